"""Reproduce Ichiki & Hayakawa's simulations: a sweep over (u_inf, St), then fits and report.

    python examples/reproduce_paper.py --quick          # 16 x 2000 a/U0: ~3 hours on 2 cores
    python examples/reproduce_paper.py                  # the paper's full grid (days)
    python examples/reproduce_paper.py --quick --scheduler tcp://host:8786   # your cluster

The quick grid runs the lines of the paper's figures: St = 10 against u_inf (Figs. 5, 10,
12: u_c, A_E, epsilon, epsilon'), u_inf = 0.3 against St (Figs. 6, 7, 11, 13, 14: V_H,
the channel-bubble transition, C_H, D_H) and two more flows in the bubbling phase for
C_H(u_inf).  Results go to results/paper_quick/ (summary.csv, fits.json, figures/,
report.md); the full grid to results/paper_full/.  Rerunning skips finished points, so an
interrupted sweep continues where it stopped.
"""
from __future__ import annotations

import argparse
import sys

from ase_fluidbed.report import write_report
from ase_fluidbed.presets import PRESETS
from ase_fluidbed.sweep import (FULL_RUN, PAPER_FLOWS, PAPER_STOKES, QUICK_POINTS, QUICK_RUN,
                                SWEEP_PRESET, run_sweep, sweep_knobs)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the quick grid (16 points x 2000 a/U0, ~3 hours on 2 cores)")
    ap.add_argument("--workers", type=int, default=2, help="local Dask workers")
    ap.add_argument("--scheduler", default=None, help="Dask scheduler address (default: local)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--total-time", type=float, default=None, help="override the run length [a/U0]")
    ap.add_argument("--out", default=None, help="results folder")
    ap.add_argument("--preset", choices=sorted(PRESETS), default=SWEEP_PRESET,
                    help="numerics preset (ase_fluidbed.presets; default fast)")
    args = ap.parse_args(argv)
    run = dict(QUICK_RUN if args.quick else FULL_RUN)
    if args.total_time:
        run["total_time"] = args.total_time
    out = args.out or ("results/paper_quick" if args.quick else "results/paper_full")
    if args.quick:
        points = [(u, st, seed) for (u, st) in QUICK_POINTS for seed in args.seeds]
    else:
        points = [(u, st, seed) for u in PAPER_FLOWS for st in PAPER_STOKES for seed in args.seeds]
    knobs, run["dt"] = sweep_knobs(args.preset)
    print(f"{len(points)} points, {run['total_time']:g} a/U0 each, knobs {knobs} -> {out}")
    res = run_sweep(None, None, out_dir=out, points=points, n_workers=args.workers,
                    scheduler=args.scheduler, knobs=knobs, **run)
    print(f"{res.computed} computed, {res.skipped} skipped, {res.failed} failed -> {res.table}")
    print(write_report(out))
    return 0 if res.failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
