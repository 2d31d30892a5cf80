"""Cost per step in a developed bubbling bed, for the settings of ``bench_performance.py``.

``bench_performance.py`` starts its runs 10-20 a/U0 after the flow is switched on, when
the bed is still expanding and the spheres move slowly: the far field (``far_field_refresh``)
is rebuilt there about once in 13 steps.  In the developed bed the spheres move faster and
it is rebuilt about every third step.  This script starts from the quick grid's (0.3, 10)
point at t = 1000 a/U0 (``results/state_u0.3_St10_t1000.npz``: positions and velocities)
and times the recommended and fastest settings that ``bench_performance.py`` chose (and
the recommended knobs at the default time step, when it chose another one; read
from ``results/bench_performance.json``; the settings below when it is missing), the
sweeps' setting and the paper's model side by side, interleaved in chunks of 20 steps,
each chunk against a 798 x 798 Cholesky timed just before it.

Run: ``python benchmarks/bench_developed_bed.py [--rounds 12]``; writes
``results/bench_developed_bed.json``.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from _common import RESULTS, machine, save  # noqa: E402
# the same interleaved chunk timing from the same state as bench_performance's
from bench_performance import CHUNK_STEPS, DEVELOPED_STATE, developed_costs  # noqa: E402

from ase_fluidbed.presets import PRESETS  # noqa: E402

SETTINGS = {
    "recommended": dict(ewald_tol=1e-6, lub_cutoff=3.5, min_gap=1e-4, far_field_refresh=0.1,
                        far_field_precision="single"),
    "fastest": dict(ewald_tol=1e-5, lub_cutoff=3.5, min_gap=1e-4, far_field_refresh=0.1,
                    far_field_precision="single", linear_solver="mixed", solve_rtol=1e-8),
    # (the label is a key of the committed results: kept as it was)
    "quick grid's run (tol 1e-6, refresh 0.05)": dict(ewald_tol=1e-6, far_field_refresh=0.05),
}
DT = 0.05
# the presets of the registry, each at its own time step and integrator
PRESET_SETTINGS = {f"preset {name}": (dict(preset=name), p.timestep)
                   for name, p in PRESETS.items() if name != "reference"}


def chosen_settings():
    """The recommended and fastest knobs of ``bench_performance.json`` (with their dt)."""
    import json

    path = RESULTS / "bench_performance.json"
    out = {}
    if path.exists():
        perf = json.loads(path.read_text())
        for label in ("recommended", "fastest", "recommended_default_dt"):
            run = perf.get(label + "_run")
            if run:
                out[label] = (dict(run["knobs"]), float(run["dt"]))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=12, help="chunks per setting")
    args = ap.parse_args()
    settings = {name: (knobs, DT) for name, knobs in SETTINGS.items()}
    settings.update(PRESET_SETTINGS)
    for label, choice in chosen_settings().items():
        settings[label] = choice
        print(f"{label}: {choice[0]}, dt {choice[1]} (bench_performance.json)")
    rows = {}
    for name, (knobs, dt), r in zip(settings, settings.values(),
                                    developed_costs(list(settings.values()), args.rounds)):
        rows[name] = dict(knobs=knobs, dt=dt, seconds_per_step=r["seconds_per_step"],
                          step_per_cholesky=r["step_per_cholesky"], quartiles=r["quartiles"],
                          far_field_builds=r["builds"], solves=r["solves"],
                          time_units_per_wall_second=r["time_units_per_wall_second"])
        print(f"{name:34s} {r['seconds_per_step'] * 1e3:6.2f} ms/step = "
              f"{r['step_per_cholesky']:.3f} Cholesky(798) (quartiles {r['quartiles'][0]:.2f}-"
              f"{r['quartiles'][1]:.2f}); far field built {r['builds']} times in {r['solves']} "
              f"solves; {r['time_units_per_wall_second']:.2f} a/U0 per wall second")
    z = np.load(DEVELOPED_STATE)
    save("bench_developed_bed", dict(machine=machine(), state_time=float(z["time"]),
                                     chunk_steps=CHUNK_STEPS, rounds=args.rounds, rows=rows))


if __name__ == "__main__":
    main()
