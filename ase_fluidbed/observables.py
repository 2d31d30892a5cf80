"""Instantaneous observables of a fluidized bed (paper Sec. III A), pure array functions.

Units: velocities in ``U0``, heights in ``a``.
"""
from __future__ import annotations

import numpy as np


def kinetic_energy(velocities, mobile=None):
    """``E(t) = (1/N_M) sum_alpha |U_alpha|^2`` over the mobile spheres (paper Sec. III A).

    Parameters
    ----------
    velocities : array_like, shape (..., N, 3)
        Sphere velocities [U0] (one frame or a stack of frames).
    mobile : array_like of bool, shape (N,), optional
        Mobile-sphere mask (default: all).

    Returns
    -------
    float or ndarray, shape (...)
        ``E`` [U0^2] (no factor 1/2, as in the paper).
    """
    u = np.asarray(velocities, float)
    if mobile is not None:
        u = u[..., np.asarray(mobile, bool), :]
    return np.mean(np.sum(u * u, axis=-1), axis=-1)


def mean_height(positions, mobile=None):
    """``H(t) = (1/N_M) sum_alpha z_alpha`` over the mobile spheres (paper Sec. III A).

    Parameters
    ----------
    positions : array_like, shape (..., N, 3)
        Unwrapped sphere centres [a].
    mobile : array_like of bool, shape (N,), optional

    Returns
    -------
    float or ndarray, shape (...)
        Mean height [a].
    """
    x = np.asarray(positions, float)
    if mobile is not None:
        x = x[..., np.asarray(mobile, bool), :]
    return np.mean(x[..., 2], axis=-1)
