"""Neighbour pairs with periodic images (pure array kernels).

A pair is ``(i, j, r_vec)`` with ``r_vec = x_i - x_j + n L`` for one lattice vector
``n L``; every image of ``j`` closer than the cutoff is its own pair, which is what a
thin cell needs (the paper's ``Ly = 2``: a sphere's own images touch it, and a
neighbour can have several images within a lubrication range of ``4 a``).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _pair_buffers(n):
    """Empty pair arrays sized for a dense suspension (grown by :func:`_append`)."""
    cap = 16 * n + 16
    return np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty((cap, 3))


@nb.njit(cache=True)
def _append(ii, jj, rv, k, i, j, x, y, z):
    if k == ii.size:
        cap = 2 * ii.size
        ii2 = np.empty(cap, np.int64)
        jj2 = np.empty(cap, np.int64)
        rv2 = np.empty((cap, 3))
        ii2[:k] = ii[:k]
        jj2[:k] = jj[:k]
        rv2[:k] = rv[:k]
        ii, jj, rv = ii2, jj2, rv2
    ii[k] = i
    jj[k] = j
    rv[k, 0] = x
    rv[k, 1] = y
    rv[k, 2] = z
    return ii, jj, rv


@nb.njit(cache=True)
def _add_images(ii, jj, rv, k, i, j, d, lo, hi, lengths, c2, include_self_images):
    """Append every image ``d + n L`` (``lo <= n <= hi``) of pair ``(i, j)`` closer than
    ``sqrt(c2)``; for ``i == j`` skip ``n = 0`` and keep one of each ``+-n`` (the caller
    doubles it).  Returns the arrays (possibly grown) and the new count."""
    for n0 in range(lo[0], hi[0] + 1):
        for n1 in range(lo[1], hi[1] + 1):
            for n2 in range(lo[2], hi[2] + 1):
                if i == j:
                    if not include_self_images:
                        continue
                    if n0 < 0 or (n0 == 0 and (n1 < 0 or (n1 == 0 and n2 <= 0))):
                        continue
                x = d[0] + n0 * lengths[0]
                y = d[1] + n1 * lengths[1]
                z = d[2] + n2 * lengths[2]
                if x * x + y * y + z * z >= c2:
                    continue
                ii, jj, rv = _append(ii, jj, rv, k, i, j, x, y, z)
                k += 1
    return ii, jj, rv, k


@nb.njit(cache=True)
def _pairs_within(pos, lengths, periodic, cutoff, include_self_images):
    n = pos.shape[0]
    ii, jj, rv = _pair_buffers(n)
    k = 0
    c2 = cutoff * cutoff
    lo = np.zeros(3, np.int64)
    hi = np.zeros(3, np.int64)
    d = np.empty(3)
    for i in range(n):
        for j in range(i, n):
            for a in range(3):
                d[a] = pos[i, a] - pos[j, a]
                if periodic:
                    d[a] -= lengths[a] * np.rint(d[a] / lengths[a])
                    lo[a] = math.ceil((-cutoff - d[a]) / lengths[a])
                    hi[a] = math.floor((cutoff - d[a]) / lengths[a])
                else:
                    lo[a] = 0
                    hi[a] = 0
            ii, jj, rv, k = _add_images(ii, jj, rv, k, i, j, d, lo, hi, lengths, c2,
                                        include_self_images)
    return ii[:k], jj[:k], rv[:k]


@nb.njit(cache=True)
def _pairs_cell_list(pos, lengths, cutoff, nbins, include_self_images):
    """Cell-list version of :func:`_pairs_within` for a periodic cell.

    Axes with ``nbins[a] >= 3`` are binned with bins no smaller than ``cutoff`` (so only
    the minimum image can be in range along them); the other axes (``nbins[a] == 1``,
    short sides such as the paper's ``Ly = 2``) keep the explicit image loop.
    """
    n = pos.shape[0]
    nb_tot = nbins[0] * nbins[1] * nbins[2]
    cell_of = np.empty(n, np.int64)
    for i in range(n):
        c = 0
        for a in range(3):
            f = pos[i, a] / lengths[a]
            f -= math.floor(f)
            b = int(f * nbins[a])
            if b >= nbins[a]:
                b = nbins[a] - 1
            c = c * nbins[a] + b
        cell_of[i] = c
    # counting sort of the spheres by bin
    start = np.zeros(nb_tot + 1, np.int64)
    for i in range(n):
        start[cell_of[i] + 1] += 1
    for c in range(nb_tot):
        start[c + 1] += start[c]
    order = np.empty(n, np.int64)
    fill = start[:-1].copy()
    for i in range(n):
        order[fill[cell_of[i]]] = i
        fill[cell_of[i]] += 1

    ii, jj, rv = _pair_buffers(n)
    k = 0
    c2 = cutoff * cutoff
    lo = np.zeros(3, np.int64)
    hi = np.zeros(3, np.int64)
    d = np.empty(3)
    span = np.empty(3, np.int64)
    for a in range(3):
        span[a] = 1 if nbins[a] >= 3 else 0
    for i in range(n):
        ci = cell_of[i]
        b2 = ci % nbins[2]
        b1 = (ci // nbins[2]) % nbins[1]
        b0 = ci // (nbins[2] * nbins[1])
        for o0 in range(-span[0], span[0] + 1):
            for o1 in range(-span[1], span[1] + 1):
                for o2 in range(-span[2], span[2] + 1):
                    c = (((b0 + o0) % nbins[0]) * nbins[1] + (b1 + o1) % nbins[1]) * nbins[2] \
                        + (b2 + o2) % nbins[2]
                    for q in range(start[c], start[c + 1]):
                        j = order[q]
                        if j < i:
                            continue
                        for a in range(3):
                            d[a] = pos[i, a] - pos[j, a]
                            d[a] -= lengths[a] * np.rint(d[a] / lengths[a])
                            if nbins[a] >= 3:
                                lo[a] = 0
                                hi[a] = 0
                            else:
                                lo[a] = math.ceil((-cutoff - d[a]) / lengths[a])
                                hi[a] = math.floor((cutoff - d[a]) / lengths[a])
                        ii, jj, rv, k = _add_images(ii, jj, rv, k, i, j, d, lo, hi, lengths,
                                                    c2, include_self_images)
    return ii[:k], jj[:k], rv[:k]


def cell_list_bins(cell, cutoff):
    """Bins per axis for the cell list: ``floor(L / cutoff)`` where that is >= 3, else 1."""
    nb_ = np.floor(np.asarray(cell, float) / float(cutoff)).astype(np.int64)
    return np.where(nb_ >= 3, nb_, 1)


# Below this many spheres the all-pairs loop is as fast as binning.
CELL_LIST_MIN_SPHERES = 64


def pairs_within(positions, cell, cutoff, *, self_images=True):
    """All sphere pairs (periodic images included) with centre distance below ``cutoff``.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Centres [a]; unwrapped allowed.
    cell : array_like, shape (3,) or None
        Orthorhombic periodic lengths [a], or ``None`` for free space.
    cutoff : float
        Centre–centre distance [a].
    self_images : bool
        Also return pairs of a sphere with its own periodic images (``i == j``); only
        one of each ``+-n`` image pair is returned.

    Returns
    -------
    i, j : ndarray of int, shape (K,)
        ``i <= j``.
    r_vec : ndarray, shape (K, 3)
        ``x_i - x_j + n L`` [a] for the image in range.

    Periodic cells with a side of at least three cutoffs use a cell list (``O(N)``
    candidates; short sides keep the explicit image loop); otherwise all pairs are
    tried.  The pairs come in a different order but are the same set.
    """
    pos = np.ascontiguousarray(positions, dtype=float)
    if cell is None:
        return _pairs_within(pos, np.ones(3), False, float(cutoff), False)
    lengths = np.asarray(cell, float)
    bins = cell_list_bins(lengths, cutoff)
    if pos.shape[0] >= CELL_LIST_MIN_SPHERES and bins.max() >= 3:
        return _pairs_cell_list(pos, lengths, float(cutoff), bins, bool(self_images))
    return _pairs_within(pos, lengths, True, float(cutoff), bool(self_images))


def max_displacement(positions, reference):
    """Largest Euclidean displacement [a] of a sphere between two ``(N, 3)`` arrays."""
    d = np.asarray(positions, float) - reference
    return float(np.sqrt(np.einsum("ij,ij->i", d, d).max()))


class VerletPairs:
    """Pairs within ``cutoff`` along a trajectory, from a list built at ``cutoff + skin``.

    The candidate list (with each candidate's image shift) is rebuilt by
    :func:`pairs_within` only when some sphere has moved more than ``skin / 2`` since the
    last build; in between, the candidates' separations are recomputed from the current
    positions and filtered to ``cutoff``.  Any pair closer than ``cutoff`` now was closer
    than ``cutoff + skin`` at the build, so the pair set equals :func:`pairs_within`'s
    (Verlet 1967; Allen & Tildesley 2017, sec. 5.3).

    Parameters
    ----------
    cutoff : float
        Centre distance [a].
    skin : float
        Extra range of the candidate list [a], ``> 0``.
    self_images : bool
        As for :func:`pairs_within`.

    Attributes
    ----------
    builds : int
        Candidate-list builds so far.
    """

    def __init__(self, cutoff, skin=0.5, *, self_images=True):
        if not (np.isfinite(skin) and skin > 0):
            raise ValueError(f"skin must be a positive length [a], got {skin!r}")
        self.cutoff = float(cutoff)
        self.skin = float(skin)
        self.self_images = bool(self_images)
        self.builds = 0
        self._ref = self._key = None

    def reset(self):
        """Forget the candidate list (the next call rebuilds it)."""
        self._ref = self._key = None

    @property
    def reference(self):
        """Positions [a], shape (N, 3), the candidate list was built at (None before)."""
        return self._ref

    def rebuild_at(self, positions, cell):
        """Build the candidate list at ``positions`` (as a call there would)."""
        pos = np.ascontiguousarray(positions, dtype=float)
        ii, jj, rv = pairs_within(pos, cell, self.cutoff + self.skin,
                                  self_images=self.self_images)
        # the image shift of each candidate: r_vec = x_i - x_j + shift
        self._cand = (ii, jj, rv - (pos[ii] - pos[jj]))
        self._ref = pos.copy()
        self._key = (None if cell is None else tuple(np.asarray(cell, float)), pos.shape)
        self.builds += 1

    def _update(self, pos, cell):
        key = (None if cell is None else tuple(np.asarray(cell, float)), pos.shape)
        # the Euclidean displacement of each sphere (not its largest coordinate): two
        # spheres closing by less than the skin stay inside the candidate range
        if (self._ref is None or key != self._key
                or max_displacement(pos, self._ref) > 0.5 * self.skin):
            self.rebuild_at(pos, cell)

    def __call__(self, positions, cell):
        """``(i, j, r_vec)`` as :func:`pairs_within` returns for ``cutoff``."""
        pos = np.ascontiguousarray(positions, dtype=float)
        self._update(pos, cell)
        ii, jj, shift = self._cand
        return _filter_candidates(pos, ii, jj, shift, self.cutoff * self.cutoff)

    def candidates(self, positions, cell):
        """Every candidate ``(i, j, r_vec)`` at the current positions, unfiltered.

        The same list (order included) from one build to the next (:attr:`builds`): what a
        sparse matrix with a fixed pattern needs.  Every pair closer than ``cutoff`` is in it.
        """
        pos = np.ascontiguousarray(positions, dtype=float)
        self._update(pos, cell)
        ii, jj, shift = self._cand
        return ii, jj, pos[ii] - pos[jj] + shift


@nb.njit(cache=True)
def _filter_candidates(pos, ii, jj, shift, c2):
    """The candidates ``(i, j, x_i - x_j + shift)`` closer than ``sqrt(c2)``, in list order."""
    m = ii.size
    keep = np.empty(m, np.bool_)
    rv = np.empty((m, 3))
    k = 0
    for p in range(m):
        i = ii[p]
        j = jj[p]
        r2 = 0.0
        for a in range(3):
            d = pos[i, a] - pos[j, a] + shift[p, a]
            rv[k, a] = d
            r2 += d * d
        keep[p] = r2 < c2
        if keep[p]:
            k += 1
    return ii[keep], jj[keep], rv[:k].copy()
