"""Candidate pairs of the step: every periodic image within reach, in a canonical order.

The list holds the pairs closer than ``contact + skin`` with ``skin = 3 max|chord| +
0.05 contact`` (one's own chord plus the one a collision partner may hand over); it is
rebuilt when a chord leaves its sphere's ball of radius ``skin / 2``.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..geometry.periodic import neighbour_pairs_kernel
from .state import Pairs


@njit(cache=True)
def _counting_order(key, nkeys, perm):
    """``perm`` stably reordered by ``key[perm]`` (counting sort, keys ``0 <= key < nkeys``)."""
    start = np.zeros(nkeys + 1, np.int64)
    for r in range(perm.shape[0]):
        start[key[perm[r]] + 1] += 1
    for c in range(nkeys):
        start[c + 1] += start[c]
    out = np.empty(perm.shape[0], np.int64)
    for r in range(perm.shape[0]):
        c = key[perm[r]]
        out[start[c]] = perm[r]
        start[c] += 1
    return out


@njit(cache=True)
def _order_by_pair(ii, jj, N):
    """Stable order of the pairs by ``(i, j)`` (two counting sorts, least significant first):
    the permutation a stable sort of ``i N + j`` gives, in ``O(K + N)``."""
    return _counting_order(ii, N, _counting_order(jj, N, np.arange(ii.shape[0])))


@njit(cache=True)
def _build_pairs(X, skip_fixed_pairs, fixed, L, periodic, R):
    """Pairs ``(i < j, image shift S)`` with ``|X_j - X_i + S| < R``, in canonical order.

    Every image within ``R`` is a separate pair (a cell length below ``2 R`` admits
    several), the self image never (:func:`~ase_fluidbed.geometry.periodic.neighbour_pairs_kernel`).
    The bins the search visits depend on where the wrapped centres fall, i.e. on a
    translation of the whole system; the order of the pairs sets the order of the network
    solves, so it is made canonical: by ``(i, j)``, the images of one pair in increasing
    lexicographic order of ``S``.
    """
    N = X.shape[0]
    skip = fixed if skip_fixed_pairs else np.zeros(N, np.bool_)
    ii, jj, rv, img = neighbour_pairs_kernel(X, L, periodic, R, np.bool_(False), skip,
                                             4 * N + 64)
    K = ii.shape[0]
    order = _order_by_pair(ii, jj, N)
    pi = np.empty(K, np.int64)
    pj = np.empty(K, np.int64)
    S = np.empty((K, 3))
    # the search gives a pair's images in increasing order of the lattice index of
    # x_i - x_j, i.e. decreasing order of S = -index * L: reverse each pair's run
    r = 0
    while r < K:
        e = r
        while (e + 1 < K and ii[order[e + 1]] == ii[order[r]]
               and jj[order[e + 1]] == jj[order[r]]):
            e += 1
        for t in range(r, e + 1):
            k = order[e - (t - r)]
            pi[t] = ii[k]
            pj[t] = jj[k]
            for c in range(3):
                S[t, c] = (-img[k, c]) * L[c]
        r = e + 1
    return pi, pj, S


@njit(cache=True)
def _adjacency(N, pi, pj, sph):
    """CSR lists of the pairs of each *mobile* sphere (fixed spheres hold no events)."""
    ptr = np.zeros(N + 1, np.int64)
    for p in range(pi.shape[0]):
        if sph[pi[p]].im > 0.0:
            ptr[pi[p] + 1] += 1
        if sph[pj[p]].im > 0.0:
            ptr[pj[p] + 1] += 1
    for k in range(N):
        ptr[k + 1] += ptr[k]
    fill = ptr[:-1].copy()
    idx = np.empty(ptr[N], np.int64)
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        if sph[i].im > 0.0:
            idx[fill[i]] = p
            fill[i] += 1
        if sph[j].im > 0.0:
            idx[fill[j]] = p
            fill[j] += 1
    return ptr, idx


@njit(cache=True)
def _rebuild(sph, fixed, L, periodic, C):
    """Candidate pairs around the anchors ``sph.x0``, reaching every chord end."""
    N = sph.shape[0]
    X = np.empty((N, 3))
    maxchord = 0.0
    for k in range(N):
        l2 = 0.0
        for c in range(3):
            X[k, c] = sph[k].x0[c]
            e = sph[k].e[c] - sph[k].x0[c]
            l2 += e * e
        maxchord = max(maxchord, math.sqrt(l2))
    # 3 chords: one's own plus the one a collision partner may hand over
    skin = 3.0 * maxchord + 0.05 * C
    pi, pj, S = _build_pairs(X, np.bool_(True), fixed, L, periodic, C + skin)
    aptr, aidx = _adjacency(N, pi, pj, sph)
    return Pairs(pi, pj, S, X, skin, aptr, aidx, np.zeros(pi.shape[0], np.bool_))


@njit(cache=True)
def _chord_valid(sph, pairs, k):
    """The chord end of sphere ``k`` is still within ``skin / 2`` of where the list was built."""
    half = 0.5 * pairs.skin
    e = sph[k].e
    ex = e[0] - pairs.built_at[k, 0]
    ey = e[1] - pairs.built_at[k, 1]
    ez = e[2] - pairs.built_at[k, 2]
    return ex * ex + ey * ey + ez * ez <= half * half


@njit(cache=True)
def _chords_valid(sph, pairs, ks, nk):
    for r in range(nk):
        if not _chord_valid(sph, pairs, ks[r]):
            return False
    return True
