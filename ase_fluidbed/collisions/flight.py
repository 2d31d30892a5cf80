"""Free flight: the exact relaxation of eq. (1) between contacts, ``St dU/dt = -U + V``.

The only module that knows the equation of motion (DynamO's "dynamics"): the closed
form of the flight, the true velocity along a chord and the chords themselves.  ``V``
is frozen over the step.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _ff_coeffs(t, st):
    """``(cd, cu)`` with ``x = x0 + V t + (U0 - V) cd`` and ``U = V + (U0 - V) cu``."""
    if st == 0.0:
        return 0.0, 0.0
    if math.isinf(st):
        return t, 1.0
    r = t / st
    # expm1 keeps cd = St (1 - e^{-r}) accurate for r << 1; r = inf gives cd = St.
    return -st * math.expm1(-r), math.exp(-r)


@njit(cache=True)
def _flight_disp(u, v, t, cd, ballistic):
    """Displacement [a] of one component over ``t`` from ``U = u`` (``cd`` from ``_ff_coeffs``).

    Every chord of the step is drawn by this expression, so a contact-free sphere ends
    bitwise where :func:`free_flight` puts it.
    """
    if ballistic:
        return u * t
    return v * t + (u - v) * cd


@njit(cache=True)
def _free_flight_kernel(U, V, t, st, disp, unew):
    cd, cu = _ff_coeffs(t, st)
    ballistic = math.isinf(st)
    for k in range(U.shape[0]):
        for c in range(3):
            u = U[k, c]
            v = V[k, c]
            disp[k, c] = _flight_disp(u, v, t, cd, ballistic)
            unew[k, c] = u if ballistic else v + (u - v) * cu


def free_flight(U, V, t, stokes):
    """Exact free flight of eq. (1) without contacts over a time ``t``, ``V`` frozen.

    Solves ``St dU/dt = -U + V`` (Ichiki & Hayakawa eq. (1) with ``F_c = 0``)::

        U(t) = V + (U0 - V) exp(-t/St)
        x(t) = x0 + V t + St (U0 - V) (1 - exp(-t/St))

    evaluated with ``expm1`` (no cancellation for ``t << St``, no overflow for
    ``t >> St``).  ``St = 0`` is the overdamped limit ``U = V, x = x0 + V t``;
    ``St = inf`` is ballistic ``U = U0, x = x0 + U0 t``.

    Parameters
    ----------
    U : array_like, shape (N, 3) or (3,)
        Velocities at the start [U0].
    V : array_like, same shape as U
        Terminal velocities, frozen over ``t`` [U0].
    t : float
        Flight time [a/U0], ``>= 0``.
    stokes : float
        Effective Stokes number ``St`` [a/U0], ``>= 0`` (``inf`` allowed).

    Returns
    -------
    displacement : ndarray, same shape as U
        ``x(t) - x0`` [a].
    U_new : ndarray, same shape as U
        ``U(t)`` [U0].
    """
    U = np.asarray(U, dtype=np.float64)
    V = np.asarray(V, dtype=np.float64)
    if U.shape != V.shape or U.shape[-1:] != (3,) or U.ndim > 2:
        raise ValueError(f"U and V must both have shape (N, 3) or (3,), got {U.shape} "
                         f"and {V.shape}")
    t = float(t)
    stokes = float(stokes)
    if not (np.isfinite(t) and t >= 0):
        raise ValueError(f"t must be a finite time >= 0 [a/U0], got {t!r}")
    if not stokes >= 0:
        raise ValueError(f"stokes (St) must be >= 0, got {stokes!r}")
    U2 = np.ascontiguousarray(U.reshape(-1, 3))
    V2 = np.ascontiguousarray(V.reshape(-1, 3))
    disp = np.empty_like(U2)
    unew = np.empty_like(U2)
    _free_flight_kernel(U2, V2, t, stokes, disp, unew)
    return disp.reshape(U.shape), unew.reshape(U.shape)


@njit(cache=True)
def _u_at(r, s, stokes, c):
    """Component ``c`` of the true (exponential) velocity of sphere record ``r`` at ``s``."""
    if stokes == 0.0:
        return r.v[c]
    if math.isinf(stokes):
        return r.u[c]
    v = r.v[c]
    return v + (r.u[c] - v) * math.exp(-(s - r.t0) / stokes)


@njit(cache=True)
def _anchor(sph, k, s, stokes):
    """Move the anchor of mobile sphere ``k`` to time ``s`` along its chord."""
    r = sph[k]
    if r.im == 0.0 or r.t0 == s:
        return
    for c in range(3):
        u = _u_at(r, s, stokes, c)
        r.x0[c] = r.x0[c] + r.w[c] * (s - r.t0)
        r.u[c] = u
    r.t0 = s


@njit(cache=True)
def _rechord(sph, k, T, stokes):
    """New chord of an anchored sphere: free flight from its ``U`` over the time ``T`` left."""
    cd, cu = _ff_coeffs(T, stokes)
    ballistic = math.isinf(stokes)
    r = sph[k]
    for c in range(3):
        disp = _flight_disp(r.u[c], r.v[c], T, cd, ballistic)
        r.e[c] = r.x0[c] + disp
        r.w[c] = disp / T
