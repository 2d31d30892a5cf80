"""BedObservables: an MDAnalysis AnalysisBase on any Universe (ase_fluidbed.analysis.mda)."""
import warnings

import MDAnalysis as mda
import numpy as np
import pytest
from MDAnalysis.coordinates.memory import MemoryReader

from ase_fluidbed.analysis import BedObservables
from ase_fluidbed.io import H5MDWriter
from ase_fluidbed.spheres import make_spheres

warnings.filterwarnings("ignore", message=".*no reference attributes.*")


def _bed_file(tmp_path, n_frames=40, seed=0):
    """An H5MD file of 3 fixed + 12 mobile spheres with known E(t), H(t)."""
    rng = np.random.default_rng(seed)
    fixed = np.r_[np.ones(3, bool), np.zeros(12, bool)]
    pos0 = np.column_stack([np.arange(15) * 2.2, np.zeros(15), np.r_[np.ones(3), 5 + rng.random(12)]])
    atoms = make_spheres(pos0, cell=(40.0, 2.0, 40.0), fixed=fixed)
    path = tmp_path / "bed.h5md"
    E, H = [], []
    with H5MDWriter(path, atoms) as w:
        for k in range(n_frames):
            atoms.positions[~fixed, 2] = 5 + 2 * np.sin(0.3 * k) + rng.random(12)
            v = np.zeros((15, 3))
            v[~fixed] = rng.normal(0, 0.3, (12, 3)) * [1, 0, 1]
            atoms.set_velocities(v)
            E.append(np.mean(np.sum(v[~fixed] ** 2, axis=1)))
            H.append(atoms.positions[~fixed, 2].mean())
            w.write(time=0.5 * k, step=k)
    return path, np.array(E), np.array(H), fixed


def test_plain_universe_of_our_file_averages_the_mobile_spheres(tmp_path):
    path, E, H, fixed = _bed_file(tmp_path)
    u = mda.Universe(str(path))            # MDAnalysis' own H5MD reader: no types
    res = BedObservables(u).run().results
    np.testing.assert_allclose(res.kinetic_energy, E, rtol=1e-6)   # float32 in the reader
    np.testing.assert_allclose(res.height, H, rtol=1e-6)
    assert res.V_H == pytest.approx(np.var(H), rel=1e-5)
    assert res.E_mean == pytest.approx(E.mean(), rel=1e-6)
    assert res.H_err > 0 and res.E_err > 0
    # run(start, stop, step) as in MDAnalysis
    part = BedObservables(u).run(start=10, stop=30, step=5).results
    np.testing.assert_allclose(part.height, H[10:30:5], rtol=1e-6)
    np.testing.assert_allclose(part.times, 0.5 * np.arange(10, 30, 5))


def test_files_that_mark_none_use_every_atom_and_mobile_overrides(tmp_path):
    rng = np.random.default_rng(2)
    n, t = 6, 20
    x = rng.random((t, n, 3)).astype(np.float32) * 10
    v = rng.normal(0, 1, (t, n, 3)).astype(np.float32)
    u = mda.Universe.empty(n, trajectory=False)
    u.load_new(x, format=MemoryReader, velocities=v, order="fac")
    res = BedObservables(u).run().results          # nothing marked: all atoms
    np.testing.assert_allclose(res.kinetic_energy, np.mean(np.sum(v ** 2, axis=2), axis=1),
                               rtol=1e-5)
    mask = np.array([True, False, True, False, True, False])
    sub = BedObservables(u, mobile=mask).run().results
    np.testing.assert_allclose(sub.height, x[:, mask, 2].mean(axis=1), rtol=1e-6)
    grp = BedObservables(u, mobile=u.atoms[[0, 2, 4]]).run().results
    np.testing.assert_allclose(grp.height, sub.height)
    with pytest.raises(ValueError):
        BedObservables(u, mobile=np.zeros(n, bool))
    with pytest.raises(ValueError):
        BedObservables(u, mobile=[True, False])


def test_to_universe_types_and_a_lammps_dump(tmp_path):
    from ase_fluidbed.io import read_h5md, to_universe, write_lammps_dump

    path, E, H, fixed = _bed_file(tmp_path, n_frames=10)
    res = BedObservables(to_universe(path)).run().results
    np.testing.assert_allclose(res.height, H, rtol=1e-6)
    dump = tmp_path / "bed.lammpstrj"
    write_lammps_dump(dump, read_h5md(path, index=slice(None)))
    u = mda.Universe(str(dump), format="LAMMPSDUMP")
    lam = BedObservables(u, mobile=~fixed).run().results     # a dump marks no fixed mask
    np.testing.assert_allclose(lam.height, H, rtol=1e-5)


def test_planar_rdf_and_diffusion_equal_the_array_kernels(tmp_path):
    from ase_fluidbed.analysis import PlanarRDF, ZeroFrequencyDiffusion
    from ase_fluidbed.analysis.structure import rdf_planar
    from ase_fluidbed.analysis.timeseries import as_trajectory, zero_frequency_diffusion

    path, E, H, fixed = _bed_file(tmp_path)
    u = mda.Universe(str(path))
    tr = as_trajectory(path)
    g = PlanarRDF(u, nbins=40).run().results
    # MDAnalysis holds float32 coordinates: the reference bins the same numbers
    x32 = tr.positions[:, ~fixed].astype(np.float32).astype(float)
    ref = rdf_planar(x32, tr.box, nbins=40)
    np.testing.assert_allclose(g.rdf, ref.g, rtol=1e-5, atol=1e-6)
    d = ZeroFrequencyDiffusion(u).run().results
    dref = zero_frequency_diffusion(tr.times, tr.velocities, ~fixed, positions=tr.positions)
    assert d.D_p == pytest.approx(dref.D_p, rel=1e-5)


def test_diffusion_of_independent_random_walkers_in_3d():
    # a process with a known answer: velocities white noise of variance s^2 per
    # component, sampled every h, integrate to D = s^2 h / 2 per dimension
    from ase_fluidbed.analysis import ZeroFrequencyDiffusion

    rng = np.random.default_rng(5)
    n, t, h, s = 200, 400, 0.5, 0.4
    v = rng.normal(0, s, (t, n, 3)).astype(np.float32)
    x = np.cumsum(v * h, axis=0).astype(np.float32)
    u = mda.Universe.empty(n, trajectory=False)
    u.load_new(x, format=MemoryReader, velocities=v, order="fac", dt=h)
    res = ZeroFrequencyDiffusion(u, components=(0, 1, 2)).run().results
    assert res.D_p == pytest.approx(s * s * h / 2, rel=0.08)
    assert abs(res.D_p - s * s * h / 2) < 4 * res.error


def test_bed_observables_agree_with_the_run_summary(tmp_path):
    # one implementation: the MDAnalysis analysis and the sweep's summary give the same
    # window averages (to MDAnalysis' float32 coordinates)
    from ase_fluidbed.analysis import summarize_run

    path, E, H, fixed = _bed_file(tmp_path, n_frames=60)
    s = summarize_run(path, 0.3, 10.0, window=(5.0, 29.5), msd=False)
    res = BedObservables(mda.Universe(str(path))).run(start=10, stop=60).results
    assert res.E_mean == pytest.approx(s["E_mean"], rel=1e-6)
    assert res.H_mean == pytest.approx(s["H_mean"], rel=1e-6)
    assert res.V_H == pytest.approx(s["V_H"], rel=1e-4)
    assert res.E_err == pytest.approx(s["E_err"], rel=1e-3)
