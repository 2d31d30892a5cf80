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
import time

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from _common import RESULTS, cholesky_unit, machine, save  # noqa: E402

from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator  # noqa: E402
from ase_fluidbed.scenes import paper_bed  # noqa: E402

SETTINGS = {
    "recommended": dict(tol=1e-6, lub_cutoff=3.5, min_gap=1e-4, far_field_refresh=0.1,
                        far_field_precision="single"),
    "fastest": dict(tol=1e-5, lub_cutoff=3.5, min_gap=1e-4, far_field_refresh=0.1,
                    far_field_precision="single", linear_solver="mixed", cg_tol=1e-8),
    "sweeps (tol 1e-6, refresh 0.05)": dict(tol=1e-6, far_field_refresh=0.05),
    "paper's model (M_inf every step)": dict(tol=1e-6),
}
CHUNK = 20
DT = 0.05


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
    z = np.load(RESULTS / "state_u0.3_St10_t1000.npz")
    settings = {name: (knobs, DT) for name, knobs in SETTINGS.items()}
    for label, choice in chosen_settings().items():
        settings[label] = choice
        print(f"{label}: {choice[0]}, dt {choice[1]} (bench_performance.json)")
    dyns = {}
    for name, (knobs, dt) in settings.items():
        atoms = paper_bed()
        atoms.positions = z["positions"]
        atoms.set_velocities(z["velocities"])
        atoms.calc = StokesianCalculator(flow=float(z["flow"]), **knobs)
        dyn = EffectiveStokesDynamics(atoms, timestep=dt, stokes=float(z["stokes"]))
        dyn.run(5)
        dyns[name] = (dyn, atoms)
    times = {name: [] for name in settings}
    for _ in range(args.rounds):
        for name, (dyn, _) in dyns.items():
            unit = cholesky_unit(repeat=5)
            t0 = time.perf_counter()
            dyn.run(CHUNK)
            t = (time.perf_counter() - t0) / CHUNK
            times[name].append((t, t / unit))
    rows = {}
    for name, (dyn, atoms) in dyns.items():
        v = np.array(times[name])
        s = atoms.calc.solver
        knobs, dt = settings[name]
        rows[name] = dict(knobs=knobs, dt=dt, seconds_per_step=float(np.median(v[:, 0])),
                          step_per_cholesky=float(np.median(v[:, 1])),
                          quartiles=[float(np.percentile(v[:, 1], 25)),
                                     float(np.percentile(v[:, 1], 75))],
                          far_field_builds=s.builds, solves=s.solves,
                          time_units_per_wall_second=float(dt / np.median(v[:, 0])))
        r = rows[name]
        print(f"{name:34s} {r['seconds_per_step'] * 1e3:6.2f} ms/step = "
              f"{r['step_per_cholesky']:.3f} Cholesky(798) (quartiles {r['quartiles'][0]:.2f}-"
              f"{r['quartiles'][1]:.2f}); far field built {s.builds} times in {s.solves} solves; "
              f"{r['time_units_per_wall_second']:.2f} a/U0 per wall second")
    save("bench_developed_bed", dict(machine=machine(), state_time=float(z["time"]),
                                     chunk_steps=CHUNK, rounds=args.rounds, rows=rows))


if __name__ == "__main__":
    main()
