"""Benchmark of the dynamics on the paper's bed (issue: dynamics).

Seconds per step and simulated time units per wall second at the default accuracy, with
the split between hydrodynamics (terminal-velocity solve), collisions and bookkeeping,
and collisions per step; also as ratios to one 798 x 798 Cholesky timed in the same run.
Prints and saves ``results/bench_dynamics.json`` and ``results/bench_dynamics.png``.

Run: ``python benchmarks/bench_dynamics.py [--steps 400] [--flow 0.3] [--stokes 10]``
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from _common import cholesky_unit, machine, save  # noqa: E402

from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator  # noqa: E402
from ase_fluidbed.scenes import paper_bed  # noqa: E402


def run(flow, stokes, dt, steps, knobs):
    atoms = paper_bed()
    atoms.calc = StokesianCalculator(flow=flow, **{"preset": "paper", **knobs})
    dyn = EffectiveStokesDynamics(atoms, timestep=dt, stokes=stokes)
    rows = []
    marks = []
    for _ in dyn.irun(steps):
        marks.append(time.perf_counter())
        if dyn.nsteps:
            rows.append(dict(dyn.last_step, t=dyn.get_time()))
    walls = np.diff(marks)  # whole iterations: step, solve, observers
    return atoms, dyn, rows, walls


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--flow", type=float, default=0.3)
    ap.add_argument("--stokes", type=float, default=10.0)
    ap.add_argument("--dt", type=float, default=0.05)
    args = ap.parse_args()
    chol = cholesky_unit()
    print(f"one 798x798 Cholesky: {chol * 1e3:.2f} ms (median)")
    atoms, dyn, rows, walls = run(args.flow, args.stokes, args.dt, args.steps, {})
    half = len(rows) // 2  # the second half: the bed is moving
    late = rows[half:]
    wall = float(np.median(walls[half:]))
    coll = float(np.median([r["seconds_collisions"] for r in late]))
    hydro_solve = float(np.median([r["seconds_hydro"] for r in late]))
    book = wall - hydro_solve - coll
    per_step = dict(total=wall, hydrodynamics=hydro_solve, collisions=coll, bookkeeping=book)
    payload = dict(machine=machine(), cholesky_798_s=chol, flow=args.flow, stokes=args.stokes,
                   dt=args.dt, steps=args.steps, seconds_per_step=per_step,
                   seconds_per_step_per_cholesky={k: v / chol for k, v in per_step.items()},
                   time_units_per_wall_second=args.dt / wall,
                   collisions_per_step_mean=float(np.mean([r["collisions"] for r in late])),
                   collisions_per_step_max=int(np.max([r["collisions"] for r in late])),
                   max_overlap=float(np.max([r["max_overlap"] for r in rows])),
                   far_field_builds=atoms.calc.solver.builds, solves=atoms.calc.solver.solves)
    print(f"\npaper bed, u = {args.flow}, St = {args.stokes}, dt = {args.dt}, {args.steps} steps")
    for k, v in per_step.items():
        print(f"  {k:14s} {v * 1e3:8.2f} ms/step = {v / chol:6.2f} Cholesky(798)")
    print(f"  simulated time per wall second: {payload['time_units_per_wall_second']:.3f} a/U0")
    print(f"  collisions per step: mean {payload['collisions_per_step_mean']:.2f}, "
          f"max {payload['collisions_per_step_max']}; worst overlap {payload['max_overlap']:.2e}")
    save("bench_dynamics", payload)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    t = [r["t"] for r in rows]
    ax[0].plot(t, walls * 1e3, lw=0.6, label="whole step")
    ax[0].plot(t, [r["seconds_hydro"] * 1e3 for r in rows], lw=0.6, label="hydrodynamics")
    ax[0].plot(t, [r["seconds_collisions"] * 1e3 for r in rows], lw=0.6, label="collisions")
    ax[0].axhline(chol * 1e3, color="k", ls="--", lw=0.8, label="one Cholesky(798)")
    ax[0].set_xlabel("t [a/U0]")
    ax[0].set_ylabel("ms per step")
    ax[0].legend()
    ax[1].bar(list(per_step)[1:], [per_step[k] / chol for k in list(per_step)[1:]])
    ax[1].set_ylabel("median time per step / Cholesky(798)")
    fig.tight_layout()
    path = __import__("pathlib").Path(__file__).parent / "results" / "bench_dynamics.png"
    fig.savefig(path, dpi=120)
    print(f"saved {path}")


if __name__ == "__main__":
    main()
