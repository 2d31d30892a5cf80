"""Pair searches for cells where every pair has at most one image in range.

When every side of an orthorhombic cell exceeds twice the cutoff, a pair's only candidate
is its minimum image and no sphere meets its own images.  That is the Ewald real-space
sum of a 3D bed, whose balanced cutoff is ``r_cut ~ L / 4``
(:mod:`ase_fluidbed.hydro.fast_ewald`).  The general searches of :mod:`.periodic` use bins no
smaller than the cutoff; with three or four of them a side they test nearly all pairs.
Here:

* :func:`fine_cell_pairs` bins space ``m`` times finer than the cutoff and visits the half
  stencil of ``(2m + 1)^3`` bins, ``~ ((2m + 1) / m)^3 / (4 pi / 3)`` candidates per pair
  found (6.4 at m = 1, 3.7 at 2, 2.7 at 4; more where the bins come out larger than
  ``cutoff / m``), in a single numba pass; pairs come out grouped by the bin of the sphere
  visited, so a sweep over them touches nearby spheres together;
* :func:`kdtree_pairs` asks scipy's periodic k-d tree, for cells too short for the fine
  bins (fewer than ``2m + 1`` bins a side for every ``m`` up to :data:`FINE_MAX`);
* :func:`minimum_image_pairs` picks between them.

All three return the same pair set as :func:`.periodic.pairs_all` (separations within the
cutoff, a pair at exactly the cutoff left out), ``i < j``, in their own order.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .periodic import _bin_members, _grow, wrap

__all__ = ["fine_cell_pairs", "kdtree_pairs", "minimum_image_pairs", "fine_bins", "FINE_MAX"]

#: Largest refinement ``m`` (bins of ``cutoff / m``) tried by :func:`fine_bins`.
FINE_MAX = 6


def _check(positions, cell, cutoff, name):
    pos = np.ascontiguousarray(positions, dtype=float)
    lengths = np.asarray(cell, float)
    cutoff = float(cutoff)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {pos.shape}")
    if lengths.shape != (3,) or not np.all(lengths > 2.0 * cutoff) or not cutoff > 0:
        raise ValueError(f"{name} needs a cutoff > 0 and every side > 2 cutoff = "
                         f"{2 * cutoff:g}, got cell {cell!r}; use neighbour_pairs")
    return pos, lengths, cutoff


def _wrapped(pos, lengths):
    w = wrap(pos, lengths)
    # in floating point x just below 0 wraps to L, and x just below k L to a hair below 0;
    # the searches filter on the true separations, so any bin near the edge is right
    w[(w >= lengths) | (w < 0.0)] = 0.0
    return w


def fine_bins(cell, cutoff, n=None):
    """Bins per side for :func:`fine_cell_pairs`, or None where no refinement fits.

    Each ``m`` in ``1 .. FINE_MAX`` with ``floor(m L_a / cutoff) >= 2m + 1`` on every side
    fits (each bin at least ``cutoff / m``, so a pair in range is at most ``m`` bins apart,
    and the ``2m + 1`` stencil offsets reach distinct bins).  Of those the one of least
    work per sphere is taken: ``(2m + 1)^3 / 2`` bins visited plus the distance tests of
    the spheres in them, ``rho ((2m + 1) s)^3 / 2`` for bins of side ``s`` (with ``n``;
    without it the bins alone count, favouring small ``m``).

    Parameters
    ----------
    cell : array_like, shape (3,)
        Periodic lengths [length].
    cutoff : float
        Centre distance [length].
    n : int, optional
        Number of spheres.

    Returns
    -------
    ndarray of int64, shape (3,), or None
    """
    lengths = np.asarray(cell, float)
    rho = 0.0 if n is None else n / float(np.prod(lengths))
    best, best_cost = None, np.inf
    for m in range(1, FINE_MAX + 1):
        nb = np.floor(m * lengths / cutoff).astype(np.int64)
        if np.any(nb < 2 * m + 1):
            continue
        side = float(np.prod(lengths / nb)) ** (1.0 / 3.0)
        cost = 0.5 * (2 * m + 1) ** 3 * (1.0 + rho * side ** 3)
        if cost < best_cost:
            best, best_cost = nb, cost
    return best


@njit(cache=True)
def _bin_index(w, lengths, nb):
    n = w.shape[0]
    cell_of = np.empty(n, np.int64)
    for i in range(n):
        c = 0
        for a in range(3):
            b = int(w[i, a] / lengths[a] * nb[a])
            c = c * nb[a] + min(max(b, 0), nb[a] - 1)
        cell_of[i] = c
    return cell_of


@njit(cache=True)
def _half_stencil(m):
    """Offsets in ``[-m, m]^3`` lexicographically after ``(0, 0, 0)``."""
    out = np.empty((((2 * m + 1) ** 3 - 1) // 2, 3), np.int64)
    k = 0
    for ox in range(-m, m + 1):
        for oy in range(-m, m + 1):
            for oz in range(-m, m + 1):
                if ox > 0 or (ox == 0 and (oy > 0 or (oy == 0 and oz > 0))):
                    out[k, 0], out[k, 1], out[k, 2] = ox, oy, oz
                    k += 1
    return out


@njit(cache=True)
def _record(pos, lengths, i, j, c2, ii, jj, rv, im, k):
    """Append ``(min, max)`` of ``i, j`` if their minimum image is within ``sqrt(c2)``;
    returns the new count (capacity checked by the caller)."""
    if i > j:
        i, j = j, i
    d0 = pos[i, 0] - pos[j, 0]
    d1 = pos[i, 1] - pos[j, 1]
    d2 = pos[i, 2] - pos[j, 2]
    m0 = np.rint(d0 / lengths[0])
    m1 = np.rint(d1 / lengths[1])
    m2 = np.rint(d2 / lengths[2])
    d0 -= lengths[0] * m0
    d1 -= lengths[1] * m1
    d2 -= lengths[2] * m2
    if d0 * d0 + d1 * d1 + d2 * d2 >= c2:
        return k
    ii[k], jj[k] = i, j
    rv[k, 0], rv[k, 1], rv[k, 2] = d0, d1, d2
    im[k, 0], im[k, 1], im[k, 2] = -int(m0), -int(m1), -int(m2)
    return k + 1


@njit(cache=True)
def _fine_search(pos, w, lengths, cutoff, nb, m, capacity):
    n = pos.shape[0]
    nbt = nb[0] * nb[1] * nb[2]
    start, members = _bin_members(_bin_index(w, lengths, nb), nbt)
    stencil = _half_stencil(m)
    c2 = cutoff * cutoff
    ii = np.empty(capacity, np.int64)
    jj = np.empty(capacity, np.int64)
    rv = np.empty((capacity, 3))
    im = np.empty((capacity, 3), np.int64)
    k = 0
    for b in range(nbt):
        bz = b % nb[2]
        by = (b // nb[2]) % nb[1]
        bx = b // (nb[1] * nb[2])
        for p in range(start[b], start[b + 1]):
            i = members[p]
            # worst case of this sphere: every member of its bin and its stencil's bins
            while k + n > ii.size:
                ii, jj, rv, im = _grow(ii, jj, rv, im, k)
            for q in range(p + 1, start[b + 1]):
                k = _record(pos, lengths, i, members[q], c2, ii, jj, rv, im, k)
            for s in range(stencil.shape[0]):
                cx = (bx + stencil[s, 0]) % nb[0]
                cy = (by + stencil[s, 1]) % nb[1]
                cz = (bz + stencil[s, 2]) % nb[2]
                c = (cx * nb[1] + cy) * nb[2] + cz
                for q in range(start[c], start[c + 1]):
                    k = _record(pos, lengths, i, members[q], c2, ii, jj, rv, im, k)
    return ii[:k], jj[:k], rv[:k], im[:k]


def fine_cell_pairs(positions, cell, cutoff, nbins=None):
    """Pairs within ``cutoff`` by a cell list ``m`` times finer than the cutoff.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Centres [length]; unwrapped allowed.
    cell : array_like, shape (3,)
        Orthorhombic periodic lengths [length], each ``> 2 cutoff``.
    cutoff : float
        Centre distance [length]; pairs at exactly ``cutoff`` are left out.
    nbins : array_like of int, shape (3,), optional
        Bins per side (default :func:`fine_bins`); each bin must be at least
        ``cutoff / m`` with ``nbins >= 2m + 1``.

    Returns
    -------
    i, j : ndarray of int64, shape (K,)
        ``i < j``, grouped by the bin of the wrapped ``i`` or ``j``.
    r_vec : ndarray, shape (K, 3)
        ``x_i - x_j + image * cell`` [length], the minimum image.
    image : ndarray of int64, shape (K, 3)

    Raises
    ------
    ValueError
        If a side is not longer than ``2 cutoff``, or no refinement fits (use
        :func:`kdtree_pairs`).
    """
    pos, lengths, cutoff = _check(positions, cell, cutoff, "fine_cell_pairs")
    nb = (fine_bins(lengths, cutoff, pos.shape[0]) if nbins is None
          else np.asarray(nbins, np.int64))
    if nb is None:
        raise ValueError(f"no bins of cutoff / m (m <= {FINE_MAX}) fit 2m + 1 times in "
                         f"cell {cell!r} at cutoff {cutoff:g}; use kdtree_pairs")
    # the least m with every bin at least cutoff / m; the stencil needs 2m + 1 bins a side
    m = int(np.max(np.ceil(nb * cutoff / lengths * (1.0 - 1e-12)))) if nb.shape == (3,) else 0
    if m < 1 or np.any(nb < 2 * m + 1):
        raise ValueError(f"nbins {nb.tolist()} are not a valid refinement of cutoff "
                         f"{cutoff:g} in cell {cell!r}")
    expect = 0.5 * pos.shape[0] ** 2 * (4 / 3) * np.pi * cutoff ** 3 / np.prod(lengths)
    return _fine_search(pos, _wrapped(pos, lengths), lengths, cutoff, nb, m,
                        int(1.2 * expect) + pos.shape[0] + 16)


def kdtree_pairs(positions, cell, cutoff):
    """The pairs of :func:`.periodic.neighbour_pairs` by scipy's periodic k-d tree, for
    cells whose every side exceeds ``2 cutoff``.

    There :class:`scipy.spatial.cKDTree` with ``boxsize`` (Maneewongvatana & Mount 1999
    sliding-midpoint tree) visits only nearby leaves; measured 5x faster than the cell list
    of :mod:`.periodic` at N = 4000, r_cut = 9.7 a.  The tree's candidates, taken slightly
    beyond ``cutoff``, are filtered with the same separations as :func:`.periodic.pairs_all`;
    the order is the tree's.

    Parameters and returns as :func:`fine_cell_pairs` (without ``nbins``; the pairs in the
    tree's order).

    Raises
    ------
    ValueError
        If a side is not longer than ``2 cutoff`` (use :func:`.periodic.neighbour_pairs`).
    """
    from scipy.spatial import cKDTree

    pos, lengths, cutoff = _check(positions, cell, cutoff, "kdtree_pairs")
    tree = cKDTree(_wrapped(pos, lengths), boxsize=lengths)
    ij = tree.query_pairs(cutoff * (1.0 + 1e-9), output_type="ndarray")
    ii, jj = ij[:, 0].astype(np.int64), ij[:, 1].astype(np.int64)
    d = pos[ii] - pos[jj]
    m = np.rint(d / lengths)
    d -= lengths * m
    keep = np.einsum("ij,ij->i", d, d) < cutoff * cutoff
    return ii[keep], jj[keep], d[keep], -m[keep].astype(np.int64)


def minimum_image_pairs(positions, cell, cutoff):
    """Pairs within ``cutoff`` where every side exceeds ``2 cutoff``: :func:`fine_cell_pairs`
    where its bins fit (:func:`fine_bins`), else :func:`kdtree_pairs`.

    Measured (one thread, 3D random beds at volume fraction 0.3, Ewald real-space cutoffs
    ~13 a): N = 16000, 5.4e6 pairs: fine bins 0.35 s, tree 2.0 s.

    Parameters and returns as :func:`kdtree_pairs`.
    """
    pos, lengths, cutoff = _check(positions, cell, cutoff, "minimum_image_pairs")
    nb = fine_bins(lengths, cutoff, pos.shape[0])
    if nb is None:
        return kdtree_pairs(pos, lengths, cutoff)
    return fine_cell_pairs(pos, lengths, cutoff, nb)
