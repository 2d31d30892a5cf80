"""H5MD writer/reader: round trip, MDAnalysis compatibility, append, crash safety, bad input."""
import hashlib
import json
import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest

from ase_fluidbed.io import H5MDWriter, read_h5md, read_h5md_metadata, read_h5md_observables
from ase_fluidbed.spheres import make_spheres

ROOT = Path(__file__).resolve().parents[1]
CELL = (34.0, 2.0, 100.0)


def scene(n=12, seed=0, planar=True, cell=CELL, tv=True):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3)) * np.asarray(cell if cell is not None else (10, 10, 10))
    if planar:
        pos[:, 1] = 1.0
    pos[0, 0] = -7.5            # unwrapped: outside the primary cell
    fixed = np.zeros(n, bool)
    fixed[:3] = True
    a = make_spheres(pos, cell=cell, fixed=fixed, velocities=rng.normal(size=(n, 3)))
    if tv:
        a.arrays["terminal_velocity"] = rng.normal(size=(n, 3))
    return a


def advance(a, dt=0.1):
    a.positions += dt * a.get_velocities()
    if "terminal_velocity" in a.arrays:
        a.arrays["terminal_velocity"] *= 0.9


def sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_run(path, n_frames=7, flush_every=3, **kw):
    a = scene(**kw)
    snaps = []
    with H5MDWriter(path, a, flush_every=flush_every, metadata={"St": 0.5, "N": len(a)}) as w:
        for k in range(n_frames):
            advance(a)
            w.write(time=0.25 * k, step=5 * k)
            snaps.append(a.copy())
    return snaps


def test_round_trip(tmp_path):
    p = tmp_path / "run.h5md"
    snaps = write_run(p)
    frames = read_h5md(p, index=":")
    assert len(frames) == len(snaps)
    for k, (b, a) in enumerate(zip(frames, snaps)):
        assert np.array_equal(b.positions, a.positions)          # unwrapped, float64 exact
        assert np.array_equal(b.get_velocities(), a.get_velocities())
        assert np.array_equal(b.arrays["terminal_velocity"], a.arrays["terminal_velocity"])
        assert np.allclose(b.cell[:], a.cell[:]) and b.pbc.all()
        assert np.array_equal(b.arrays["fixed"], a.arrays["fixed"])
        assert np.array_equal(b.arrays["radius"], a.arrays["radius"])
        assert b.constraints[0].index.tolist() == [0, 1, 2]
        assert b.get_chemical_symbols() == a.get_chemical_symbols()
        assert np.allclose(b.get_masses(), 1.0)
        assert b.info == {"time": 0.25 * k, "step": 5 * k}
    last = read_h5md(p)            # default: last frame, one Atoms
    assert np.array_equal(last.positions, snaps[-1].positions)
    assert len(read_h5md(p, index="::3")) == 3
    assert read_h5md_metadata(p) == {"metadata": {"St": 0.5, "N": 12}}


def test_observables_and_layout(tmp_path):
    p = tmp_path / "run.h5md"
    snaps = write_run(p, n_frames=5)
    obs = read_h5md_observables(p)
    mob = ~snaps[0].arrays["fixed"]
    for k, a in enumerate(snaps):
        v = a.get_velocities()[mob]
        assert obs["E"][k] == pytest.approx(np.mean(np.sum(v ** 2, axis=1)))
        assert obs["H"][k] == pytest.approx(np.mean(a.positions[mob, 2]))
    assert np.allclose(obs["dt"], 0.25)
    with h5py.File(p, "r") as f:
        g = f["particles/trajectory"]
        pos = g["position/value"]
        assert pos.chunks is not None and pos.compression == "gzip"
        assert pos.attrs["unit"] == "Angstrom" and pos.attrs["reduced_unit"] == "a"
        assert g["position/time"].attrs["reduced_unit"] == "a/U0"
        assert g["velocity/value"].attrs["reduced_unit"] == "U0"
        assert list(g["box"].attrs["boundary"]) == [b"periodic"] * 3
        assert g["box"].attrs["dimension"] == 3
        assert np.allclose(g["box/edges/value"][:], CELL)
        assert g["fixed"][:].tolist() == [True] * 3 + [False] * 9
        assert g["species"][:].tolist() == [18] * 3 + [14] * 9   # Ar fixed, Si mobile
        units = json.loads(f["parameters"].attrs["units"])
        assert units["time"] == "a/U0"
        # one step/time pair shared by every element (hard links)
        assert g["velocity/time"] == g["position/time"]
        assert f["observables/E/step"] == g["position/step"]


def test_mdanalysis_reads_file_without_topology(tmp_path):
    mda = pytest.importorskip("MDAnalysis")
    p = tmp_path / "run.h5md"
    snaps = write_run(p, n_frames=6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # "cannot guess types" of a minimal topology
        u = mda.Universe(str(p))
    assert u.atoms.n_atoms == 12 and u.trajectory.n_frames == 6
    assert u.trajectory.dt == pytest.approx(0.25)                 # reduced a/U0, unchanged
    for ts in u.trajectory:
        a = snaps[ts.frame]
        assert ts.time == pytest.approx(0.25 * ts.frame)
        assert np.allclose(ts.positions, a.positions, atol=1e-5)  # float32 in MDAnalysis
        assert np.allclose(ts.velocities, a.get_velocities(), atol=1e-5)
        assert np.allclose(ts.dimensions, [*CELL, 90, 90, 90])
        assert ts.data["step"] == 5 * ts.frame
        assert "E" in ts.data and "H" in ts.data


def test_free_space_scene(tmp_path):
    mda = pytest.importorskip("MDAnalysis")
    p = tmp_path / "free.h5md"
    write_run(p, n_frames=2, cell=None, planar=False)
    b = read_h5md(p)
    assert not b.pbc.any()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe(str(p))
    assert u.dimensions is None


def test_attach_to_ase_dynamics(tmp_path):
    from ase.calculators.calculator import Calculator, all_changes
    from ase.md.verlet import VelocityVerlet

    class Free(Calculator):     # force-free: spheres move at constant velocity
        implemented_properties = ["energy", "forces"]

        def calculate(self, atoms=None, properties=("forces",), system_changes=all_changes):
            super().calculate(atoms, properties, system_changes)
            self.results = {"energy": 0.0, "forces": np.zeros((len(atoms), 3))}

    a = scene(tv=False)
    a.calc = Free()
    x0, v0 = a.positions.copy(), a.get_velocities().copy()
    dyn = VelocityVerlet(a, timestep=0.05)
    p = tmp_path / "dyn.h5md"
    with H5MDWriter(p, a, flush_every=2) as w:
        w.attach(dyn, interval=4)
        dyn.run(20)
    frames = read_h5md(p, ":")
    assert [f.info["step"] for f in frames] == [0, 4, 8, 12, 16, 20]
    for f in frames:
        t = f.info["time"]
        assert t == pytest.approx(0.05 * f.info["step"])
        assert np.allclose(f.positions, x0 + v0 * t)
    # plain dyn.attach(w.write) also works (time from atoms.info / frame index)
    dyn = VelocityVerlet(a, timestep=0.05)     # the first writer is closed: new dynamics
    p2 = tmp_path / "plain.h5md"
    with H5MDWriter(p2, a, dynamics=dyn) as w:
        dyn.attach(w.write, interval=5)
        dyn.run(10)
    assert len(read_h5md(p2, ":")) == 3


def test_append(tmp_path):
    p = tmp_path / "run.h5md"
    snaps = write_run(p, n_frames=4)
    a = snaps[-1].copy()
    with H5MDWriter(p, a, mode="a", flush_every=2, metadata={"restart": 1}) as w:
        for k in range(4, 7):
            advance(a)
            w.write(time=0.25 * k, step=5 * k)
            snaps.append(a.copy())
    frames = read_h5md(p, ":")
    assert len(frames) == 7
    assert [f.info["step"] for f in frames] == [5 * k for k in range(7)]
    for b, s in zip(frames, snaps):
        assert np.array_equal(b.positions, s.positions)
    assert np.allclose(read_h5md_observables(p)["dt"], 0.25)
    md = read_h5md_metadata(p)
    assert md["metadata@frame4"] == {"restart": 1} and md["metadata"]["St"] == 0.5


def test_unflushed_frames_are_written_on_close(tmp_path):
    p = tmp_path / "run.h5md"
    write_run(p, n_frames=5, flush_every=100)
    assert len(read_h5md(p, ":")) == 5


_CHILD = r"""
import sys, time, numpy as np
sys.path.insert(0, sys.argv[2])
from ase_fluidbed.io import H5MDWriter
from ase_fluidbed.spheres import make_spheres
rng = np.random.default_rng(1)
a = make_spheres(rng.random((50, 3)) * 10, cell=(10, 10, 10),
                 velocities=rng.normal(size=(50, 3)))
w = H5MDWriter(sys.argv[1], a, flush_every=5)
for k in range(13):
    a.positions += 0.1 * a.get_velocities()
    w.write(time=0.1 * k, step=k)
print("ready", w.n_frames, flush=True)   # 10 frames flushed, 3 still buffered
time.sleep(60)
"""


def test_sigkill_leaves_readable_file(tmp_path):
    p = tmp_path / "killed.h5md"
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(p), str(ROOT)],
                            stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.split() == ["ready", "13"], line
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    frames = read_h5md(p, ":")
    assert len(frames) == 10                          # every frame up to the last flush
    assert [f.info["step"] for f in frames] == list(range(10))
    mda = pytest.importorskip("MDAnalysis")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe(str(p))
    assert u.trajectory.n_frames == 10
    u.trajectory.close()           # HDF5 refuses a writer while a reader holds the file
    # and the run can be resumed by appending
    a = frames[-1]
    with H5MDWriter(p, a, mode="a") as w:
        w.write(time=1.0, step=10)
    assert len(read_h5md(p, ":")) == 11


# ---------------------------------------------------------------------------- bad input
def test_truncated_file(tmp_path):
    p = tmp_path / "run.h5md"
    write_run(p)
    data = p.read_bytes()
    t = tmp_path / "truncated.h5md"
    t.write_bytes(data[: len(data) // 2])
    with pytest.raises(OSError, match="cannot be opened as HDF5"):
        read_h5md(t)
    before = sha(t)
    with pytest.raises(OSError):
        H5MDWriter(t, scene(), mode="a")
    assert sha(t) == before


def test_foreign_files(tmp_path):
    txt = tmp_path / "notes.h5md"
    txt.write_text("not hdf5\n")
    with pytest.raises(OSError, match="cannot be opened as HDF5"):
        read_h5md(txt)
    with pytest.raises(FileNotFoundError):
        read_h5md(tmp_path / "missing.h5md")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["data"] = np.arange(3)
    with pytest.raises(ValueError, match="no /particles group"):
        read_h5md(other)
    before = sha(other)
    with pytest.raises(ValueError, match="no /particles group"):
        H5MDWriter(other, scene(), mode="a")
    assert sha(other) == before


def test_missing_dataset(tmp_path):
    p = tmp_path / "run.h5md"
    write_run(p)
    with h5py.File(p, "r+") as f:
        del f["particles/trajectory/position/value"]
    with pytest.raises(ValueError,
                       match="missing dataset /particles/trajectory/position/value"):
        read_h5md(p)


@pytest.mark.parametrize("change", ["count", "fixed", "periodicity"])
def test_refused_append_leaves_file_untouched(tmp_path, change):
    p = tmp_path / "run.h5md"
    write_run(p)
    before = sha(p)
    if change == "count":
        a, msg = scene(n=13), "cannot append 13 spheres to a file holding 12"
    elif change == "fixed":
        a = scene()
        fixed = a.arrays["fixed"].copy()
        fixed[5] = True
        a = make_spheres(a.positions, cell=CELL, fixed=fixed)
        msg = "fixed mask differs"
    else:
        a, msg = scene(cell=None), "free-space scene to a periodic file"
    with pytest.raises(ValueError, match=msg):
        H5MDWriter(p, a, mode="a")
    assert sha(p) == before
    assert len(read_h5md(p, ":")) == 7
    assert sha(p) == before                      # reading never writes either


def test_write_rejects_changed_frame(tmp_path):
    with H5MDWriter(tmp_path / "x.h5md", scene()) as w:
        with pytest.raises(ValueError, match="frame has 5 spheres, file has 12"):
            w.write(scene(n=5))


def _corrupt_last_chunk(path, dataset):
    with h5py.File(path, "r") as f:
        ds = f[dataset]
        info = ds.id.get_chunk_info(ds.id.get_num_chunks() - 1)
        first_frame = info.chunk_offset[0]
    with open(path, "r+b") as fh:      # garbage where the compressed chunk should be
        fh.seek(info.byte_offset)
        fh.write(b"\xff" * info.size)
    return first_frame


def test_unreadable_final_chunk_is_cut_off_on_read_and_append(tmp_path):
    # what a SIGKILL inside a flush can leave: the index points at a chunk never written
    p = tmp_path / "run.h5md"
    snaps = write_run(p, n_frames=9, flush_every=3)
    cut = _corrupt_last_chunk(p, "particles/trajectory/velocity/value")
    assert 0 < cut < 9
    with pytest.warns(RuntimeWarning, match="unreadable final chunks"):
        frames = read_h5md(p, ":")
    assert len(frames) == cut
    assert np.array_equal(frames[-1].positions, snaps[cut - 1].positions)
    with pytest.raises(ValueError, match="truncate_h5md"):
        from ase_fluidbed.io import to_universe
        to_universe(p)
    a = frames[-1]
    with pytest.warns(RuntimeWarning, match="truncating"):
        with H5MDWriter(p, a, mode="a") as w:
            w.write(time=0.25 * cut, step=5 * cut)
    frames = read_h5md(p, ":")
    assert len(frames) == cut + 1 and frames[-1].info["step"] == 5 * cut


def test_files_with_the_legacy_mobile_marker_read_as_si(tmp_path):
    # files written before 0.2 marked mobile spheres He (ase gui drew them at a quarter
    # of their size); they read back as Si, fixed spheres stay Ar
    import h5py

    from ase_fluidbed.io import H5MDWriter, read_h5md
    from ase_fluidbed.spheres import make_spheres

    atoms = make_spheres([[0.0, 0, 0], [3.0, 0, 0]], cell=(10.0, 10.0, 10.0),
                         fixed=[True, False])
    path = tmp_path / "old.h5md"
    with H5MDWriter(path, atoms) as w:
        w.write(time=0.0)
    with h5py.File(path, "r+") as f:
        g = f["particles"][list(f["particles"])[0]]
        g["species"][...] = [18, 2]
    back = read_h5md(path)
    assert back.get_chemical_symbols() == ["Ar", "Si"]
