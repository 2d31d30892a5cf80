"""Cost of the collision step on the paper's bed, and what the load direction does to it.

The collision kernel (:func:`ase_fluidbed.collisions.advance_with_collisions`) orders a
contact network that rests on fixed spheres "from the support up" along a load
direction.  This benchmark records the inputs of the collision step ``(X, U, V)`` along
real runs of the paper's bed in three regimes — a resting (fixed-phase) bed
``(u, St) = (0.05, 10)``, a bubbling bed ``(0.3, 10)`` and a dense overdamped bed
``(0.3, 0.1)``, plus 20 steps stored from the quick grid's ``(0.3, 0.1)`` point at
``t = 810`` (``results/collision_inputs_dense_St0.1_t810.npz``: a dense bed whose mean
``V`` points up) — and times the kernel on them with the load along gravity (what
:class:`~ase_fluidbed.EffectiveStokesDynamics` passes by default) and with the older
default, the mean terminal velocity, which in a fluidized bed can point up, away from the
distributor.  Reported per regime: median and maximum time per step, as a ratio to one
798 x 798 Cholesky timed in the same run, events, network solves, steps that hit the
event cap (their remainder then only follows the chords and overlaps are projected away).

Run: ``python benchmarks/bench_collisions.py [--quick]``; writes
``results/bench_collisions.json`` and ``results/bench_collisions.png``.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from _common import RESULTS, cholesky_unit, machine, save, save_figure  # noqa: E402

import ase_fluidbed.dynamics as dynamics  # noqa: E402
from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator  # noqa: E402
from ase_fluidbed.collisions import advance_with_collisions  # noqa: E402
from ase_fluidbed.scenes import paper_bed  # noqa: E402

REGIMES = {"resting (0.05, 10)": (0.05, 10.0), "bubbling (0.3, 10)": (0.3, 10.0),
           "dense (0.3, 0.1)": (0.3, 0.1)}
# 20 steps recorded from the quick grid's (0.3, 0.1) point at t = 810 a/U0 (its checkpoint
# is not in git): a dense bed whose mean V points up
RECORDED = {"dense (0.3, 0.1) at t = 810": "collision_inputs_dense_St0.1_t810.npz"}
DT = 0.05
LOADS = {"gravity": (0.0, 0.0, -1.0), "mean V": None}


def record_inputs(flow, stokes, t_spin, n_steps):
    """``n_steps`` collision-step inputs after ``t_spin`` a/U0 from the settled bed."""
    atoms = paper_bed()
    atoms.calc = StokesianCalculator(flow=flow, preset="paper", ewald_tol=1e-6,
                                     far_field_refresh=0.05)
    dyn = EffectiveStokesDynamics(atoms, timestep=DT, stokes=stokes)
    dyn.run(int(round(t_spin / DT)))
    rec = []
    orig = dynamics.advance_with_collisions

    def spy(X, U, V, fixed, cell, dt, st, **kw):
        rec.append((np.array(X), np.array(U), np.array(V), np.array(fixed), cell, dt, st))
        return orig(X, U, V, fixed, cell, dt, st, **kw)

    dynamics.advance_with_collisions = spy
    try:
        dyn.run(n_steps)
    finally:
        dynamics.advance_with_collisions = orig
    return rec


def load_recorded(name):
    z = np.load(RESULTS / name)
    cell = z["L"] if z["L"].shape == (3,) else None
    return [(z["X"][k], z["U"][k], z["V"][k], z["f"], cell, float(z["dt"]), float(z["st"]))
            for k in range(len(z["X"]))]


def time_kernel(rec, load):
    times, events, resolves, capped, projected = [], [], [], [], []
    X, U, V, f, L, dt, st = rec[0]
    advance_with_collisions(X, U, V, f, L, dt, st, load_direction=load)  # compile
    for X, U, V, f, L, dt, st in rec:
        t0 = time.perf_counter()
        r = advance_with_collisions(X, U, V, f, L, dt, st, load_direction=load)
        times.append(time.perf_counter() - t0)
        events.append(r.n_events)
        resolves.append(r.n_resolves)
        capped.append(r.capped)
        projected.append(r.projected)
    return dict(median_s=float(np.median(times)), max_s=float(np.max(times)),
                mean_s=float(np.mean(times)), events_mean=float(np.mean(events)),
                resolves_mean=float(np.mean(resolves)), capped_fraction=float(np.mean(capped)),
                projected_fraction=float(np.mean(projected)), steps=len(rec))


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="shorter spin-up, fewer steps")
    args = ap.parse_args()
    t_spin, n_steps = (10.0, 20) if args.quick else (40.0, 60)
    chol = cholesky_unit()
    print(f"one 798x798 Cholesky: {chol * 1e3:.2f} ms")
    payload = dict(machine=machine(), cholesky_798_s=chol, dt=DT, t_spin=t_spin,
                   steps=n_steps, regimes={})
    sources = [(name, lambda f=flow, s=stokes: record_inputs(f, s, t_spin, n_steps),
                f"recorded after {t_spin} a/U0 from the settled bed")
               for name, (flow, stokes) in REGIMES.items()]
    sources += [(name, lambda f=fname: load_recorded(f), f"stored in results/{fname}")
                for name, fname in RECORDED.items()]
    for name, get, how in sources:
        t0 = time.perf_counter()
        rec = get()
        print(f"\n{name}: {len(rec)} steps {how} ({time.perf_counter() - t0:.0f} s)")
        rows = {}
        for lname, load in LOADS.items():
            r = time_kernel(rec, load)
            r["median_per_cholesky"] = r["median_s"] / chol
            rows[lname] = r
            print(f"  load {lname:8s}: median {r['median_s'] * 1e3:8.2f} ms "
                  f"({r['median_per_cholesky']:.3f} Chol), max {r['max_s'] * 1e3:8.1f} ms, "
                  f"events {r['events_mean']:8.1f}, network solves {r['resolves_mean']:8.1f}, "
                  f"capped {r['capped_fraction']:.0%}, projected {r['projected_fraction']:.0%}")
        payload["regimes"][name] = rows
    save("bench_collisions", payload)
    plot(payload)


def plot(payload):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(payload["regimes"])
    fig, ax = plt.subplots(figsize=(8.5, 3.8))
    x = np.arange(len(names))
    for k, (lname, m) in enumerate((("gravity", "C0"), ("mean V", "C3"))):
        med = [payload["regimes"][n][lname]["median_per_cholesky"] for n in names]
        mx = [payload["regimes"][n][lname]["max_s"] / payload["cholesky_798_s"] for n in names]
        ax.bar(x + (k - 0.5) * 0.38, med, 0.38, color=m, label=f"load {lname}: median")
        ax.scatter(x + (k - 0.5) * 0.38, mx, color="k", marker="_", s=200,
                   label="max" if k == 0 else None)
    ax.set_yscale("log")
    ax.set_xticks(x, [n.replace(" at ", "\nat ") for n in names], fontsize=8)
    ax.set_ylabel("collision step / Cholesky(798)")
    ax.set_title("paper bed, dt = 0.05: collision step against the load direction")
    ax.legend(fontsize=8)
    save_figure(fig, "bench_collisions")


if __name__ == "__main__":
    main()
