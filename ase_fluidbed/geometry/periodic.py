"""Periodic geometry of orthorhombic cells: minimum image, displacement, wrap, pair search.

The one place that knows the boundary conditions (DynamO's ``BC/PBC.cpp`` and
``globals/cells.cpp``), in the manner of jax-md's ``space.periodic``.  It imports nothing
from the rest of the package.  Units are whatever the positions carry (``a`` in the
package).

Conventions, used everywhere in the package:

* displacement ``d(r_a, r_b) = r_a - r_b`` (jax-md's ``displacement_fn(Ra, Rb)``);
* the nearest image of a separation ``d`` along an axis of length ``L`` is
  ``n = rint(d / L)`` — round half to even, as :func:`numpy.rint` — and its minimum image
  ``d - L rint(d / L)``, in ``[-L/2, L/2]``; at exactly half a cell both images are at the
  same distance and the pair searches below return every image within range, so which one
  is "minimum" changes no pair set;
* wrapping puts a coordinate in ``[0, L)``: ``x - L floor(x / L)``;
* a pair ``(i, j, image)`` has separation ``x_i - x_j + image * L`` (``image`` an integer
  lattice vector); every image closer than the cutoff is its own pair, which is what a
  thin cell needs (the paper's ``Ly = 2``: a sphere's own images touch it, and a
  neighbour can have several images within the lubrication range).

:func:`periodic_space` and :func:`free_space` return ``(displacement, shift)`` functions on arrays;
the ``@njit`` kernels (:func:`minimum_image`, :func:`image_range`, :func:`bin_of`,
:func:`pairs_all`, :func:`pairs_cell_list`, :func:`neighbour_pairs_kernel`) are for the
package's numba code.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["periodic_space", "free_space", "minimum_image", "minimum_image_scaled", "wrap", "wrap_images", "nearest_image",
           "image_range",           "bin_of", "cell_list_bins", "neighbour_pairs", "pairs_all", "pairs_cell_list",
           "neighbour_pairs_kernel", "is_planar", "PLANAR_RTOL", "CELL_LIST_MIN_SPHERES"]

PLANAR_RTOL = 1e-12
"""Relative tolerance of :func:`is_planar`: round-off of coordinates of order 1-100."""

CELL_LIST_MIN_SPHERES = 64
"""Below this many spheres the all-pairs search is as fast as binning."""


# --------------------------------------------------------------------------------------
# scalar kernels: the rounding convention
# --------------------------------------------------------------------------------------
@njit(cache=True)
def nearest_image(d, L):
    """Index of the lattice image nearest a separation, ``rint(d / L)`` (ties to even).

    Parameters
    ----------
    d : float
        Separation along one axis [length].
    L : float
        Period of that axis [length], ``> 0``.

    Returns
    -------
    float
        The integer ``n`` (as a float) with ``d - n L`` the minimum image.
    """
    return np.rint(d / L)


@njit(cache=True)
def minimum_image(d, L):
    """Minimum image ``d - L rint(d / L)`` of a separation along a period.

    Parameters
    ----------
    d : float
        Separation along one axis [length].
    L : float
        Period of that axis [length], ``> 0``.

    Returns
    -------
    float
        The image of ``d`` in ``[-L/2, L/2]`` [length] (at ``+-L/2`` the tie goes to the
        even lattice index, as :func:`numpy.rint`).
    """
    return d - L * np.rint(d / L)


@njit(cache=True)
def minimum_image_scaled(d, L, inv_L):
    """:func:`minimum_image` with the reciprocal period ``inv_L = 1 / L`` precomputed.

    ``d - L rint(d inv_L)``: a multiply for the divide in hot loops.  The same image as
    :func:`minimum_image` except where ``d / L`` lies within an ulp of a half-integer
    (two images at the same distance).

    Parameters
    ----------
    d : float
        Separation [length].
    L : float
        Period [length].
    inv_L : float
        ``1 / L`` [1/length].

    Returns
    -------
    float
        The image of ``d`` in ``[-L/2, L/2]`` [length].
    """
    return d - L * np.rint(d * inv_L)


@njit(cache=True)
def image_range(d, L, cutoff):
    """Lattice indices ``lo <= n <= hi`` whose images ``d + n L`` may be within ``cutoff``.

    Parameters
    ----------
    d : float
        Separation along one axis [length] (any image).
    L : float
        Period [length].
    cutoff : float
        Distance [length].

    Returns
    -------
    lo, hi : int
        ``ceil((-cutoff - d) / L)`` and ``floor((cutoff - d) / L)``: every ``n`` with
        ``|d + n L| <= cutoff`` (empty when ``lo > hi``).
    """
    return math.ceil((-cutoff - d) / L), math.floor((cutoff - d) / L)


@njit(cache=True)
def bin_of(x, L, nbins):
    """Cell-list bin of a coordinate, wrapped into the period.

    Parameters
    ----------
    x : float
        Coordinate [length], unwrapped allowed.
    L : float
        Period [length].
    nbins : int
        Bins along the axis, each ``L / nbins`` wide.

    Returns
    -------
    int
        ``0 <= b < nbins`` (round-off at ``L`` goes to the last bin).
    """
    f = x / L
    f -= math.floor(f)
    b = int(f * nbins)
    if b >= nbins:
        b = nbins - 1
    return b


# --------------------------------------------------------------------------------------
# array functions (jax-md's space)
# --------------------------------------------------------------------------------------
def wrap(x, side):
    """Coordinates wrapped into the cell, ``x - side floor(x / side)``.

    Parameters
    ----------
    x : array_like, shape (..., 3) (or anything broadcasting against ``side``)
        Coordinates [length], unwrapped allowed.
    side : array_like, shape (3,) or scalar
        Periods [length].

    Returns
    -------
    ndarray
        Coordinates in ``[0, side)`` (``side`` itself only by round-off of a tiny
        negative ``x``), same shape as ``x``.
    """
    return wrap_images(x, side)[0]


def wrap_images(x, side, origin=0.0):
    """Coordinates wrapped into ``[origin, origin + side)`` and their image flags.

    Parameters
    ----------
    x : array_like, shape (..., 3) (or anything broadcasting against ``side``)
        Coordinates [length], unwrapped allowed.
    side : array_like, shape (3,) or scalar
        Periods [length].
    origin : array_like, shape (3,) or scalar, optional
        Lower corner of the cell [length] (LAMMPS' ``lo``).

    Returns
    -------
    wrapped : ndarray
        Same shape as ``x``, in ``[origin, origin + side)`` up to round-off.
    images : ndarray of int64
        Same shape, with ``x == wrapped + images * side`` (LAMMPS' image flags).
    """
    side = np.asarray(side, float)
    x = np.asarray(x, float)
    images = np.floor((x - origin) / side)
    return x - side * images, images.astype(np.int64)


def periodic_space(side):
    """The displacement and shift functions of an orthorhombic periodic cell.

    Parameters
    ----------
    side : array_like, shape (3,)
        Periods [length], finite and positive.

    Returns
    -------
    displacement : callable
        ``displacement(Ra, Rb)``: the minimum image of ``Ra - Rb`` (arrays of shape
        ``(..., 3)`` that broadcast) [length].
    shift : callable
        ``shift(R, dR)``: ``R + dR`` wrapped into ``[0, side)`` [length].

    Raises
    ------
    ValueError
        ``side`` not three positive finite lengths.
    """
    side = np.asarray(side, float)
    if side.shape != (3,) or not (np.isfinite(side).all() and (side > 0).all()):
        raise ValueError(f"side must be three positive lengths, got {side!r}")

    def displacement(Ra, Rb):
        """Minimum image of ``Ra - Rb``, shape ``(..., 3)``."""
        d = np.asarray(Ra, float) - np.asarray(Rb, float)
        return d - side * np.rint(d / side)

    def shift(R, dR):
        """``R + dR`` wrapped into ``[0, side)``, shape ``(..., 3)``."""
        return wrap(np.asarray(R, float) + dR, side)

    return displacement, shift


def free_space():
    """The displacement and shift functions of free space (no periodicity).

    Returns
    -------
    displacement : callable
        ``displacement(Ra, Rb) = Ra - Rb``, shape ``(..., 3)`` [length].
    shift : callable
        ``shift(R, dR) = R + dR``, shape ``(..., 3)`` [length].
    """

    def displacement(Ra, Rb):
        """``Ra - Rb``, shape ``(..., 3)``."""
        return np.asarray(Ra, float) - np.asarray(Rb, float)

    def shift(R, dR):
        """``R + dR``, shape ``(..., 3)``."""
        return np.asarray(R, float) + dR

    return displacement, shift


def is_planar(positions, axis=1, *, atol=0.0, rtol=PLANAR_RTOL):
    """True when all centres share one coordinate along ``axis`` (default ``y``).

    ``ptp(c) <= atol + rtol * max(1, max|c|)`` for the coordinates ``c``; ``True`` for no
    spheres.

    Parameters
    ----------
    positions : array_like, shape (N, 3) or (F, N, 3)
        Centres [length] (frames too).
    axis : int
        The coordinate that must be shared.
    atol : float
        Absolute tolerance [length].
    rtol : float
        Relative tolerance (of the largest ``|coordinate|``, at least 1).

    Returns
    -------
    bool
    """
    c = np.asarray(positions, float)[..., axis]
    if c.size == 0:
        return True
    tol = atol
    if rtol:
        tol = atol + rtol * max(1.0, float(np.abs(c).max()))
    return bool(np.ptp(c) <= tol)


def cell_list_bins(cell, cutoff, max_cells=None):
    """Bins per axis for :func:`pairs_cell_list`.

    Parameters
    ----------
    cell : array_like, shape (3,)
        Periods [length].
    cutoff : float
        Pair distance [length].
    max_cells : int, optional
        Halve the largest count until the product is at most this (sparse systems in big
        cells would allocate huge grids); counts below 3 become 1.

    Returns
    -------
    ndarray of int64, shape (3,)
        ``floor(L / cutoff)`` where that is at least 3, else 1 (the axis keeps an
        explicit image loop): bins are never narrower than ``cutoff``.
    """
    nb = np.floor(np.asarray(cell, float) / float(cutoff)).astype(np.int64)
    nb = np.where(nb >= 3, nb, 1)
    if max_cells is not None:
        while nb.prod() > max_cells and nb.max() > 1:
            a = int(np.argmax(nb))
            nb[a] = nb[a] // 2 if nb[a] // 2 >= 3 else 1
    return nb


# --------------------------------------------------------------------------------------
# pair search kernels
# --------------------------------------------------------------------------------------
@njit(cache=True)
def _grow(ii, jj, rv, im, k):
    """The pair arrays with twice the capacity, the first ``k`` entries copied."""
    cap = 2 * ii.size
    ii2 = np.empty(cap, np.int64)
    jj2 = np.empty(cap, np.int64)
    rv2 = np.empty((cap, 3))
    im2 = np.empty((cap, 3), np.int64)
    # element loops: slice assignment would compile numba's whole broadcasting machinery
    for q in range(k):
        ii2[q] = ii[q]
        jj2[q] = jj[q]
        for a in range(3):
            rv2[q, a] = rv[q, a]
            im2[q, a] = im[q, a]
    return ii2, jj2, rv2, im2


@njit(cache=True)
def _bin_members(cell_of, nb_tot):
    """Counting sort of the spheres by bin: ``(start, order)``, stable in the index."""
    n = cell_of.shape[0]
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
    return start, order


@njit(cache=True)
def _neighbour_bin(b, o, nb, periodic):
    """Bin ``b + o`` along an axis of ``nb`` bins: wrapped if periodic, else -1 outside."""
    q = b + o
    if periodic:
        return q % nb
    if q < 0 or q >= nb:
        return -1
    return q


@njit(cache=True)
def _search(pos, lengths, periodic, cutoff, include_self_images, skip, nbins, cell_of):
    """The one pair search behind :func:`pairs_all`, :func:`pairs_cell_list` and the
    free-space cell list: sphere ``i`` by sphere, its own and the adjacent bins in order,
    each neighbour ``j >= i`` once, then every image of the pair in lexicographic order.

    Periodic axes with ``nbins[a] >= 3`` (bins at least ``cutoff`` wide) visit the
    adjacent bins, wrapped, and only the minimum image; axes with one bin loop over the
    images within reach (:func:`image_range`).  In free space the adjacent bins are
    clipped to the grid and the only image is ``0``.  Returns ``(i, j, r_vec, image)``
    as :func:`pairs_all`.
    """
    n = pos.shape[0]
    start, order = _bin_members(cell_of, nbins[0] * nbins[1] * nbins[2])
    cap = 16 * n + 16
    ii = np.empty(cap, np.int64)
    jj = np.empty(cap, np.int64)
    rv = np.empty((cap, 3))
    im = np.empty((cap, 3), np.int64)
    k = np.int64(0)  # typed, not literal: one compiled specialisation of _grow
    c2 = cutoff * cutoff
    L0, L1, L2 = lengths[0], lengths[1], lengths[2]
    s0 = 1 if nbins[0] >= 3 or not periodic else 0
    s1 = 1 if nbins[1] >= 3 or not periodic else 0
    s2 = 1 if nbins[2] >= 3 or not periodic else 0
    for i in range(n):
        ci = cell_of[i]
        b2 = ci % nbins[2]
        b1 = (ci // nbins[2]) % nbins[1]
        b0 = ci // (nbins[2] * nbins[1])
        for o0 in range(-s0, s0 + 1):
            q0 = _neighbour_bin(b0, o0, nbins[0], periodic)
            if q0 < 0:
                continue
            for o1 in range(-s1, s1 + 1):
                q1 = _neighbour_bin(b1, o1, nbins[1], periodic)
                if q1 < 0:
                    continue
                for o2 in range(-s2, s2 + 1):
                    q2 = _neighbour_bin(b2, o2, nbins[2], periodic)
                    if q2 < 0:
                        continue
                    c = (q0 * nbins[1] + q1) * nbins[2] + q2
                    for q in range(start[c], start[c + 1]):
                        j = order[q]
                        if j < i or (skip[i] and skip[j]):
                            continue
                        # the separation x_i - x_j, reduced to its minimum image -m
                        d0 = pos[i, 0] - pos[j, 0]
                        d1 = pos[i, 1] - pos[j, 1]
                        d2 = pos[i, 2] - pos[j, 2]
                        m0 = m1 = m2 = 0
                        lo0 = hi0 = lo1 = hi1 = lo2 = hi2 = 0
                        if periodic:
                            r = nearest_image(d0, L0)
                            m0 = np.int64(r)
                            d0 = d0 - L0 * r
                            r = nearest_image(d1, L1)
                            m1 = np.int64(r)
                            d1 = d1 - L1 * r
                            r = nearest_image(d2, L2)
                            m2 = np.int64(r)
                            d2 = d2 - L2 * r
                            if nbins[0] < 3:
                                lo0, hi0 = image_range(d0, L0, cutoff)
                            if nbins[1] < 3:
                                lo1, hi1 = image_range(d1, L1, cutoff)
                            if nbins[2] < 3:
                                lo2, hi2 = image_range(d2, L2, cutoff)
                        for n0 in range(lo0, hi0 + 1):
                            x = d0 + n0 * L0
                            for n1 in range(lo1, hi1 + 1):
                                y = d1 + n1 * L1
                                for n2 in range(lo2, hi2 + 1):
                                    if i == j:
                                        # a sphere's own images: one of each +-n, never n = 0
                                        if not include_self_images:
                                            continue
                                        if n0 < 0 or (n0 == 0 and (n1 < 0 or (n1 == 0
                                                                              and n2 <= 0))):
                                            continue
                                    z = d2 + n2 * L2
                                    if x * x + y * y + z * z >= c2:
                                        continue
                                    if k == ii.size:
                                        ii, jj, rv, im = _grow(ii, jj, rv, im, k)
                                    ii[k] = i
                                    jj[k] = j
                                    rv[k, 0] = x
                                    rv[k, 1] = y
                                    rv[k, 2] = z
                                    im[k, 0] = n0 - m0
                                    im[k, 1] = n1 - m1
                                    im[k, 2] = n2 - m2
                                    k += 1
    return ii[:k], jj[:k], rv[:k], im[:k]


@njit(cache=True)
def pairs_all(pos, lengths, periodic, cutoff, include_self_images, skip):
    """All pairs ``i <= j`` closer than ``cutoff`` over all images, by trying every pair.

    Pairs come in the order ``i``, then ``j``, then image (lexicographic).  The
    brute-force oracle of the cell list.

    Parameters
    ----------
    pos : ndarray, shape (N, 3)
        Centres [length], float64, unwrapped allowed.
    lengths : ndarray, shape (3,)
        Periods [length] (ignored, e.g. ones, in free space).
    periodic : bool
        Periodic cell (else free space).
    cutoff : float
        Centre distance [length]; pairs at exactly ``cutoff`` are left out.
    include_self_images : bool
        Also pairs ``(i, i)`` of a sphere with its own images (one of each ``+-n``).
    skip : ndarray of bool, shape (N,)
        Drop the pairs of two skipped spheres (e.g. two fixed ones).

    Returns
    -------
    i, j : ndarray of int64, shape (K,)
        ``i <= j``.
    r_vec : ndarray, shape (K, 3)
        ``x_i - x_j + image * lengths`` [length].
    image : ndarray of int64, shape (K, 3)
        Lattice vector of each pair (zeros in free space).
    """
    return _search(pos, lengths, periodic, cutoff, include_self_images, skip,
                   np.ones(3, np.int64), np.zeros(pos.shape[0], np.int64))


@njit(cache=True)
def pairs_cell_list(pos, lengths, cutoff, nbins, include_self_images, skip):
    """Cell-list version of :func:`pairs_all` for a periodic cell (same pairs, other order).

    Axes with ``nbins[a] >= 3`` are binned with bins no smaller than ``cutoff`` (so only
    the minimum image can be in range along them); the other axes (``nbins[a] == 1``,
    short sides such as the paper's ``Ly = 2``) keep the explicit image loop.  Pairs come
    sphere ``i`` by sphere, neighbour bins in order, then images (lexicographic).

    Parameters
    ----------
    pos : ndarray, shape (N, 3)
        Centres [length], float64, unwrapped allowed.
    lengths : ndarray, shape (3,)
        Periods [length].
    nbins : ndarray of int64, shape (3,)
        Bins per axis (:func:`cell_list_bins`).
    cutoff : float
        Centre distance [length]; pairs at exactly ``cutoff`` are left out.
    include_self_images : bool
        Also pairs ``(i, i)`` of a sphere with its own images (one of each ``+-n``).
    skip : ndarray of bool, shape (N,)
        Drop the pairs of two skipped spheres (e.g. two fixed ones).

    Returns
    -------
    i, j : ndarray of int64, shape (K,)
        ``i <= j``.
    r_vec : ndarray, shape (K, 3)
        ``x_i - x_j + image * lengths`` [length].
    image : ndarray of int64, shape (K, 3)
        Lattice vector of each pair (zeros in free space).
    """
    n = pos.shape[0]
    cell_of = np.empty(n, np.int64)
    for i in range(n):
        c = 0
        for a in range(3):
            c = c * nbins[a] + bin_of(pos[i, a], lengths[a], nbins[a])
        cell_of[i] = c
    return _search(pos, lengths, np.bool_(True), cutoff, include_self_images, skip, nbins,
                   cell_of)


@njit(cache=True)
def _pairs_free_cells(pos, cutoff, max_cells, skip):
    """Pairs ``i < j`` closer than ``cutoff`` in free space: bins over the bounding box
    (at least ``cutoff`` wide, coarsened to at most ``max_cells``)."""
    n = pos.shape[0]
    lo_x = np.zeros(3)
    hi_x = np.zeros(3)
    if n > 0:
        for a in range(3):
            lo_x[a] = pos[0, a]
            hi_x[a] = pos[0, a]
        for k in range(n):
            for a in range(3):
                lo_x[a] = min(lo_x[a], pos[k, a])
                hi_x[a] = max(hi_x[a], pos[k, a])
    nb = np.ones(3, np.int64)
    h = cutoff
    while True:
        for a in range(3):
            nb[a] = int((hi_x[a] - lo_x[a]) / h) + 1
        if nb[0] * nb[1] * nb[2] <= max_cells:
            break
        h *= 2.0
    cell_of = np.empty(n, np.int64)
    for i in range(n):
        c = 0
        for a in range(3):
            b = int((pos[i, a] - lo_x[a]) / h)
            c = c * nb[a] + min(max(b, 0), nb[a] - 1)
        cell_of[i] = c
    return _search(pos, np.ones(3), np.bool_(False), cutoff, np.bool_(False), skip, nb, cell_of)


@njit(cache=True)
def neighbour_pairs_kernel(pos, lengths, periodic, cutoff, include_self_images, skip,
                           max_cells):
    """Pairs within ``cutoff`` over all images, each found once, by a cell list.

    Periodic: :func:`pairs_cell_list` where an axis has at least 3 bins (coarsened to at
    most ``max_cells``), else :func:`pairs_all`.  Free space: a cell list over the bounding
    box (self images do not exist).  Same set, same ``r_vec`` and ``image`` as
    :func:`pairs_all`; the order depends on the bins (a pair's images stay together, in
    lexicographic order).

    Parameters
    ----------
    pos : ndarray, shape (N, 3)
        Centres [length], float64, unwrapped allowed.
    lengths : ndarray, shape (3,)
        Periods [length] (ignored, e.g. ones, in free space).
    periodic : bool
        Periodic cell (else free space).
    cutoff : float
        Centre distance [length]; pairs at exactly ``cutoff`` are left out.
    include_self_images : bool
        Also pairs ``(i, i)`` of a sphere with its own images (one of each ``+-n``).
    skip : ndarray of bool, shape (N,)
        Drop the pairs of two skipped spheres (e.g. two fixed ones).
    max_cells : int
        Most bins of the cell list.

    Returns
    -------
    i, j : ndarray of int64, shape (K,)
        ``i <= j``.
    r_vec : ndarray, shape (K, 3)
        ``x_i - x_j + image * lengths`` [length].
    image : ndarray of int64, shape (K, 3)
        Lattice vector of each pair (zeros in free space).
    """
    if not periodic:
        return _pairs_free_cells(pos, cutoff, max_cells, skip)
    nb = np.ones(3, np.int64)
    for a in range(3):
        q = int(math.floor(lengths[a] / cutoff))
        nb[a] = q if q >= 3 else 1
    while nb[0] * nb[1] * nb[2] > max_cells and max(nb[0], nb[1], nb[2]) > 1:
        a = 0
        for b in range(1, 3):
            if nb[b] > nb[a]:
                a = b
        nb[a] = nb[a] // 2 if nb[a] // 2 >= 3 else 1
    if max(nb[0], nb[1], nb[2]) >= 3:
        return pairs_cell_list(pos, lengths, cutoff, nb, include_self_images, skip)
    return pairs_all(pos, lengths, periodic, cutoff, include_self_images, skip)


def neighbour_pairs(positions, cell, cutoff, *, self_images=True, skip=None):
    """All sphere pairs (periodic images included) with centre distance below ``cutoff``.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Centres; unwrapped allowed.
    cell : array_like, shape (3,), or None
        Orthorhombic periodic lengths, or ``None`` for free space.
    cutoff : float
        Centre–centre distance.
    self_images : bool
        Also return pairs of a sphere with its own periodic images (``i == j``); only
        one of each ``+-n`` image pair is returned.
    skip : array_like of bool, shape (N,), optional
        Drop the pairs of two skipped spheres.

    Returns
    -------
    i, j : ndarray of int, shape (K,)
        ``i <= j``.
    r_vec : ndarray, shape (K, 3)
        ``x_i - x_j + image * cell``.
    image : ndarray of int, shape (K, 3)
        The lattice vector of each pair (zeros in free space).

    Periodic cells with a side of at least three cutoffs use a cell list (``O(N)``
    candidates; short sides keep the explicit image loop) from
    :data:`CELL_LIST_MIN_SPHERES` spheres on; otherwise all pairs are tried.  The pairs
    come in a different order but are the same set.
    """
    pos = np.ascontiguousarray(positions, dtype=float)
    skip = (np.zeros(pos.shape[0], np.bool_) if skip is None
            else np.ascontiguousarray(skip, dtype=np.bool_))
    if cell is None:
        return pairs_all(pos, np.ones(3), False, float(cutoff), False, skip)
    lengths = np.asarray(cell, float)
    bins = cell_list_bins(lengths, cutoff)
    if pos.shape[0] >= CELL_LIST_MIN_SPHERES and bins.max() >= 3:
        return pairs_cell_list(pos, lengths, float(cutoff), bins, bool(self_images), skip)
    return pairs_all(pos, lengths, True, float(cutoff), bool(self_images), skip)
