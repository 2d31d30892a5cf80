"""Pairwise lubrication correction ``R_lub = R_2B - (M_2B^inf)^-1`` (paper eq. A6).

Units: resistance in ``6 pi mu a``, lengths in ``a``.  For each pair (periodic images
included) closer than ``cutoff`` the exact two-sphere resistance of Jeffrey & Onishi
(1984) minus the inverse of the two-sphere RPY mobility — the part of the pair's
interaction that the far-field ``(M^inf)^-1`` already carries — is added to the
resistance (Durlofsky, Brady & Bossis 1987; Brady & Bossis 1988).

Knobs
-----
cutoff
    Centre–centre distance [a] beyond which a pair gets no lubrication.  ``R_lub``
    decays like ``s^-4`` (RPY reproduces the two-body resistance to ``O(s^-3)``), so
    the truncation error at ``s = 4`` is ~1e-2 of an isolated-sphere drag coefficient
    in the tangential ``Y`` functions and less in ``X``; ``benchmarks/`` measures it.
min_gap
    The paper's appendix B "cut-off length" (Sangani et al. 1996): gaps
    ``xi = s - 2`` below ``min_gap`` are evaluated at ``min_gap`` in the two-body
    resistance functions.  It keeps ``R`` finite at contact (where the hard-sphere
    collisions put spheres) and bounds its condition number by ~``1/(4 min_gap)``.

Self-image pairs
----------------
In a periodic cell with a short side (the paper's ``Ly = 2``) a sphere touches its own
images.  A sphere and its image move *together* (they are the same sphere), so only the
rigid-translation combinations ``X11A + X12A`` and ``Y11A + Y12A`` enter, which are
finite at contact (Stimson & Jeffery 1926 along the line of centres): such pairs
are evaluated at their true separation without ``min_gap`` and contribute
``2 [(XS - 1/(1 + m_par)) dd + (YS - 1/(1 + m_perp)) (I - dd)]`` to the sphere's own
block (the factor 2 counts the images at ``+n L`` and ``-n L``), where
``m_par = 3/(2s) - 1/s^3`` and ``m_perp = 3/(4s) + 1/(2 s^3)`` are the RPY couplings whose
two-body inverse is removed.  Lubrication between two *different* spheres uses every
image of the partner within ``cutoff``.
"""
from __future__ import annotations

import functools

import numba as nb
import numpy as np

from .pairs import pairs_within
from .rpy import rpy_fg, rpy_pair_coefficients
# numba's on-disk cache (cache=True) keys a kernel on its own file: after editing
# two_body.py or rpy.py, clear __pycache__ so that the kernels here are recompiled
from .two_body import _resistance_point, point_tables, two_body_rigid_sums
from .validation import raise_overlaps

DEFAULT_CUTOFF = 4.0
DEFAULT_MIN_GAP = 1e-6


def lubrication_coefficients(s, *, min_gap=DEFAULT_MIN_GAP):
    """Scalar lubrication functions of a pair of distinct spheres at separation ``s``.

    Parameters
    ----------
    s : ndarray, shape (K,)
        Centre–centre separations [a]; ``s < 2`` (a tiny overlap) is allowed and is
        treated as the gap ``min_gap`` in the two-body functions.
    min_gap : float
        Smallest gap ``s - 2`` [a] used in the Jeffrey & Onishi functions.

    Returns
    -------
    ndarray, shape (4,) + s.shape
        ``X11, X12, Y11, Y12`` of ``R_2B - (M_2B^inf)^-1`` [6 pi mu a].
    """
    if not min_gap > 0:
        raise ValueError(f"min_gap must be positive, got {min_gap!r}")
    arr = np.asarray(s, dtype=float)
    if not (np.isfinite(arr).all() and (arr > 0).all()):
        raise ValueError("separations must be finite and positive [a]")
    flat = np.ascontiguousarray(arr).ravel()
    out = np.empty((4, flat.size))
    _distinct_pair_coefficients(flat, np.arange(flat.size), float(min_gap), *point_tables(),
                                out)
    return out.reshape((4,) + arr.shape)


@nb.njit(cache=True)
def _distinct_pair_coefficients(s, cols, min_gap, coef, tail, values, u0, h, at_contact,
                                x_switch, y_min, out):
    """``out[:, p]`` = the lubrication functions of pair ``p = cols[q]`` at separation ``s[p]``.

    ``R_2B`` at ``max(s, 2 + min_gap)`` (Jeffrey & Onishi 1984, :mod:`.two_body`) minus the
    two-sphere RPY inverse ``1 / (1 - m^2)`` (along: ``-m / (1 - m^2)`` for the coupling)
    at the *true* separation, so that it cancels exactly what ``M^inf`` (built at the true
    positions, overlap-regularized) contains.
    """
    ser = np.empty((coef.shape[0], 1))
    for q in range(cols.size):
        p = cols[q]
        r = s[p]
        xi = max(r, 2.0 + min_gap) - 2.0
        x11, x12, y11, y12 = _resistance_point(xi, coef, tail, values, u0, h, at_contact,
                                               x_switch, y_min, ser)
        f, g = rpy_fg(r)
        m_par = f + g
        m_perp = f
        dpar = 1.0 / (1.0 - m_par * m_par)
        dperp = 1.0 / (1.0 - m_perp * m_perp)
        out[0, p] = x11 - dpar
        out[1, p] = x12 + m_par * dpar
        out[2, p] = y11 - dperp
        out[3, p] = y12 + m_perp * dperp


def self_image_coefficients(s):
    """Lubrication of a sphere with one of its own periodic images at distance ``s >= 2``.

    Returns
    -------
    ndarray, shape (2, K)
        ``XS, YS``: the rigid-translation combination ``(X11 + X12) - 1/(1 + m)`` along and
        across the line of centres [6 pi mu a] (see the module docstring).
    """
    s = np.asarray(s, float)
    xs, ys = two_body_rigid_sums(s)
    m_par, m_perp = rpy_pair_coefficients(s)
    return np.stack([xs - 1.0 / (1.0 + m_par), ys - 1.0 / (1.0 + m_perp)])


@nb.njit(cache=True, inline="always")
def _pair_entries(rv, coef, p, ca, cb, same):
    """Entry ``(ca, cb)`` of pair ``p``'s blocks ``X dd + Y (I - dd)``: ``(b11, b12)``."""
    r2 = rv[p, 0] ** 2 + rv[p, 1] ** 2 + rv[p, 2] ** 2
    dd = rv[p, ca] * rv[p, cb] / r2
    eye = 1.0 if same else 0.0
    return (coef[0, p] * dd + coef[2, p] * (eye - dd),
            coef[1, p] * dd + coef[3, p] * (eye - dd))


@nb.njit(cache=True)
def _scatter_add(rows, cols, vals, out):
    """``out[rows[k], cols[k]] += vals[k]`` for a dense ``out`` (duplicates summed)."""
    for k in range(rows.size):
        out[rows[k], cols[k]] += vals[k]


@functools.lru_cache(maxsize=16)
def _cached_self_image_coefficients(s_bytes):
    # the self-image distances are lattice lengths: the same at every step of a run
    out = self_image_coefficients(np.frombuffer(s_bytes, dtype=np.float64))
    out.setflags(write=False)
    return out


def lubrication_matrix(positions, cell=None, *, cutoff=DEFAULT_CUTOFF, min_gap=DEFAULT_MIN_GAP,
                       components=(0, 1, 2), out=None, overlap_tol=None, pairs=None):
    """Pairwise lubrication resistance ``R_lub`` (paper eq. A6; Jeffrey & Onishi 1984).

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Sphere centres [a].
    cell : array_like, shape (3,) or None
        Orthorhombic periodic lengths [a]; ``None`` for free space.
    cutoff : float
        Pairs with centre distance ``>= cutoff`` [a] get no lubrication.
    min_gap : float
        Minimum gap [a] used in the two-body functions (paper appendix B cut-off length).
    components : tuple of int
        Cartesian components kept (``(0, 2)`` for a planar scene).
    out : ndarray, shape (nc N, nc N), optional
        Added to in place (e.g. the inverse far-field mobility) and returned.
    overlap_tol : float, optional
        Also check the pairs for overlaps beyond this [a] (``ValueError`` naming the
        worst, as :func:`~ase_fluidbed.hydro.validation.check_overlaps`), before ``out``
        is touched: the lubrication pairs cover contact, so no second pair search.
    pairs : callable, optional
        ``pairs(positions, cell) -> (i, j, r_vec)`` for ``cutoff`` (e.g. a
        :class:`~ase_fluidbed.hydro.pairs.VerletPairs` reused along a trajectory);
        default :func:`~ase_fluidbed.hydro.pairs.pairs_within`.

    Returns
    -------
    ndarray, shape (nc N, nc N)
        Interleaved resistance [6 pi mu a].
    """
    pos = np.ascontiguousarray(positions, float)
    n = pos.shape[0]
    comps = np.asarray(components, np.int64)
    nc = comps.size
    if out is None:
        out = np.zeros((nc * n, nc * n))
    ii, jj, rv, coef = lubrication_pairs(pos, cell, cutoff=cutoff, min_gap=min_gap,
                                         overlap_tol=overlap_tol, pairs=pairs)
    if ii.size:
        _scatter_add(*_block_entries(ii, jj, rv, coef, comps), out)
    return out


def lubrication_pairs(positions, cell=None, *, cutoff=DEFAULT_CUTOFF, min_gap=DEFAULT_MIN_GAP,
                      overlap_tol=None, pairs=None):
    """The pairs of ``R_lub`` and their scalar functions (paper eq. A6).

    Parameters are those of :func:`lubrication_matrix`.

    Returns
    -------
    ii, jj : ndarray of int, shape (K,)
        Sphere indices (``ii == jj``: a sphere and one of its own periodic images).
    rv : ndarray, shape (K, 3)
        ``x_i - x_j + n L`` [a].
    coef : ndarray, shape (4, K)
        ``X11, X12, Y11, Y12`` [6 pi mu a] of each pair; for own images ``XS, 0, YS, 0``
        (:func:`self_image_coefficients`, entered twice into the sphere's own block).
    """
    if not min_gap > 0:
        raise ValueError(f"min_gap must be positive, got {min_gap!r}")
    if not cutoff > 2.0:
        raise ValueError(f"lubrication cutoff must exceed the contact distance 2, got {cutoff!r}")
    pos = np.ascontiguousarray(positions, float)
    if pairs is None:
        ii, jj, rv = pairs_within(pos, cell, cutoff, self_images=True)
    else:
        ii, jj, rv = pairs(pos, cell)
    s = np.sqrt(np.einsum("ij,ij->i", rv, rv))
    own = ii == jj
    if overlap_tol is not None:
        raise_overlaps(ii[~own], jj[~own], s[~own], overlap_tol)
    coef = np.zeros((4, ii.size))
    _distinct_pair_coefficients(s, np.flatnonzero(~own), float(min_gap), *point_tables(), coef)
    if np.any(own):
        # every sphere has the same images (same lattice vectors): evaluate each distinct
        # distance once — the two-body series near contact is the costly part
        s_unique, inverse = np.unique(s[own], return_inverse=True)
        xs, ys = _cached_self_image_coefficients(s_unique.tobytes())[:, inverse]
        coef[0, own] = xs
        coef[2, own] = ys
    return ii, jj, rv, coef


@nb.njit(cache=True)
def _block_entries(ii, jj, rv, coef, comps):
    """COO ``(rows, cols, values)`` of the pair blocks ``X dd + Y (I - dd)`` of ``R_lub``.

    Rows and columns of the interleaved ``nc``-component vector; a pair ``(i, j)`` fills
    the blocks ``ii, jj`` (``b11``) and ``ij, ji`` (``b12``), a sphere's own image twice
    its own block (the images at ``+n L`` and ``-n L``).
    """
    nc = comps.size
    cap = 0
    for p in range(ii.size):
        cap += nc * nc if ii[p] == jj[p] else 4 * nc * nc
    rows = np.empty(cap, np.int64)
    cols = np.empty(cap, np.int64)
    vals = np.empty(cap)
    k = 0
    for p in range(ii.size):
        i = ii[p]
        j = jj[p]
        for a in range(nc):
            for b in range(nc):
                b11, b12 = _pair_entries(rv, coef, p, comps[a], comps[b], a == b)
                if i == j:
                    rows[k], cols[k], vals[k] = i * nc + a, i * nc + b, 2.0 * b11
                    k += 1
                    continue
                for ra, cb, v in ((i, i, b11), (j, j, b11), (i, j, b12), (j, i, b12)):
                    rows[k], cols[k], vals[k] = ra * nc + a, cb * nc + b, v
                    k += 1
    return rows, cols, vals


def lubrication_sparse(positions, cell=None, *, cutoff=DEFAULT_CUTOFF, min_gap=DEFAULT_MIN_GAP,
                       components=(0, 1, 2), overlap_tol=None, pairs=None):
    """:func:`lubrication_matrix` as a sparse matrix (``scipy.sparse`` CSR).

    The same blocks (paper eq. A6; Jeffrey & Onishi 1984), ``O(N)`` memory: what the
    matrix-free solve of large beds (:mod:`.matrix_free`) multiplies with.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (nc N, nc N)
        Interleaved resistance [6 pi mu a].
    """
    import scipy.sparse as sp

    pos = np.ascontiguousarray(positions, float)
    comps = np.asarray(components, np.int64)
    n = pos.shape[0] * comps.size
    ii, jj, rv, coef = lubrication_pairs(pos, cell, cutoff=cutoff, min_gap=min_gap,
                                         overlap_tol=overlap_tol, pairs=pairs)
    rows, cols, vals = _block_entries(ii, jj, rv, coef, comps)
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))  # duplicates are summed
