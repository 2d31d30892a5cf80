"""Input checks shared by the hydrodynamic entry points (clear errors, never a silent NaN)."""
from __future__ import annotations

import numpy as np

from .pairs import pairs_within

DEFAULT_OVERLAP_TOL = 1e-6
"""Largest overlap ``2 - r`` [a] accepted by the hydrodynamics (regularized RPY there)."""


def check_positions(positions):
    """Return ``positions`` as a float ``(N, 3)`` array or raise ``ValueError``."""
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {pos.shape}")
    if pos.shape[0] == 0:
        raise ValueError("no spheres: positions is empty")
    bad = ~np.isfinite(pos).all(axis=1)
    if bad.any():
        raise ValueError(f"non-finite positions for spheres {np.flatnonzero(bad)[:10].tolist()}")
    return np.ascontiguousarray(pos)


def check_cell(cell):
    """Return the orthorhombic lengths ``(3,)`` or ``None``; raise on bad cells."""
    if cell is None:
        return None
    c = np.asarray(cell, dtype=float)
    if c.shape == (3, 3):
        off = c - np.diag(np.diag(c))
        if np.abs(off).max() > 1e-12 * np.abs(c).max():
            raise ValueError("only orthorhombic cells are supported; got a cell with "
                             "off-diagonal entries:\n" + str(c))
        c = np.diag(c).copy()
    if c.shape != (3,):
        raise ValueError(f"cell must be (Lx, Ly, Lz) or a diagonal 3x3 matrix, got shape {c.shape}")
    if not np.isfinite(c).all():
        raise ValueError(f"cell lengths must be finite, got {c.tolist()}")
    if (c < 2.0 - 1e-12).any():
        raise ValueError(f"periodic lengths {c.tolist()} [a]: each must be at least one "
                         "sphere diameter (2 a), or a sphere would overlap its own image")
    return c


def check_overlaps(positions, cell, tol=DEFAULT_OVERLAP_TOL):
    """Raise ``ValueError`` naming the worst overlapping pair if any overlap exceeds ``tol``.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
    cell : ndarray, shape (3,) or None
    tol : float
        Accepted overlap ``2 - r`` [a].
    """
    ii, jj, rv = pairs_within(positions, cell, 2.0 - tol, self_images=False)
    if ii.size:
        raise_overlaps(ii, jj, np.sqrt(np.einsum("ij,ij->i", rv, rv)), tol)


def raise_overlaps(ii, jj, r, tol=DEFAULT_OVERLAP_TOL):
    """Raise the error of :func:`check_overlaps` if any of the given pairs overlaps.

    For callers that already hold a pair list covering contact (the lubrication pairs).

    Parameters
    ----------
    ii, jj : ndarray of int, shape (K,)
        Pairs (``i != j``).
    r : ndarray, shape (K,)
        Their centre distances [a].
    tol : float
        Accepted overlap ``2 - r`` [a].
    """
    bad = np.flatnonzero(r < 2.0 - tol)
    if bad.size:
        k = bad[int(np.argmin(r[bad]))]
        raise ValueError(
            f"{bad.size} overlapping sphere pair(s); worst: spheres {ii[k]} and {jj[k]} at "
            f"centre distance {r[k]:.6g} a (overlap {2.0 - r[k]:.3g} a > tolerance {tol:g} a). "
            "Separate them first, e.g. with ase_fluidbed.scenes.relax_overlaps.")
