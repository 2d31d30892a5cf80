"""Bitwise regression record of the collision step (issue 16: the split of collisions).

Records the inputs and every output of :func:`ase_fluidbed.collisions.advance_with_collisions`
(positions, velocities, every counter and flag of the result, the event log), and of
``free_flight`` and ``find_overlaps`` on the same inputs, over

* ``dense_t810``: the 20 steps stored in ``results/collision_inputs_dense_St0.1_t810.npz``,
  with the load along gravity and with the mean ``V`` (``bench_collisions.py``'s two loads);
* ``bench``: the three regimes of ``bench_collisions.py`` (resting, bubbling, dense; its full
  spin-up of 40 a/U0 and 60 recorded steps), both loads;
* ``stress``: every step of every case of ``tests/stress/cases.py`` (quick and slow), as
  :func:`tests.stress.cases.run_case` runs them through the ASE layer;
* ``paper60``: the 60 steps of ``tests/test_presets.py::test_paper_preset_is_bitwise_the_old_default``
  (the paper preset on the 24 + 4 bed, flow 0.6, St 1).

Usage::

    python benchmarks/collision_regression.py record [--out runs/collision_regression]
    python benchmarks/collision_regression.py check  [--out ...] [--chain]

``record`` (run once, with the code to be preserved) writes ``record.npz`` (tens of MB:
not committed; ``runs/`` is ignored) and ``digests.json`` (sha256 of every array, small).
``check`` replays every stored input through the current code and reports every array
equal (``np.array_equal``, dtype and shape included) or the first differences;
``--chain`` also re-runs the dynamics that produced the inputs (so hydrodynamics and the
periodic geometry are covered too) and compares the inputs themselves.  Exit status 1 on
any difference.  Bitwise means: same machine, same numba and LLVM.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

RESULT_FIELDS = ("positions", "velocities", "n_collisions", "max_overlap", "n_events", "capped",
                 "n_constraints", "n_resolves", "n_rebuilds", "n_held", "projected")
LOG_FIELDS = ("time", "i", "j", "kind")
LOADS = {"gravity": (0.0, 0.0, -1.0), "meanV": None}


# --------------------------------------------------------------------------------------
# gathering the inputs
# --------------------------------------------------------------------------------------
def _spy_dynamics(sink, tag):
    """Context: every call of the dynamics' collision step appends ``(tag, args, kwargs)``."""
    import contextlib

    import ase_fluidbed.dynamics as dynamics

    @contextlib.contextmanager
    def cm():
        real = dynamics.advance_with_collisions

        def spy(positions, U, V, fixed, cell, dt, stokes, **kw):
            sink.append(dict(tag=tag, X=np.array(positions, float), U=np.array(U, float),
                             V=np.array(V, float), fixed=np.array(fixed, bool),
                             cell=None if cell is None else np.array(cell, float), dt=float(dt),
                             stokes=float(stokes), overlap_tol=float(kw.get("overlap_tol", 1e-9)),
                             max_events=kw.get("max_events"),
                             load=None if kw.get("load_direction") is None
                             else np.array(kw["load_direction"], float)))
            return real(positions, U, V, fixed, cell, dt, stokes, **kw)

        dynamics.advance_with_collisions = spy
        try:
            yield
        finally:
            dynamics.advance_with_collisions = real
    return cm()


def inputs_dense_t810():
    z = np.load(ROOT / "benchmarks/results/collision_inputs_dense_St0.1_t810.npz")
    cell = z["L"] if z["L"].shape == (3,) else None
    out = []
    for lname, load in LOADS.items():
        for k in range(len(z["X"])):
            out.append(dict(tag=f"dense_t810/{lname}/{k}", X=z["X"][k], U=z["U"][k], V=z["V"][k],
                            fixed=np.asarray(z["f"], bool), cell=cell, dt=float(z["dt"]),
                            stokes=float(z["st"]), overlap_tol=1e-9, max_events=None,
                            load=None if load is None else np.array(load)))
    return out


def inputs_bench(t_spin=40.0, n_steps=60):
    import bench_collisions as bc

    out = []
    for name, (flow, stokes) in bc.REGIMES.items():
        t0 = time.perf_counter()
        rec = bc.record_inputs(flow, stokes, t_spin, n_steps)
        print(f"  bench {name}: {len(rec)} steps ({time.perf_counter() - t0:.0f} s)", flush=True)
        for lname, load in LOADS.items():
            for k, (X, U, V, f, L, dt, st) in enumerate(rec):
                out.append(dict(tag=f"bench/{name}/{lname}/{k}", X=X, U=U, V=V,
                                fixed=np.asarray(f, bool),
                                cell=None if L is None else np.array(L, float), dt=float(dt),
                                stokes=float(st), overlap_tol=1e-9, max_events=None,
                                load=None if load is None else np.array(load)))
    return out


def inputs_stress():
    from tests.stress.cases import all_cases, run_case

    out = []
    for case in all_cases():
        t0 = time.perf_counter()
        sink = []
        with _spy_dynamics(sink, None):
            rec = run_case(case)
        for k, r in enumerate(sink):
            r["tag"] = f"stress/{case.name}/{k}"
        out += sink
        print(f"  stress {case.name}: {len(sink)} steps, passed {rec['passed']} "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
    return out


def inputs_paper60():
    from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
    from ase_fluidbed.scenes import bed

    atoms = bed(24, 4, (12.0, 2.0, 40.0), planar=True, seed=0)
    atoms.calc = StokesianCalculator(flow=0.6, preset="paper")
    sink = []
    with _spy_dynamics(sink, None):
        EffectiveStokesDynamics(atoms, stokes=1.0).run(60)
    for k, r in enumerate(sink):
        r["tag"] = f"paper60/{k}"
    ref = np.load(ROOT / "tests/data/paper_default_small_bed_60_steps.npz")
    same = (np.array_equal(atoms.positions, ref["positions"])
            and np.array_equal(atoms.get_velocities(), ref["velocities"]))
    print(f"  paper60: {len(sink)} steps, end state bitwise the stored one: {same}", flush=True)
    return sink


SOURCES = {"dense_t810": inputs_dense_t810, "bench": inputs_bench, "stress": inputs_stress,
           "paper60": inputs_paper60}


# --------------------------------------------------------------------------------------
# outputs of the current code on one input
# --------------------------------------------------------------------------------------
def outputs(inp):
    """Every output of the public collision functions on one input, as a flat dict."""
    from ase_fluidbed.collisions import advance_with_collisions, find_overlaps, free_flight

    args = (inp["X"], inp["U"], inp["V"], inp["fixed"], inp["cell"], inp["dt"], inp["stokes"])
    kw = dict(overlap_tol=inp["overlap_tol"], max_events=inp["max_events"],
              load_direction=inp["load"])
    out = {}
    for rec in (False, True):
        res = advance_with_collisions(*args, record=rec, **kw)
        pre = "rec_" if rec else ""
        for f in RESULT_FIELDS:
            out[pre + f] = np.asarray(getattr(res, f))
        if rec:
            for f in LOG_FIELDS:
                out["log_" + f] = np.asarray(res.event_log[f])
        else:
            assert res.event_log is None
    mob = ~inp["fixed"]
    d, u = free_flight(inp["U"][mob], inp["V"][mob], inp["dt"], inp["stokes"])
    out["ff_disp"], out["ff_u"] = d, u
    pairs, ov, sh = find_overlaps(out["positions"], inp["cell"], tol=0.0, return_shifts=True)
    out["fo_pairs"], out["fo_overlap"], out["fo_shifts"] = pairs, ov, sh
    # a longer contact finds pairs (and images) that the step's own contact does not
    c = 2.5 if inp["cell"] is None else min(2.5, float(np.min(inp["cell"])))
    pairs, ov = find_overlaps(inp["X"], inp["cell"], contact=c, tol=0.01)
    out["fo25_pairs"], out["fo25_overlap"] = pairs, ov
    return out


INPUT_KEYS = ("X", "U", "V", "fixed", "cell", "dt", "stokes", "overlap_tol", "max_events", "load")


def _digest(a):
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()[:32]


def _pack(inputs, outs):
    flat = {}
    index = []
    for k, (inp, out) in enumerate(zip(inputs, outs)):
        index.append(inp["tag"])
        for key in INPUT_KEYS:
            v = inp[key]
            flat[f"{k}/in/{key}"] = np.array([]) if v is None else np.asarray(v)
            flat[f"{k}/none/{key}"] = np.array(v is None)
        for key, v in out.items():
            flat[f"{k}/out/{key}"] = v
    flat["index"] = np.array(json.dumps(index))
    return flat


def _unpack(z):
    index = json.loads(str(z["index"]))
    inputs, outs = [], []
    for k, tag in enumerate(index):
        inp = dict(tag=tag)
        for key in INPUT_KEYS:
            if bool(z[f"{k}/none/{key}"]):
                inp[key] = None
            else:
                v = z[f"{k}/in/{key}"]
                inp[key] = v.item() if v.ndim == 0 and key in ("dt", "stokes", "overlap_tol",
                                                                "max_events") else v
        if inp["max_events"] is not None:
            inp["max_events"] = int(inp["max_events"])
        inputs.append(inp)
        prefix = f"{k}/out/"
        outs.append({key[len(prefix):]: z[key] for key in z.files if key.startswith(prefix)})
    return inputs, outs


def _compare(a, b):
    a = np.asarray(a)
    b = np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return f"dtype/shape {a.dtype}{a.shape} != {b.dtype}{b.shape}"
    if not np.array_equal(a, b):
        if a.dtype.kind == "f":
            return f"max |diff| {np.nanmax(np.abs(a - b)):.3g}"
        return "values differ"
    return None


def gather(names):
    inputs = []
    for name in names:
        t0 = time.perf_counter()
        print(f"{name} ...", flush=True)
        got = SOURCES[name]()
        print(f"{name}: {len(got)} inputs ({time.perf_counter() - t0:.0f} s)", flush=True)
        inputs += got
    return inputs


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", choices=("record", "check"))
    ap.add_argument("--out", default=str(ROOT / "runs" / "collision_regression"))
    ap.add_argument("--sources", default=",".join(SOURCES))
    ap.add_argument("--chain", action="store_true",
                    help="check: also re-run the dynamics and compare the inputs")
    args = ap.parse_args()
    import ase_fluidbed

    print(f"ase_fluidbed from {ase_fluidbed.__file__}")
    out_dir = Path(args.out)
    names = args.sources.split(",")
    if args.mode == "record":
        inputs = gather(names)
        t0 = time.perf_counter()
        outs = [outputs(inp) for inp in inputs]
        print(f"outputs of {len(inputs)} inputs ({time.perf_counter() - t0:.0f} s)")
        out_dir.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(out_dir / "record.npz", **_pack(inputs, outs))
        digests = {inp["tag"]: {k: _digest(v) for k, v in out.items()}
                   for inp, out in zip(inputs, outs)}
        (out_dir / "digests.json").write_text(json.dumps(digests, indent=0, sort_keys=True))
        print(f"wrote {out_dir / 'record.npz'} and digests.json")
        return 0
    z = np.load(out_dir / "record.npz")
    inputs, ref = _unpack(z)
    keep = [k for k, inp in enumerate(inputs) if inp["tag"].split("/")[0] in names]
    bad = []
    n_arrays = 0
    t0 = time.perf_counter()
    for k in keep:
        got = outputs(inputs[k])
        if set(got) != set(ref[k]):
            bad.append((inputs[k]["tag"], "fields", sorted(set(got) ^ set(ref[k]))))
        for key in ref[k]:
            n_arrays += 1
            msg = _compare(got[key], ref[k][key])
            if msg:
                bad.append((inputs[k]["tag"], key, msg))
    print(f"replayed {len(keep)} inputs, compared {n_arrays} arrays "
          f"({time.perf_counter() - t0:.0f} s): {len(bad)} differ")
    for b in bad[:40]:
        print("  DIFF", *b)
    if args.chain:
        fresh = gather(names)
        tags = {inp["tag"]: inp for inp in inputs}
        n_in = 0
        missing = [f["tag"] for f in fresh if f["tag"] not in tags]
        if missing or len(fresh) != len(keep):
            bad.append(("chain", "inputs", f"{len(fresh)} calls against {len(keep)} stored"))
        for f in fresh:
            old = tags.get(f["tag"])
            if old is None:
                continue
            for key in INPUT_KEYS:
                n_in += 1
                a, b = f[key], old[key]
                if (a is None) != (b is None):
                    bad.append((f["tag"], "in/" + key, "None differs"))
                elif a is not None and _compare(np.asarray(a), np.asarray(b)):
                    bad.append((f["tag"], "in/" + key, _compare(np.asarray(a), np.asarray(b))))
        print(f"chain: re-ran the dynamics, compared {n_in} inputs: "
              f"{sum(1 for b in bad if b[1].startswith('in/') or b[0] == 'chain')} differ")
        for b in [b for b in bad if b[1].startswith("in/")][:20]:
            print("  DIFF", *b)
    print("BITWISE EQUAL" if not bad else "DIFFERENCES FOUND")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
