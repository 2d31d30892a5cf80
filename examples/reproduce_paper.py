"""Reproduce Ichiki & Hayakawa's simulations: a sweep over (u_inf, St), then fits and report.

    python examples/reproduce_paper.py --quick          # 16 points x 2000 a/U0
    python examples/reproduce_paper.py                  # the paper's full 8 x 9 grid
    python examples/reproduce_paper.py --quick --scheduler tcp://host:8786   # your cluster

A thin wrapper of ``ase-fluidbed sweep --grid quick|full --report`` (the one entry point
of sweeps): the quick grid runs the lines of the paper's figures (St = 10 against u_inf,
u_inf = 0.3 against St, two more flows for C_H(u_inf)); results go to
results/paper_quick/ (summary.csv, fits.json, figures/, report.md), the full grid to
results/paper_full/.  Rerunning skips finished points, so an interrupted sweep continues
where it stopped.  Every point runs at the preset of ``--preset`` (default "fast").
"""
from __future__ import annotations

import argparse
import sys

from ase_fluidbed.cli import main as cli_main
from ase_fluidbed.presets import PRESETS
from ase_fluidbed.sweep import SWEEP_PRESET


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the quick grid (16 points x 2000 a/U0)")
    ap.add_argument("--workers", type=int, default=2, help="local Dask workers")
    ap.add_argument("--scheduler", default=None, help="Dask scheduler address (default: local)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--total-time", type=float, default=None, help="override the run length [a/U0]")
    ap.add_argument("--out", default=None, help="results folder")
    ap.add_argument("--preset", choices=sorted(PRESETS), default=SWEEP_PRESET,
                    help="numerics preset (ase_fluidbed.presets; default fast)")
    args = ap.parse_args(argv)
    cmd = ["sweep", "--grid", "quick" if args.quick else "full", "--workers", str(args.workers),
           "--preset", args.preset, "--seeds", *map(str, args.seeds), "--report"]
    for flag, value in (("--scheduler", args.scheduler), ("--total-time", args.total_time),
                        ("--out", args.out)):
        if value is not None:
            cmd += [flag, str(value)]
    return cli_main(cmd)


if __name__ == "__main__":
    sys.exit(main())
