"""Periodic Rotne–Prager–Yamakawa mobility by Ewald summation (Beenakker 1986).

Units: lengths in ``a`` (radius 1), mobility in ``1/(6 pi mu a)`` so that an isolated
sphere has ``M = I``.  Layout: interleaved, block ``(i, j)`` of the returned matrix is
``M[i*nc:(i+1)*nc, j*nc:(j+1)*nc]`` with ``nc`` the number of Cartesian components kept
(3, or 2 for the ``(x, z)`` components of a planar scene).

Beenakker, J. Chem. Phys. 85, 1581 (1986), eqs. (5)–(7), splits the lattice sum of
the RPY tensor into

* a real-space sum ``sum_n M^(r)(r_ij + n L)`` with
  ``M^(r)(r) = F(r) I + G(r) rhat rhat``, where ``F, G`` combine ``erfc(xi r)`` with
  ``exp(-xi^2 r^2)`` polynomials (:func:`real_space_fg`),
* a reciprocal-space sum ``sum_{k != 0} m(k) (I - khat khat) cos(k . r_ij)`` with
  ``m(k) = (1 - k^2/3)(1 + k^2/(4 xi^2) + k^4/(8 xi^4)) (6 pi / (k^2 V)) exp(-k^2/(4 xi^2))``,
* the self term ``(1 - 6 xi / sqrt(pi) + 40 xi^3 / (3 sqrt(pi))) I``.

The ``k = 0`` term is dropped: the mean velocity of the suspension-plus-fluid mixture
is the reference frame and the net force is balanced by the mean pressure gradient —
the standard periodic Stokesian-dynamics convention (Brady et al. 1988) used by the paper.

Overlapping pairs (``r < 2``) get the regularized RPY form (:mod:`.rpy`), added as a
correction ``M_overlap(r) - M_RPY(r)`` to the Ewald sum (which splits the ``r >= 2``
form), so the matrix stays positive definite for tiny overlaps.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numba as nb
import numpy as np

from ..geometry.periodic import image_range, minimum_image
from .rpy import rpy_fg, rpy_fg_nonoverlap

_SQRT_PI = math.sqrt(math.pi)


@nb.njit(cache=True, inline="always")
def real_space_fg(r, xi):
    """Beenakker (1986) eq. (6): real-space Ewald coefficients ``(F, G)`` at ``r > 0``.

    ``M^(r)(r) = F I + G rhat rhat`` in units of ``1/(6 pi mu a)``, ``a = 1``.
    """
    x2 = xi * xi
    x3 = x2 * xi
    x5 = x3 * x2
    x7 = x5 * x2
    r2 = r * r
    ir = 1.0 / r
    ir2 = ir * ir
    ir3 = ir2 * ir
    ec = math.erfc(xi * r)
    ex = math.exp(-x2 * r2) / _SQRT_PI
    f = ec * (0.75 * ir + 0.5 * ir3) + ex * (
        4.0 * x7 * r2 * r2 + 3.0 * x3 * r2 - 20.0 * x5 * r2 - 4.5 * xi + 14.0 * x3 + xi * ir2)
    g = ec * (0.75 * ir - 1.5 * ir3) + ex * (
        -4.0 * x7 * r2 * r2 - 3.0 * x3 * r2 + 16.0 * x5 * r2 + 1.5 * xi - 2.0 * x3 - 3.0 * xi * ir2)
    return f, g


def reciprocal_weight(k2, xi, volume):
    """Beenakker (1986) eq. (7): ``m(k)`` for squared wavenumbers ``k2`` (array, ``a = 1``)."""
    k2 = np.asarray(k2, float)
    q = k2 / (4.0 * xi * xi)
    return ((1.0 - k2 / 3.0) * (1.0 + q + 2.0 * q * q)
            * (6.0 * np.pi / (k2 * volume)) * np.exp(-q))


def self_mobility(xi):
    """Beenakker (1986) eq. (5): Ewald self term (scalar times ``I``)."""
    return 1.0 - 6.0 * xi / _SQRT_PI + 40.0 * xi ** 3 / (3.0 * _SQRT_PI)


# ----------------------------------------------------------------------------------
# Choice of splitting parameter and cutoffs from a requested accuracy
# ----------------------------------------------------------------------------------

def _real_bound(r, xi):
    """Upper bound on ``|F| + |G|`` of the real-space terms at distance ``r``."""
    r = np.asarray(r, float)
    x2 = xi * xi
    from scipy.special import erfc
    ex = np.exp(-x2 * r * r) / _SQRT_PI
    poly = (8 * xi ** 7 * r ** 4 + 6 * xi ** 3 * r * r + 36 * xi ** 5 * r * r
            + 6 * xi + 16 * xi ** 3 + 4 * xi / (r * r))
    return erfc(xi * r) * (1.5 / r + 2.0 / r ** 3) + ex * poly


def _recip_bound(k, xi, volume):
    k2 = np.asarray(k, float) ** 2
    return 2.0 * np.abs(reciprocal_weight(k2, xi, volume))


def _cutoff_where_below(bound, grid, tol):
    """Smallest grid value beyond which ``bound`` stays below ``tol``."""
    above = np.nonzero(bound >= tol)[0]
    if above.size == 0:
        return grid[0]
    i = above[-1] + 1
    if i >= grid.size:
        raise RuntimeError("Ewald cutoff search ran off its grid; tol too small?")
    return grid[i]


def _lattice_count(cutoff, lengths, half=False):
    """Number of lattice vectors ``n * lengths`` (or reciprocal vectors) inside ``cutoff``."""
    m = np.floor(cutoff / lengths).astype(int)
    if np.prod(2 * m.astype(float) + 1) > 5e6:
        return np.inf
    axes = [np.arange(-mi, mi + 1) * li for mi, li in zip(m, lengths)]
    g = np.meshgrid(*axes, indexing="ij")
    r2 = g[0] ** 2 + g[1] ** 2 + g[2] ** 2
    n = int(np.count_nonzero(r2 < cutoff * cutoff))
    return (n - 1) / 2 if half else n


@dataclass(frozen=True)
class EwaldParameters:
    """Splitting parameter and cutoffs of one Ewald sum (lengths in ``a``).

    Attributes
    ----------
    xi : float
        Splitting parameter ``xi`` [1/a].
    r_cut : float
        Real-space cutoff [a].
    k_cut : float
        Reciprocal-space cutoff [1/a].
    cell : tuple of float
        ``(Lx, Ly, Lz)`` [a].
    tol : float
        Requested accuracy: estimated truncation error of each sum (absolute, in
        units of ``1/(6 pi mu a)``) below ``tol``.
    """

    xi: float
    r_cut: float
    k_cut: float
    cell: tuple
    tol: float


# Relative cost of one real-space (pair, image) evaluation (erfc, exp) against one
# (pair, k-vector) term of the reciprocal sum done as a BLAS product; measured on
# x86-64 with numba and OpenBLAS (benchmarks/bench_hydro.py) — only steers the choice.
_REAL_COST_PER_TERM = 12.0


_TAIL_SAFETY = 10.0
# The continuum tail estimates below are within a factor ~2 of the measured truncation
# error (thin cells included, tests/test_mobility.py); a factor 10 of margin costs only
# ~5% larger cutoffs because the tails are Gaussian.


def _cutoffs(xi, tol, lengths):
    volume = float(np.prod(lengths))
    tol = tol / _TAIL_SAFETY
    rg = np.linspace(1e-3, 40.0 / xi, 8001)
    # Tail of a lattice sum ~ term at the cutoff times the number of lattice points
    # in the shell over which the Gaussian decays (continuum density): keeps the
    # estimate honest for large cells where many images sit near the cutoff.
    rb = _real_bound(rg, xi) * (1.0 + 2.0 * np.pi * rg / (xi * xi * volume))
    r_cut = _cutoff_where_below(rb, rg, tol)
    kg = np.linspace(1e-3, 40.0 * xi, 8001)
    kb = _recip_bound(kg, xi, volume) * (1.0 + kg * xi * xi * volume / np.pi ** 2)
    k_cut = _cutoff_where_below(kb, kg, tol)
    return float(r_cut), float(k_cut)


@lru_cache(maxsize=64)
def ewald_parameters(cell, tol=1e-10, xi=None):
    """Choose the Ewald splitting parameter and both cutoffs for accuracy ``tol``.

    Parameters
    ----------
    cell : tuple of float, shape (3,)
        Orthorhombic periodic lengths ``(Lx, Ly, Lz)`` [a]; any aspect ratio.
    tol : float
        Target truncation error of each of the two lattice sums [1/(6 pi mu a)].
    xi : float, optional
        Force this splitting parameter [1/a] (tests of ``xi``-independence);
        otherwise ``xi`` minimises an operation-count model of the two sums, counted on
        the actual lattice (so thin cells such as the paper's ``(34, 2, 100)`` get
        the right trade-off: ``k_y = 2 pi / 2`` is a large wavenumber there).

    Returns
    -------
    EwaldParameters
    """
    lengths = np.asarray(cell, float)
    if not (tol > 0 and np.isfinite(tol)):
        raise ValueError(f"tol must be a positive number, got {tol!r}")
    if xi is not None:
        xi = float(xi)
        if not xi > 0:
            raise ValueError(f"xi must be positive, got {xi!r}")
        rc, kc = _cutoffs(xi, tol, lengths)
        return EwaldParameters(xi, rc, kc, tuple(map(float, cell)), float(tol))
    best = None
    vol13 = float(np.prod(lengths)) ** (1.0 / 3.0)
    for x in np.geomspace(0.3 / vol13, 30.0 / vol13, 41):
        rc, kc = _cutoffs(x, tol, lengths)
        nr = _lattice_count(rc, lengths)
        nk = _lattice_count(kc, 2 * np.pi / lengths, half=True)
        cost = _REAL_COST_PER_TERM * nr + nk
        if best is None or cost < best[0]:
            best = (cost, x, rc, kc)
    _, x, rc, kc = best
    return EwaldParameters(float(x), rc, kc, tuple(map(float, cell)), float(tol))


# ----------------------------------------------------------------------------------
# Kernels
# ----------------------------------------------------------------------------------

@nb.njit(cache=True, inline="always")
def real_space_pair(r2, xi, rc2):
    """``(F, G / r^2)`` of one real-space image at squared distance ``r2`` (Beenakker eq. 6).

    Zero beyond the cutoff ``sqrt(rc2)``; below contact (``r < 2``) the overlap
    regularization of :mod:`.rpy` is added as the difference to the ``r >= 2`` form.
    """
    r = math.sqrt(r2)
    f = 0.0
    g = 0.0
    if r2 < rc2:
        f, g = real_space_fg(r, xi)
    if r < 2.0:
        fo, go = rpy_fg(r)
        fr, gr = rpy_fg_nonoverlap(r)
        f += fo - fr
        g += go - gr
    return f, g / r2


@nb.njit(cache=True, inline="always")
def _accumulate_pair(acc, rx, ry, rz, i_eq_j, lengths, xi, rc2, comps):
    """Sum real-space Ewald terms (and overlap corrections) over the images of one pair."""
    reach2 = max(rc2, 4.0)
    reach = math.sqrt(reach2)
    nc = comps.size
    lo0, hi0 = image_range(rx, lengths[0], reach)
    lo1, hi1 = image_range(ry, lengths[1], reach)
    lo2, hi2 = image_range(rz, lengths[2], reach)
    v = np.empty(3)
    for n0 in range(lo0, hi0 + 1):
        v[0] = rx + n0 * lengths[0]
        for n1 in range(lo1, hi1 + 1):
            v[1] = ry + n1 * lengths[1]
            for n2 in range(lo2, hi2 + 1):
                v[2] = rz + n2 * lengths[2]
                r2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
                if r2 >= reach2:
                    continue
                if i_eq_j and n0 == 0 and n1 == 0 and n2 == 0:
                    continue
                f, g = real_space_pair(r2, xi, rc2)
                for a in range(nc):
                    va = v[comps[a]]
                    acc[a, a] += f
                    for b in range(nc):
                        acc[a, b] += g * va * v[comps[b]]


@nb.njit(cache=True, parallel=True)
def _real_space_sum(pos, lengths, xi, rc, comps, out):
    """Real-space part plus self term into ``out`` of shape ``(N, nc, N, nc)``."""
    n = pos.shape[0]
    nc = comps.size
    rc2 = rc * rc
    selfm = 1.0 - 6.0 * xi / _SQRT_PI + 40.0 * xi ** 3 / (3.0 * _SQRT_PI)
    half = (n + 1) // 2
    # Rows t and n-1-t are handled together so every thread gets the same amount of
    # work from the triangular j >= i loop.
    for t in nb.prange(half):
        acc = np.zeros((nc, nc))
        tt = np.int64(t)  # prange indices are unsigned; keep index arithmetic integer
        for which in range(2):
            i = tt if which == 0 else n - 1 - tt
            if which == 1 and i == tt:
                break
            for j in range(i, n):
                rx = pos[i, 0] - pos[j, 0]
                ry = pos[i, 1] - pos[j, 1]
                rz = pos[i, 2] - pos[j, 2]
                rx = minimum_image(rx, lengths[0])
                ry = minimum_image(ry, lengths[1])
                rz = minimum_image(rz, lengths[2])
                acc[:, :] = 0.0
                _accumulate_pair(acc, rx, ry, rz, i == j, lengths, xi, rc2, comps)
                if i == j:
                    for a in range(nc):
                        acc[a, a] += selfm
                for a in range(nc):
                    for b in range(nc):
                        out[i, a, j, b] = acc[a, b]
                        out[j, b, i, a] = acc[a, b]


@nb.njit(cache=True, parallel=True)
def _free_space(pos, comps, out):
    n = pos.shape[0]
    nc = comps.size
    for i in nb.prange(n):
        v = np.empty(3)  # per thread: a shared scratch array would race
        for a in range(nc):
            for b in range(nc):
                out[i, a, i, b] = 1.0 if a == b else 0.0
        for j in range(n):
            if j == i:
                continue
            for d in range(3):
                v[d] = pos[i, d] - pos[j, d]
            r2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
            r = math.sqrt(r2)
            f, g = rpy_fg(r)
            g /= r2
            for a in range(nc):
                for b in range(nc):
                    out[i, a, j, b] = g * v[comps[a]] * v[comps[b]] + (f if a == b else 0.0)


@lru_cache(maxsize=64)
def _kvectors(cell, k_cut):
    """Half-space reciprocal vectors ``|k| < k_cut`` (one of each ``+-k`` pair), shape (K, 3)."""
    lengths = np.asarray(cell, float)
    b = 2 * np.pi / lengths
    m = np.floor(k_cut / b).astype(int)
    g = np.meshgrid(*[np.arange(-mi, mi + 1) for mi in m], indexing="ij")
    idx = np.stack([x.ravel() for x in g], axis=1)
    # Keep the lexicographically positive half: the sum over -k equals that over k.
    pos = (idx[:, 0] > 0) | ((idx[:, 0] == 0) & (idx[:, 1] > 0)) | (
        (idx[:, 0] == 0) & (idx[:, 1] == 0) & (idx[:, 2] > 0))
    k = idx[pos] * b
    k = k[np.einsum("ij,ij->i", k, k) < k_cut * k_cut]
    k.setflags(write=False)
    return k


def _reciprocal_sum(pos, params, comps, out):
    """Add the reciprocal-space sum as dense BLAS products (``cos(k.(ri-rj))`` factorised)."""
    k = _kvectors(params.cell, params.k_cut)
    if k.shape[0] == 0:
        return
    volume = float(np.prod(params.cell))
    k2 = np.einsum("ij,ij->i", k, k)
    m = 2.0 * reciprocal_weight(k2, params.xi, volume)  # x2: the +-k pair
    phase = pos @ k.T
    cs = np.concatenate([np.cos(phase), np.sin(phase)], axis=1)
    nc = len(comps)
    for a in range(nc):
        for b in range(a, nc):
            ca, cb = comps[a], comps[b]
            w = m * ((1.0 if ca == cb else 0.0) - k[:, ca] * k[:, cb] / k2)
            block = (cs * np.concatenate([w, w])) @ cs.T
            out[:, a, :, b] += block
            if b != a:
                out[:, b, :, a] += block


def periodic_mobility(positions, cell, *, tol=1e-10, xi=None, components=(0, 1, 2)):
    """Ewald-summed periodic RPY mobility matrix (Beenakker 1986, eqs. 5–7).

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Sphere centres [a] (unwrapped allowed).
    cell : array_like, shape (3,)
        Orthorhombic periodic lengths ``(Lx, Ly, Lz)`` [a].
    tol : float
        Accuracy of each lattice sum [1/(6 pi mu a)]; sets ``xi`` and both cutoffs.
    xi : float, optional
        Override the splitting parameter (the result must not depend on it beyond ``tol``).
    components : tuple of int
        Cartesian components kept, e.g. ``(0, 2)`` for the ``(x, z)`` block of a planar scene.

    Returns
    -------
    ndarray, shape (nc N, nc N)
        Interleaved mobility [1/(6 pi mu a)], ``nc = len(components)``.
    """
    pos = np.ascontiguousarray(positions, dtype=float)
    n = pos.shape[0]
    comps = np.asarray(components, dtype=np.int64)
    params = ewald_parameters(tuple(float(c) for c in cell), float(tol),
                              None if xi is None else float(xi))
    out = np.zeros((n, comps.size, n, comps.size))
    _real_space_sum(pos, np.asarray(params.cell, float), params.xi, params.r_cut, comps, out)
    _reciprocal_sum(pos, params, tuple(int(c) for c in comps), out)
    return out.reshape(n * comps.size, n * comps.size)


def free_space_mobility(positions, *, components=(0, 1, 2)):
    """Free-space RPY mobility matrix (Rotne & Prager 1969), interleaved ``(nc N, nc N)``."""
    pos = np.ascontiguousarray(positions, dtype=float)
    n = pos.shape[0]
    comps = np.asarray(components, dtype=np.int64)
    out = np.empty((n, comps.size, n, comps.size))
    _free_space(pos, comps, out)
    return out.reshape(n * comps.size, n * comps.size)
