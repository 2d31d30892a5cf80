"""Matrix-free spectral Ewald mobility against the direct Ewald sum (Beenakker 1986)."""
import numpy as np
import pytest

from ase_fluidbed.hydro import HydroSettings, mobility_matrix
from ase_fluidbed.hydro.resistance import solve_terminal_velocities
from ase_fluidbed.hydro.spectral_ewald import (SpectralEwaldMobility,
                                               far_field_terminal_velocities,
                                               spectral_ewald_parameters)


def suspension(n, box, seed=0):
    rng = np.random.default_rng(seed)
    cell = np.asarray(box, float)
    pos = []
    while len(pos) < n:
        p = rng.uniform(0, 1, 3) * cell
        if all(np.sum((d - cell * np.rint(d / cell)) ** 2) > 4.0001
               for d in (np.asarray(pos) - p if pos else [])):
            pos.append(p)
    return np.array(pos), cell


@pytest.mark.parametrize("tol", [1e-4, 1e-6, 1e-8])
@pytest.mark.parametrize("box", [(12.0, 12.0, 12.0), (11.0, 13.0, 16.0)])
def test_matvec_matches_direct_ewald(tol, box):
    pos, cell = suspension(40, box)
    f = np.random.default_rng(3).standard_normal(pos.shape)
    ref = (mobility_matrix(pos, cell, tol=1e-12) @ f.ravel()).reshape(pos.shape)
    u = SpectralEwaldMobility(cell, tol).matvec(pos, f)
    assert np.abs(u - ref).max() <= 3 * tol * np.abs(ref).max()


def test_hasimoto_single_sphere():
    # Hasimoto (1959): a cubic lattice of spheres settles at 1 - 2.8372975 a/L + (4 pi/3)(a/L)^3
    L = 10.0
    u = SpectralEwaldMobility((L, L, L), 1e-8).matvec(np.array([[1.0, 2.0, 3.0]]),
                                                       np.array([[0.0, 0.0, 1.0]]))
    expected = 1 - 2.8372974794806 / L + 4 * np.pi / 3 / L ** 3
    assert u[0, 2] == pytest.approx(expected, abs=1e-7)
    assert abs(u[0, 0]) < 1e-8 and abs(u[0, 1]) < 1e-8


def test_symmetric_and_translation_invariant():
    pos, cell = suspension(30, (12.0, 12.0, 12.0), seed=5)
    rng = np.random.default_rng(7)
    f, g = rng.standard_normal((2, *pos.shape))
    op = SpectralEwaldMobility(cell, 1e-8)
    assert np.sum(g * op.matvec(pos, f)) == pytest.approx(np.sum(f * op.matvec(pos, g)),
                                                          rel=1e-7)
    shift = np.array([0.37, -5.1, 13.3])  # and unwrapped images of some spheres
    moved = pos + shift
    moved[::3] += cell * np.array([1, -2, 3])
    np.testing.assert_allclose(op.matvec(moved, f), op.matvec(pos, f), atol=1e-8)


def test_far_field_solve_matches_dense_solve():
    pos, cell = suspension(45, (12.0, 12.0, 14.0), seed=2)
    fixed = np.zeros(len(pos), bool)
    fixed[np.argsort(pos[:, 2])[:6]] = True
    v, its = far_field_terminal_velocities(pos, cell, fixed, flow=0.3, tol=1e-8, cg_tol=1e-11)
    ref = solve_terminal_velocities(pos, cell, fixed, HydroSettings(tol=1e-11, lubrication=False),
                                    flow=0.3).terminal_velocities
    assert its > 0
    assert np.abs(v - ref).max() <= 1e-6 * np.abs(ref).max()


def test_bad_parameters():
    with pytest.raises(ValueError, match="eta"):
        spectral_ewald_parameters((12.0, 12.0, 12.0), 1e-6, eta=1.5)
    with pytest.raises(ValueError, match="tol"):
        spectral_ewald_parameters((12.0, 12.0, 12.0), 0.0)
