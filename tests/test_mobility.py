"""Far-field mobility: Ewald-summed periodic RPY (Beenakker 1986) and free-space RPY."""
import numpy as np
import pytest

from ase_fluidbed.hydro import ewald_parameters, mobility_matrix
from ase_fluidbed.hydro.ewald import periodic_mobility

# Hasimoto (1959), J. Fluid Mech. 5, 317, eq. (29)/(34): drag on a simple cubic array;
# the self-mobility of an RPY sphere in a cubic cell of side L is exactly
# 1 - c a/L + (4 pi/3)(a/L)^3 with c = 2.8372974794806 (also used by libMobility's tests).
HASIMOTO_C = 2.8372974794806

PAPER_CELL = (34.0, 2.0, 100.0)


def _random_nonoverlapping(rng, n, cell, min_dist=2.05):
    pos = []
    while len(pos) < n:
        p = rng.uniform(0, 1, 3) * np.asarray(cell)
        ok = True
        for q in pos:
            d = p - q
            d -= np.asarray(cell) * np.rint(d / np.asarray(cell))
            if np.linalg.norm(d) < min_dist:
                ok = False
                break
        if ok:
            pos.append(p)
    return np.array(pos)


@pytest.mark.parametrize("inv_l", [0.05, 0.1, 0.2, 0.3, 0.4, 0.5])
def test_hasimoto_self_mobility_cubic_cell(inv_l):
    L = 1.0 / inv_l
    m = mobility_matrix(np.array([[0.3, -0.2, 0.1]]), (L, L, L), tol=1e-13)
    expected = 1.0 - HASIMOTO_C * inv_l + 4.0 * np.pi / 3.0 * inv_l ** 3
    # tolerance: 1e-13 per lattice sum, a few hundred terms -> 1e-11 is safe
    np.testing.assert_allclose(np.diag(m), expected, rtol=0, atol=1e-11)
    np.testing.assert_allclose(m - np.diag(np.diag(m)), 0.0, atol=1e-12)


def test_xi_independence_in_paper_cell():
    rng = np.random.default_rng(7)
    pos = _random_nonoverlapping(rng, 8, PAPER_CELL)
    pos[:, 1] = rng.uniform(0, 2, len(pos))  # off-plane too: all components
    ref = periodic_mobility(pos, PAPER_CELL, tol=1e-13, xi=0.25)
    for xi in (0.08, 0.15, 0.6, 1.2):
        m = periodic_mobility(pos, PAPER_CELL, tol=1e-13, xi=xi)
        # the issue asks for xi-independence to ~1e-10
        assert np.abs(m - ref).max() < 1e-10, xi


def test_automatic_xi_meets_tolerance():
    rng = np.random.default_rng(3)
    pos = _random_nonoverlapping(rng, 10, PAPER_CELL)
    ref = periodic_mobility(pos, PAPER_CELL, tol=1e-14, xi=0.3)
    for tol in (1e-4, 1e-6, 1e-8, 1e-10):
        err = np.abs(mobility_matrix(pos, PAPER_CELL, tol=tol) - ref).max()
        assert err < tol, (tol, err)


def test_free_space_limit_of_large_cell():
    # Finite-size correction to a pair coupling ~ c/L: at L = 2000, ~1.4e-3 * ... small
    pos = np.array([[0.0, 0.0, 0.0], [3.0, 1.0, -2.0]])
    free = mobility_matrix(pos)
    for L in (200.0, 400.0):
        per = mobility_matrix(pos, (L, L, L), tol=1e-12)
        # leading periodic correction is -c/L on the diagonal and pair blocks alike
        corr = per - free
        np.testing.assert_allclose(corr[:3, :3], -HASIMOTO_C / L * np.eye(3), atol=5e-5)
    # exact free-space RPY pair block (Rotne & Prager 1969)
    r = pos[0] - pos[1]
    s = np.linalg.norm(r)
    d = r / s
    rpy = (0.75 / s + 0.5 / s ** 3) * np.eye(3) + (0.75 / s - 1.5 / s ** 3) * np.outer(d, d)
    np.testing.assert_allclose(free[:3, 3:], rpy, atol=1e-15)
    np.testing.assert_allclose(free[:3, :3], np.eye(3))


@pytest.mark.parametrize("cell", [None, (12.0, 12.0, 12.0), PAPER_CELL])
def test_symmetric_positive_definite_dense(cell):
    rng = np.random.default_rng(11)
    box = (12.0, 12.0, 12.0) if cell is None else cell
    pos = _random_nonoverlapping(rng, 30 if cell != PAPER_CELL else 20, box)
    m = mobility_matrix(pos, cell, tol=1e-8)
    np.testing.assert_allclose(m, m.T, atol=1e-14)
    assert np.linalg.eigvalsh(m).min() > 0


def test_overlapping_pair_stays_positive_definite():
    # Regularized RPY (Rotne & Prager 1969, eq. 4.10) for r < 2a.
    pos = np.array([[0.0, 0.0, 0.0], [1.999, 0.0, 0.0], [0.0, 1.5, 0.5], [5, 5, 5]])
    for cell in (None, (10.0, 10.0, 10.0)):
        m = mobility_matrix(pos, cell, tol=1e-10)
        assert np.linalg.eigvalsh(m).min() > 0
    # continuity across r = 2a
    a = mobility_matrix(np.array([[0, 0, 0], [2 - 1e-9, 0, 0]]))
    b = mobility_matrix(np.array([[0, 0, 0], [2 + 1e-9, 0, 0]]))
    np.testing.assert_allclose(a, b, atol=1e-8)


def test_translation_invariance_and_unwrapped_positions():
    rng = np.random.default_rng(5)
    pos = _random_nonoverlapping(rng, 6, PAPER_CELL)
    m0 = mobility_matrix(pos, PAPER_CELL, tol=1e-10)
    shift = np.array([34.0 * 2, -2.0 * 3, 100.0]) + 0.37
    m1 = mobility_matrix(pos + shift, PAPER_CELL, tol=1e-10)
    np.testing.assert_allclose(m0, m1, atol=1e-12)


def test_ewald_parameters_thin_cell_uses_few_k_vectors():
    from ase_fluidbed.hydro.ewald import _REAL_COST_PER_TERM, _cutoffs, _lattice_count

    lengths = np.asarray(PAPER_CELL, float)

    def cost(xi):
        rc, kc = _cutoffs(xi, 1e-10, lengths)
        return (_REAL_COST_PER_TERM * _lattice_count(rc, lengths)
                + _lattice_count(kc, 2 * np.pi / lengths, half=True))

    p = ewald_parameters(PAPER_CELL, 1e-10)
    # the chosen split is the cheapest on the thin lattice: a factor 1.5 either way costs
    # more, and in the 2 a direction (k_y = pi) only a handful of wavenumbers are summed
    assert cost(p.xi) <= min(cost(p.xi * 1.5), cost(p.xi / 1.5))
    assert int(np.floor(p.k_cut / (2 * np.pi / 2.0))) <= 3
    # and it delivers the accuracy asked for, against a far tighter sum
    rng = np.random.default_rng(11)
    pos = _random_nonoverlapping(rng, 5, PAPER_CELL)
    m = mobility_matrix(pos, PAPER_CELL, tol=1e-10)
    ref = mobility_matrix(pos, PAPER_CELL, tol=1e-14)
    assert np.abs(m - ref).max() < 1e-9
    with pytest.raises(ValueError):
        ewald_parameters(PAPER_CELL, -1.0)


@pytest.mark.parametrize("bad", [
    dict(positions=np.zeros((0, 3))),
    dict(positions=np.array([[0.0, np.nan, 0.0]])),
    dict(positions=np.zeros((2, 2))),
    dict(positions=np.zeros((1, 3)), cell=(10.0, 1.5, 10.0)),
    dict(positions=np.zeros((1, 3)), cell=np.array([[10, 1, 0], [0, 10, 0], [0, 0, 10.0]])),
])
def test_bad_input(bad):
    with pytest.raises(ValueError):
        mobility_matrix(bad["positions"], bad.get("cell"))
