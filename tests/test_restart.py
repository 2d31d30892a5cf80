"""Checkpoint/resume (bitwise), signals and crash safety of a run (runner.simulate_point)."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from ase_fluidbed.io import read_checkpoint, read_h5md, write_checkpoint
from ase_fluidbed.runner import RunInterrupted, simulate_point
from ase_fluidbed.scenes import bed


def small_bed():
    return bed(24, 4, (12.0, 2.0, 40.0), planar=True, seed=0)


RUN = dict(flow=0.6, stokes=1.0, dt=0.1, sample_interval=0.5, checkpoint_interval=1.0)


def _assert_same_frames(a, b, n_frames):
    """The two runs' trajectories hold ``n_frames`` frames, bitwise equal."""
    fa = read_h5md(a["trajectory"], index=slice(None))
    fb = read_h5md(b["trajectory"], index=slice(None))
    assert len(fa) == len(fb) == n_frames
    for x, y in zip(fa, fb):
        assert np.array_equal(x.positions, y.positions)
        assert np.array_equal(x.get_velocities(), y.get_velocities())


def test_resumed_run_is_bitwise_identical(tmp_path):
    a = simulate_point(total_time=4.0, out_dir=tmp_path / "a", atoms=small_bed(), **RUN)
    simulate_point(total_time=2.0, out_dir=tmp_path / "b", atoms=small_bed(), **RUN)
    b = simulate_point(total_time=4.0, out_dir=tmp_path / "b", atoms=small_bed(), **RUN)
    assert b["resumed_from"] == pytest.approx(2.0)
    _assert_same_frames(a, b, 9)


def test_resume_refuses_other_settings(tmp_path):
    simulate_point(total_time=0.5, out_dir=tmp_path, atoms=small_bed(), **RUN)
    with pytest.raises(ValueError, match="other settings"):
        simulate_point(total_time=1.0, out_dir=tmp_path, atoms=small_bed(),
                       **dict(RUN, stokes=2.0))


def test_checkpoint_is_atomic_and_validated(tmp_path):
    atoms = small_bed()
    p = write_checkpoint(tmp_path / "c.npz", atoms, nsteps=3, time=0.3, settings={"a": 1})
    ck = read_checkpoint(p)
    assert ck["nsteps"] == 3 and ck["settings"] == {"a": 1}
    assert np.array_equal(ck["positions"], atoms.positions)
    assert not [f for f in os.listdir(tmp_path) if "tmp" in f]
    (tmp_path / "junk.npz").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable"):
        read_checkpoint(tmp_path / "junk.npz")


SCRIPT = textwrap.dedent("""
    import sys
    from ase_fluidbed.runner import simulate_point, RunInterrupted
    from ase_fluidbed.scenes import bed
    try:
        simulate_point(flow=0.6, stokes=1.0, dt=0.1, sample_interval=0.5, checkpoint_interval=1.0,
                       total_time=float(sys.argv[2]), out_dir=sys.argv[1],
                       atoms=bed(24, 4, (12.0, 2.0, 40.0), planar=True, seed=0))
    except RunInterrupted:
        sys.exit(3)
    print("finished")
""")


T_NEVER = 1e6  # [a/U0]: hours of wall time, so the run can only end by the signal


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_writes_checkpoint_and_resume_completes(tmp_path, sig):
    # a run that cannot finish on its own: if the signal path is broken the run goes on
    # and the wait below times out (no skip can hide it)
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(out), str(T_NEVER)],
                            stdout=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "checkpoint.npz").exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(sig)
    try:
        rc = proc.wait(timeout=60)
    finally:
        proc.kill()
    assert rc == 3, "the run did not stop with RunInterrupted on the signal"
    ck = read_checkpoint(out / "checkpoint.npz")
    assert 0 < ck["time"] < T_NEVER
    t_end = float(ck["time"]) + 5.0
    res = simulate_point(total_time=t_end, out_dir=out, atoms=small_bed(), **RUN)
    assert res["resumed_from"] == pytest.approx(ck["time"])
    ref = simulate_point(total_time=t_end, out_dir=tmp_path / "ref", atoms=small_bed(), **RUN)
    last_ref = read_h5md(ref["trajectory"], index=-1)
    last = read_h5md(res["trajectory"], index=-1)
    assert np.array_equal(last.positions, last_ref.positions)


def test_sigkill_leaves_readable_trajectory_and_resumable_checkpoint(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(out), "30.0"])
    deadline = time.time() + 120
    while time.time() < deadline:
        if (out / "checkpoint.npz").exists() and read_checkpoint(out / "checkpoint.npz")["time"] >= 2:
            break
        time.sleep(0.1)
    proc.kill()
    proc.wait(timeout=60)
    frames = read_h5md(out / "trajectory.h5md", index=slice(None))
    assert len(frames) >= 1
    # the kill lands at an unknown time: resume to two time units past the checkpoint
    t_ck = float(read_checkpoint(out / "checkpoint.npz")["time"])
    total = t_ck + 2.0
    res = simulate_point(total_time=total, out_dir=out, atoms=small_bed(), **RUN)
    assert res["resumed_from"] == pytest.approx(t_ck)
    assert len(read_h5md(res["trajectory"], index=slice(None))) == round(total / 0.5) + 1


# ---------------------------------------------------------------- knob names (issue 16)
def _as_written_before_the_renaming(path, **changes):
    """Rewrite a checkpoint's settings with the old knob names (``tol``, ``cg_tol``)."""
    z = dict(np.load(path, allow_pickle=False))
    settings = json.loads(str(z["settings"]))
    knobs = settings["knobs"]
    knobs["tol"] = knobs.pop("ewald_tol")
    knobs["cg_tol"] = knobs.pop("solve_rtol")
    knobs.update(changes)
    z["settings"] = np.array(json.dumps(settings, sort_keys=True))
    np.savez(path, **z)
    return settings


def test_checkpoint_with_old_knob_names_resumes_bitwise(tmp_path):
    a = simulate_point(total_time=4.0, out_dir=tmp_path / "a", atoms=small_bed(), **RUN)
    simulate_point(total_time=2.0, out_dir=tmp_path / "b", atoms=small_bed(), **RUN)
    ckpt = tmp_path / "b" / "checkpoint.npz"
    old = _as_written_before_the_renaming(ckpt)
    assert read_checkpoint(ckpt)["settings"] == old and "tol" in old["knobs"]
    b = simulate_point(total_time=4.0, out_dir=tmp_path / "b", atoms=small_bed(), **RUN)
    assert b["resumed_from"] == pytest.approx(2.0)
    _assert_same_frames(a, b, 9)
    # what the resumed run writes holds the new names
    knobs = read_checkpoint(ckpt)["settings"]["knobs"]
    assert "ewald_tol" in knobs and "tol" not in knobs and "cg_tol" not in knobs
    assert b["settings"]["knobs"] == a["settings"]["knobs"] == knobs


def test_checkpoint_with_old_names_and_other_values_is_refused(tmp_path):
    simulate_point(total_time=0.5, out_dir=tmp_path, atoms=small_bed(), **RUN)
    _as_written_before_the_renaming(tmp_path / "checkpoint.npz", tol=1e-3)
    with pytest.raises(ValueError, match="other settings"):
        simulate_point(total_time=1.0, out_dir=tmp_path, atoms=small_bed(), **RUN)
    # a knob given by its old name resumes a run whose records hold the new one
    simulate_point(total_time=0.5, out_dir=tmp_path / "c", atoms=small_bed(), tol=1e-6, **RUN)
    r = simulate_point(total_time=1.0, out_dir=tmp_path / "c", atoms=small_bed(),
                       ewald_tol=1e-6, **RUN)
    assert r["resumed_from"] == pytest.approx(0.5) and r["settings"]["knobs"]["ewald_tol"] == 1e-6
