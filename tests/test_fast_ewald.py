"""The fast matrix-free Ewald product (real-space pairs + NUFFT reciprocal sum) against the
direct Ewald sum of :mod:`ase_fluidbed.hydro.ewald` (Beenakker 1986), 3D and planar, for
every NUFFT backend installed here."""
import sys

import numpy as np
import pytest

from ase_fluidbed.hydro.ewald import periodic_mobility
from ase_fluidbed.hydro.fast_ewald import FastEwaldMobility, fast_ewald_parameters
from ase_fluidbed.hydro.nufft import available_backends, make_nufft
from ase_fluidbed.hydro.real_space import real_space_apply, real_space_pairs

BACKENDS = available_backends()
BOX = np.array([11.3, 13.1, 15.7])      # non-cubic: a swapped axis cannot hide
PLANAR_CELL = np.array([17.3, 2.0, 13.1])  # the paper's thin Ly = 2


def _spheres(rng, n, cell, planar=False):
    pos = []
    while len(pos) < n:
        p = rng.uniform(0, 1, 3) * cell
        if planar:
            p[1] = 0.77
        d = np.asarray(pos) - p if pos else np.zeros((0, 3))
        d -= cell * np.rint(d / cell)
        if not len(pos) or np.einsum("ij,ij->i", d, d).min() > 4.02:
            pos.append(p)
    return np.array(pos)


@pytest.fixture(scope="module")
def spatial():
    rng = np.random.default_rng(11)
    pos = _spheres(rng, 40, BOX)
    f = rng.standard_normal(pos.shape)
    ref = (periodic_mobility(pos, BOX, tol=1e-12) @ f.ravel()).reshape(pos.shape)
    return pos, f, ref


@pytest.fixture(scope="module")
def planar():
    rng = np.random.default_rng(12)
    pos = _spheres(rng, 24, PLANAR_CELL, planar=True)
    f = rng.standard_normal((len(pos), 2))
    m = periodic_mobility(pos, PLANAR_CELL, tol=1e-11, components=(0, 2))
    return pos, f, (m @ f.ravel()).reshape(f.shape)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("tol", [1e-5, 1e-8])
def test_product_matches_the_direct_ewald_sum(spatial, backend, tol):
    pos, f, ref = spatial
    op = FastEwaldMobility(BOX, tol, backend=backend, n=len(pos))
    err = np.abs(op.matvec(pos, f) - ref).max() / np.abs(ref).max()
    # the cutoffs bound each lattice sum by tol (with margin); measured errors are ~tol / 5
    assert err <= tol, err
    # and the result does not depend on the splitting beyond tol
    other = FastEwaldMobility(BOX, tol, backend=backend, n=len(pos), r_cut=4.0)
    assert other.params.xi > 1.2 * op.params.xi
    assert np.abs(other.matvec(pos, f) - ref).max() / np.abs(ref).max() <= tol


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("tol", [1e-5, 1e-8])
def test_planar_product_matches_the_direct_planar_sum(planar, backend, tol):
    # 2D transforms with the k_y-summed multiplier against the dense (x, z) block: a
    # dropped k_y != 0 term (also at k_x = k_z = 0) or a missing own image would show
    pos, f, ref = planar
    op = FastEwaldMobility(PLANAR_CELL, tol, components=(0, 2), backend=backend, n=len(pos))
    err = np.abs(op.matvec(pos, f) - ref).max() / np.abs(ref).max()
    assert err <= tol, err
    # the y images of a pair are one entry (their (x, z) separations are the same)
    p = op.pairs
    entries = set(zip(p.ii.tolist(), p.jj.tolist(), np.round(p.rv[:, 0], 9).tolist(),
                      np.round(p.rv[:, 2], 9).tolist()))
    assert len(entries) == p.ii.size and np.all(p.rv[:, 1] == 0.0)


def test_planar_operator_is_the_spatial_one_restricted():
    rng = np.random.default_rng(13)
    pos = _spheres(rng, 18, PLANAR_CELL, planar=True)
    f = rng.standard_normal((len(pos), 2))
    f3 = np.zeros((len(pos), 3))
    f3[:, [0, 2]] = f
    u3 = FastEwaldMobility(PLANAR_CELL, 1e-9, n=len(pos)).matvec(pos, f3)
    u2 = FastEwaldMobility(PLANAR_CELL, 1e-9, components=(0, 2), n=len(pos)).matvec(pos, f)
    np.testing.assert_allclose(u2, u3[:, [0, 2]], rtol=0, atol=1e-8 * np.abs(u3).max())
    assert np.abs(u3[:, 1]).max() < 1e-8 * np.abs(u3).max()  # no y motion in a planar scene


def test_hasimoto_self_mobility():
    # Hasimoto (1959): a sphere in a cubic cell of side L settles at 1 - c/L + (4 pi/3)/L^3
    side = 9.123
    op = FastEwaldMobility((side,) * 3, 1e-9, n=1)
    u = op.matvec(np.array([[1.0, 2.0, 3.0]]), np.array([[0.0, 0.0, 1.0]]))
    assert u[0, 2] == pytest.approx(1 - 2.8372974794806 / side + 4 * np.pi / 3 / side ** 3,
                                    abs=1e-8)
    assert np.abs(u[0, :2]).max() < 1e-9


def test_symmetric_translation_invariant_and_positive(spatial):
    pos, f, _ = spatial
    g = np.random.default_rng(5).standard_normal(pos.shape)
    op = FastEwaldMobility(BOX, 1e-8, n=len(pos))
    assert np.sum(g * op.matvec(pos, f)) == pytest.approx(np.sum(f * op.matvec(pos, g)),
                                                          rel=1e-7)
    assert np.sum(f * op.matvec(pos, f)) > 0
    moved = pos + np.array([0.37, -5.1, 13.3])
    moved[::3] += BOX * np.array([1, -2, 3])  # unwrapped images of some spheres
    np.testing.assert_allclose(op.matvec(moved, f), op.matvec(pos, f), atol=1e-8)


@pytest.mark.parametrize("rc", [6.0, 5.0])  # 5 < BOX / 2: the k-d tree search
def test_real_space_kernel_against_a_numpy_loop(spatial, rc):
    from ase_fluidbed.hydro.ewald import real_space_fg, self_mobility
    from ase_fluidbed.hydro.pairs import pairs_within

    pos, f, _ = spatial
    xi = 0.6
    out = real_space_apply(real_space_pairs(pos, BOX, xi, rc), f)
    ref = self_mobility(xi) * f
    ii, jj, rv = pairs_within(pos, BOX, rc, self_images=True)  # all separations > 2
    for i, j, r in zip(ii, jj, rv):
        s = np.linalg.norm(r)
        fr, gr = real_space_fg(s, xi)
        t = fr * np.eye(3) + gr * np.outer(r, r) / s ** 2
        ref[i] += (2 if i == j else 1) * t @ f[j]
        if i != j:
            ref[j] += t @ f[i]
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("backend", [b for b in BACKENDS if b != "gaussian"])
def test_library_nufft_is_the_direct_fourier_sum(backend):
    rng = np.random.default_rng(7)
    lengths, modes = np.array([7.0, 9.0, 8.0]), (9, 11, 7)
    x = rng.uniform(0, 1, (30, 3)) * lengths
    c = rng.standard_normal((2, 30)) + 1j * rng.standard_normal((2, 30))
    k = np.stack([g.ravel() for g in np.meshgrid(
        *[2 * np.pi * np.fft.fftfreq(m) * m / L for m, L in zip(modes, lengths)],
        indexing="ij")], axis=1)
    nu = make_nufft(backend, lengths, modes, 1e-11, 2, xi=1.0, k_cut=1.0)
    nu.set_points(x)
    ref = (c @ np.exp(-1j * x @ k.T)).reshape(2, *modes)
    assert np.abs(nu.forward(c) - ref).max() < 1e-9 * np.abs(ref).max()
    u = ref / np.abs(ref).max()
    back = (np.exp(1j * x @ k.T) @ u.reshape(2, -1).T).T
    assert np.abs(nu.adjoint(u) - back).max() < 1e-9 * np.abs(back).max()


def test_missing_library_fails_clearly_and_auto_falls_back(monkeypatch):
    monkeypatch.setitem(sys.modules, "finufft", None)  # import finufft -> ImportError
    monkeypatch.setitem(sys.modules, "ducc0", None)
    with pytest.raises(ImportError, match="pip install finufft"):
        make_nufft("finufft", np.ones(3), (3, 3, 3), 1e-6, 1, xi=1.0, k_cut=1.0)
    assert available_backends() == ["gaussian"]
    fast_ewald_parameters.cache_clear()
    assert FastEwaldMobility(BOX, 1e-6, n=10).params.backend == "gaussian"
    fast_ewald_parameters.cache_clear()


def test_wide_planar_cell_splits_inside_the_searched_range():
    """The issue's wide planar bed (4256 spheres in (544, 2, 100)): the real-space search
    runs over the many ``L_y = 2`` images, so the balanced ``xi`` is large on the scale of
    the cell.  An ``xi`` range scaled by the cell alone capped it, at the range's end
    (``r_cut`` 16.4 a at this tolerance, 14.9 a at 1e-6), a product 4.5 times slower.  Measured whole
    solves (one bind and ~30 products, ``bench_fast_ewald.py --planar --scan``) are flat
    within noise from 7 to 12 a; the model, with the cost of the bind, picks ~12 a."""
    from ase_fluidbed.hydro.fast_ewald import _cutoffs

    p = fast_ewald_parameters((544.0, 2.0, 100.0), 1e-5, components=(0, 2), n=4256,
                              backend="ducc0" if "ducc0" in BACKENDS else BACKENDS[0])
    capped = _cutoffs(60.0 / np.sqrt(544.0 * 100.0), 1e-5, np.array([544.0, 2.0, 100.0]))[0]
    assert capped > 14.5 and 5.0 < p.r_cut < capped - 1.5, (p, capped)
