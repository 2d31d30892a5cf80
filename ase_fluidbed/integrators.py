"""Exponential integrators of eq. (1) with a terminal velocity linear in time over a step.

Between collisions each mobile sphere obeys ``St dU/dt = -U + V(t)`` (paper eq. 1).
With ``V`` frozen at its value at the start of the step (the ``"frozen"`` scheme) the
step is exact for constant ``V`` and first order in ``dt`` otherwise.  The ``"linear"``
scheme takes ``V(t) = V_n + A t`` over the step, with the slope ``A = (V_n - V_{n-1}) /
dt_{n-1}`` from the previous solve (an exponential Adams–Bashforth scheme of second
order, "ETD2" of Cox & Matthews 2002, J. Comput. Phys. 176, 430, eq. 22, here for the
linear relaxation of eq. 1 with the drive ``V`` extrapolated; the slope is limited,
:func:`limited_slope`, which keeps the frozen scheme's stability with stiff resting
contacts at small ``St``), and integrates that exactly.  With ``h = t / St``, ``e = exp(-h)``::

    U(t) = V_n + A (t - St) + (U_0 - V_n + A St) e
    x(t) = x_0 + V_n t + A (t^2/2 - St t) + St (U_0 - V_n + A St)(1 - e)

The collision kernel (:func:`ase_fluidbed.collisions.advance_with_collisions`) follows
free flights with a constant drive.  The end position of the linear drive equals that
of the constant drive ``V_n + w A``, and its end velocity exceeds the constant drive's
by ``c A``; :func:`linear_drive_weights` gives ``w`` and ``c``.  The dynamics hands the
kernel ``V_n + w A`` and adds ``c A`` to the velocities after the step: exact for a
sphere that collides with nothing during the step, and for a colliding one the
collision is found on the chord of the constant drive, the same ``O(dt^2)`` local error
per contact as the frozen scheme's.  Limits: ``St -> 0`` gives ``w = c = dt/2``
(``dx/dt = V(t)`` by the trapezoid rule, exact for linear ``V``); a lone sphere has a
constant ``V``, so ``A = 0`` and the step stays exact.
"""
from __future__ import annotations

import math

import numpy as np

_SERIES_H = 0.2  # below this h the closed forms lose digits to cancellation: series


def _phi_terms(h):
    """``(1 - e^-h,  h - (1 - e^-h),  (1 - e^-h) - h + h^2/2)`` without cancellation."""
    om = -math.expm1(-h)
    if h >= _SERIES_H:
        return om, h - om, om - h + 0.5 * h * h
    # alternating Taylor series, truncation < 1e-18 relative for h < 0.2
    d = sum((-1) ** k * h ** k / math.factorial(k) for k in range(2, 16))
    n = sum((-1) ** (k + 1) * h ** k / math.factorial(k) for k in range(3, 17))
    return om, d, n


def linear_drive_weights(dt, stokes):
    """Weights ``(w, c)`` that map the linear drive onto a constant one (module docstring).

    For ``V(t) = V_n + A t`` over ``[0, dt]``: the end position of eq. (1) equals that of
    the constant drive ``V_n + w A``, and the end velocity is that drive's plus ``c A``.

    Parameters
    ----------
    dt : float
        Time step [a/U0], ``> 0``.
    stokes : float
        ``St`` [a/U0], ``>= 0`` and finite.

    Returns
    -------
    w : float
        Drive offset time [a/U0]: ``St (om - h + h^2/2) / (h - om)`` with
        ``h = dt/St``, ``om = 1 - e^{-h}``; ``dt/2`` at ``St = 0``, ``-> dt/3`` as
        ``St -> inf``.
    c : float
        Velocity correction time [a/U0]: ``St (h - om) - w om``; ``dt/2`` at ``St = 0``.
    """
    dt = float(dt)
    stokes = float(stokes)
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive time [a/U0], got {dt!r}")
    if not (stokes >= 0 and math.isfinite(stokes)):
        raise ValueError(f"stokes must be >= 0 and finite, got {stokes!r}")
    if stokes == 0.0:
        return 0.5 * dt, 0.5 * dt
    h = dt / stokes
    if h > 1e3:
        # e^-h = 0 to round-off: n/d = (h-1)/2 + 1/(2(h-1)) in closed form (no h^2)
        w = 0.5 * dt - 0.5 * stokes + 0.5 * stokes / (h - 1.0)
        return w, dt - stokes - w
    if h < 1e-6:
        # n/d = (h/3)(1 + h/12 + O(h^2)), c = dt h/6 (1 - h/6 + O(h^2)): no h^k underflow
        return dt / 3.0 * (1.0 + h / 12.0), dt * h / 6.0 * (1.0 - h / 6.0)
    om, d, n = _phi_terms(h)
    w = stokes * n / d
    return w, stokes * d - w * om


def limited_slope(slope, slope_prev):
    """Slope of ``V`` over the last step, limited by the one before (minmod).

    ``A = minmod(A_n, A_{n-1})`` per component, ``A_n = (V_n - V_{n-1}) / dt_{n-1}``:
    the smaller in magnitude where both have the same sign, else zero (Roe's minmod
    limiter; LeVeque 2002, *Finite Volume Methods for Hyperbolic Problems*, eq. 6.26).
    Where ``V(t)`` is smooth the two slopes agree to ``O(dt)`` and the scheme stays
    second order; where ``V`` alternates from step to step — stiff resting contacts at
    small ``St``, where the unlimited extrapolation (Adams–Bashforth 2) is unstable for
    ``dt |lambda| > 1`` while the frozen scheme is stable to 2 — the slope is zero and
    the step is the frozen one.

    Parameters
    ----------
    slope : ndarray, shape (N, 3)
        ``A_n`` [U0^2/a].
    slope_prev : ndarray, shape (N, 3), or None
        ``A_{n-1}``; None (the second step): ``A_n`` unlimited.

    Returns
    -------
    ndarray, shape (N, 3)
    """
    if slope_prev is None:
        return slope
    return np.where(slope * slope_prev > 0.0,
                    np.where(np.abs(slope) < np.abs(slope_prev), slope, slope_prev), 0.0)


def linear_drive_free_flight(x0, u0, v0, a, t, stokes):
    """Exact solution of ``St dU/dt = -U + V_n + A t`` (module docstring), no collisions.

    Parameters
    ----------
    x0, u0, v0, a : array_like, shape (N, 3)
        Positions [a], velocities [U0], drive ``V_n`` [U0] and slope ``A`` [U0^2/a].
    t : float
        Time [a/U0], ``>= 0``.
    stokes : float
        ``St`` [a/U0], ``>= 0``.

    Returns
    -------
    x, u : ndarray, shape (N, 3)
    """
    x0, u0, v0, a = (np.asarray(q, float) for q in (x0, u0, v0, a))
    if stokes == 0.0:
        return x0 + v0 * t + 0.5 * a * t * t, v0 + a * t
    e = math.exp(-t / stokes)
    amp = u0 - v0 + a * stokes
    u = v0 + a * (t - stokes) + amp * e
    x = x0 + v0 * t + a * (0.5 * t * t - stokes * t) + stokes * amp * (-math.expm1(-t / stokes))
    return x, u
