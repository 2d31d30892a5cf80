"""Benchmark of the hydrodynamics core (issue: hydrodynamics core).

Prints and saves ``results/bench_hydro.json`` and ``results/bench_hydro.png``:

* times of the mobility build, the lubrication assembly and the terminal-velocity solve
  on the paper's 266-sphere bed and on 1000 random spheres at volume fraction 0.3 in a
  cube, each also as a ratio to one 798 x 798 LAPACK Cholesky timed in the same run;
* speed against error of ``mobility_matrix`` for tol = 1e-3 ... 1e-10 against a
  tol = 1e-13 reference (max |dM| / max |M|), and of the planar table's grid spacing.

Run: ``python benchmarks/bench_hydro.py`` (add ``--quick`` to skip the 1000-sphere case).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from _common import cholesky_unit, machine, median_time, save  # noqa: E402

from ase_fluidbed.hydro import (HydroSettings, lubrication_matrix, mobility_matrix,  # noqa: E402
                                solve_terminal_velocities)
from ase_fluidbed.hydro.ewald import ewald_parameters, periodic_mobility  # noqa: E402
from ase_fluidbed.hydro.planar_table import planar_periodic_mobility, planar_table  # noqa: E402
from ase_fluidbed.hydro.resistance import _mobility  # noqa: E402


def random_suspension(n, phi, rng):
    """``n`` non-overlapping spheres at volume fraction ``phi`` in a cube (sequential addition)."""
    box = (n * 4.0 / 3.0 * np.pi / phi) ** (1 / 3)
    cell = np.full(3, box)
    pos = np.empty((0, 3))
    while len(pos) < n:
        p = rng.uniform(0, box, 3)
        d = pos - p
        d -= cell * np.rint(d / cell)
        if len(pos) == 0 or np.einsum("ij,ij->i", d, d).min() > 4.0 * 1.0001:
            pos = np.vstack([pos, p])
    return pos, cell


def paper_scene():
    from ase_fluidbed.scenes import paper_bed
    from ase_fluidbed.spheres import fixed_mask

    atoms = paper_bed()
    return atoms.positions.copy(), np.diag(atoms.cell[:]).copy(), fixed_mask(atoms)


def time_case(name, pos, cell, fixed, chol, tol=1e-6):
    from ase_fluidbed.threads import kernel_threads, limit_threads

    planar = bool(np.ptp(pos[:, 1]) < 1e-12)
    comps = (0, 2) if planar else (0, 1, 2)
    # every part under the thread policy the solver itself applies
    with limit_threads(kernel_threads(len(comps) * len(pos))):
        return _time_case(name, pos, cell, fixed, chol, tol, comps, planar)


def _time_case(name, pos, cell, fixed, chol, tol, comps, planar):
    settings = HydroSettings(ewald_tol=tol)
    out = {}
    out["mobility_s"] = median_time(lambda: _mobility(pos, cell, tol, None, comps, settings), 5)
    out["mobility_ewald_s"] = median_time(
        lambda: periodic_mobility(pos, cell, tol=tol, components=comps), 3)
    out["lubrication_s"] = median_time(lambda: lubrication_matrix(pos, cell, components=comps), 5)
    out["terminal_velocity_solve_s"] = median_time(
        lambda: solve_terminal_velocities(pos, cell, fixed, settings, flow=0.3), 5)
    ratios = {k[:-2] + "_per_cholesky": v / chol for k, v in out.items()}
    out.update(ratios)
    out.update(n=len(pos), planar=planar, tol=tol)
    print(f"\n{name} (N = {len(pos)}, planar = {planar}, tol = {tol:g}):")
    for k in ("mobility", "mobility_ewald", "lubrication", "terminal_velocity_solve"):
        print(f"  {k:26s} {out[k + '_s'] * 1e3:9.2f} ms  = {out[k + '_per_cholesky']:7.2f} Cholesky")
    return out


def tol_curve(pos, cell, tols):
    from ase_fluidbed.threads import kernel_threads, limit_threads

    with limit_threads(kernel_threads(3 * len(pos))):
        return _tol_curve(pos, cell, tols)


def _tol_curve(pos, cell, tols):
    ref = mobility_matrix(pos, cell, ewald_tol=1e-13)
    scale = np.abs(ref).max()
    rows = []
    for tol in tols:
        t = median_time(lambda: mobility_matrix(pos, cell, ewald_tol=tol), 3)
        err = np.abs(mobility_matrix(pos, cell, ewald_tol=tol) - ref).max() / scale
        p = ewald_parameters(tuple(cell), tol)
        rows.append(dict(tol=tol, seconds=t, max_rel_error=float(err), xi=p.xi, r_cut=p.r_cut,
                         k_cut=p.k_cut))
        print(f"  tol {tol:8.0e}: {t * 1e3:8.2f} ms, max rel error {err:9.2e} "
              f"(xi {p.xi:.3f}, r_cut {p.r_cut:.1f}, k_cut {p.k_cut:.2f})")
    return rows


def spacing_curve(pos, cell, spacings):
    from ase_fluidbed.threads import kernel_threads, limit_threads

    with limit_threads(kernel_threads(2 * len(pos))):
        return _spacing_curve(pos, cell, spacings)


def _spacing_curve(pos, cell, spacings):
    idx = np.arange(3 * len(pos)).reshape(-1, 3)[:, [0, 2]].ravel()
    ref = mobility_matrix(pos, cell, ewald_tol=1e-13)[np.ix_(idx, idx)]
    scale = np.abs(ref).max()
    rows = []
    for h in spacings:
        planar_table.cache_clear()
        import time as _t
        t0 = _t.perf_counter()
        planar_table(tuple(cell), 1e-12, h)
        build = _t.perf_counter() - t0
        t = median_time(lambda: planar_periodic_mobility(pos, cell, tol=1e-12, spacing=h), 5)
        err = np.abs(planar_periodic_mobility(pos, cell, tol=1e-12, spacing=h) - ref).max() / scale
        rows.append(dict(spacing=h, seconds=t, table_build_seconds=build, max_rel_error=float(err)))
        print(f"  spacing {h:5.3f}: {t * 1e3:7.2f} ms per build of M, table {build:6.2f} s once, "
              f"max rel error {err:9.2e}")
    return rows


def plot(payload, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chol = payload["cholesky_798_s"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    rows = payload["tol_curve_paper_bed"]
    ax[0].loglog([r["max_rel_error"] for r in rows], [r["seconds"] / chol for r in rows], "o-",
                 label="direct Ewald, 3D (3N)")
    for r in rows:
        ax[0].annotate(f"{r['tol']:.0e}", (r["max_rel_error"], r["seconds"] / chol), fontsize=7)
    rows = payload["spacing_curve_paper_bed"]
    ax[0].loglog([r["max_rel_error"] for r in rows], [r["seconds"] / chol for r in rows], "s-",
                 label="planar table (2N)")
    for r in rows:
        ax[0].annotate(f"h={r['spacing']:g}", (r["max_rel_error"], r["seconds"] / chol), fontsize=7)
    ax[0].set_xlabel("max |ΔM| / max |M|")
    ax[0].set_ylabel("build time / Cholesky(798)")
    ax[0].set_title("far field M∞ of the paper's bed: speed vs error")
    ax[0].legend()
    cases = [c for c in ("paper_bed", "random_1000_phi0.3") if c in payload]
    parts = ["mobility", "lubrication", "terminal_velocity_solve"]
    x = np.arange(len(parts))
    for k, c in enumerate(cases):
        ax[1].bar(x + 0.4 * k, [payload[c][p + "_per_cholesky"] for p in parts], 0.4, label=c)
    ax[1].set_xticks(x + 0.2, ["M∞ build", "R_lub", "V solve (all)"])
    ax[1].set_yscale("log")
    ax[1].axhline(3.0, color="k", ls="--", lw=0.8)
    ax[1].text(0, 3.2, "target: solve ≤ 3 Cholesky", fontsize=8)
    ax[1].set_ylabel("time / Cholesky(798)")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"saved {path}")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="skip the 1000-sphere case")
    args = ap.parse_args()
    chol = cholesky_unit()
    chol_all = cholesky_unit(threads=__import__("numba").config.NUMBA_NUM_THREADS)
    print(f"one 798x798 Cholesky: {chol * 1e3:.2f} ms (median, thread policy: 1 thread); "
          f"{chol_all * 1e3:.2f} ms on all threads")
    payload = dict(machine=machine(), cholesky_798_s=chol, cholesky_798_all_threads_s=chol_all)
    pos, cell, fixed = paper_scene()
    payload["paper_bed"] = time_case("paper bed", pos, cell, fixed, chol)
    print("\nmobility_matrix (3D Ewald) speed vs error on the paper's bed:")
    payload["tol_curve_paper_bed"] = tol_curve(pos, cell, [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8,
                                                           1e-9, 1e-10])
    print("\nplanar table spacing vs error on the paper's bed:")
    payload["spacing_curve_paper_bed"] = spacing_curve(pos, cell, [0.4, 0.2, 0.1, 0.05])
    if not args.quick:
        rpos, rcell = random_suspension(1000, 0.3, np.random.default_rng(1))
        payload["random_1000_phi0.3"] = time_case("random 1000 spheres, phi = 0.3", rpos, rcell,
                                                  np.zeros(1000, bool), chol)
    target = payload["paper_bed"]["terminal_velocity_solve_per_cholesky"]
    payload["target_solve_le_3_cholesky_met"] = bool(target <= 3.0)
    print(f"\ntarget (paper bed solve at tol 1e-6 <= 3 Cholesky): {target:.2f} -> "
          f"{'met' if target <= 3.0 else 'NOT met'}")
    save("bench_hydro", payload)
    plot(payload, __import__("pathlib").Path(__file__).parent / "results" / "bench_hydro.png")


if __name__ == "__main__":
    main()
