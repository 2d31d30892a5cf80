"""Sweep on Dask: retries of a killed worker, failure records, atomic outputs, reruns."""
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from ase_fluidbed.analysis.summary import read_table
from ase_fluidbed.sweep import load_valid_summary, point_id, run_point, run_sweep
from synthetic_bed import synthetic_simulate_point

FAST = {"msd": False}
SETTINGS = dict(total_time=40.0, dt=0.05, sample_interval=0.5)


def fake_simulate(flow, stokes, *, seed, out_dir, marker_dir=None, calls_dir=None, **kw):
    """Writes a synthetic H5MD; u=0.4 raises; u=0.3 kills its worker on first try."""
    if calls_dir is not None:
        Path(calls_dir, f"{point_id(flow, stokes, seed)}-{os.getpid()}-"
                        f"{os.urandom(3).hex()}").touch()
    if flow == 0.4:
        raise ValueError("this point is bad")
    if flow == 0.3 and marker_dir is not None:
        m = Path(marker_dir) / "killed-once"
        if not m.exists():
            m.touch()
            os._exit(13)          # the worker process dies mid-task
    return synthetic_simulate_point(flow, stokes, seed=seed, out_dir=out_dir, n_mobile=16,
                                    **kw)


@pytest.fixture
def by_value():
    # worker processes must unpickle fake_simulate without importing this test module
    cloudpickle = pytest.importorskip("cloudpickle")

    mod = sys.modules[__name__]
    cloudpickle.register_pickle_by_value(mod)
    yield
    cloudpickle.unregister_pickle_by_value(mod)


def test_local_cluster_killed_worker_and_failure(tmp_path, by_value):
    pytest.importorskip("distributed")
    out = tmp_path / "sweep"
    marks = tmp_path / "marks"
    marks.mkdir()
    res = run_sweep([0.2, 0.3, 0.4], [2.0], out_dir=out, simulate=fake_simulate,
                    knobs={"marker_dir": str(marks)}, n_workers=2, retries=1,
                    summarize_kwargs=FAST, progress=False, **SETTINGS)
    assert (marks / "killed-once").exists()            # a worker really died
    status = {r["point_id"]: r["status"] for r in res.rows}
    assert status == {"u0.2_St2_seed0": "ok", "u0.3_St2_seed0": "ok",
                      "u0.4_St2_seed0": "failed"}
    assert (res.computed, res.skipped, res.failed) == (2, 0, 1)
    fail = json.loads((out / "points/u0.4_St2_seed0/failure.json").read_text())
    assert "this point is bad" in fail["error"] and fail["error_type"] == "ValueError"
    assert json.loads((out / "failures.json").read_text())[0]["point_id"] == "u0.4_St2_seed0"
    tab = read_table(out / "summary.csv")
    assert list(tab["status"]) == ["ok", "ok", "failed"]
    assert np.isfinite(tab["E_mean"][:2]).all() and np.isnan(tab["E_mean"][2])
    assert tab["package_version"][0] and tab["settings.run.total_time"][0] == 40.0
    for pid in ("u0.2_St2_seed0", "u0.3_St2_seed0"):
        pdir = out / "points" / pid
        assert (pdir / "trajectory.h5md").exists() and not (pdir / "_partial").exists()
        assert load_valid_summary(pdir, *map(float, (0.2 if "0.2" in pid else 0.3, 2.0)),
                                  0) is not None


def test_rerun_skips_finished_and_retries_failed(tmp_path):
    out = tmp_path / "sweep"
    calls = tmp_path / "calls"
    calls.mkdir()
    kw = dict(out_dir=out, simulate=fake_simulate, knobs={"calls_dir": str(calls)},
              scheduler="sync", retries=0, summarize_kwargs=FAST, progress=False, **SETTINGS)
    first = run_sweep([0.2, 0.4], [1.0, 10.0], **kw)
    assert (first.computed, first.failed) == (2, 2)
    n_calls = len(list(calls.iterdir()))
    assert n_calls == 4
    second = run_sweep([0.2, 0.4], [1.0, 10.0], **kw)
    assert (second.computed, second.skipped, second.failed) == (0, 2, 2)
    assert len(list(calls.iterdir())) == n_calls + 2   # only the failed points ran again
    # a corrupted summary is not "finished": the point is recomputed
    (out / "points/u0.2_St1_seed0/summary.json").write_text("{truncated")
    third = run_sweep([0.2], [1.0], **kw)
    assert third.computed == 1
    # different run settings do not count as finished either
    kw2 = {**kw, "total_time": 30.0}
    fourth = run_sweep([0.2], [1.0], **kw2)
    assert fourth.computed == 1 and fourth.skipped == 0
    tab = read_table(out / "summary.csv")
    assert tab["settings.run.total_time"][0] == 30.0


def test_run_point_writes_atomically_and_skips(tmp_path):
    s = run_point(0.2, 10.0, 3, out_dir=tmp_path, simulate=synthetic_simulate_point,
                  run_settings=SETTINGS, summarize_kwargs=FAST)
    pdir = tmp_path / "points" / "u0.2_St10_seed3"
    assert s["status"] == "ok" and s["trajectory"] == os.path.join(
        "points", "u0.2_St10_seed3", "trajectory.h5md")
    assert sorted(p.name for p in pdir.iterdir()) == ["series.npz", "summary.json",
                                                      "trajectory.h5md"]
    again = run_point(0.2, 10.0, 3, out_dir=tmp_path, simulate=None,   # never imported
                      run_settings=SETTINGS, summarize_kwargs=FAST)
    assert again["skipped"] is True
    assert load_valid_summary(pdir, 0.2, 10.0, 4) is None            # other seed


def test_committed_summaries_without_trajectories_are_skipped(tmp_path):
    # a fresh clone holds summaries but no trajectories: a rerun with the same settings
    # must skip those points, and one with other settings must recompute them
    from ase_fluidbed.sweep import run_sweep

    kw = dict(out_dir=tmp_path, simulate=synthetic_simulate_point, total_time=40.0,
              sample_interval=0.5, scheduler="sync", progress=False)
    first = run_sweep([0.3], [10.0], [0], **kw)
    assert first.computed == 1
    (tmp_path / "points" / "u0.3_St10_seed0" / "trajectory.h5md").unlink()
    again = run_sweep([0.3], [10.0], [0], **kw)
    assert again.skipped == 1 and again.computed == 0
    other = run_sweep([0.3], [10.0], [0], **dict(kw, total_time=50.0))
    assert other.computed == 1


def test_table_carries_the_grid_phases_and_a_skipping_rerun_keeps_it(tmp_path):
    # the table rebuilt from the points' summaries had the per-run criterion as 'phase',
    # so a rerun that skipped every committed point rewrote 64 of 136 phases
    from ase_fluidbed.report_sections import classify_table

    kw = dict(out_dir=tmp_path, simulate=synthetic_simulate_point, total_time=40.0,
              sample_interval=0.5, scheduler="sync", progress=False)
    run_sweep([0.05, 0.3], [1.0, 10.0], [0], **kw)
    csv = tmp_path / "summary.csv"
    before = csv.read_bytes()
    t = read_table(tmp_path)
    grid, _, _ = classify_table({k: v for k, v in t.items() if k != "phase_run"}
                                | {"phase": t["phase_run"]})
    assert list(t["phase"]) == list(grid["phase"]) and "phase_run" in t
    assert run_sweep([0.05, 0.3], [1.0, 10.0], [0], **kw).skipped == 4
    assert csv.read_bytes() == before


# ---------------------------------------------------------------- knob names (issue 16)
COMMITTED = Path(__file__).resolve().parents[1] / "results" / "paper_full" / "points"


def _today_fast_settings():
    """The run settings ``ase-fluidbed sweep --grid full`` records today (cli._cmd_sweep)."""
    from ase_fluidbed.presets import PRESETS
    from ase_fluidbed.sweep import FULL_RUN

    fast = PRESETS["fast"]
    return {**FULL_RUN, "dt": fast.timestep_at, "knobs": fast.simulate_knobs()}


def test_committed_point_with_old_knob_names_is_still_skipped(tmp_path):
    import shutil

    src = COMMITTED / "u0.2_St10_seed0"
    if not (src / "summary.json").exists():
        pytest.skip("the committed results/paper_full points are not in this checkout")
    stored = json.loads((src / "summary.json").read_text())
    old_knobs = stored["settings"]["run"]["knobs"]
    assert "tol" in old_knobs and "cg_tol" in old_knobs  # written before the renaming
    assert "ewald_tol" not in old_knobs
    today = _today_fast_settings()
    assert "ewald_tol" in today["knobs"] and "tol" not in today["knobs"]
    at_10 = {**today, "dt": today["dt"](10.0)}
    s = load_valid_summary(src, 0.2, 10.0, 0, at_10)
    assert s is not None and s["point_id"] == "u0.2_St10_seed0"
    # normalising does not accept anything: another Ewald tolerance is another setting
    other = {**at_10, "knobs": {**today["knobs"], "ewald_tol": 1e-6}}
    assert load_valid_summary(src, 0.2, 10.0, 0, other) is None
    # a rerun of the sweep over a copy of the committed point skips it
    pdir = tmp_path / "points" / "u0.2_St10_seed0"
    pdir.mkdir(parents=True)
    shutil.copy(src / "summary.json", pdir / "summary.json")

    def never(*a, **k):
        raise AssertionError("the committed point was recomputed")

    res = run_sweep(None, None, points=[(0.2, 10.0, 0)], out_dir=tmp_path, simulate=never,
                    total_time=today["total_time"], dt=today["dt"],
                    sample_interval=today["sample_interval"], knobs=today["knobs"],
                    scheduler="sync", retries=0, progress=False)
    assert res.skipped == 1 and res.computed == 0 and res.failed == 0


def test_sweep_passes_and_records_the_new_knob_names(tmp_path):
    seen = {}

    def simulate(flow, stokes, *, seed, out_dir, **kw):
        seen.update(kw)
        return synthetic_simulate_point(flow, stokes, seed=seed, out_dir=out_dir, n_mobile=16,
                                        **{k: v for k, v in kw.items()
                                           if k in ("total_time", "dt", "sample_interval")})

    kw = dict(out_dir=tmp_path, simulate=simulate, run_settings=SETTINGS,
              summarize_kwargs=FAST)
    s = run_point(0.2, 10.0, 0, knobs={"tol": 1e-6, "cg_tol": 1e-9}, **kw)
    assert seen["ewald_tol"] == 1e-6 and seen["solve_rtol"] == 1e-9 and "tol" not in seen
    assert s["settings"]["run"]["knobs"] == {"ewald_tol": 1e-6, "solve_rtol": 1e-9}
    # the same settings under either name: skipped
    assert run_point(0.2, 10.0, 0, knobs={"ewald_tol": 1e-6, "solve_rtol": 1e-9},
                     **kw)["skipped"] is True
    assert run_point(0.2, 10.0, 0, knobs={"tol": 1e-6, "cg_tol": 1e-9}, **kw)["skipped"] is True
    with pytest.raises(TypeError, match="got both"):
        run_point(0.2, 10.0, 0, knobs={"tol": 1e-6, "ewald_tol": 1e-6}, **kw)


def test_sweep_takes_each_points_time_step_from_a_rule_of_st(tmp_path):
    # the fast preset's step depends on St: each point runs and records its own, and a
    # rerun skips exactly the points whose recorded step is still the rule's
    steps = {}

    def simulate(flow, stokes, *, seed, out_dir, dt, **kw):
        steps[stokes] = dt
        return synthetic_simulate_point(flow, stokes, seed=seed, out_dir=out_dir, n_mobile=16,
                                        dt=dt, total_time=kw["total_time"],
                                        sample_interval=kw["sample_interval"])

    def rule(st):
        return 0.5 if st >= 10 else 0.25

    kw = dict(points=[(0.2, 1.0, 0), (0.2, 10.0, 0)], out_dir=tmp_path, simulate=simulate,
              total_time=SETTINGS["total_time"], sample_interval=SETTINGS["sample_interval"],
              scheduler="sync", retries=0, progress=False, summarize_kwargs=FAST)
    res = run_sweep(None, None, dt=rule, **kw)
    assert res.computed == 2 and steps == {1.0: 0.25, 10.0: 0.5}
    recorded = {r["stokes"]: r["settings"]["run"]["dt"] for r in res.rows}
    assert recorded == {1.0: 0.25, 10.0: 0.5}
    steps.clear()
    res = run_sweep(None, None, dt=lambda st: 0.5 if st >= 10 else 0.35, **kw)
    assert res.skipped == 1 and steps == {1.0: 0.35}
