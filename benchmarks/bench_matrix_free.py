"""The full model ``R = (M^inf)^-1 + R_lub`` of large beds, matrix-free (issue 17, items 2–3).

:class:`ase_fluidbed.hydro.matrix_free.MatrixFreeSolver` — fast Ewald products of ``M^inf``
(``O(N log N)``), sparse lubrication, GMRES on the mobility form preconditioned by the
sparse Cholesky factor of the pruned, shifted near field and the fixed spheres' dense
mobility — against the dense path (Ewald matrix, inverse, Cholesky) on

* 3D beds (``--phi``, several allowed): random spheres in a cubic cell (random sequential
  addition up to 0.35, a jittered FCC lattice above, where addition jams), the lowest 4 %
  fixed, ``u = 0.3``;
* with ``--planar``: planar beds of ``n`` spheres at one ``y`` in a ``(Lx, 2, 100)`` cell,
  the lowest ``n / 25`` fixed (the issue's 4096 + 160 in (544, 2, 100) is ``--sizes 4256``).

For each (N, phi): GMRES iterations, the seconds of one solve (set-up included: operator,
pair lists, factorizations) and, up to ``--dense-max``, of the dense solve and the
difference of the two answers (max |dV| / max |V| over the mobile spheres).  Times are
also ratios to one 798 x 798 Cholesky timed in the same run.

Iteration counts do not depend on the machine; the times do.  On a quiet machine::

    python benchmarks/bench_matrix_free.py --sizes 1000 2000 4000 8000 16000 --phi 0.1 0.2 0.3 0.45
    python benchmarks/bench_matrix_free.py --planar --sizes 1064 2128 4256 --dense-max 2200

write ``results/bench_matrix_free.json`` (``_planar`` for planar beds).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from _common import cholesky_unit, machine, save  # noqa: E402
from bench_fast_ewald import planar_bed  # noqa: E402
from bench_scaling import random_bed  # noqa: E402

from ase_fluidbed.hydro import HydroSettings, solve_terminal_velocities  # noqa: E402
from ase_fluidbed.hydro.matrix_free import DEFAULT_LONG_WAVE, MatrixFreeSolver  # noqa: E402
from ase_fluidbed.hydro.near_field import DEFAULT_PRUNE, DEFAULT_SKIN  # noqa: E402

FLOW = 0.3
KNOBS = dict(lub_cutoff=4.0, min_gap=1e-4)


def dense_bed(n, phi, seed=0, jitter=0.12):
    """``n`` spheres near volume fraction ``phi``: a jittered FCC lattice (phi > 0.35)."""
    rng = np.random.default_rng(seed)
    cells = int(np.ceil((n / 4) ** (1 / 3)))
    c = (4 * (4.0 / 3.0) * np.pi / phi) ** (1 / 3)
    jitter = min(jitter, 0.9 * (c / np.sqrt(2) - 2.0) / (2 * np.sqrt(3)))
    if c / np.sqrt(2) < 2.0 + 2 * jitter * np.sqrt(3):
        raise ValueError(f"phi = {phi} is too dense for the jittered lattice")
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    g = np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), -1).reshape(-1, 1, 3)
    pos = ((g + basis) * c).reshape(-1, 3)
    pos = pos[rng.permutation(len(pos))[:n]] + rng.uniform(-jitter, jitter, (n, 3))
    cell = np.full(3, cells * c)
    fixed = np.zeros(n, bool)
    fixed[np.argsort(pos[:, 2])[:max(1, n // 25)]] = True
    return pos, cell, fixed


def scene(n, phi, planar):
    if planar:
        pos, cell = planar_bed(n, phi2d=phi)
        fixed = np.zeros(n, bool)
        fixed[np.argsort(pos[:, 2])[:max(1, n // 25)]] = True
        return pos, cell, fixed
    return random_bed(n, phi=phi) if phi <= 0.35 else dense_bed(n, phi)


def run_one(n, phi, args, chol):
    pos, cell, fixed = scene(n, phi, args.planar)
    comps = (0, 2) if args.planar else (0, 1, 2)
    t0 = time.perf_counter()
    solver = MatrixFreeSolver(cell, components=comps, ewald_tol=args.tol, n=n,
                              backend=args.backend, solve_rtol=args.gmres_tol, prune=args.prune,
                              prune_skin=args.prune_skin, fixed_block=args.fixed_block,
                              long_wave=args.long_wave, **KNOBS)
    v, info = solver.solve(pos, fixed, flow=FLOW)
    t_mf = time.perf_counter() - t0
    row = dict(n=n, phi=phi, long_wave=args.long_wave, fixed_block=args.fixed_block, grid=list(solver.operator.params.modes),
               r_cut=solver.operator.params.r_cut, matrix_free_s=t_mf,
               matrix_free_per_cholesky=t_mf / chol, gmres_iterations=info["iterations"],
               gmres_residual=info["residual"], lubrication_nonzeros=info["lubrication_nonzeros"],
               factor=solver.near_field.method, prune=args.prune, prune_skin=args.prune_skin,
               factor_nonzeros=solver.near_field.factor_nonzeros)
    if n <= args.dense_max:
        st = HydroSettings(ewald_tol=args.tol, planar=args.planar, far_field="ewald", **KNOBS)
        t0 = time.perf_counter()
        ref = solve_terminal_velocities(pos, cell, fixed, st, flow=FLOW).terminal_velocities
        t_d = time.perf_counter() - t0
        mob = ~fixed
        row.update(dense_s=t_d, dense_per_cholesky=t_d / chol,
                   difference=float(np.abs(v[mob] - ref[mob]).max() / np.abs(ref[mob]).max()))
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 2000, 4000, 8000, 16000])
    ap.add_argument("--phi", type=float, nargs="+", default=[0.3],
                    help="volume fractions (3D) or area fractions (planar)")
    ap.add_argument("--planar", action="store_true")
    ap.add_argument("--dense-max", type=int, default=2000)
    ap.add_argument("--tol", type=float, default=1e-6, help="Ewald accuracy of both paths")
    ap.add_argument("--gmres-tol", type=float, default=1e-6)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--prune", type=float, default=DEFAULT_PRUNE,
                    help="range [a] of the preconditioner's near field")
    ap.add_argument("--prune-skin", type=float, default=DEFAULT_SKIN,
                    help="Verlet skin [a] of the preconditioner's pair list")
    ap.add_argument("--fixed-block", default="self", choices=("dense", "self"))
    ap.add_argument("--long-wave", type=float, default=DEFAULT_LONG_WAVE,
                    help="wavenumber [1/a] of the preconditioner's long-wave correction")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    chol = cholesky_unit()
    print(f"one 798x798 Cholesky: {chol * 1e3:.2f} ms (median)")
    rows = []
    for phi in args.phi:
        for n in args.sizes:
            row = run_one(n, phi, args, chol)
            rows.append(row)
            dense = (f"; dense {row['dense_s']:.3g} s ({row['dense_per_cholesky']:.3g} "
                     f"Cholesky), max|dV|/max|V| {row['difference']:.2e}"
                     if "dense_s" in row else "")
            print(f"phi = {phi} N = {n}: matrix-free {row['matrix_free_s']:.3g} s "
                  f"({row['matrix_free_per_cholesky']:.3g} Cholesky), {row['gmres_iterations']} "
                  f"GMRES its (residual {row['gmres_residual']:.1e}), factor nnz "
                  f"{row['factor_nonzeros']}, modes {row['grid']}, "
                  f"r_cut {row['r_cut']:.2f}{dense}", flush=True)
    name = args.out or ("bench_matrix_free_planar" if args.planar else "bench_matrix_free")
    save(name, dict(machine=machine(), cholesky_798_s=chol, flow=FLOW, knobs=KNOBS,
                    tol=args.tol, gmres_tol=args.gmres_tol, prune=args.prune,
                    prune_skin=args.prune_skin, fixed_block=args.fixed_block,
                    planar=args.planar, rows=rows))


if __name__ == "__main__":
    main()
