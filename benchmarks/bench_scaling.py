"""Cost against size: seconds per step and how each part grows with N (issue: performance).

Scenes: the paper's planar bed (N = 266, 2N unknowns) and 3D beds of N = 266, 1000, 2000
and 4000 random spheres at volume fraction 0.3 in a cubic periodic cell, the lowest 4 %
fixed (a distributor).  For each, the parts of one time step are timed separately under
the thread policy the solver applies (:mod:`ase_fluidbed.threads`):

* ``far_field``: building ``M^inf`` (direct Ewald sum; the planar table for the paper bed);
* ``far_inverse``: ``(M^inf)^-1`` (LAPACK potrf + potri) -- with ``far_field_refresh`` both
  are paid once per refresh, not per step;
* ``lubrication``: pair search (cell list) and assembly of ``R_lub``;
* ``factor_solve``: Cholesky factorization of ``R_MM`` and the solve (``linear_solver="direct"``);
* ``cg_solve``: the warm-started CG of ``linear_solver="cg"`` after one step's motion
  (preconditioned with the factor of the previous step; iterations reported);
* ``collisions``: one step of the event-driven collision kernel (``U = V``, dt = 0.05).

Every time is also a ratio to one 798 x 798 Cholesky timed in the same run, and the
growth exponent between the two largest sizes is printed.  The dense direct path grows
like ``N^3`` in ``far_inverse`` and ``factor_solve``.  ``pme_matvec`` is the matrix-free
spectral Ewald product ``M^inf f`` (:mod:`ase_fluidbed.hydro.spectral_ewald`, ``O(N log N)``,
its error against the dense Ewald matrix reported); ``fast_matvec`` the fast product of
:mod:`ase_fluidbed.hydro.fast_ewald` (real-space pairs + NUFFT, 3D and planar, error
reported); with ``--matrix-free``, ``matrix_free_step`` is one full matrix-free solve of
the model (:class:`~ase_fluidbed.hydro.matrix_free.MatrixFreeSolver`, set-up included,
GMRES iterations reported) and ``step_matrix_free_s`` the step it makes with the
collisions: the smallest N where it beats ``step_direct_s`` is
``hydro.dense_limits.MATRIX_FREE_CROSSOVER`` (in unknowns).  For ``--pme-sizes`` only the
products and the matrix-free solves are timed (no dense matrix).

Run: ``python benchmarks/bench_scaling.py [--sizes 266 1000 2000 4000] [--matrix-free]``
(on a quiet machine: ``--sizes 266 1000 2000 4000 --pme-sizes 8000 16000 --matrix-free``).
Saves ``results/bench_scaling.json`` and ``results/bench_scaling.png``.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from _common import cholesky_unit, machine, median_time, save  # noqa: E402

from ase_fluidbed.collisions import advance_with_collisions  # noqa: E402
from ase_fluidbed.hydro import HydroSettings  # noqa: E402
from ase_fluidbed.hydro.iterative import cholesky_factor, preconditioned_cg  # noqa: E402
from ase_fluidbed.hydro.resistance import (_components, _linear_system, _mobility,  # noqa: E402
                                           _spd_inverse, far_field_resistance)
from ase_fluidbed.hydro.lubrication import lubrication_matrix  # noqa: E402
from ase_fluidbed.hydro.spectral_ewald import (SpectralEwaldMobility,  # noqa: E402
                                               far_field_terminal_velocities)

PARTS = ("far_field", "far_inverse", "lubrication", "factor_solve", "cg_solve", "collisions",
         "pme_matvec", "dense_matvec", "fast_matvec", "matrix_free_step")


def random_bed(n, phi=0.3, seed=0):
    """``n`` non-overlapping spheres at volume fraction ``phi`` in a cube; lowest 4 % fixed."""
    rng = np.random.default_rng(seed)
    box = (n * 4.0 / 3.0 * np.pi / phi) ** (1 / 3)
    cell = np.full(3, box)
    # random sequential addition with a cell list (O(N))
    nb = max(1, int(box / 2.0))
    h = box / nb
    grid = {}
    pos = []
    while len(pos) < n:
        p = rng.uniform(0, box, 3)
        c = tuple((p // h).astype(int) % nb)
        ok = True
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    for q in grid.get(((c[0] + dx) % nb, (c[1] + dy) % nb, (c[2] + dz) % nb), ()):
                        d = pos[q] - p
                        d -= cell * np.rint(d / cell)
                        if d @ d < 4.0 * 1.0001:
                            ok = False
                            break
        if ok:
            grid.setdefault(c, []).append(len(pos))
            pos.append(p)
    pos = np.array(pos)
    fixed = np.zeros(n, bool)
    fixed[np.argsort(pos[:, 2])[:max(1, n // 25)]] = True
    return pos, cell, fixed


def paper_scene():
    from ase_fluidbed.scenes import paper_bed
    from ase_fluidbed.spheres import fixed_mask

    atoms = paper_bed()
    return atoms.positions.copy(), np.diag(atoms.cell[:]).copy(), fixed_mask(atoms)


def time_matrix_free(pos, cell, fixed, comps, tol, t, out, dense=None):
    """The fast product (and its error against ``dense``) and one matrix-free solve."""
    from ase_fluidbed.hydro.fast_ewald import FastEwaldMobility
    from ase_fluidbed.hydro.matrix_free import MatrixFreeSolver

    op = FastEwaldMobility(cell, tol, components=comps, n=len(pos))
    op.bind(pos)
    f = np.random.default_rng(1).standard_normal((len(pos), len(comps)))
    t["fast_matvec"] = median_time(lambda: op.apply(f), 3)
    out["fast_matvec_modes"] = list(op.params.modes)
    if dense is not None:
        ref = (dense @ f.ravel()).reshape(f.shape)
        out["fast_matvec_error"] = float(np.abs(op.apply(f) - ref).max() / np.abs(ref).max())
    if out.get("with_matrix_free"):
        t0 = time.perf_counter()
        solver = MatrixFreeSolver(cell, components=comps, ewald_tol=tol, n=len(pos),
                                  solve_rtol=1e-6)
        _, info = solver.solve(pos, fixed, flow=0.3)
        t["matrix_free_step"] = time.perf_counter() - t0
        out["matrix_free_iterations"] = info["iterations"]


def time_parts(pos, cell, fixed, chol, tol=1e-6, repeat=3, matrix_free=False):
    from ase_fluidbed.threads import kernel_threads, limit_threads

    settings = HydroSettings(ewald_tol=tol)
    comps = _components(pos, "auto")
    n_unk = len(comps) * len(pos)
    out = dict(n=len(pos), unknowns=n_unk, planar=len(comps) == 2,
               threads=kernel_threads(n_unk), with_matrix_free=matrix_free)
    with limit_threads(kernel_threads(n_unk)):
        t = {}
        m = None

        def far():
            nonlocal m
            m = _mobility(pos, cell, tol, None, comps, settings)

        t["far_field"] = median_time(far, repeat, warmup=0 if len(pos) > 1500 else 1)
        t["far_inverse"] = median_time(lambda: _spd_inverse(m, "M"), repeat,
                                       warmup=0 if len(pos) > 1500 else 1)
        far_inv = far_field_resistance(pos, cell, settings, comps)
        t["lubrication"] = median_time(
            lambda: lubrication_matrix(pos, cell, components=comps, out=far_inv.copy()), repeat)
        system = _linear_system(pos, cell, fixed, settings, 0.3, -1.0, None, far_inv)

        def direct():
            f = cholesky_factor(system.r_mm)
            from scipy.linalg import lapack
            lapack.dpotrs(f, system.rhs)

        t["factor_solve"] = median_time(direct, repeat, warmup=0 if len(pos) > 1500 else 1)
        # one step of motion: the spheres move along their terminal velocities by dt = 0.05
        factor = cholesky_factor(system.r_mm)
        from scipy.linalg import lapack
        x0 = lapack.dpotrs(factor, system.rhs)[0]
        v = np.zeros_like(pos)
        mob = ~fixed
        rel = x0.reshape(-1, len(comps))
        v[np.ix_(np.flatnonzero(mob), comps)] = rel
        v[mob, 2] += 0.3
        res = advance_with_collisions(pos, v, v, fixed, cell, 0.05, 10.0)
        moved = res.positions
        sys2 = _linear_system(moved, cell, fixed, settings, 0.3, -1.0, None, far_inv)
        its = []

        def cg():
            x, k, ok = preconditioned_cg(sys2.r_mm, sys2.rhs, factor, x0=x0, rtol=1e-8,
                                         maxiter=200)
            its.append(k if ok else -k)

        t["cg_solve"] = median_time(cg, repeat, warmup=0)
        t["collisions"] = median_time(
            lambda: advance_with_collisions(pos, v, v, fixed, cell, 0.05, 10.0), repeat)
        if len(comps) == 3:
            op = SpectralEwaldMobility(cell, tol)
            f = np.random.default_rng(1).standard_normal(pos.shape)
            t["pme_matvec"] = median_time(lambda: op.matvec(pos, f), repeat)
            dense = (m @ f.ravel()).reshape(pos.shape)
            out["pme_matvec_error"] = float(np.abs(op.matvec(pos, f) - dense).max()
                                            / np.abs(dense).max())
            t["dense_matvec"] = median_time(lambda: m @ f.ravel(), repeat)
        time_matrix_free(pos, cell, fixed, comps, tol, t, out, dense=m)
    out["seconds"] = t
    out["per_cholesky"] = {k: s / chol for k, s in t.items()}
    out["cg_iterations"] = its[-1]
    out["step_direct_s"] = t["far_field"] + t["far_inverse"] + t["lubrication"] \
        + t["factor_solve"] + t["collisions"]
    if "matrix_free_step" in t:
        out["step_matrix_free_s"] = t["matrix_free_step"] + t["collisions"]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[266, 1000, 2000, 4000])
    ap.add_argument("--pme-sizes", type=int, nargs="*", default=[8000, 16000],
                    help="sizes timed with the matrix-free far field only (no dense matrix)")
    ap.add_argument("--matrix-free", action="store_true",
                    help="also time one full matrix-free solve at every size")
    args = ap.parse_args()
    chol = cholesky_unit()
    print(f"one 798x798 Cholesky: {chol * 1e3:.2f} ms (median)")
    rows = []
    scenes = [("paper bed (planar)", *paper_scene())]
    scenes += [(f"3D bed N = {n}", *random_bed(n)) for n in args.sizes]
    for name, pos, cell, fixed in scenes:
        t0 = time.perf_counter()
        r = time_parts(pos, cell, fixed, chol, repeat=1 if len(pos) > 1500 else 3,
                       matrix_free=args.matrix_free)
        r["name"] = name
        rows.append(r)
        parts = "  ".join(f"{k} {r['seconds'][k]:.3g}s ({r['per_cholesky'][k]:.3g})"
                          for k in PARTS if k in r["seconds"])
        print(f"{name}: {parts}; CG its {r['cg_iterations']}; full direct step "
              f"{r['step_direct_s']:.3g} s = {r['step_direct_s'] / chol:.3g} Cholesky "
              f"[{time.perf_counter() - t0:.0f} s]", flush=True)
    pme_rows = []
    for n in args.pme_sizes:
        pos, cell, fixed = random_bed(n)
        op = SpectralEwaldMobility(cell, 1e-6)
        f = np.random.default_rng(1).standard_normal(pos.shape)
        with __import__("ase_fluidbed.threads", fromlist=["x"]).limit_threads(2):
            tm = median_time(lambda: op.matvec(pos, f), 1)
            t0 = time.perf_counter()
            _, its = far_field_terminal_velocities(pos, cell, fixed, flow=0.3, operator=op)
            ts = time.perf_counter() - t0
        extra, tt = dict(with_matrix_free=args.matrix_free), {}
        time_matrix_free(pos, cell, fixed, (0, 1, 2), 1e-6, tt, extra)
        pme_rows.append(dict(n=n, grid=list(op.params.grid), pme_matvec_s=tm,
                             far_field_solve_s=ts, far_field_solve_iterations=its,
                             pme_matvec_per_cholesky=tm / chol, **extra,
                             **{k + "_s": v for k, v in tt.items()}))
        print(f"PME N = {n}: matvec {tm:.3g} s ({tm / chol:.3g} Cholesky), grid "
              f"{op.params.grid}; matrix-free far-field solve {ts:.3g} s ({its} CG its)",
              flush=True)
    three_d = [r for r in rows if not r["planar"]]
    growth = {}
    if len(three_d) >= 2:
        a, b = three_d[-2], three_d[-1]
        for k in PARTS:
            if k not in a["seconds"] or k not in b["seconds"]:
                continue
            growth[k] = float(np.log(b["seconds"][k] / a["seconds"][k]) / np.log(b["n"] / a["n"]))
        print("growth exponent between N = {} and {}: ".format(a["n"], b["n"])
              + ", ".join(f"{k} {v:.2f}" for k, v in growth.items()))
    payload = dict(machine=machine(), cholesky_798_s=chol, rows=rows, growth_exponents=growth,
                   pme_only=pme_rows)
    save("bench_scaling", payload)
    plot(payload)


def plot(payload):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from _common import RESULTS

    chol = payload["cholesky_798_s"]
    rows = [r for r in payload["rows"] if not r["planar"]]
    fig, ax = plt.subplots(figsize=(6, 4.2))
    n = [r["n"] for r in rows]
    for k in PARTS:
        if all(k in r["per_cholesky"] for r in rows):
            ax.loglog(n, [r["per_cholesky"][k] for r in rows], "o-", label=k)
    pme = payload.get("pme_only", [])
    if pme:
        ax.loglog([r["n"] for r in pme], [r["pme_matvec_per_cholesky"] for r in pme], "s:",
                  color="C6", label="pme_matvec (matrix-free only)")
    ax.loglog(n, [r["step_direct_s"] / chol for r in rows], "k--", label="step (direct)")
    paper = [r for r in payload["rows"] if r["planar"]]
    if paper:
        ax.plot([paper[0]["n"]], [paper[0]["step_direct_s"] / chol], "k*", ms=10,
                label="paper bed step (planar)")
    ax.set_xlabel("N spheres (3D beds, φ = 0.3)")
    ax.set_ylabel("seconds / Cholesky(798)")
    ax.set_title("cost of the parts of one step against N")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(RESULTS / "bench_scaling.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
