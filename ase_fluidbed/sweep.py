"""Parameter sweeps over ``(u_inf, St, seed)`` on Dask, with restartable bookkeeping.

Layout of a sweep folder (default ``results/paper_quick``)::

    summary.csv                  one row per point: observables with errors, settings,
                                 package version, status ("ok" / "failed")
    failures.json                the failure records of this run's failed points
    points/<point_id>/
        trajectory.h5md            H5MD trajectory (written by the simulate callable)
        series.npz               E(t), H(t), per-segment D, void tracks (committed)
        summary.json             analysis of the trajectory (written last, atomically)
        failure.json             when the point failed (exception, traceback)
        _partial/                the simulate callable's out_dir while it runs

How a point runs (:func:`run_point`, on a Dask worker)
------------------------------------------------------
1. If ``summary.json`` exists, parses, has ``status == "ok"``, the same ``flow``,
   ``stokes``, ``seed`` and run settings: return it (skip; its trajectory need not be
   there — a fresh clone of committed summaries skips them too).
2. Call ``simulate(flow, stokes, seed=..., total_time=..., dt=..., sample_interval=...,
   out_dir=<point>/_partial, **knobs)`` (settings left at None are not passed, so the
   callable's defaults apply).  Default callable: ``ase_fluidbed.runner.simulate_point``,
   imported lazily on the worker.  It returns ``{"trajectory": path, "seconds": wall,
   "steps": n, ...}``.
3. Move every file of ``_partial`` into the point folder with ``os.replace`` (atomic
   per file), so a killed run never leaves a half-written ``trajectory.h5md`` that looks
   finished.
4. :func:`ase_fluidbed.analysis.summarize_run` on the trajectory; write
   ``summary.json`` to a temporary file and ``os.replace`` it into place.

Failures: an exception in a point is retried by Dask (``retries=``); a worker that
dies (killed, out of memory) has its point rescheduled on another worker up to
``retries`` times (``distributed.scheduler.allowed-failures`` of the local cluster).  A
point that still fails becomes a failure record (``failure.json``, a ``status="failed"``
row in ``summary.csv``); every other point goes on.  A rerun skips finished points and
retries failed ones.
"""
from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path


from .aliases import KNOB_ALIASES, normalize_settings, rename_aliases
from .analysis.paper import PAPER_FLOWS, PAPER_STOKES  # noqa: F401 - the paper's grid
from .analysis.summary import write_table
from .io.records import jsonable as _jsonify
from .io.records import write_json_atomic  # noqa: F401 - part of this module's API
from .presets import DEFAULT_PRESET

DEFAULT_OUT = os.path.join("results", "paper_quick")


#: The quick grid: the lines of the paper's figures.  St = 10 against u_inf (Figs. 5, 10,
#: 12: u_c, A_E, epsilon, epsilon'), u_inf = 0.3 against St (Figs. 6, 7, 11, 13, 14: V_H,
#: the channel-bubble transition, C_H, D_H) and two more flows in the bubbling phase for
#: C_H(u_inf).
QUICK_POINTS = tuple(sorted({
    *((u, 10.0) for u in (0.05, 0.1, 0.15, 0.2, 0.3, 0.45, 0.6)),
    *((0.3, st) for st in (0.1, 1.0, 3.0, 10.0, 30.0, 100.0)),
    *((u, st) for u in (0.2, 0.45) for st in (30.0, 100.0)),
}))
#: The lines of the paper's figures in the full grid, run with several seeds: St = 10
#: against u_inf (Figs. 5, 10, 12) and u_inf = 0.2, 0.3, 0.4 against St (Figs. 6, 7, 11,
#: 13, 14).
FULL_LINES = tuple(sorted({
    *((u, 10.0) for u in PAPER_FLOWS),
    *((u, st) for u in (0.2, 0.3, 0.4) for st in PAPER_STOKES),
}))
#: Seeds of the full grid: on the lines, and at the other points.
FULL_LINE_SEEDS = (0, 1, 2)
FULL_OTHER_SEEDS = (0,)


def full_grid_points(line_seeds=FULL_LINE_SEEDS, other_seeds=FULL_OTHER_SEEDS):
    """The full grid's ``(flow, stokes, seed)`` triples in the order they are run.

    ``PAPER_FLOWS x PAPER_STOKES`` (72 points) with ``line_seeds`` on :data:`FULL_LINES`
    and ``other_seeds`` elsewhere.  Order: every point's first seed (lines first), then
    the further seeds of the lines — so an interrupted sweep has the whole phase diagram
    before it has the error bars.
    """
    lines = set(FULL_LINES)
    first = [(u, st) for u, st in FULL_LINES] + [
        (u, st) for u in PAPER_FLOWS for st in PAPER_STOKES if (u, st) not in lines]
    out = []
    for u, st in first:
        seeds = line_seeds if (u, st) in lines else other_seeds
        if seeds:
            out.append((float(u), float(st), int(seeds[0])))
    for sd in line_seeds[1:]:
        out += [(float(u), float(st), int(sd)) for u, st in FULL_LINES]
    for sd in other_seeds[1:]:
        out += [(float(u), float(st), int(sd)) for u in PAPER_FLOWS for st in PAPER_STOKES
                if (u, st) not in lines]
    return out


#: Run settings [a/U0] of the quick grid (16 points; ~3 hours on the 2-core reference machine,
#: whose two cores are hyperthreads: a point takes 6-20 min per worker) and the full grid.
#: The time step ``dt`` comes from the preset at each point's St (``ase-fluidbed sweep
#: --preset``; ``--dt`` fixes one step for every point).
QUICK_RUN = dict(total_time=2000.0, sample_interval=1.0)
FULL_RUN = dict(total_time=4000.0, sample_interval=1.0)
#: The preset sweeps run with (:mod:`ase_fluidbed.presets`): the package's default.
SWEEP_PRESET = DEFAULT_PRESET


def point_id(flow, stokes, seed):
    """Folder name of a point, e.g. ``u0.3_St10_seed0``."""
    return f"u{float(flow):g}_St{float(stokes):g}_seed{int(seed)}"


def _same_settings(a, b):
    """Equal run settings, the knob names of both normalised (records written before the
    renaming of issue 16 hold ``tol``, ``cg_tol``: :mod:`ase_fluidbed.aliases`)."""
    a, b = normalize_settings(a), normalize_settings(b)
    return json.dumps(_jsonify(a), sort_keys=True) == json.dumps(_jsonify(b), sort_keys=True)


def load_valid_summary(point_dir, flow, stokes, seed, run_settings=None):
    """The point's ``summary.json`` if it marks a finished, matching run, else None.

    Valid means: parses as JSON; ``status == "ok"``; ``flow``, ``stokes``, ``seed``
    equal to the request; the recorded run settings equal ``run_settings`` (when
    given), knob names compared under today's names (a record's ``tol``, ``cg_tol`` are
    ``ewald_tol``, ``solve_rtol``, :func:`ase_fluidbed.aliases.normalize_settings`).  The
    trajectory need not be there: summaries are the committed record of a sweep (written
    last, atomically, after the analysis), trajectories are not, so a fresh clone skips
    the points its committed summaries already hold.
    """
    p = Path(point_dir) / "summary.json"
    try:
        s = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(s, dict) or s.get("status") != "ok":
        return None
    try:
        if not (math.isclose(float(s["flow"]), float(flow), rel_tol=1e-9, abs_tol=1e-12)
                and math.isclose(float(s["stokes"]), float(stokes), rel_tol=1e-9,
                                 abs_tol=1e-12)
                and int(s["seed"]) == int(seed)):
            return None
    except (KeyError, TypeError, ValueError):
        return None
    if run_settings is not None:
        rec = (s.get("settings") or {}).get("run")
        if rec is None or not _same_settings(rec, run_settings):
            return None
    return s


def _default_simulate():
    from .runner import simulate_point   # lazy: the runner pulls in the whole engine

    return simulate_point


def _callable_name(f):
    return f"{getattr(f, '__module__', '?')}.{getattr(f, '__qualname__', repr(f))}"


def _move_into(src_dir, dst_dir):
    """Move every entry of ``src_dir`` into ``dst_dir`` (``os.replace``), then remove it."""
    src_dir, dst_dir = Path(src_dir), Path(dst_dir)
    if not src_dir.is_dir():
        return
    for entry in src_dir.iterdir():
        target = dst_dir / entry.name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        os.replace(entry, target)
    shutil.rmtree(src_dir, ignore_errors=True)


def _remap(value, old, new):
    """Paths inside ``old`` (strings) -> the same path inside ``new`` (after the move)."""
    if isinstance(value, dict):
        return {k: _remap(v, old, new) for k, v in value.items()}
    if isinstance(value, (str, os.PathLike)):
        try:
            rel = Path(value).resolve().relative_to(Path(old).resolve())
        except (ValueError, OSError):
            return value
        return str(Path(new) / rel)
    return value


def run_point(flow, stokes, seed, *, out_dir, simulate=None, run_settings=None, knobs=None,
              summarize_kwargs=None, force=False):
    """Simulate and analyse one point (the task each Dask worker runs).

    Parameters
    ----------
    flow, stokes : float
        ``u_inf`` [U0], ``St``.
    seed : int
    out_dir : str or os.PathLike
        The sweep folder; the point lives in ``out_dir/points/<point_id>``.
    simulate : callable, optional
        ``simulate(flow, stokes, *, seed, out_dir, **settings, **knobs) -> dict``
        (default ``ase_fluidbed.runner.simulate_point``).
    run_settings : dict, optional
        ``total_time``, ``dt``, ``sample_interval`` (None values are not passed).
    knobs : dict, optional
        Extra keyword arguments of ``simulate`` (old knob names are passed and recorded
        under their new ones, :data:`ase_fluidbed.aliases.KNOB_ALIASES`).
    summarize_kwargs : dict, optional
        Passed to :func:`ase_fluidbed.analysis.summarize_run`.
    force : bool
        Recompute even if a valid summary exists.

    Returns
    -------
    dict
        The summary (``status="ok"``; ``"skipped": True`` when it was already there).

    Raises
    ------
    Exception
        Whatever the simulation or the analysis raised (Dask retries it, the client
        records it).
    """
    from .analysis.summary import summarize_run

    run_settings = dict(run_settings or {})
    knobs = rename_aliases(knobs or {}, KNOB_ALIASES, "run_point")
    recorded = {**run_settings, "knobs": knobs}
    pid = point_id(flow, stokes, seed)
    pdir = Path(out_dir) / "points" / pid
    if not force:
        s = load_valid_summary(pdir, flow, stokes, seed, recorded)
        if s is not None:
            return {**s, "skipped": True}
    pdir.mkdir(parents=True, exist_ok=True)
    partial = pdir / "_partial"
    partial.mkdir(exist_ok=True)
    sim = simulate if simulate is not None else _default_simulate()
    kwargs = {k: v for k, v in run_settings.items() if v is not None}
    t0 = time.perf_counter()
    res = sim(float(flow), float(stokes), seed=int(seed), out_dir=str(partial), **kwargs,
              **knobs)
    wall = time.perf_counter() - t0
    res = dict(res or {})
    traj = Path(res.get("trajectory") or partial / "trajectory.h5md")
    try:
        rel = traj.resolve().relative_to(partial.resolve())
        final = pdir / rel
    except ValueError:      # the callable wrote somewhere else: leave it there
        final = traj
    _move_into(partial, pdir)
    if not final.exists():
        raise FileNotFoundError(f"{pid}: simulate returned trajectory {traj} but "
                                f"{final} does not exist")
    extras = {k: _remap(v, partial, pdir) for k, v in res.items()
              if k not in ("trajectory", "seconds", "steps")}
    settings = {"run": recorded, "simulate": _callable_name(sim), "result": extras}
    summary = summarize_run(final, flow, stokes, seed=seed,
                            seconds=res.get("seconds", wall), steps=res.get("steps"),
                            settings=settings, series_path=pdir / "series.npz",
                            **(summarize_kwargs or {}))
    try:
        tpath = os.path.relpath(final, pdir)
    except ValueError:
        tpath = str(final)
    summary.update({"point_id": pid, "trajectory_path": tpath,
                    "trajectory": os.path.relpath(final, out_dir)
                    if not os.path.isabs(tpath) else tpath,
                    "synthetic": bool(extras.get("synthetic", False))})
    write_json_atomic(pdir / "summary.json", summary)
    fail = pdir / "failure.json"
    if fail.exists():
        fail.unlink()
    return summary


def failure_record(flow, stokes, seed, exc, tb=None, attempts=None):
    """Row of a failed point (``status="failed"``, the error and its traceback)."""
    if tb is None:
        tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    elif not isinstance(tb, str):
        tb = "".join(traceback.format_tb(tb))
    return {"flow": float(flow), "stokes": float(stokes), "seed": int(seed),
            "status": "failed", "phase": None, "point_id": point_id(flow, stokes, seed),
            "error": f"{type(exc).__name__}: {exc}", "error_type": type(exc).__name__,
            "traceback": tb, "attempts": attempts,
            "time": time.strftime("%Y-%m-%dT%H:%M:%S")}


@dataclass
class SweepResult:
    """What :func:`run_sweep` did."""

    out_dir: Path
    table: Path
    """``summary.csv``"""
    rows: list = field(default_factory=list)
    """One dict per point, grid order (summaries and failure records)."""
    computed: int = 0
    skipped: int = 0
    failed: int = 0

    @property
    def failures(self):
        return [r for r in self.rows if r.get("status") != "ok"]


def grid(flows, stokes, seeds=(0,)):
    """All ``(flow, stokes, seed)`` triples, flows outermost."""
    return [(float(u), float(s), int(k)) for u, s, k in itertools.product(flows, stokes, seeds)]


def _make_client(scheduler, n_workers, processes, retries):
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None and not isinstance(scheduler, str):
        return scheduler, None, False      # a Client given by the caller: not ours
    if scheduler is None:
        with dask.config.set({"distributed.scheduler.allowed-failures": int(retries)}):
            cluster = LocalCluster(n_workers=int(n_workers), threads_per_worker=1,
                                   processes=processes, dashboard_address=None)
        return Client(cluster), cluster, True
    return Client(scheduler), None, True


def run_sweep(flows, stokes, seeds=(0,), *, out_dir=DEFAULT_OUT, simulate=None,
              total_time=None, dt=None, sample_interval=None, knobs=None, n_workers=2,
              scheduler=None, retries=2, processes=True, progress=True,
              summarize_kwargs=None, force=False, points=None):
    """Run (or resume) a sweep over ``flows x stokes x seeds`` on Dask.

    Parameters
    ----------
    flows : sequence of float
        ``u_inf`` values [U0].
    stokes : sequence of float
        ``St`` values.
    seeds : sequence of int
    out_dir : str or os.PathLike
        Sweep folder (default ``results/paper_quick``).
    simulate : callable, optional
        Per-point simulation, see :func:`run_point` (default
        ``ase_fluidbed.runner.simulate_point``).  Must be picklable (a module-level
        function) for process-based workers.
    total_time, dt, sample_interval : float, optional
        Run settings [a/U0] passed to ``simulate`` (None: the callable's default).
        ``dt`` may also be a function of St, the time step of each point (the CLI passes
        :meth:`~ase_fluidbed.presets.Preset.timestep_at`): each point records its own.
    knobs : dict, optional
        Further keyword arguments of ``simulate`` (old knob names are passed and recorded
        under their new ones).
    n_workers : int
        Workers of the local cluster (default 2), one thread each.
    scheduler : None, str, "sync" or distributed.Client
        None: a new ``distributed.LocalCluster``; an address (``"tcp://host:8786"``):
        connect to that scheduler; a ``Client``: use it; ``"sync"``: no Dask, points run
        one after another in this process (same retry and failure handling).
    retries : int
        Retries of a failed point (exception or dead worker) before it is recorded as
        failed (default 2).
    processes : bool
        Local cluster with worker processes (default) or threads.
    progress : bool
        tqdm progress bar over completed points.
    summarize_kwargs : dict, optional
        Passed to :func:`ase_fluidbed.analysis.summarize_run`.
    force : bool
        Recompute points that already have a valid summary.
    points : sequence of (flow, stokes, seed), optional
        An explicit list of points instead of the product ``flows x stokes x seeds``
        (e.g. the lines of the paper's figures); ``flows``/``stokes``/``seeds`` are then
        ignored.

    Returns
    -------
    SweepResult
        Also written: ``out_dir/summary.csv`` (every point found under ``out_dir``,
        this run's and earlier ones) and ``out_dir/failures.json`` (this run's).
    """
    from tqdm.auto import tqdm

    out = Path(out_dir)
    (out / "points").mkdir(parents=True, exist_ok=True)
    if points is None:
        points = grid(flows, stokes, seeds)
    else:
        points = [(float(f), float(s), int(sd)) for f, s, sd in points]
    knobs = rename_aliases(knobs or {}, KNOB_ALIASES, "run_sweep")

    def run_settings(p):  # a point's run settings: dt may be a rule of St
        return {"total_time": total_time, "dt": float(dt(p[1])) if callable(dt) else dt,
                "sample_interval": sample_interval}

    rows = {}
    todo = []
    for p in points:
        s = None if force else load_valid_summary(out / "points" / point_id(*p), *p,
                                                  {**run_settings(p), "knobs": knobs})
        if s is not None:
            rows[p] = s
        else:
            todo.append(p)
    n_skipped = len(points) - len(todo)
    task_kw = dict(out_dir=str(out), simulate=simulate, knobs=knobs,
                   summarize_kwargs=summarize_kwargs, force=force)
    bar = tqdm(total=len(points), initial=n_skipped, desc="sweep", unit="point",
               disable=not progress, file=sys.stderr)
    n_failed = 0

    def record_failure(p, exc, tb, attempts):
        nonlocal n_failed
        n_failed += 1
        rec = failure_record(*p, exc, tb, attempts)
        pdir = out / "points" / point_id(*p)
        pdir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(pdir / "failure.json", rec)
        rows[p] = rec
        bar.set_postfix(failed=n_failed)

    try:
        if todo and scheduler == "sync":
            for p in todo:
                for attempt in range(int(retries) + 1):
                    try:
                        rows[p] = run_point(*p, **task_kw, run_settings=run_settings(p))
                        break
                    except Exception as exc:  # noqa: BLE001 - recorded, sweep goes on
                        if attempt == int(retries):
                            record_failure(p, exc, None, attempt + 1)
                bar.update(1)
        elif todo:
            from distributed import as_completed

            client, cluster, own = _make_client(scheduler, n_workers, processes, retries)
            try:
                futs = {}
                for p in todo:
                    f = client.submit(run_point, *p, **task_kw, run_settings=run_settings(p),
                                      retries=int(retries),
                                      pure=False, key=f"point-{point_id(*p)}-{os.urandom(4).hex()}")
                    futs[f] = p
                for f in as_completed(list(futs)):
                    p = futs[f]
                    try:
                        rows[p] = f.result()
                    except Exception as exc:  # noqa: BLE001 - incl. KilledWorker
                        try:
                            tb = f.traceback()
                        except Exception:  # noqa: BLE001
                            tb = None
                        record_failure(p, exc, tb, int(retries) + 1)
                    bar.update(1)
            finally:
                if own:
                    client.close()
                if cluster is not None:
                    cluster.close()
    finally:
        bar.close()
    ordered = []
    for p in points:
        r = dict(rows.get(p) or failure_record(*p, RuntimeError("not run"), ""))
        r.pop("skipped", None)
        ordered.append(r)
    write_json_atomic(out / "failures.json", [r for r in ordered if r.get("status") != "ok"])
    # the table covers every point in out_dir, not only this run's: a sweep of a few
    # points into an existing folder must not drop the others' rows
    table = collect_results(out)
    computed = len(todo) - n_failed
    return SweepResult(out, table, ordered, computed, n_skipped, n_failed)


def collect_results(out_dir=DEFAULT_OUT):
    """Rebuild ``summary.csv`` from the points' ``summary.json``/``failure.json``, with the
    grid's phases (:func:`~ase_fluidbed.report.stamp_grid_phases`).

    Returns
    -------
    Path
        The table written.
    """
    out = Path(out_dir)
    rows = []
    for pdir in sorted((out / "points").glob("*")):
        for name in ("summary.json", "failure.json"):
            f = pdir / name
            if f.exists():
                try:
                    r = json.loads(f.read_text(encoding="utf-8"))
                except ValueError:
                    continue
                if name == "failure.json" or r.get("status") == "ok":
                    rows.append({k: v for k, v in r.items() if k != "traceback"})
                    break
    rows.sort(key=lambda r: (r.get("flow", 0), r.get("stokes", 0), r.get("seed", 0)))
    write_table(rows, out / "summary.csv")
    if any(r.get("status") == "ok" for r in rows):
        # the per-run criterion is not the grid's classification: stamp the grid's, so a
        # rerun that skips every point leaves the committed table as it was
        from .report import stamp_grid_phases

        stamp_grid_phases(out / "summary.csv")
    return out / "summary.csv"
