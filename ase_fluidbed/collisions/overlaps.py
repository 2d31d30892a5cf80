"""The overlap projection: push overlapping pairs to contact along their line of centres.

One Gauss-Seidel projection of positions, used at the end of a collision step (scheme
step 5) and by :func:`ase_fluidbed.scenes.relax_overlaps` to separate an overlapping
starting configuration.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .contact import _unit_normal
from .neighbours import _build_pairs
from .state import Candidates

_MAX_PROJECTION_SWEEPS = 20000


@njit(cache=True)
def _max_overlap(X, pi, pj, S, C):
    """Largest ``C - |x_j - x_i + S|`` over the pairs [a] (0 if none overlaps)."""
    mo = 0.0
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        dx = X[j, 0] - X[i, 0] + S[p, 0]
        dy = X[j, 1] - X[i, 1] + S[p, 1]
        dz = X[j, 2] - X[i, 2] + S[p, 2]
        ov = C - math.sqrt(dx * dx + dy * dy + dz * dz)
        if ov > mo:
            mo = ov
    return mo


@njit(cache=True)
def _project_overlaps(X, wgt, fixed, L, periodic, C, tol, max_sweeps, cand):
    """Gauss-Seidel projection of positions ``X`` (in place) from the pairs ``cand``.

    Each overlapping pair is pushed to contact along ``n``, the correction shared by the
    weights ``wgt`` (0: the sphere does not move).  Stops when no overlap exceeds
    ``tol / 2``; rebuilds its pair list when a sphere has moved more than ``skin / 2``
    from where it was built.  Returns ``(max_overlap, sweeps)``.
    """
    N = X.shape[0]
    pi = cand.i
    pj = cand.j
    S = cand.shift
    Pb = cand.built_at
    skin = cand.skin
    half = 0.5 * skin
    for sweep in range(max_sweeps):
        # pairs are valid while every sphere stays within skin/2 of its build position
        rebuild = False
        for k in range(N):
            ex = X[k, 0] - Pb[k, 0]
            ey = X[k, 1] - Pb[k, 1]
            ez = X[k, 2] - Pb[k, 2]
            if ex * ex + ey * ey + ez * ez > half * half:
                rebuild = True
                break
        if rebuild:
            mo = _max_overlap(X, pi, pj, S, C)
            skin = max(0.05 * C, 4.0 * mo)
            half = 0.5 * skin
            pi, pj, S = _build_pairs(X, np.bool_(True), fixed, L, periodic, C + skin)
            Pb = X.copy()
        maxov = 0.0
        for p in range(pi.shape[0]):
            i = pi[p]
            j = pj[p]
            dx = X[j, 0] - X[i, 0] + S[p, 0]
            dy = X[j, 1] - X[i, 1] + S[p, 1]
            dz = X[j, 2] - X[i, 2] + S[p, 2]
            nx, ny, nz, dist = _unit_normal(dx, dy, dz)
            ov = C - dist
            if ov <= 0.0:
                continue
            if ov > maxov:
                maxov = ov
            dl = ov / (wgt[i] + wgt[j])
            X[i, 0] -= wgt[i] * dl * nx
            X[i, 1] -= wgt[i] * dl * ny
            X[i, 2] -= wgt[i] * dl * nz
            X[j, 0] += wgt[j] * dl * nx
            X[j, 1] += wgt[j] * dl * ny
            X[j, 2] += wgt[j] * dl * nz
        if maxov <= 0.5 * tol:
            return _max_overlap(X, pi, pj, S, C), sweep + 1
    return _max_overlap(X, pi, pj, S, C), max_sweeps


@njit(cache=True)
def _relax(X, fixed, L, periodic, C, tol, max_sweeps):
    """:func:`_project_overlaps` from scratch: unit weights, fixed spheres stay."""
    N = X.shape[0]
    wgt = np.empty(N)
    for k in range(N):
        wgt[k] = 0.0 if fixed[k] else 1.0
    pi, pj, S = _build_pairs(X, np.bool_(True), fixed, L, periodic, C)
    skin = max(0.05 * C, 4.0 * _max_overlap(X, pi, pj, S, C))
    pi, pj, S = _build_pairs(X, np.bool_(True), fixed, L, periodic, C + skin)
    return _project_overlaps(X, wgt, fixed, L, periodic, C, tol, max_sweeps,
                             Candidates(pi, pj, S, X.copy(), skin))


def project_overlaps(positions, cell, fixed, *, contact=2.0, tol=1e-9,
                     max_sweeps=_MAX_PROJECTION_SWEEPS):
    """Push overlapping spheres apart along their lines of centres; fixed spheres stay.

    Projected Gauss-Seidel over all pairs and periodic images: each overlapping pair is
    moved to contact (a mobile pair half each way, a mobile sphere off a fixed one all
    the way) until no overlap exceeds ``tol / 2``.  Pairs of two fixed spheres are left
    as they are.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Centres [a], unwrapped allowed; float64, C-contiguous (validated by the caller).
    cell : ndarray, shape (3,), or None
        Orthorhombic periodic lengths [a], each ``>= contact``, or ``None``.
    fixed : ndarray of bool, shape (N,)
    contact : float
        Contact distance [a].
    tol : float
        Overlap [a] the result may keep, ``> 0``.
    max_sweeps : int
        Sweeps over the pairs before giving up.

    Returns
    -------
    positions : ndarray, shape (N, 3)
        Projected centres [a] (a new array).
    max_overlap : float
        Largest remaining overlap [a] (``<= tol / 2`` unless the sweeps ran out).
    sweeps : int
    """
    X = np.array(positions, dtype=np.float64, order="C")
    L = np.ones(3) if cell is None else np.ascontiguousarray(cell, dtype=np.float64)
    fixed = np.ascontiguousarray(fixed, dtype=np.bool_)
    mo, sweeps = _relax(X, fixed, L, cell is not None, float(contact), float(tol),
                        int(max_sweeps))
    return X, float(mo), int(sweeps)
