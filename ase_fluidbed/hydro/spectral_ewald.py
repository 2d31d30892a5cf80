"""Matrix-free periodic RPY mobility by spectral (particle-mesh) Ewald summation.

Units: lengths in ``a``, mobility in ``1/(6 pi mu a)``, forces in ``6 pi mu a U0``.

For large 3D beds the dense ``M^inf`` of :mod:`.ewald` costs ``O(N^2)`` memory and time
to build and ``O(N^3)`` to invert.  Here the product ``u = M^inf f`` is computed without
the matrix, in ``O(N log N)``, with the same Beenakker (1986) splitting:

* real space (eq. 6) summed over pairs within ``r_cut`` found by a cell list
  (``O(N)``), with the overlap regularization of :mod:`.ewald`;
* reciprocal space (eq. 7) by the spectral Ewald method of Lindbo & Tornberg (J. Comput.
  Phys. 229, 8994, 2010; for Stokes: J. Comput. Phys. 230, 8744, 2011): the forces are
  spread to a uniform grid with Gaussians ``g(r) = exp(-r^2 / (2 sigma^2))``, Fourier
  transformed, multiplied by ``m(k) (I - khat khat) / ghat(k)^2`` (the deconvolution of
  spreading and gathering), transformed back and gathered with the same Gaussians at
  the sphere centres.  ``sigma^2 = eta / (4 xi^2)`` takes a fraction ``eta`` of the
  Ewald Gaussian ``exp(-k^2 / (4 xi^2))`` into the window, so the deconvolved kernel
  still decays.

Accuracy knobs (chosen from ``tol``, measured against the direct Ewald sum in
``tests/test_spectral_ewald.py`` and ``benchmarks/bench_scaling.py``): the Gaussian support
``2 R_s`` with ``exp(-R_s^2 / (2 sigma^2)) = tol``, and the grid spacing ``h`` at which
the aliased images of the window, ``ghat(k + 2 pi / h) / ghat(k)``, weighted by ``m(k)``,
stay below ``tol``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .ewald import _cutoffs, real_space_pair, reciprocal_weight, self_mobility
from .pairs import pairs_within


@dataclass(frozen=True)
class SpectralEwaldParameters:
    """Splitting, cutoffs, grid and window of a spectral Ewald sum.

    Attributes
    ----------
    xi : float
        Ewald splitting parameter [1/a].
    r_cut : float
        Real-space cutoff [a].
    k_cut : float
        Wavenumber [1/a] beyond which the reciprocal terms are below ``tol``.
    grid : tuple of int
        Grid points per axis.
    support : int
        Grid points per axis of each Gaussian window.
    sigma : float
        Window width [a].
    cell : tuple of float
    tol : float
    """

    xi: float
    r_cut: float
    k_cut: float
    grid: tuple
    support: int
    sigma: float
    cell: tuple
    tol: float


def _fast_len(n):
    """Smallest 2^a 3^b 5^c >= n (FFT-friendly)."""
    best = None
    for a in range(0, 20):
        for b in range(0, 13):
            for c in range(0, 9):
                v = 2 ** a * 3 ** b * 5 ** c
                if v >= n and (best is None or v < best):
                    best = v
    return best


def spectral_ewald_parameters(cell, tol=1e-6, *, r_cut=5.0, eta=0.8):
    """Parameters for accuracy ``tol`` with real-space cutoff near ``r_cut`` [a].

    ``xi`` is the smallest splitting whose real-space cutoff (:func:`.ewald._cutoffs`) is
    at most ``r_cut``; a larger ``r_cut`` shifts work from the grid to the pair sum.
    """
    lengths = np.asarray(cell, float)
    if lengths.shape != (3,) or not np.all(lengths >= r_cut):
        raise ValueError(f"cell must be 3 periodic lengths >= r_cut, got {cell!r}")
    if not (0 < eta < 1):
        raise ValueError(f"eta must be in (0, 1), got {eta!r}")
    if not (0 < tol < 1):
        raise ValueError(f"tol must be in (0, 1), got {tol!r}")
    xi = None
    for x in np.geomspace(0.05, 5.0, 400):
        rc, kc = _cutoffs(x, tol, lengths)
        if rc <= r_cut:
            xi, r_c, k_c = float(x), rc, kc
            break
    if xi is None:  # pragma: no cover - r_cut below any sensible value
        raise ValueError(f"r_cut = {r_cut} is too small for tol = {tol}")
    sigma2 = eta / (4.0 * xi * xi)
    sigma = math.sqrt(sigma2)
    # grid: aliasing error max_k m(k)/m(k_min) * ghat(2pi/h - k)/ghat(k) below tol
    k = np.linspace(1e-3, k_c, 400)
    mk = np.abs(reciprocal_weight(k * k, xi, 1.0))
    mk /= mk.max()
    h = None
    for hh in np.geomspace(1.5, 0.05, 200):
        kn = 2.0 * np.pi / hh
        alias = mk * np.exp(-0.5 * sigma2 * ((kn - k) ** 2 - k ** 2))
        if np.pi / hh >= k_c and alias.max() <= tol:
            h = hh
            break
    if h is None:  # pragma: no cover
        raise ValueError(f"no grid spacing reaches tol = {tol}")
    grid = tuple(int(_fast_len(math.ceil(L / h))) for L in lengths)
    h_min = min(L / m for L, m in zip(lengths, grid))
    r_s = sigma * math.sqrt(2.0 * math.log(1.0 / tol))
    support = int(math.ceil(2.0 * r_s / h_min)) + 1
    if any(support > m for m in grid):
        raise ValueError("cell too small for the spectral Ewald window; use the direct sum")
    return SpectralEwaldParameters(xi, float(r_c), float(k_c), grid, support, sigma,
                                   tuple(map(float, lengths)), float(tol))


@nb.njit(cache=True)
def _window(x, h, m, p, sigma, w, idx):
    """1D Gaussian weights ``w[:p]`` and wrapped grid indices ``idx[:p]`` around ``x``."""
    s = x / h
    first = int(math.floor(s)) - p // 2 + 1
    inv = 1.0 / (2.0 * sigma * sigma)
    for q in range(p):
        g = first + q
        d = g * h - x
        w[q] = math.exp(-d * d * inv)
        idx[q] = g % m


@nb.njit(cache=True)
def _spread(pos, f, lengths, grid_shape, p, sigma, out):
    n = pos.shape[0]
    h = np.empty(3)
    for d in range(3):
        h[d] = lengths[d] / grid_shape[d]
    w = np.empty((3, p))
    ix = np.empty((3, p), np.int64)
    for j in range(n):
        for d in range(3):
            _window(pos[j, d], h[d], grid_shape[d], p, sigma, w[d], ix[d])
        for a in range(p):
            for b in range(p):
                wab = w[0, a] * w[1, b]
                ga = ix[0, a]
                gb = ix[1, b]
                for c in range(p):
                    wt = wab * w[2, c]
                    gc = ix[2, c]
                    out[ga, gb, gc, 0] += wt * f[j, 0]
                    out[ga, gb, gc, 1] += wt * f[j, 1]
                    out[ga, gb, gc, 2] += wt * f[j, 2]


@nb.njit(cache=True, parallel=True)
def _gather(pos, field, lengths, grid_shape, p, sigma, scale, out):
    n = pos.shape[0]
    for j in nb.prange(n):
        h = np.empty(3)
        w = np.empty((3, p))
        ix = np.empty((3, p), np.int64)
        for d in range(3):
            h[d] = lengths[d] / grid_shape[d]
            _window(pos[j, d], h[d], grid_shape[d], p, sigma, w[d], ix[d])
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        for a in range(p):
            for b in range(p):
                wab = w[0, a] * w[1, b]
                ga = ix[0, a]
                gb = ix[1, b]
                for c in range(p):
                    wt = wab * w[2, c]
                    gc = ix[2, c]
                    u0 += wt * field[ga, gb, gc, 0]
                    u1 += wt * field[ga, gb, gc, 1]
                    u2 += wt * field[ga, gb, gc, 2]
        out[j, 0] += scale * u0
        out[j, 1] += scale * u1
        out[j, 2] += scale * u2


@nb.njit(cache=True)
def _real_space_matvec(ii, jj, rv, f, xi, rc2, selfm, out):
    n = f.shape[0]
    for i in range(n):
        for a in range(3):
            out[i, a] += selfm * f[i, a]
    for p in range(ii.size):
        i = ii[p]
        j = jj[p]
        r2 = rv[p, 0] ** 2 + rv[p, 1] ** 2 + rv[p, 2] ** 2
        fr, gr = real_space_pair(r2, xi, rc2)
        if i == j:
            # the images at +n L and -n L of the sphere itself
            dot = rv[p, 0] * f[i, 0] + rv[p, 1] * f[i, 1] + rv[p, 2] * f[i, 2]
            for a in range(3):
                out[i, a] += 2.0 * (fr * f[i, a] + gr * rv[p, a] * dot)
            continue
        dj = rv[p, 0] * f[j, 0] + rv[p, 1] * f[j, 1] + rv[p, 2] * f[j, 2]
        di = rv[p, 0] * f[i, 0] + rv[p, 1] * f[i, 1] + rv[p, 2] * f[i, 2]
        for a in range(3):
            out[i, a] += fr * f[j, a] + gr * rv[p, a] * dj
            out[j, a] += fr * f[i, a] + gr * rv[p, a] * di


class SpectralEwaldMobility:
    """``u = M^inf f`` for spheres in an orthorhombic periodic cell, matrix-free.

    Parameters
    ----------
    cell : array_like, shape (3,)
        Periodic lengths [a].
    tol : float
        Target accuracy of both Ewald sums [1/(6 pi mu a)].
    r_cut : float
        Real-space cutoff [a] (sets ``xi``).
    eta : float
        Share of the Ewald Gaussian put into the spreading window (0 < eta < 1).

    Examples
    --------
    >>> op = SpectralEwaldMobility((20.0, 20.0, 20.0), tol=1e-6)   # doctest: +SKIP
    >>> u = op.matvec(positions, forces)                           # doctest: +SKIP
    """

    def __init__(self, cell, tol=1e-6, *, r_cut=5.0, eta=0.8):
        self.params = spectral_ewald_parameters(cell, tol, r_cut=r_cut, eta=eta)
        p = self.params
        self.lengths = np.asarray(p.cell, float)
        m = np.asarray(p.grid)
        h = self.lengths / m
        k = [2.0 * np.pi * np.fft.fftfreq(m[0], d=h[0]),
             2.0 * np.pi * np.fft.fftfreq(m[1], d=h[1]),
             2.0 * np.pi * np.fft.rfftfreq(m[2], d=h[2])]
        kx, ky, kz = np.meshgrid(*k, indexing="ij", sparse=True)
        k2 = kx ** 2 + ky ** 2 + kz ** 2
        volume = float(np.prod(self.lengths))
        with np.errstate(divide="ignore", invalid="ignore"):
            mk = reciprocal_weight(k2, p.xi, volume)
            ghat2 = ((2.0 * np.pi * p.sigma ** 2) ** 1.5 * np.exp(-0.5 * p.sigma ** 2 * k2)) ** 2
            scale = mk / ghat2 * float(np.prod(h))
        scale[0, 0, 0] = 0.0  # k = 0 dropped (see .ewald)
        self._k = (kx, ky, kz)
        self._k2 = np.where(k2 > 0, k2, 1.0)
        self._scale = scale
        self._cell_volume_h = float(np.prod(h))
        self._selfm = self_mobility(p.xi)

    def real_space_pairs(self, positions):
        """The real-space pairs of :meth:`matvec` (reusable while the spheres stand still)."""
        pos = np.ascontiguousarray(positions, float)
        return pairs_within(pos, self.params.cell, max(self.params.r_cut, 2.0), self_images=True)

    def matvec(self, positions, forces, pairs=None):
        """``M^inf f`` [U0] for centres ``positions`` (N, 3) [a] and ``forces`` (N, 3).

        ``pairs``: :meth:`real_space_pairs` of these positions, to skip the pair search
        in repeated products (an iterative solve).
        """
        pos = np.ascontiguousarray(positions, float)
        f = np.ascontiguousarray(forces, float).reshape(pos.shape)
        p = self.params
        out = np.zeros_like(f)
        ii, jj, rv = self.real_space_pairs(pos) if pairs is None else pairs
        _real_space_matvec(ii, jj, rv, f, p.xi, p.r_cut ** 2, self._selfm, out)
        shape = np.asarray(p.grid, np.int64)
        # component-last layout: a window's three components are adjacent in memory
        grid = np.zeros((*p.grid, 3))
        _spread(pos, f, self.lengths, shape, p.support, p.sigma, grid)
        fk = np.fft.rfftn(grid, axes=(0, 1, 2))
        kx, ky, kz = self._k
        kdotf = (kx * fk[..., 0] + ky * fk[..., 1] + kz * fk[..., 2]) / self._k2
        uk = np.empty_like(fk)
        uk[..., 0] = self._scale * (fk[..., 0] - kx * kdotf)
        uk[..., 1] = self._scale * (fk[..., 1] - ky * kdotf)
        uk[..., 2] = self._scale * (fk[..., 2] - kz * kdotf)
        field = np.fft.irfftn(uk, s=p.grid, axes=(0, 1, 2)) * float(np.prod(p.grid))
        _gather(pos, np.ascontiguousarray(field), self.lengths, shape, p.support, p.sigma,
                self._cell_volume_h, out)
        return out


def far_field_terminal_velocities(positions, cell, fixed, *, flow=0.0, gravity=-1.0, tol=1e-6,
                                  cg_tol=1e-8, maxiter=500, operator=None):
    """Terminal velocities with the far field only (``R = (M^inf)^-1``), matrix-free.

    Mobile spheres carry gravity ``F_M = gravity e_z``; the fixed spheres' forces make their
    velocity zero, ``M_FF F_F = -u - M_FM F_M`` (solved by conjugate gradients with the
    spectral Ewald product), then ``V_M = u + M_MM F_M + M_MF F_F`` (paper eqs. 2, A7 with
    ``R_lub = 0``).  Lubrication is not included here; the full model, matrix-free, is
    :func:`ase_fluidbed.hydro.matrix_free.matrix_free_terminal_velocities`.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
    cell : array_like, shape (3,)
    fixed : ndarray of bool, shape (N,)
    flow, gravity : float
        ``u^inf`` along z [U0] and the gravity force [6 pi mu a U0].
    tol : float
        Spectral Ewald accuracy.
    cg_tol : float
        Relative residual of the fixed-sphere solve.
    operator : SpectralEwaldMobility, optional
        Reuse an operator built for this cell.

    Returns
    -------
    velocities : ndarray, shape (N, 3)
        ``V`` [U0] (zero rows for fixed spheres).
    iterations : int
        CG iterations of the fixed-sphere solve.
    """
    from scipy.sparse.linalg import LinearOperator, cg

    pos = np.asarray(positions, float)
    fixed = np.asarray(fixed, bool)
    op = operator or SpectralEwaldMobility(cell, tol)
    f = np.zeros_like(pos)
    f[~fixed, 2] = gravity
    nf = int(fixed.sum())
    its = 0
    real_pairs = op.real_space_pairs(pos)
    if nf:
        base = op.matvec(pos, f, pairs=real_pairs)[fixed]
        rhs = (-base - np.array([0.0, 0.0, flow])).ravel()

        def apply(x):
            g = np.zeros_like(pos)
            g[fixed] = x.reshape(nf, 3)
            return op.matvec(pos, g, pairs=real_pairs)[fixed].ravel()

        counter = [0]

        def count(_):
            counter[0] += 1

        lin = LinearOperator((3 * nf, 3 * nf), matvec=apply, dtype=float)
        x, info = cg(lin, rhs, rtol=cg_tol, maxiter=maxiter, callback=count)
        if info != 0:
            raise RuntimeError(f"fixed-sphere CG did not converge in {maxiter} iterations")
        its = counter[0]
        f[fixed] = x.reshape(nf, 3)
    v = op.matvec(pos, f, pairs=real_pairs)
    v[:, 2] += flow
    v[fixed] = 0.0
    return v, its
