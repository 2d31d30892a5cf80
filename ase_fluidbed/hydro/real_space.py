"""Real-space part of the Ewald-summed RPY mobility as a cached pair operator.

Units: lengths in ``a``, mobility in ``1/(6 pi mu a)``, forces in ``6 pi mu a U0``.

Beenakker (1986) eq. (6) gives the real-space sum ``sum_n M^(r)(r_ij + n L)`` with
``M^(r)(r) = F(r) I + G(r) rhat rhat``; :func:`.ewald.real_space_pair` evaluates
``(F, G / r^2)`` of one image (with the overlap regularization of :mod:`.rpy` below
contact).  An iterative solve multiplies by ``M^inf`` some tens of times at the same
positions, so the pairs within ``r_cut`` and their two coefficients are found and
evaluated once (:func:`real_space_pairs`) and each product is then a sparse sweep over
them (:func:`real_space_apply`): no ``erfc``/``exp`` per product.

The kernels work on the ``nc`` Cartesian components ``comps`` of the forces, ``(0, 1, 2)``
in 3D or ``(0, 2)`` for a planar scene (all spheres at one ``y``), where the ``xy`` and
``yz`` couplings of each ``+n_y`` image cancel against those of its ``-n_y`` mirror (see
:mod:`.resistance`): the ``(x, z)`` block of the pair tensor is summed over the images.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from ..geometry.min_image_pairs import minimum_image_pairs
from ..geometry.periodic import neighbour_pairs, wrap
from .ewald import real_space_pair, self_mobility
from .pairs import pairs_within


@dataclass(frozen=True)
class RealSpacePairs:
    """Pairs of one real-space Ewald sum and their coefficients (reusable at fixed positions).

    Attributes
    ----------
    ii, jj : ndarray of int64, shape (K,)
        Sphere indices, ``ii <= jj``; ``ii == jj`` is a sphere and one of its own images
        (one of each ``+-n`` image pair, counted twice by the kernel).
    rv : ndarray, shape (K, 3)
        ``x_i - x_j + n L`` [a].
    f, g : ndarray, shape (K,)
        ``F(r)`` and ``G(r) / r^2`` of Beenakker's eq. (6) [1/(6 pi mu a)], overlap-corrected.
    self_term : float
        Ewald self term (Beenakker eq. 5) [1/(6 pi mu a)].
    n : int
        Number of spheres.
    order : ndarray of int64, shape (N,), optional
        The spheres' spatial order: ``ii``, ``jj`` index ``positions[order]`` (None: the
        given order).
    """

    ii: np.ndarray
    jj: np.ndarray
    rv: np.ndarray
    f: np.ndarray
    g: np.ndarray
    self_term: float
    n: int
    order: np.ndarray | None = None


def spatial_order(positions, cell, side=4.0):
    """A permutation of the spheres that lists them cell by cell (cells of ``~side`` [a],
    x-major), so the partners of a pair, and the pairs in a row, sit close in memory.

    Measured (one thread, 3D beds at phi 0.3, the model's r_cut): a real-space sweep of
    4.0e6 pairs at N = 16000 takes 75 against 99 ms in the beds' random order, 15 against
    17 ms at N = 2000 (the forces of 2000 spheres stay in cache in any order).  Whole
    steps at N = 4000 with cells of 2 / 4 / 8 a or none (``benchmarks/bench_knobs.py``):
    192 / 196 / 195 / 193 Cholesky(798), the same within the runs' spread; velocities
    agree to 2e-13.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Centres [a] (unwrapped allowed).
    cell : array_like, shape (3,)
        Periodic lengths [a].
    side : float
        Cell side [a].

    Returns
    -------
    ndarray of int64, shape (N,)
    """
    lengths = np.asarray(cell, float)
    nb = np.maximum(1, (lengths // side).astype(np.int64))
    w = wrap(positions, lengths)
    b = np.clip((w / lengths * nb).astype(np.int64), 0, nb - 1)
    return np.argsort(np.ravel_multi_index(tuple(b.T), tuple(nb)), kind="stable")


@nb.njit(cache=True)
def _pair_coefficients(rv, xi, rc2):
    k = rv.shape[0]
    f = np.empty(k)
    g = np.empty(k)
    for p in range(k):
        r2 = rv[p, 0] ** 2 + rv[p, 1] ** 2 + rv[p, 2] ** 2
        f[p], g[p] = real_space_pair(r2, xi, rc2)
    return f, g


def real_space_pairs(positions, cell, xi, r_cut, *, planar=False):
    """Find the real-space pairs and evaluate their Ewald coefficients (Beenakker eq. 6).

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Centres [a] (unwrapped allowed).
    cell : array_like, shape (3,)
        Orthorhombic periodic lengths [a].
    xi : float
        Ewald splitting parameter [1/a].
    r_cut : float
        Real-space cutoff [a]; pairs closer than 2 (overlaps) are kept whatever ``r_cut``.
    planar : bool
        All spheres at one ``y`` and only the ``(x, z)`` components applied: the images of
        a pair that differ only along ``y`` share their ``(x, z)`` separation, so their
        coefficients are summed into one entry (:func:`_merge_y_images`).  In the paper's
        ``L_y = 2`` a neighbour within 7 a has ~7 such images: the sweep gets as many
        times shorter.

    Returns
    -------
    RealSpacePairs
    """
    order = spatial_order(np.asarray(positions, float), cell)
    pos = np.ascontiguousarray(np.asarray(positions, float)[order])
    reach = max(float(r_cut), 2.0)
    lengths = np.asarray(cell, float)
    if planar:
        ii, jj, rv, image = neighbour_pairs(pos, lengths, reach, self_images=True)
    elif np.all(lengths > 2.0 * reach):  # minimum images only: fine bins or the k-d tree
        ii, jj, rv, _ = minimum_image_pairs(pos, lengths, reach)
    else:
        ii, jj, rv = pairs_within(pos, cell, reach, self_images=True)
    f, g = _pair_coefficients(rv, float(xi), float(r_cut) ** 2)
    if planar:
        ii, jj, rv, f, g = _merge_y_images(ii, jj, rv, image, f, g, pos.shape[0])
    return RealSpacePairs(ii, jj, rv, f, g, float(self_mobility(xi)), pos.shape[0], order)


def _merge_y_images(ii, jj, rv, image, f, g, n):
    """One entry per ``(i, j, image_x, image_z)``: ``F`` and ``G / r^2`` summed over the
    ``y`` images, the separation's ``y`` set to 0.  Exact for the ``(x, z)`` block, where
    every image contributes ``F I + (G / r^2) r r`` with the same ``(r_x, r_z)``."""
    if not ii.size:
        return ii, jj, rv, f, g
    ix, iz = image[:, 0], image[:, 2]
    span = int(max(np.abs(ix).max(), np.abs(iz).max())) * 2 + 1
    key = ((ii * n + jj) * span + (ix + span // 2)) * span + (iz + span // 2)
    uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
    inv = inv.ravel()
    rv1 = rv[first].copy()
    rv1[:, 1] = 0.0
    return (ii[first], jj[first], rv1, np.bincount(inv, f, uniq.size),
            np.bincount(inv, g, uniq.size))


@nb.njit(cache=True)
def _apply(ii, jj, rv, f, g, comps, x, self_term, out):
    nc = comps.size
    n = x.shape[0]
    for i in range(n):
        for a in range(nc):
            out[i, a] += self_term * x[i, a]
    for p in range(ii.size):
        i = ii[p]
        j = jj[p]
        fp = f[p]
        gp = g[p]
        if i == j:
            dot = 0.0
            for a in range(nc):
                dot += rv[p, comps[a]] * x[i, a]
            for a in range(nc):
                out[i, a] += 2.0 * (fp * x[i, a] + gp * rv[p, comps[a]] * dot)
            continue
        dj = 0.0
        di = 0.0
        for a in range(nc):
            dj += rv[p, comps[a]] * x[j, a]
            di += rv[p, comps[a]] * x[i, a]
        for a in range(nc):
            ra = rv[p, comps[a]]
            out[i, a] += fp * x[j, a] + gp * ra * dj
            out[j, a] += fp * x[i, a] + gp * ra * di


def real_space_apply(pairs, x, comps=(0, 1, 2), out=None):
    """Add the real-space Ewald sum and self term times ``x`` to ``out``.

    Parameters
    ----------
    pairs : RealSpacePairs
    x : ndarray, shape (N, nc)
        Forces [6 pi mu a U0] in the components ``comps``.
    comps : tuple of int
        Cartesian components of ``x``'s columns.
    out : ndarray, shape (N, nc), optional
        Accumulated into (zeros if None) and returned.

    Returns
    -------
    ndarray, shape (N, nc)
        Velocities [U0].
    """
    x = np.ascontiguousarray(x, float)
    if out is None:
        out = np.zeros_like(x)
    comps = np.asarray(comps, np.int64)
    if pairs.order is None:
        _apply(pairs.ii, pairs.jj, pairs.rv, pairs.f, pairs.g, comps, x, pairs.self_term, out)
        return out
    y = np.zeros_like(x)
    _apply(pairs.ii, pairs.jj, pairs.rv, pairs.f, pairs.g, comps, x[pairs.order],
           pairs.self_term, y)
    out[pairs.order] += y
    return out
