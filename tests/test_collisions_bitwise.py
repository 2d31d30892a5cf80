"""The collision step gives, bit for bit, what it gave before its split into a package.

``tests/data/collision_step_digests.json`` holds the sha256 of every output of
:func:`~ase_fluidbed.collisions.advance_with_collisions` (positions, velocities, every
counter and flag, the event log), ``free_flight`` and ``find_overlaps`` on the first six
of the 20 stored dense-bed steps (``benchmarks/results/collision_inputs_dense_St0.1_t810.npz``,
St = 0.1, the bed's mean V pointing up) with both load directions, written by
``benchmarks/collision_regression.py record`` with the one-file ``collisions.py``.  That
script checks 1880 steps (stress cases, the benchmark's regimes, the paper preset's
60-step run) with ``np.array_equal``; this is its cheap sentinel.  The mean-V entries were
re-recorded once, deliberately, when the constraint weights came to be ordered away from
each network's support (this bed's mean V points up, so with that load every network
hung from the distributor upside down); the gravity entries are the one-file module's.
Bitwise results hold
on one platform (numba, LLVM, CPU): where the digests were written.  A deliberate change
of the kernel's results re-records them (and says so in its commit).
"""
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from ase_fluidbed.collisions import advance_with_collisions, find_overlaps, free_flight

ROOT = Path(__file__).resolve().parents[1]
REF = json.loads((ROOT / "tests/data/collision_step_digests.json").read_text())["digests"]
FIELDS = ("positions", "velocities", "n_collisions", "max_overlap", "n_events", "capped",
          "n_constraints", "n_resolves", "n_rebuilds", "n_held", "projected")
LOADS = {"gravity": (0.0, 0.0, -1.0), "meanV": None}


def _digest(a):
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()[:32]


def _outputs(X, U, V, f, cell, dt, st, load):
    out = {}
    for rec in (False, True):
        res = advance_with_collisions(X, U, V, f, cell, dt, st, record=rec, load_direction=load)
        for name in FIELDS:
            out[("rec_" if rec else "") + name] = np.asarray(getattr(res, name))
        if rec:
            for name in ("time", "i", "j", "kind"):
                out["log_" + name] = np.asarray(res.event_log[name])
    out["ff_disp"], out["ff_u"] = free_flight(U[~f], V[~f], dt, st)
    out["fo_pairs"], out["fo_overlap"], out["fo_shifts"] = find_overlaps(
        out["positions"], cell, tol=0.0, return_shifts=True)
    out["fo25_pairs"], out["fo25_overlap"] = find_overlaps(X, cell, contact=min(2.5, cell.min()),
                                                           tol=0.01)
    return out


@pytest.mark.parametrize("load", sorted(LOADS))
def test_dense_bed_steps_are_bitwise_the_recorded_ones(load):
    z = np.load(ROOT / "benchmarks/results/collision_inputs_dense_St0.1_t810.npz")
    f = np.asarray(z["f"], bool)
    for k in range(6):
        out = _outputs(z["X"][k], z["U"][k], z["V"][k], f, z["L"], float(z["dt"]),
                       float(z["st"]), LOADS[load])
        want = REF[f"dense_t810/{load}/{k}"]
        assert set(out) == set(want)
        bad = sorted(name for name, a in out.items() if _digest(a) != want[name])
        assert not bad, f"step {k}: {bad} differ from the recorded outputs"
