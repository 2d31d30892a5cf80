"""The ASE I/O plugin (entry point ``ase.ioformats``): ase.io.read/iread/write of H5MD."""
import ase.io
import numpy as np
import pytest

from ase_fluidbed.io import H5MDWriter, read_h5md
from ase_fluidbed.scenes import bed
from ase_fluidbed.spheres import fixed_mask


@pytest.fixture
def trajectory(tmp_path):
    atoms = bed(24, 4, (12.0, 2.0, 40.0), planar=True, seed=0)
    rng = np.random.default_rng(1)
    path = tmp_path / "t.h5md"
    with H5MDWriter(path, atoms) as w:
        for k in range(7):
            atoms.positions[4:] += rng.normal(0, 0.01, (24, 3)) * [1, 0, 1]
            atoms.set_velocities(rng.normal(0, 0.1, (28, 3)) * [1, 0, 1])
            atoms.arrays["terminal_velocity"] = rng.normal(0, 0.1, (28, 3))
            w.write(time=0.5 * k, step=10 * k)
    return path


def test_entry_point_is_registered_through_the_installed_metadata():
    from ase.io.formats import filetype, ioformats

    assert "fluidbed-h5md" in ioformats
    assert ioformats["fluidbed-h5md"].module_name == "ase_fluidbed.io.ase_plugin"


def test_ase_read_returns_the_frames_the_package_reader_returns(trajectory):
    frames = ase.io.read(trajectory, index=":")
    ours = read_h5md(trajectory, index=slice(None))
    assert len(frames) == 7
    for a, b in zip(frames, ours):
        assert np.array_equal(a.positions, b.positions)
        assert np.array_equal(a.get_velocities(), b.get_velocities())
        assert np.array_equal(a.arrays["terminal_velocity"], b.arrays["terminal_velocity"])
        assert np.array_equal(fixed_mask(a), fixed_mask(b)) and fixed_mask(a).sum() == 4
        assert np.all(a.arrays["radius"] == 1.0)
    assert frames[3].info["time"] == 1.5 and frames[3].info["step"] == 30
    last = ase.io.read(trajectory)                      # ASE's default: the last frame
    assert last.info["step"] == 60
    assert ase.io.read(trajectory, index=2).info["step"] == 20


def test_iread_streams_slices(trajectory):
    steps = [a.info["step"] for a in ase.io.iread(trajectory, index="1::2")]
    assert steps == [10, 30, 50]
    assert [a.info["step"] for a in ase.io.iread(trajectory, index="::-3")] == [60, 30, 0]


def test_ase_write_round_trip(trajectory, tmp_path):
    frames = ase.io.read(trajectory, index=":")
    ase.io.write(tmp_path / "copy.h5md", frames)
    back = ase.io.read(tmp_path / "copy.h5md", index=":")
    assert len(back) == 7
    assert np.array_equal(back[-1].positions, frames[-1].positions)
    assert np.array_equal(fixed_mask(back[-1]), fixed_mask(frames[-1]))


def test_streaming_across_read_blocks_and_bad_frames(trajectory, monkeypatch):
    import ase_fluidbed.io.ase_plugin as plugin

    monkeypatch.setattr(plugin, "STREAM_BLOCK", 2)      # 7 frames: several HDF5 reads
    assert [a.info["step"] for a in ase.io.iread(trajectory, index=":")] == \
        [10 * k for k in range(7)]
    assert [a.info["step"] for a in ase.io.iread(trajectory, index="::-2")] == [60, 40, 20, 0]
    with pytest.raises(IndexError):
        ase.io.read(trajectory, index=30)
