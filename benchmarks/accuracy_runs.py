"""Long runs behind the statistical accuracy table of ``bench_throughput.py`` (issue 13).

Each case is one ``(setting, u_inf, St, seed)``: the paper's bed ``paper_bed(seed)`` run
for ``--total`` a/U0 from the settled start, its observables averaged over
``[--t-start, --total]`` (the start-up transient discarded) with blocking errors
(:func:`ase_fluidbed.analysis.summary.summarize_run`).  Trajectories go to
``runs/accuracy/`` (not committed; a run interrupted there resumes from its checkpoint),
one JSON summary per case to ``results/accuracy/<setting>/`` (committed).  A case whose
summary exists with the same settings is skipped, so the script resumes after any stop:

    nohup python benchmarks/accuracy_runs.py --settings paper fast > runs/accuracy.log &

A setting's time step is the preset's at the case's St (the fast preset's depends on
St); ``--adopt`` gives a setting the stored cases of other names that are the same
simulation (after the fast preset took 0.35 at 1 <= St < 10, ``fast`` at St = 1 *is*
``fast:timestep=0.35``; its old dt-0.5 cases move to ``fast:timestep=0.5``).

A setting is a name of the preset registry (:data:`ase_fluidbed.presets.PRESETS`),
``lub<r>`` for the fast preset with the lubrication range ``r`` a, or a preset with
overrides, ``fast:timestep=0.4,far_field_refresh=0.4`` (knobs of
:func:`ase_fluidbed.presets.resolve_preset`).
"""
from __future__ import annotations

import argparse
import json

import numpy as np
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import RESULTS  # noqa: E402

POINTS = ((0.3, 10.0), (0.3, 1.0), (0.15, 10.0))
SEEDS = (0, 1, 2, 3)
RUN_ROOT = Path(__file__).resolve().parents[1] / "runs" / "accuracy"
OUT_ROOT = RESULTS / "accuracy"
TOTAL = 1400.0
T_START = 400.0
SAMPLE = 0.5


def resolve(name, stokes):
    """``(knobs, dt, integrator)`` of a setting name (see the module docstring) at ``St``:
    the preset's time step may depend on St (:meth:`ase_fluidbed.presets.Preset.timestep_at`)."""
    from ase_fluidbed.presets import resolve_preset

    if name.startswith("lub"):
        p = resolve_preset("fast", lub_cutoff=float(name[3:]))
    elif ":" in name:
        base, _, spec = name.partition(":")
        over = {}
        for item in spec.split(","):
            key, _, value = item.partition("=")
            try:
                over[key] = float(value)
            except ValueError:
                over[key] = value
        p = resolve_preset(base, **over)
    else:
        p = resolve_preset(name)
    return p.calculator_knobs(), p.timestep_at(stokes), p.integrator


def same_case(recorded, settings):
    """A stored case's settings equal ``settings``, its knob names under today's names.

    The committed summaries were written before the knobs were renamed (``tol``,
    ``cg_tol`` for ``ewald_tol``, ``solve_rtol``: :mod:`ase_fluidbed.aliases`).
    """
    from ase_fluidbed.aliases import normalize_settings

    return recorded is not None and normalize_settings(recorded) == normalize_settings(settings)


def case_name(flow, stokes, seed):
    return f"u{flow:g}_St{stokes:g}_seed{seed}"


def folder(name):
    """A setting's folder name (no ``:``, which some file systems refuse)."""
    return name.replace(":", "+")


def adopt(name):
    """Give ``name`` the stored cases it would run identically, copied from other settings.

    A case is the same simulation under two setting names when knobs, time step,
    integrator, point, seed and windows agree (e.g. ``fast`` at St = 1 is
    ``fast:timestep=0.35`` once the fast preset takes 0.35 there).  A case of ``name``
    whose record no longer matches what ``name`` resolves to is moved to the folder of
    the setting it was run as (``<base>:timestep=<dt>``), then the matching cases of
    other settings are copied in, each marked ``copied_from``.  Returns the copies.
    """
    recs = {f: json.loads(f.read_text()) for f in sorted(OUT_ROOT.glob("*/*.json"))}
    base = name.partition(":")[0]
    for f, rec in list(recs.items()):  # stale cases of `name`: to their true label
        c = rec["case"]
        if c["setting"] != name or same_case(c, _settings(name, c)):
            continue
        true = f"{base}:timestep={c['dt']:g}"
        if not same_case(c, dict(_settings(true, c), setting=name)):
            raise RuntimeError(f"{f}: cannot name the setting it was run as")
        rec["case"]["setting"] = true
        dest = OUT_ROOT / folder(true) / f.name
        dest.parent.mkdir(parents=True, exist_ok=True)
        if dest.exists():
            raise FileExistsError(dest)
        dest.write_text(json.dumps(rec, indent=1, default=float))
        f.unlink()
        recs[dest] = recs.pop(f)
        print(f"moved {f} -> {dest}")
    copied = []
    for f, rec in recs.items():
        c = rec["case"]
        if c["setting"] == name:
            continue
        dest = OUT_ROOT / folder(name) / f.name
        want = _settings(name, c)
        if dest.exists() or not same_case(dict(c, setting=name), want):
            continue
        new = dict(rec, case=dict(c, setting=name), copied_from=c["setting"])
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(json.dumps(new, indent=1, default=float))
        copied.append(dest)
        print(f"copied {f} -> {dest}")
    return copied


def _settings(name, case):
    """The case settings ``run_case`` records for ``name`` at ``case``'s point and windows."""
    return case_settings(name, case["flow"], case["stokes"], case["seed"], case["total_time"],
                         case["t_start"], case["sample_interval"])


def case_settings(name, flow, stokes, seed, total, t_start, sample):
    """What a case of setting ``name`` records (and is compared by, :func:`same_case`)."""
    knobs, dt, integrator = resolve(name, stokes)
    return dict(setting=name, knobs=knobs, dt=dt, integrator=integrator, flow=flow,
                stokes=stokes, seed=seed, total_time=total, t_start=t_start,
                sample_interval=sample)


def diffusion_x(traj, t_start, t_end, n_blocks=5):
    """``D_x`` [a U0] from the EinsteinMSD slope along x over ``[t_start, t_end]`` and
    its blocking error: the scatter of the slopes of ``n_blocks`` equal sub-windows
    (each much longer than the velocity correlation time of the bed) over sqrt(n)."""
    from ase_fluidbed.analysis.timeseries import as_trajectory, msd_diffusion

    tr = as_trajectory(traj)
    t = np.asarray(tr.times, float)
    sel = (t >= t_start - 1e-9) & (t <= t_end + 1e-9)
    idx = np.flatnonzero(sel)
    whole, _ = msd_diffusion(t[idx], tr.positions[idx], tr.mobile, components=(0,),
                             remove_drift="com")
    parts = []
    for chunk in np.array_split(idx, n_blocks):
        d, _ = msd_diffusion(t[chunk], tr.positions[chunk], tr.mobile, components=(0,),
                             remove_drift="com")
        parts.append(d)
    return float(whole), float(np.std(parts, ddof=1) / np.sqrt(n_blocks))


def void_summary(traj, t_start, t_end):
    """Bubble and channel statistics (:func:`ase_fluidbed.analysis.voids.void_statistics`)."""
    from ase_fluidbed.analysis.voids import void_statistics

    v = void_statistics(traj, t_start=t_start, t_end=t_end, every=2)
    return {k: float(x) for k, x in v.items() if np.isscalar(x)}


def run_case(name, flow, stokes, seed, total=TOTAL, t_start=T_START, sample=SAMPLE):
    """Run one case (resuming its checkpoint) and write its summary JSON; returns it."""
    from ase_fluidbed.analysis.summary import summarize_run
    from ase_fluidbed.runner import simulate_point

    settings = case_settings(name, flow, stokes, seed, total, t_start, sample)
    knobs, dt, integrator = settings["knobs"], settings["dt"], settings["integrator"]
    out = OUT_ROOT / folder(name) / f"{case_name(flow, stokes, seed)}.json"
    if out.exists() and same_case(json.loads(out.read_text()).get("case"), settings):
        return None
    run_dir = RUN_ROOT / folder(name) / case_name(flow, stokes, seed)
    t0 = time.perf_counter()
    kwargs = dict(seed=seed, total_time=total, dt=dt, sample_interval=sample, out_dir=run_dir,
                  preset=name.partition(":")[0] if not name.startswith("lub") else "fast",
                  integrator=integrator, **knobs)
    try:
        res = simulate_point(flow, stokes, resume=True, **kwargs)
    except ValueError as exc:  # a checkpoint of older settings: start the case afresh
        if "other settings" not in str(exc):
            raise
        print(f"  {exc}: restarting", flush=True)
        res = simulate_point(flow, stokes, resume=False, **kwargs)
    summary = summarize_run(run_dir / "trajectory.h5md", flow, stokes, seed=seed,
                            window=(t_start, total), seconds=res["seconds"])
    summary.pop("settings", None)
    summary["D_x"], summary["D_x_err"] = diffusion_x(run_dir / "trajectory.h5md", t_start, total)
    summary["voids"] = void_summary(run_dir / "trajectory.h5md", t_start, total)
    record = dict(case=settings, summary=summary, seconds=res["seconds"],
                  seconds_total=time.perf_counter() - t0, steps=res["steps"],
                  collisions=res["collisions"])
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1, default=float))
    tmp.replace(out)
    return record


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--settings", nargs="+", default=["paper", "fast"])
    ap.add_argument("--points", nargs="+", default=None,
                    help="u,St pairs, e.g. 0.3,10 (default: the three of issue 13)")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    ap.add_argument("--total", type=float, default=TOTAL)
    ap.add_argument("--t-start", type=float, default=T_START)
    ap.add_argument("--add-dx", action="store_true",
                    help="add D_x and the void statistics to finished summaries that lack "
                         "them (from the trajectories in runs/accuracy/)")
    ap.add_argument("--adopt", action="store_true",
                    help="give each of --settings the stored cases of other settings that "
                         "are the same simulation (see adopt()), then stop")
    args = ap.parse_args(argv)
    if args.adopt:
        for name in args.settings:
            adopt(name)
        return
    if args.add_dx:
        for f in sorted(OUT_ROOT.glob("*/*.json")):
            rec = json.loads(f.read_text())
            if "D_x" in rec["summary"] and "voids" in rec["summary"]:
                continue
            c = rec["case"]
            name = case_name(c["flow"], c["stokes"], c["seed"])
            traj = RUN_ROOT / folder(c["setting"]) / name / "trajectory.h5md"
            if not traj.exists():  # written before setting folders lost their ':'
                traj = RUN_ROOT / c["setting"] / name / "trajectory.h5md"
            if "D_x" not in rec["summary"]:
                rec["summary"]["D_x"], rec["summary"]["D_x_err"] = diffusion_x(
                    traj, c["t_start"], c["total_time"])
            rec["summary"]["voids"] = void_summary(traj, c["t_start"], c["total_time"])
            f.write_text(json.dumps(rec, indent=1, default=float))
            print(f, rec["summary"]["D_x"], rec["summary"]["D_x_err"])
        return
    points = POINTS if args.points is None else [tuple(map(float, p.split(",")))
                                                 for p in args.points]
    # seeds outermost: a partial run still has every point and setting at a few seeds
    for seed in args.seeds:
        for flow, stokes in points:
            for name in args.settings:
                t = time.strftime("%H:%M:%S")
                print(f"[{t}] {name} u={flow:g} St={stokes:g} seed={seed}", flush=True)
                rec = run_case(name, flow, stokes, seed, args.total, args.t_start)
                if rec is None:
                    print("  done before", flush=True)
                    continue
                s = rec["summary"]
                print(f"  {rec['seconds']:.0f} s  E={s['E_mean']:.4g}+-{s['E_err']:.2g} "
                      f"H={s['H_mean']:.4g}+-{s['H_err']:.2g}", flush=True)


if __name__ == "__main__":
    main()
