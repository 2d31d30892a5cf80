"""Neighbour pairs with periodic images for the hydrodynamics, and their Verlet list.

A pair is ``(i, j, r_vec)`` with ``r_vec = x_i - x_j + n L`` for one lattice vector
``n L``; every image of ``j`` closer than the cutoff is its own pair, which is what a
thin cell needs (the paper's ``Ly = 2``: a sphere's own images touch it, and a
neighbour can have several images within a lubrication range of ``4 a``).  The search
itself is :mod:`ase_fluidbed.geometry.periodic`'s, shared with the collisions.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from ..geometry.periodic import (CELL_LIST_MIN_SPHERES, cell_list_bins,  # noqa: F401
                                 neighbour_pairs, pairs_all)


def _pairs_within(pos, lengths, periodic, cutoff, include_self_images):
    """All-pairs search, the oracle of the cell list (:func:`~ase_fluidbed.geometry.periodic.pairs_all`)."""
    ii, jj, rv, _ = pairs_all(pos, lengths, periodic, cutoff, include_self_images,
                              np.zeros(pos.shape[0], np.bool_))
    return ii, jj, rv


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

    The search of :func:`ase_fluidbed.geometry.neighbour_pairs`: periodic cells with a
    side of at least three cutoffs use a cell list (``O(N)`` candidates; short sides keep
    the explicit image loop); otherwise all pairs are tried.  The pairs come in a
    different order but are the same set.
    """
    ii, jj, rv, _ = neighbour_pairs(positions, cell, cutoff, self_images=self_images)
    return ii, jj, rv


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
