"""Pair distribution functions that are correct in the thin periodic cell.

Why not ``MDAnalysis.analysis.rdf.InterRDF``: it uses the 3D minimum image, valid only
for ``r < min(L)/2``.  In the quasi-2D cell ``(34, 2, 100)`` that is ``r < 1`` -- less
than a contact distance.  Here:

* :func:`rdf_planar` -- for planar scenes (every sphere at the same ``y``): pairs by
  their in-plane ``(x, z)`` separation under the 2D minimum image, normalised by the 2D
  ideal-gas shell area, valid up to ``min(Lx, Lz) / 2`` (17 in that cell);
* :func:`rdf_3d` -- for 3D scenes: pairs counted over *all* periodic images within
  ``r_max``, so any ``r_max`` is correct (it reduces to the minimum image when
  ``r_max <= min(L)/2``), normalised by the 3D shell volume.

Normalisation (both): ``g(r_k) = counts_k / (F * N (N-1) / (2 V) * shell_k)`` with
``counts_k`` the unordered pairs ``i < j`` (images of a sphere with itself are not
counted), ``V`` the cell area (2D) or volume (3D), ``F`` the frames.  For an ideal gas
of ``N`` points this has expectation exactly 1 at every ``r`` (the ``N - 1`` removes the
usual finite-size bias ``(N-1)/N``).  ``sigma`` is the standard error of the mean over
frames (for one frame: the Poisson error ``sqrt(counts) / expected``, which
underestimates once images of one pair are summed); frames of a real run are correlated
in time, so it is a lower bound there.

The kernels take plain arrays (positions ``(F, N, 3)`` or ``(N, 3)`` in units of ``a``,
box lengths ``(3,)``); :func:`pair_distribution` is the glue for Atoms, frame lists,
H5MD files and MDAnalysis Universes.
"""
from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np
from numba import njit

from ..geometry.periodic import is_planar as _is_planar
from ..geometry.periodic import minimum_image


class RDF(NamedTuple):
    """Result of a pair distribution computation."""

    r: np.ndarray
    """(nbins,) bin centres, units ``a``."""
    g: np.ndarray
    """(nbins,) pair distribution function."""
    sigma: np.ndarray
    """(nbins,) standard error of ``g`` (frame-to-frame; Poisson for one frame)."""
    counts: np.ndarray
    """(nbins,) number of pairs (summed over frames) in each bin."""


# ---------------------------------------------------------------------------- kernel
@njit(cache=True)
def _pair_counts(x, box, n_images, r_max, nbins, counts):
    """Add to ``counts`` the pairs i<j of ``x`` (N, 3) closer than r_max, all images.

    ``box`` (3,) periodic lengths (``inf`` for a non-periodic direction); ``n_images``
    (3,) how many images each side to visit after the minimum image (0 when
    ``r_max <= L/2``: then the minimum image is the only candidate).
    """
    n = x.shape[0]
    r2max = r_max * r_max
    inv_dr = nbins / r_max
    for i in range(n):
        for j in range(i + 1, n):
            d0 = x[j, 0] - x[i, 0]
            d1 = x[j, 1] - x[i, 1]
            d2 = x[j, 2] - x[i, 2]
            if np.isfinite(box[0]):
                d0 = minimum_image(d0, box[0])
            if np.isfinite(box[1]):
                d1 = minimum_image(d1, box[1])
            if np.isfinite(box[2]):
                d2 = minimum_image(d2, box[2])
            for a in range(-n_images[0], n_images[0] + 1):
                e0 = d0 + a * box[0] if a != 0 else d0
                for b in range(-n_images[1], n_images[1] + 1):
                    e1 = d1 + b * box[1] if b != 0 else d1
                    for c in range(-n_images[2], n_images[2] + 1):
                        e2 = d2 + c * box[2] if c != 0 else d2
                        r2 = e0 * e0 + e1 * e1 + e2 * e2
                        if r2 < r2max:
                            k = int(np.sqrt(r2) * inv_dr)
                            if k < nbins:
                                counts[k] += 1


def pair_counts(points, box, r_max, nbins, per_frame=False):
    """Histogram of pair distances over all periodic images (array kernel).

    Parameters
    ----------
    points : ndarray, shape (F, N, D) or (N, D), D in {2, 3}
        Coordinates, units ``a`` (any wrapping).
    box : array_like, shape (D,)
        Periodic lengths; ``inf`` marks a non-periodic direction.
    r_max : float
        Largest distance, units ``a``.
    nbins : int
        Number of equal bins on ``[0, r_max)``.
    per_frame : bool
        Return one histogram per frame instead of the sum.

    Returns
    -------
    counts : ndarray of int64, shape (nbins,) or (F, nbins)
        Unordered pairs ``i < j`` (summed over frames unless ``per_frame``);
        self-images excluded.
    """
    p = np.asarray(points, float)
    if p.ndim == 2:
        p = p[None]
    if p.ndim != 3 or p.shape[2] not in (2, 3):
        raise ValueError(f"points must have shape (F, N, D) or (N, D) with D = 2 or 3, "
                         f"got {np.shape(points)}")
    d = p.shape[2]
    box = np.asarray(box, float).reshape(d)
    if r_max <= 0 or nbins < 1:
        raise ValueError(f"need r_max > 0 and nbins >= 1, got {r_max}, {nbins}")
    if np.any(box <= 0):
        raise ValueError(f"box lengths must be positive, got {box}")
    box3 = np.full(3, np.inf)
    box3[:d] = box
    # images to visit beyond the minimum one: |d + nL| < r_max with |d| <= L/2 needs
    # |n| < r_max/L + 1/2
    n_img = np.array([0 if (not np.isfinite(L) or r_max <= L / 2) else
                      int(np.ceil(r_max / L + 0.5)) for L in box3], np.int64)
    x3 = np.zeros((p.shape[0], p.shape[1], 3))
    x3[:, :, :d] = p
    counts = np.zeros((p.shape[0], int(nbins)), np.int64)
    for f in range(p.shape[0]):
        _pair_counts(x3[f], box3, n_img, float(r_max), int(nbins), counts[f])
    return counts if per_frame else counts.sum(axis=0)


def _normalise(per_frame, n_points, measure, r_max, dim):
    n_frames = per_frame.shape[0]
    counts = per_frame.sum(axis=0)
    edges = np.linspace(0.0, r_max, len(counts) + 1)
    if dim == 2:
        shell = np.pi * np.diff(edges ** 2)
    else:
        shell = 4.0 / 3.0 * np.pi * np.diff(edges ** 3)
    if n_points < 2:
        raise ValueError(f"need at least 2 spheres for a pair distribution, got {n_points}")
    per_pair = 0.5 * n_points * (n_points - 1) / measure * shell
    g = counts / (n_frames * per_pair)
    if n_frames >= 2:
        # standard error of the frame mean: valid also when image sums make the counts
        # of one frame correlated (a pair seen through many images is not Poisson)
        sigma = np.std(per_frame / per_pair, axis=0, ddof=1) / np.sqrt(n_frames)
    else:
        sigma = np.sqrt(counts) / per_pair
    return RDF(0.5 * (edges[1:] + edges[:-1]), g, sigma, counts)


def rdf_planar(positions, box, *, r_max=None, nbins=100, axes=(0, 2)):
    """In-plane pair distribution ``g(r)`` of a planar (quasi-2D) scene.

    Parameters
    ----------
    positions : ndarray, shape (F, N, 3) or (N, 3)
        Sphere centres, units ``a``; only the in-plane components ``axes`` are used
        (all spheres are meant to share the out-of-plane coordinate).
    box : array_like, shape (3,)
        Periodic lengths ``(Lx, Ly, Lz)``, units ``a``.
    r_max : float, optional
        Largest distance (default and maximum ``min(L_axes) / 2``: 2D minimum image).
    nbins : int
        Number of bins on ``[0, r_max)``.
    axes : tuple of int
        The two in-plane axes (default ``(0, 2)``: x and z).

    Returns
    -------
    RDF
        ``r`` (nbins,) bin centres [a], ``g`` (nbins,), ``sigma`` (nbins,), ``counts``.

    Raises
    ------
    ValueError
        ``r_max`` beyond the 2D minimum-image range, bad shapes, fewer than 2 spheres.
    """
    p = np.asarray(positions, float)
    if p.ndim == 2:
        p = p[None]
    box = np.asarray(box, float).reshape(3)
    ax = list(axes)
    lim = 0.5 * float(min(box[ax]))
    r_max = lim if r_max is None else float(r_max)
    if r_max > lim * (1 + 1e-12):
        raise ValueError(f"r_max={r_max} exceeds the 2D minimum-image limit "
                         f"min(L)/2 = {lim} of the in-plane box {box[ax].tolist()}")
    counts = pair_counts(p[:, :, ax], box[ax], r_max, nbins, per_frame=True)
    return _normalise(counts, p.shape[1], float(np.prod(box[ax])), r_max, 2)


def rdf_3d(positions, box, *, r_max=None, nbins=100):
    """3D pair distribution ``g(r)``, all periodic images (any ``r_max`` is valid).

    Parameters
    ----------
    positions : ndarray, shape (F, N, 3) or (N, 3)
        Sphere centres, units ``a``.
    box : array_like, shape (3,)
        Periodic lengths ``(Lx, Ly, Lz)``, units ``a``.
    r_max : float, optional
        Largest distance (default ``min(L) / 2``).
    nbins : int
        Number of bins on ``[0, r_max)``.

    Returns
    -------
    RDF
        ``r`` (nbins,) bin centres [a], ``g`` (nbins,), ``sigma`` (nbins,), ``counts``.
    """
    p = np.asarray(positions, float)
    if p.ndim == 2:
        p = p[None]
    box = np.asarray(box, float).reshape(3)
    r_max = 0.5 * float(box.min()) if r_max is None else float(r_max)
    counts = pair_counts(p, box, r_max, nbins, per_frame=True)
    return _normalise(counts, p.shape[1], float(np.prod(box)), r_max, 3)


def is_planar(positions, axis=1, atol=1e-6):
    """True if all spheres share one coordinate along ``axis`` (default y).

    :func:`ase_fluidbed.geometry.is_planar` with an absolute tolerance only: positions
    read back from files (single precision in other programs' formats) carry absolute
    round-off, not the relative one of the solver's own test.

    Parameters
    ----------
    positions : ndarray, shape (N, 3) or (F, N, 3)
    axis : int
    atol : float
        Tolerance, units ``a``.
    """
    return _is_planar(positions, axis, atol=atol, rtol=0.0)


# ---------------------------------------------------------------------------- glue
def _positions_box_mask(source, index):
    """(F, N, 3) positions, (3,) box, (N,) fixed mask from any supported source."""
    from ase import Atoms

    from ..io import frame_arrays

    if isinstance(source, (str, os.PathLike)):
        from ..io.h5md import read_h5md
        source = read_h5md(source, index=slice(None) if index is None else index)
        index = None
    if hasattr(source, "trajectory") and hasattr(source, "atoms"):   # MDAnalysis Universe
        u = source
        sl = slice(None) if index is None else index
        pos, boxes = [], []
        for ts in u.trajectory[sl]:
            pos.append(u.atoms.positions.astype(float))
            if ts.dimensions is None:
                raise ValueError("the Universe has no periodic box; g(r) needs one")
            boxes.append(np.asarray(ts.dimensions[:3], float))
        fixed = (np.asarray(u.atoms.types) == "fixed") if hasattr(u.atoms, "types") \
            else np.zeros(u.atoms.n_atoms, bool)
        box = boxes[0]
    else:
        frames = [source] if isinstance(source, Atoms) else list(source)
        if index is not None:
            frames = frames[index] if isinstance(index, slice) else [frames[index]]
        arrs = [frame_arrays(a) for a in frames]
        if arrs[0]["box"] is None:
            raise ValueError("free-space scene: g(r) needs a periodic cell to normalise by")
        pos = [a["positions"] for a in arrs]
        boxes = [a["box"] for a in arrs]
        fixed = arrs[0]["fixed"]
        box = boxes[0]
    if any(not np.allclose(b, box) for b in boxes):
        raise ValueError("the box changes between frames; compute g(r) frame by frame")
    return np.stack(pos), box, fixed


def pair_distribution(source, *, kind="auto", select="all", r_max=None, nbins=100,
                      index=None):
    """``g(r)`` of a run or configuration, planar or 3D as the scene requires.

    Parameters
    ----------
    source : ase.Atoms, sequence of ase.Atoms, str/PathLike (H5MD) or MDAnalysis.Universe
        Periodic scene(s); the box must be the same in every frame.
    kind : {"auto", "planar", "3d"}
        ``"auto"``: planar if every selected sphere shares one ``y`` in every frame.
    select : {"all", "mobile", "fixed"}
        Which spheres enter (pairs within the selection; density of the selection).
    r_max : float, optional
        See :func:`rdf_planar` / :func:`rdf_3d`.
    nbins : int
    index : int or slice, optional
        Frames to use (default all).

    Returns
    -------
    RDF
    """
    pos, box, fixed = _positions_box_mask(source, index)
    mask = {"all": np.ones(len(fixed), bool), "mobile": ~fixed, "fixed": fixed}.get(select)
    if mask is None:
        raise ValueError(f"select must be 'all', 'mobile' or 'fixed', got {select!r}")
    pos = pos[:, mask]
    if kind == "auto":
        kind = "planar" if all(is_planar(p) for p in pos) else "3d"
    if kind == "planar":
        return rdf_planar(pos, box, r_max=r_max, nbins=nbins)
    if kind == "3d":
        return rdf_3d(pos, box, r_max=r_max, nbins=nbins)
    raise ValueError(f"kind must be 'auto', 'planar' or '3d', got {kind!r}")
