"""The main job ``ase-fluidbed run`` and the ``view`` / ``movie`` subcommands."""
import numpy as np
import pytest

from ase_fluidbed.cli import main, view_command


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("main") / "point"
    assert main(["run", "--time", "30", "--out", str(out)]) == 0
    return out


def test_main_job_writes_everything_and_summarises(run_dir, capsys):
    for name in ("trajectory.h5md", "trajectory.extxyz", "observables.csv", "observables.png",
                 "snapshots.png", "movie.mp4", "run.json", "checkpoint.npz"):
        assert (run_dir / name).stat().st_size > 0, name
    data = np.loadtxt(run_dir / "observables.csv", delimiter=",", skiprows=1)
    assert data[-1, 0] == pytest.approx(30.0) and len(data) == 31   # a frame per a/U0
    assert np.all(data[1:, 1] > 0)                                    # the flow moves the bed


def test_main_job_summary_line(tmp_path, capsys):
    assert main(["run", "--time", "8", "--no-movie", "--out", str(tmp_path / "p")]) == 0
    out = capsys.readouterr().out
    assert "E-bar = " in out and "H-bar = " in out and "V_H = " in out and "phase: " in out
    assert "preset fast" in out and "wall time" in out
    assert not (tmp_path / "p" / "movie.mp4").exists()


def test_movie_subcommand_and_view_command(run_dir, tmp_path):
    out = tmp_path / "m.mp4"
    assert main(["movie", str(run_dir), "--out", str(out), "--every", "5"]) == 0
    assert out.stat().st_size > 1000
    argv = view_command(run_dir)
    assert argv[-3:] == ["-R", "-90x", str(run_dir / "trajectory.h5md")]
    assert main(["view", str(run_dir), "--print-only"]) == 0
    with pytest.raises(FileNotFoundError):
        view_command(tmp_path / "nowhere")


def test_movie_frames_share_axes_and_sizes(run_dir):
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(run_dir / "movie.mp4"))
    meta = next(reader)
    frames = [np.frombuffer(f, np.uint8) for f in reader]
    assert len(frames) == 16                       # 31 frames, every 2 a/U0
    assert len({f.size for f in frames}) == 1      # one frame size: fixed axes
    assert meta["size"][0] % 2 == 0 and meta["size"][1] % 2 == 0


def test_main_job_takes_the_presets_step_at_its_st(tmp_path, capsys):
    import json

    # the fast preset's step depends on St (0.35 at 1 <= St < 10); --dt fixes one
    assert main(["run", "--stokes", "1", "--time", "2.1", "--no-movie",
                 "--out", str(tmp_path / "st1")]) == 0
    assert "dt 0.35 a/U0 at St = 1" in capsys.readouterr().out
    run = json.loads((tmp_path / "st1" / "run.json").read_text())
    assert run["settings"]["dt"] == 0.35 and run["steps"] == 6
    assert main(["run", "--stokes", "1", "--dt", "0.5", "--time", "2", "--no-movie",
                 "--out", str(tmp_path / "fixed")]) == 0
    run = json.loads((tmp_path / "fixed" / "run.json").read_text())
    assert run["settings"]["dt"] == 0.5 and run["steps"] == 4
