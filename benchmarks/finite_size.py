"""Finite-size study of the paper's bed along x (issue 17, item 4).

The paper's cell is 34 a wide (Sec. II) and its author calls the size an artefact of the
computers of the time.  This study runs the paper's point (u_inf, St) = (0.3, 10) with
the fast preset (its St rule: dt 0.5 there) in beds 1, 2, 4 (, 8) times as wide, with as
many spheres per width (:func:`ase_fluidbed.scenes.wide_paper_bed`: L_x = 34, 68, 136,
272; 256, 512, 1024, 2048 mobile spheres, L_z = 100), and compares per sphere:

* Ē (eq. 4), H̄ and V_H (eq. 5), D_x (eq. 7) -- each seed's blocking error, combined over
  seeds by :func:`ase_fluidbed.analysis.aggregate_points` (the larger of the propagated
  errors and the seed scatter);
* V_H N / 256: if columns of the bed a few bubbles wide fluctuate independently, the
  variance of the mean height falls like 1/L_x, and this product stays flat;
* the bubbles (:func:`ase_fluidbed.analysis.voids.void_statistics`): tracked bubbles per
  a/U0 and bubbles seen per frame, both per 256 spheres (per paper width), their mean
  area, median rise velocity and lifetime, from each seed's whole window (its summary).
  Errors: the scatter of the same statistics over ``--blocks`` sub-windows of every
  seed's window (400 a/U0 at 2000 a/U0 a run, 200 at 1000: much longer than a bubble's
  life; a bubble cut by a block edge counts in neither), std / sqrt(n); without the
  trajectories (a fresh clone) the seed scatter.

Runs go through :func:`ase_fluidbed.sweep.run_sweep` (resumable: a finished point is
skipped, an interrupted one resumes from its checkpoint) into
``results/finite_size/Lx<L>/``; the table, figure and JSON go to ``results/finite_size/``::

    nohup python benchmarks/finite_size.py > runs/finite_size.log 2>&1 &
    python benchmarks/finite_size.py --widths 8 --seeds 0 --total 1000   # if affordable

``--table-only`` rebuilds the table from the points found (trajectories are needed for
the bubble errors; they are not committed, so a fresh clone's table omits those).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))

from ase_fluidbed.analysis import aggregate_points, read_table  # noqa: E402
from ase_fluidbed.analysis.summary import VALUE_ERRORS  # noqa: E402
from ase_fluidbed.presets import resolve_preset  # noqa: E402
from ase_fluidbed.scenes import PAPER_CELL, PAPER_N_MOBILE  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent / "results" / "finite_size"
FLOW, STOKES = 0.3, 10.0
# width -> (seeds, total time [a/U0]): the issue's >= 2 seeds x >= 2000 a/U0 for the two
# smaller cells, >= 1 seed x >= 1000 a/U0 for the larger
PLAN = {1: ((0, 1), 2000.0), 2: ((0, 1), 2000.0), 4: ((0,), 1000.0), 8: ((0,), 1000.0)}
SUMMARY_VALUES = ("E_mean", "H_mean", "V_H", "D_x")
BUBBLE_VALUES = ("bubble_rate", "bubbles_per_frame", "bubble_area", "rise_velocity",
                 "lifetime")
PER_WIDTH = ("bubble_rate", "bubbles_per_frame")  # extensive: divided by the width
def err_key(key):
    """The error column of ``key``: the summaries' own name, else ``<key>_err``."""
    return VALUE_ERRORS.get(key, key + "_err")


def scene_name(width):
    return "paper_bed" if width == 1 else f"wide_paper_bed_x{width}"


def point_dir(width, root=None):
    return Path(root or ROOT) / f"Lx{width * PAPER_CELL[0]:g}"


def run_width(width, seeds, total, workers, root=None):
    """Run (or resume) the seeds of one width; returns the sweep's result."""
    from ase_fluidbed.sweep import run_sweep

    preset = resolve_preset("fast")
    knobs = {**preset.simulate_knobs()}
    if width != 1:
        knobs["scene"] = scene_name(width)
    points = [(FLOW, STOKES, s) for s in seeds]
    return run_sweep(None, None, points=points, out_dir=point_dir(width, root), knobs=knobs,
                     total_time=total, dt=preset.timestep_at, sample_interval=1.0,
                     n_workers=min(workers, len(points)),
                     scheduler="sync" if workers == 1 or len(points) == 1 else None)


def bubble_blocks(width, n_blocks, root=None):
    """Bubble statistics of each sub-window of each seed (needs the trajectories)."""
    from ase_fluidbed.analysis.voids import void_statistics

    blocks = []
    for pdir in sorted((point_dir(width, root) / "points").glob("u*_St*_seed*")):
        traj, summ = pdir / "trajectory.h5md", pdir / "summary.json"
        if not (traj.exists() and summ.exists()):
            continue
        s = json.loads(summ.read_text())
        edges = np.linspace(s["t_start"], s["t_end"], n_blocks + 1)
        for a, b in zip(edges[:-1], edges[1:]):
            # every frame (1 a/U0 apart), as the summaries' whole-window statistics
            v = void_statistics(traj, t_start=a, t_end=b, every=1)
            blocks.append({k: float(v[k]) for k in BUBBLE_VALUES})
    return blocks


def _whole_window_bubbles(width, root=None):
    """Each seed's whole-window bubble statistics from its summary (no trajectory)."""
    out = []
    for summ in sorted((point_dir(width, root) / "points").glob("u*_St*_seed*/summary.json")):
        s = json.loads(summ.read_text())
        out.append({k: (np.nan if s.get("void_" + k) is None else float(s["void_" + k]))
                    for k in BUBBLE_VALUES})
    return out


def width_row(width, n_blocks, root=None):
    """One row of the table: per-sphere observables of one width, with errors (None when
    the width has no finished point)."""
    table = read_table(point_dir(width, root) / "summary.csv")
    ok = np.asarray(table.get("status", ["ok"] * len(table["flow"])), object) == "ok"
    if not ok.any():
        return None
    agg = aggregate_points(table)
    n_mobile = width * PAPER_N_MOBILE
    row = dict(width=width, L_x=width * PAPER_CELL[0], n_mobile=n_mobile,
               n_seeds=int(agg["n_seeds"][0]),
               time_window=float(np.sum(np.asarray(table["time_window"], float)[ok])))
    for k in SUMMARY_VALUES:
        row[k], row[err_key(k)] = float(agg[k][0]), float(agg[err_key(k)][0])
    row["V_H_scaled"] = row["V_H"] * n_mobile / PAPER_N_MOBILE
    row["V_H_scaled_err"] = row["V_H_err"] * n_mobile / PAPER_N_MOBILE
    # values: the seeds' whole-window statistics (the same with or without trajectories);
    # errors: the scatter over sub-windows where the trajectories are here, else over seeds
    whole = _whole_window_bubbles(width, root)
    blocks = bubble_blocks(width, n_blocks, root)
    row["n_bubble_blocks"] = len(blocks)
    for k in BUBBLE_VALUES:
        scale = 1.0 / width if k in PER_WIDTH else 1.0
        vals = _finite([w[k] for w in whole])
        row[k] = float(vals.mean()) * scale if len(vals) else None
        spread = _finite([b[k] for b in blocks]) if blocks else vals
        row[k + "_err"] = (float(spread.std(ddof=1) / math.sqrt(len(spread))) * scale
                           if len(spread) > 1 else None)
    return row


def _finite(values):
    v = np.asarray(values, float)
    return v[np.isfinite(v)]


COLUMNS = [("E_mean", "Ē [U0²]", 4), ("H_mean", "H̄ [a]", 4), ("V_H", "V_H [a²]", 3),
           ("V_H_scaled", "V_H N/256 [a²]", 3), ("D_x", "D_x [a U0]", 3),
           ("bubble_rate", "bubbles per a/U0 per 256", 4),
           ("bubbles_per_frame", "bubbles per frame per 256", 3),
           ("bubble_area", "area [a²]", 3), ("rise_velocity", "rise [U0]", 3),
           ("lifetime", "lifetime [a/U0]", 3)]


def _fmt(v, e, digits):
    if v is None:
        return "n/a"
    return f"{v:.{digits}g}" + ("" if e is None else f" ± {e:.2g}")


def markdown(rows):
    head = "| L_x [a] | N | seeds | window [a/U0] | " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (4 + len(COLUMNS))]
    for r in rows:
        cells = [_fmt(r[k], r.get(err_key(k)), d) for k, _, d in COLUMNS]
        lines.append(f"| {r['L_x']:g} | {r['n_mobile']} | {r['n_seeds']} | "
                     f"{r['time_window']:g} | " + " | ".join(cells) + " |")
    ref = rows[0]
    lines += ["", f"Relative to L_x = {ref['L_x']:g} (z = difference / combined error):", "",
              "| L_x [a] | " + " | ".join(c[1] for c in COLUMNS) + " |",
              "|" + "---|" * (1 + len(COLUMNS))]
    for r in rows[1:]:
        cells = []
        for k, _, _ in COLUMNS:
            a, b = ref[k], r[k]
            ea, eb = ref.get(err_key(k)), r.get(err_key(k))
            if a is None or b is None or not a:
                cells.append("n/a")
                continue
            rel = f"{100 * (b - a) / abs(a):+.1f} %"
            if ea is not None and eb is not None and (ea or eb):
                rel += f", {(b - a) / math.hypot(ea, eb):+.1f} σ"
            cells.append(rel)
        lines.append(f"| {r['L_x']:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figure(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ["E_mean", "H_mean", "V_H_scaled", "D_x", "bubble_rate", "rise_velocity"]
    labels = {k: lab for k, lab, _ in COLUMNS}
    fig, axes = plt.subplots(2, 3, figsize=(11, 6), constrained_layout=True)
    lx = np.array([r["L_x"] for r in rows])
    for ax, k in zip(axes.ravel(), keys):
        y = np.array([np.nan if r[k] is None else r[k] for r in rows], float)
        e = np.array([np.nan if r.get(err_key(k)) is None else r[err_key(k)] for r in rows])
        ax.errorbar(lx, y, yerr=e, marker="o", capsize=3)
        ax.set_xscale("log", base=2)
        ax.set_xticks(lx, [f"{v:g}" for v in lx])
        ax.set_xlabel("L_x [a]")
        ax.set_ylabel(labels[k])
    fig.suptitle(f"Finite size along x: u∞ = {FLOW:g}, St = {STOKES:g}, fast preset "
                 "(bubble counts per 256 spheres)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--widths", type=int, nargs="+", default=[1, 2, 4],
                   help="multiples of the paper's width 34 a (default 1 2 4)")
    p.add_argument("--seeds", type=int, nargs="+", help="seeds (default: the plan's)")
    p.add_argument("--total", type=float, help="a/U0 per run (default: the plan's)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--blocks", type=int, default=4, help="bubble sub-windows per seed")
    p.add_argument("--table-only", action="store_true")
    p.add_argument("--out", type=Path, default=ROOT, help=f"study folder (default {ROOT})")
    args = p.parse_args(argv)
    for w in args.widths:
        if w < 1:
            p.error(f"--widths must be >= 1, got {w}")
        seeds, total = PLAN.get(w, ((0,), 1000.0))
        if not args.table_only:
            res = run_width(w, args.seeds or seeds, args.total or total, args.workers,
                            args.out)
            print(f"L_x = {w * PAPER_CELL[0]:g}: {res.computed} computed, {res.skipped} "
                  f"skipped, {res.failed} failed", flush=True)
    widths = sorted(w for w in set(PLAN) | set(args.widths)
                    if (point_dir(w, args.out) / "summary.csv").exists())
    rows = []
    for w in widths:
        row = width_row(w, args.blocks, args.out)
        if row is not None:
            rows.append(row)
        else:  # e.g. its one run failed: see failures.json there; a rerun retries it
            print(f"L_x = {w * PAPER_CELL[0]:g}: no finished point (the run writes why to "
                  f"failures.json in {point_dir(w, args.out)}); left out of the table",
                  flush=True)
    if not rows:
        print("no finished points")
        return 1
    out = Path(args.out)
    (out / "finite_size.json").write_text(json.dumps(rows, indent=2))
    (out / "finite_size.md").write_text(markdown(rows))
    figure(rows, out / "finite_size.png")
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
