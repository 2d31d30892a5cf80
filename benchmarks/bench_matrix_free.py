"""The full model ``R = (M^inf)^-1 + R_lub`` of large 3D beds, matrix-free (issue: performance).

:func:`ase_fluidbed.hydro.matrix_free.matrix_free_terminal_velocities` — spectral Ewald
products of ``M^inf`` (``O(N log N)``), sparse lubrication, GMRES on the mobility form —
against the dense path (Ewald matrix, inverse, Cholesky; ``linear_solver="direct"``) on
the 3D beds of ``bench_scaling.py`` (random spheres at volume fraction 0.3 in a cubic
cell, the lowest 4 % fixed, u = 0.3).  For each N: the seconds of one terminal-velocity
solve of each path (the dense one only up to ``--dense-max``; it is O(N^3)), the GMRES
iterations, and the difference of the two answers (max |dV| / max |V|).  Every time is
also a ratio to one 798 x 798 Cholesky timed in the same run.

Run: ``python benchmarks/bench_matrix_free.py [--sizes 1000 2000 4000 8000]``; writes
``results/bench_matrix_free.json`` and ``results/bench_matrix_free.png``.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from _common import cholesky_unit, machine, save, save_figure  # noqa: E402
from bench_scaling import random_bed  # noqa: E402

from ase_fluidbed.hydro import HydroSettings, solve_terminal_velocities  # noqa: E402
from ase_fluidbed.hydro.matrix_free import matrix_free_terminal_velocities  # noqa: E402
from ase_fluidbed.hydro.spectral_ewald import SpectralEwaldMobility  # noqa: E402

FLOW = 0.3
KNOBS = dict(lub_cutoff=4.0, min_gap=1e-4)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 2000, 4000, 8000])
    ap.add_argument("--dense-max", type=int, default=2000,
                    help="largest N also solved densely (bench_scaling.py times 4000)")
    ap.add_argument("--tol", type=float, default=1e-6, help="Ewald accuracy of both paths")
    ap.add_argument("--gmres-tol", type=float, default=1e-6)
    args = ap.parse_args()
    chol = cholesky_unit()
    print(f"one 798x798 Cholesky: {chol * 1e3:.2f} ms (median)")
    rows = []
    for n in args.sizes:
        pos, cell, fixed = random_bed(n)
        t0 = time.perf_counter()
        op = SpectralEwaldMobility(cell, args.tol)
        t_setup = time.perf_counter() - t0
        t0 = time.perf_counter()
        v, info = matrix_free_terminal_velocities(pos, cell, fixed, flow=FLOW, tol=args.tol,
                                                  gmres_tol=args.gmres_tol, operator=op,
                                                  **KNOBS)
        t_mf = time.perf_counter() - t0
        row = dict(n=n, grid=list(op.params.grid), operator_setup_s=t_setup,
                   matrix_free_s=t_mf, matrix_free_per_cholesky=t_mf / chol,
                   gmres_iterations=info["iterations"], gmres_residual=info["residual"],
                   lubrication_nonzeros=info["lubrication_nonzeros"])
        if n <= args.dense_max:
            st = HydroSettings(tol=args.tol, planar=False, far_field="ewald", **KNOBS)
            t0 = time.perf_counter()
            ref = solve_terminal_velocities(pos, cell, fixed, st, flow=FLOW).terminal_velocities
            t_d = time.perf_counter() - t0
            mob = ~fixed
            row.update(dense_s=t_d, dense_per_cholesky=t_d / chol,
                       difference=float(np.abs(v[mob] - ref[mob]).max()
                                        / np.abs(ref[mob]).max()))
        rows.append(row)
        dense = (f"; dense {row['dense_s']:.3g} s ({row['dense_per_cholesky']:.3g} Cholesky), "
                 f"max|dV|/max|V| {row['difference']:.2e}" if "dense_s" in row else "")
        print(f"N = {n}: matrix-free {t_mf:.3g} s ({t_mf / chol:.3g} Cholesky), "
              f"{info['iterations']} GMRES its (residual {info['residual']:.1e}), grid "
              f"{op.params.grid}{dense}", flush=True)
    payload = dict(machine=machine(), cholesky_798_s=chol, flow=FLOW, knobs=KNOBS,
                   tol=args.tol, gmres_tol=args.gmres_tol, rows=rows)
    save("bench_matrix_free", payload)
    plot(payload)


def plot(payload):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = payload["rows"]
    fig, ax = plt.subplots(figsize=(6, 4.2))
    n = [r["n"] for r in rows]
    ax.loglog(n, [r["matrix_free_per_cholesky"] for r in rows], "o-",
              label="matrix-free (spectral Ewald + sparse R_lub, GMRES)")
    dn = [r for r in rows if "dense_s" in r]
    if dn:
        ax.loglog([r["n"] for r in dn], [r["dense_per_cholesky"] for r in dn], "s-",
                  label="dense (Ewald matrix, inverse, Cholesky)")
    import json

    from _common import RESULTS

    scaling = RESULTS / "bench_scaling.json"
    if scaling.exists():  # the dense step up to N = 4000, timed by bench_scaling.py
        sc = json.loads(scaling.read_text())
        three_d = [r for r in sc["rows"] if not r["planar"] and r["n"] >= min(n)]
        ax.loglog([r["n"] for r in three_d],
                  [r["step_direct_s"] / sc["cholesky_798_s"] for r in three_d], "s:",
                  color="C1", mfc="none", label="dense step (bench_scaling.py, its own run)")
    for r in rows:
        ax.annotate(f"{r['gmres_iterations']} its", (r["n"], r["matrix_free_per_cholesky"]),
                    fontsize=7)
    ax.set_xlabel("N spheres (3D beds, φ = 0.3, 4 % fixed)")
    ax.set_ylabel("one terminal-velocity solve / Cholesky(798)")
    ax.set_title("full model R = (M∞)⁻¹ + R_lub: matrix-free against dense")
    ax.legend(fontsize=7)
    save_figure(fig, "bench_matrix_free")


if __name__ == "__main__":
    main()
