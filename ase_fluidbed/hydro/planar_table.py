"""Tabulated periodic pair mobility for planar scenes (all spheres at one ``y``).

In a planar scene every pair has ``dy = 0``, so the Ewald-summed pair tensor depends
only on the in-plane displacement ``(dx, dz)``.  Its ``(x, z)`` block minus the direct
``n = 0`` RPY term,

    T(dx, dz) = M_Ewald(dx, 0, dz) - M_RPY(dx, 0, dz),

is smooth over the whole cell (its nearest singularities are the images at
``dy = +-Ly``, at distance ``>= Ly >= 2``), so it is tabulated once per cell on a grid over
``[0, Lx/2] x [0, Lz/2]`` and interpolated per pair with 4x4-point Lagrange (bicubic)
interpolation, error ``O(h^4)``; ``T_xx, T_zz`` are even and ``T_xz`` odd in each of
``dx, dz``, which maps any displacement into the tabulated quadrant.  The table is
built from the same Ewald sum as :func:`ase_fluidbed.hydro.ewald.periodic_mobility`
(Beenakker 1986), so the only extra error is the interpolation error, controlled by
the grid spacing ``spacing`` [a] and measured in ``benchmarks/bench_hydro.py``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numba as nb
import numpy as np

from ..geometry.periodic import image_range, minimum_image_scaled
from .ewald import _kvectors, ewald_parameters, real_space_fg, reciprocal_weight, self_mobility
from .iterative import mirror_upper
from .rpy import rpy_fg, rpy_fg_nonoverlap

DEFAULT_SPACING = 0.1


@nb.njit(cache=True, parallel=True)
def _real_space_displacements(d, lengths, xi, rc):
    """Real-space Ewald sum ``(x, z)`` blocks for displacements ``d`` (P, 3), n=0 included."""
    p = d.shape[0]
    out = np.zeros((p, 3))  # xx, xz, zz
    rc2 = rc * rc
    for q in nb.prange(p):
        rx, ry, rz = d[q, 0], d[q, 1], d[q, 2]
        # the direct image n = 0 always (the table needs it below the cutoff too)
        lo0, hi0 = image_range(rx, lengths[0], rc)
        lo1, hi1 = image_range(ry, lengths[1], rc)
        lo2, hi2 = image_range(rz, lengths[2], rc)
        lo0, hi0 = min(0, lo0), max(0, hi0)
        lo1, hi1 = min(0, lo1), max(0, hi1)
        lo2, hi2 = min(0, lo2), max(0, hi2)
        sxx = 0.0
        sxz = 0.0
        szz = 0.0
        for n0 in range(lo0, hi0 + 1):
            vx = rx + n0 * lengths[0]
            for n1 in range(lo1, hi1 + 1):
                vy = ry + n1 * lengths[1]
                for n2 in range(lo2, hi2 + 1):
                    vz = rz + n2 * lengths[2]
                    r2 = vx * vx + vy * vy + vz * vz
                    direct = n0 == 0 and n1 == 0 and n2 == 0
                    if r2 == 0.0 or (r2 >= rc2 and not direct):
                        continue
                    r = math.sqrt(r2)
                    f = 0.0
                    g = 0.0
                    if r2 < rc2:
                        f, g = real_space_fg(r, xi)
                    if direct:
                        # remove the direct term (also beyond r_cut): it is added back
                        # per pair, exactly
                        fr, gr = rpy_fg_nonoverlap(r)
                        f -= fr
                        g -= gr
                    g /= r2
                    sxx += f + g * vx * vx
                    sxz += g * vx * vz
                    szz += f + g * vz * vz
        out[q, 0] = sxx
        out[q, 1] = sxz
        out[q, 2] = szz
    return out


@dataclass(frozen=True)
class PlanarTable:
    """Grid of the smooth part ``T`` of the planar periodic pair mobility.

    Attributes
    ----------
    values : ndarray, shape (nx + 3, nz + 3, 3)
        ``T_xx, T_xz, T_zz`` [1/(6 pi mu a)] on nodes ``x_i = (i - 1) hx``,
        ``z_j = (j - 1) hz`` (one padding node beyond each end for the 4-point stencil).
        The three components of a node are adjacent: a 4 x 4 stencil reads 4 runs of 12
        numbers (8 cache lines) instead of 12 runs of 4.
    hx, hz : float
        Grid spacings [a]; ``nx hx = Lx/2``, ``nz hz = Lz/2``.
    self_xx, self_zz : float
        Self block of ``M`` (self term plus own images) [1/(6 pi mu a)].
    """

    values: np.ndarray
    hx: float
    hz: float
    self_xx: float
    self_zz: float
    cell: tuple
    tol: float
    spacing: float


@lru_cache(maxsize=8)
def planar_table(cell, tol=1e-10, spacing=DEFAULT_SPACING):
    """Build (once per cell, tolerance and spacing) the :class:`PlanarTable`.

    Parameters
    ----------
    cell : tuple of float
        ``(Lx, Ly, Lz)`` [a]; ``Lx, Lz >= 4`` (smaller periods put an image of the
        partner within contact, which the table does not regularize).
    tol : float
        Ewald accuracy of the tabulated values.
    spacing : float
        Largest grid spacing [a].
    """
    lengths = np.asarray(cell, float)
    if lengths[0] < 4.0 or lengths[2] < 4.0:
        raise ValueError("the planar table needs Lx, Lz >= 4 a; use far_field='ewald'")
    if not spacing > 0:
        raise ValueError(f"table spacing must be positive, got {spacing!r}")
    params = ewald_parameters(tuple(map(float, cell)), float(tol), None)
    nx = max(2, int(math.ceil(lengths[0] / 2 / spacing)))
    nz = max(2, int(math.ceil(lengths[2] / 2 / spacing)))
    hx, hz = lengths[0] / 2 / nx, lengths[2] / 2 / nz
    gx = (np.arange(nx + 3) - 1) * hx
    gz = (np.arange(nz + 3) - 1) * hz
    X, Z = np.meshgrid(gx, gz, indexing="ij")
    d = np.stack([X.ravel(), np.zeros(X.size), Z.ravel()], axis=1)
    vals = _real_space_displacements(d, lengths, params.xi, params.r_cut)
    k = _kvectors(params.cell, params.k_cut)
    if k.shape[0]:
        k2 = np.einsum("ij,ij->i", k, k)
        m = 2.0 * reciprocal_weight(k2, params.xi, float(np.prod(lengths)))
        w = np.stack([m * (1 - k[:, 0] ** 2 / k2), -m * k[:, 0] * k[:, 2] / k2,
                      m * (1 - k[:, 2] ** 2 / k2)], axis=1)
        for start in range(0, d.shape[0], 8192):  # bounded memory for fine grids
            ph = np.cos(d[start:start + 8192] @ k.T)
            vals[start:start + 8192] += ph @ w
    # self block: self term + real-space images of itself + reciprocal at r = 0
    self_real = _real_space_displacements(np.zeros((1, 3)), lengths, params.xi, params.r_cut)[0]
    s0 = self_mobility(params.xi)
    self_xx = s0 + self_real[0]
    self_zz = s0 + self_real[2]
    if k.shape[0]:
        self_xx += float(np.sum(m * (1 - k[:, 0] ** 2 / k2)))
        self_zz += float(np.sum(m * (1 - k[:, 2] ** 2 / k2)))
    values = np.ascontiguousarray(vals.reshape(nx + 3, nz + 3, 3))
    values.setflags(write=False)
    return PlanarTable(values, hx, hz, float(self_xx), float(self_zz),
                       tuple(map(float, cell)), float(tol), float(spacing))


@nb.njit(cache=True, inline="always")
def _lagrange4(t, w):
    w[0] = -t * (t - 1.0) * (t - 2.0) / 6.0
    w[1] = (t + 1.0) * (t - 1.0) * (t - 2.0) / 2.0
    w[2] = -(t + 1.0) * t * (t - 2.0) / 2.0
    w[3] = (t + 1.0) * t * (t - 1.0) / 6.0


@nb.njit(cache=True, parallel=True)
def _planar_mobility_from_table(pos, lengths, values, hx, hz, self_xx, self_zz, out):
    """Fill the upper block triangle (``i <= j``) of ``out`` (N, 2, N, 2).

    Only the upper triangle: its writes run along rows, where the mirrored writes of
    a full matrix stride down columns (about half of the build's time, out of cache,
    for the paper's bed); the inversion reads only this triangle.
    """
    n = pos.shape[0]
    nxg = values.shape[0] - 3
    nzg = values.shape[1] - 3
    ilx, ilz = 1.0 / lengths[0], 1.0 / lengths[2]
    ihx, ihz = 1.0 / hx, 1.0 / hz
    half = (n + 1) // 2
    for t in nb.prange(half):
        wx = np.empty(4)
        wz = np.empty(4)
        tt = np.int64(t)
        for which in range(2):
            # rows t and n-1-t together: every thread gets the same amount of the triangle
            i = tt if which == 0 else n - 1 - tt
            if which == 1 and i == tt:
                break
            out[i, 0, i, 0] = self_xx
            out[i, 1, i, 1] = self_zz
            out[i, 0, i, 1] = 0.0
            out[i, 1, i, 0] = 0.0
            xi = pos[i, 0]
            zi = pos[i, 2]
            for j in range(i + 1, n):
                dx = xi - pos[j, 0]
                dz = zi - pos[j, 2]
                dx = minimum_image_scaled(dx, lengths[0], ilx)
                dz = minimum_image_scaled(dz, lengths[2], ilz)
                # T_xx, T_zz even and T_xz odd in dx and in dz: read the (|dx|, |dz|) quadrant
                sgn = 1.0 if (dx < 0.0) == (dz < 0.0) else -1.0
                fx = abs(dx) * ihx
                fz = abs(dz) * ihz
                ix = min(int(fx), nxg - 1)
                iz = min(int(fz), nzg - 1)
                _lagrange4(fx - ix, wx)
                _lagrange4(fz - iz, wz)
                txx = 0.0
                txz = 0.0
                tzz = 0.0
                for a in range(4):
                    sxx = 0.0
                    sxz = 0.0
                    szz = 0.0
                    for b in range(4):
                        sxx += wz[b] * values[ix + a, iz + b, 0]
                        sxz += wz[b] * values[ix + a, iz + b, 1]
                        szz += wz[b] * values[ix + a, iz + b, 2]
                    txx += wx[a] * sxx
                    txz += wx[a] * sxz
                    tzz += wx[a] * szz
                txz *= sgn
                # the direct n = 0 term, exact (regularized if overlapping)
                r2 = dx * dx + dz * dz
                r = math.sqrt(r2)
                f, g = rpy_fg(r)
                g /= r2
                out[i, 0, j, 0] = txx + f + g * dx * dx
                mxz = txz + g * dx * dz
                out[i, 0, j, 1] = mxz
                out[i, 1, j, 0] = mxz
                out[i, 1, j, 1] = tzz + f + g * dz * dz


def planar_periodic_mobility(positions, cell, *, tol=1e-10, spacing=DEFAULT_SPACING,
                              upper_only=False):
    """``(x, z)`` block of the periodic RPY mobility of a planar scene, from the table.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Centres [a], all with the same ``y``.
    cell : array_like, shape (3,)
        ``(Lx, Ly, Lz)`` [a], ``Lx, Lz >= 4``.
    tol : float
        Ewald accuracy of the table.
    spacing : float
        Table grid spacing [a] (interpolation error ``O(spacing^4)``).
    upper_only : bool
        Fill only the upper triangle (what a Cholesky-based inversion reads); the lower
        one is then zero.

    Returns
    -------
    ndarray, shape (2N, 2N)
        Interleaved ``(x1, z1, x2, z2, ...)`` mobility [1/(6 pi mu a)].
    """
    pos = np.ascontiguousarray(positions, float)
    tab = planar_table(tuple(float(c) for c in cell), float(tol), float(spacing))
    n = pos.shape[0]
    out = np.zeros((n, 2, n, 2))  # zeros: a lower triangle left alone stays finite
    _planar_mobility_from_table(pos, np.asarray(tab.cell, float), tab.values, tab.hx, tab.hz,
                                tab.self_xx, tab.self_zz, out)
    out = out.reshape(2 * n, 2 * n)
    if not upper_only:
        mirror_upper(out)
    return out
