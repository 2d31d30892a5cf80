"""Speed-only knobs of the matrix-free step, each against its answer.

Three constants change how fast a matrix-free step is, never what it solves for:

- ``hydro.matrix_free.LONG_WAVE_MAX_RANK``: columns of the long-wave Woodbury term of the
  preconditioner (two per 3D mode).  A preconditioner changes the iterations, not the
  solution (to the solve tolerance, 1e-6).
- ``hydro.fast_ewald.PRODUCTS_PER_BIND``: how many products a bind of the real-space pairs
  is spread over in the Ewald split's cost model; it moves r_cut, so the answer moves within
  the Ewald tolerance (1e-5).
- the cell side of ``hydro.real_space.spatial_order`` (4 a; ``off`` keeps the bed's order):
  the order in which pairs are summed, so the answer moves by round-off.

Each value runs in a fresh process (the knob patched before anything is built) that times
whole steps of ``EffectiveStokesDynamics`` (fast preset, matrix-free, u = 0.3, St = 10,
dt 0.5) on the 3D bed of ``bench_scaling.py`` and saves the terminal velocities of the first
configuration; the parent reports each step in Cholesky(798) units of its own process and
the largest velocity difference from the default, relative to the largest velocity.

Run on a quiet machine, one thread (the environment is set for the children)::

    python benchmarks/bench_knobs.py [--n 4000] [--repeats 3]

Writes ``results/bench_knobs.json``, ``results/bench_knobs.png``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import machine, save, save_figure  # noqa: E402

#: The values tried per knob; the first of each list is not special, ``DEFAULTS`` is.
KNOBS = {"long_wave_rank": [0, 200, 400, 600],
         "products_per_bind": [10.0, 30.0, 100.0],
         "order_side": ["off", 2.0, 4.0, 8.0]}
DEFAULTS = {"long_wave_rank": 400, "products_per_bind": 30.0, "order_side": 4.0}
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1", "ASE_FLUIDBED_THREADS": "1"}


def patch(knob, value):
    """Set one knob in this process, before any operator is built."""
    from ase_fluidbed.hydro import fast_ewald, matrix_free, real_space

    if knob == "long_wave_rank":
        matrix_free.LONG_WAVE_MAX_RANK = int(value)
    elif knob == "products_per_bind":
        fast_ewald.PRODUCTS_PER_BIND = float(value)
    elif knob == "order_side":
        if value == "off":
            real_space.spatial_order = lambda positions, cell, side=4.0: \
                np.arange(len(positions))
        else:
            original = real_space.spatial_order
            real_space.spatial_order = lambda positions, cell, side=float(value): \
                original(positions, cell, side)
    else:
        raise ValueError(f"unknown knob {knob!r}; known: {sorted(KNOBS)}")


def child(knob, value, n, steps, out):
    """One process: patch, velocities of the first configuration, timed steps."""
    patch(knob, value)
    from bench_scaling import full_step_atoms, time_full_steps

    from ase_fluidbed import StokesianCalculator

    atoms = full_step_atoms(n, planar=False)
    atoms.calc = StokesianCalculator(flow=0.3, preset="fast", linear_solver="matrix_free",
                                     matrix_free_above=None)
    np.save(out + ".npy", atoms.calc.get_terminal_velocities(atoms))
    row = time_full_steps(n, False, "matrix_free", steps=steps)
    Path(out + ".json").write_text(json.dumps(dict(row, knob=knob, value=value)))


def run_child(knob, value, n, steps, timeout):
    """``(row, velocities)`` of one fresh process (None, None on failure)."""
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "r")
        cmd = [sys.executable, __file__, "--child", knob, str(value), "--n", str(n),
               "--steps", str(steps), "--out", out]
        try:
            subprocess.run(cmd, check=True, timeout=timeout, env={**os.environ, **ONE_THREAD})
        except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
            print(f"  {knob} = {value}: failed ({exc})", flush=True)
            return None, None
        return json.loads(Path(out + ".json").read_text()), np.load(out + ".npy")


def measure(n, steps, repeats, timeout):
    """Every knob value ``repeats`` times; the median step and the velocity difference."""
    result = {}
    for knob, values in KNOBS.items():
        rows, vel = [], {}
        for value in values:
            runs = []
            for _ in range(repeats):
                row, v = run_child(knob, value, n, steps, timeout)
                if row is not None:
                    runs.append(row)
                    vel[str(value)] = v
            if not runs:
                continue
            ratio = [r["step_per_cholesky"] for r in runs]
            rows.append(dict(value=value, step_per_cholesky=float(np.median(ratio)),
                             spread=[float(min(ratio)), float(max(ratio))],
                             step_s=float(np.median([r["step_s"] for r in runs])),
                             iterations=runs[0]["iterations_per_solve"],
                             runs=len(runs),
                             per_run=[{k: r[k] for k in ("step_s", "cholesky_798_s",
                                                          "step_per_cholesky")}
                                      for r in runs]))
            print(f"  {knob} = {value}: {rows[-1]['step_per_cholesky']:.1f} Cholesky "
                  f"({rows[-1]['step_s']:.2f} s, {rows[-1]['iterations']:.1f} its)", flush=True)
        ref = vel.get(str(DEFAULTS[knob]))
        for r in rows:
            v = vel.get(str(r["value"]))
            r["velocity_difference"] = (None if ref is None or v is None else
                                        float(np.max(np.abs(v - ref)) / np.max(np.abs(ref))))
        result[knob] = rows
    return result


def markdown(payload):
    lines = [f"# Speed-only knobs of the matrix-free step (N = {payload['n']}, 3D, "
             "one thread)", "",
             "| knob | value | step [Cholesky] | runs' range | s | GMRES its | "
             "max ΔV / max V against the default |", "|---|---|---|---|---|---|---|"]
    for knob, rows in payload["knobs"].items():
        for r in rows:
            mark = " (default)" if str(r["value"]) == str(DEFAULTS[knob]) else ""
            dv = "—" if r["velocity_difference"] is None else f"{r['velocity_difference']:.1e}"
            lines.append(f"| {knob} | {r['value']}{mark} | {r['step_per_cholesky']:.1f} | "
                         f"{r['spread'][0]:.1f}–{r['spread'][1]:.1f} | {r['step_s']:.2f} | "
                         f"{r['iterations']:.1f} | {dv} |")
    return "\n".join(lines) + "\n"


def plot(payload):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.0), layout="constrained")
    axes = fig.subplots(1, len(payload["knobs"]))
    for ax, (knob, rows) in zip(np.atleast_1d(axes), payload["knobs"].items()):
        labels = [str(r["value"]) for r in rows]
        y = [r["step_per_cholesky"] for r in rows]
        lo = [r["step_per_cholesky"] - r["spread"][0] for r in rows]
        hi = [r["spread"][1] - r["step_per_cholesky"] for r in rows]
        colors = ["C3" if str(r["value"]) == str(DEFAULTS[knob]) else "C0" for r in rows]
        ax.bar(labels, y, yerr=[lo, hi], color=colors, capsize=3)
        ax.set_title(knob, fontsize=9)
        ax.set_ylabel("step [Cholesky(798)]")
    fig.suptitle(f"matrix-free step, N = {payload['n']} (red: default)", fontsize=9)
    return save_figure(fig, "bench_knobs")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=4000, help="mobile + fixed spheres (3D bed)")
    ap.add_argument("--steps", type=int, default=4, help="steps per process (first: set-up)")
    ap.add_argument("--repeats", type=int, default=3, help="processes per knob value")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per process")
    ap.add_argument("--child", nargs=2, metavar=("KNOB", "VALUE"), help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        knob, value = args.child
        child(knob, value if value == "off" else float(value), args.n, args.steps, args.out)
        return
    payload = dict(machine=machine(), n=args.n, steps=args.steps, repeats=args.repeats,
                   defaults=DEFAULTS, knobs=measure(args.n, args.steps, args.repeats,
                                                    args.timeout))
    save("bench_knobs", payload)
    text = markdown(payload)
    (Path(__file__).parent / "results" / "bench_knobs.md").write_text(text)
    plot(payload)
    print(text)


if __name__ == "__main__":
    main()
