"""Phase of a run: fixed / channeling / bubbling (paper Sec. III A, Fig. 1).

Criterion (applied to the window averages of one run)
-----------------------------------------------------
1. **fixed** if ``E-bar < fixed_fraction * u_inf^2`` or ``E-bar < fixed_floor``.
   In the fixed phase the spheres rest on the distributor ("particles are rest at the
   bottom"): only residual settling and collision-resolution jitter move them, far
   slower than the fluid.  Once fluidized, spheres are carried by the flow and fall back
   through bubbles/channels at speeds of order ``u_inf`` or more, i.e. ``E-bar`` of
   order ``u_inf^2``.  The default ``fixed_fraction = 0.01`` (rms sphere speed below
   10 % of ``u_inf``) separates the two by an order of magnitude in speed on either
   side; ``fixed_floor = 1e-6 U0^2`` (rms speed 1e-3 ``U0``) catches ``u_inf -> 0``.
   Because the transition is continuous (eq. 7: ``E-bar -> 0`` linearly at ``u_c``),
   points just above ``u_c`` can fall below any threshold; the ``u_c`` fit
   (:func:`ase_fluidbed.analysis.fits.fit_energy_flow`) can use the full piecewise
   model to avoid depending on this choice.
2. Otherwise **bubbling** if ``V_H >= vh_threshold`` and **channeling** if below.
   ``V_H`` is the variance of the centre-of-mass height (eq. for ``V_H``, Fig. 6): a
   steady channel leaves ``H`` nearly constant, while every bubble rising through the
   bed lifts it.  A bubble of area ``A_b`` in a cell of width ``L_x`` raises the top of
   the bed by ``A_b / L_x`` and the centre of mass by about half of that; for the
   paper's cell (``L_x = 34``) a bubble a few diameters across (``A_b ~ 30-60 a^2``)
   moves ``H`` by ``~0.5-1 a`` and gives ``V_H ~ 0.1-0.3 a^2`` over a bubbling cycle,
   while channels give ``V_H << 0.01 a^2``.  The default ``vh_threshold = 0.05 a^2``
   sits between them (on a log scale).  It scales with ``(A_b / L_x)^2``: pass a
   different value for other cell widths, or use
   :func:`ase_fluidbed.analysis.fits.transition_stokes` to locate the transition from
   the data alone.
3. Optional **transition** label (the paper's triangles): with ``transition_band=b``
   (> 1), points with ``vh_threshold / b <= V_H < vh_threshold * b`` are labelled
   ``"transition"``.  Default ``None``: no such label.
"""
from __future__ import annotations

import numpy as np

FIXED = "fixed"
CHANNELING = "channeling"
BUBBLING = "bubbling"
TRANSITION = "transition"
FLUIDIZED_UNRESOLVED = "fluidized"
"""Fluidized, but the grid's data do not split it into channeling and bubbling
(:func:`ase_fluidbed.analysis.classify.classify_grid`)."""
PHASES = (FIXED, FLUIDIZED_UNRESOLVED, CHANNELING, TRANSITION, BUBBLING)
FLUIDIZED = (FLUIDIZED_UNRESOLVED, CHANNELING, TRANSITION, BUBBLING)

DEFAULTS = {"fixed_fraction": 0.01, "fixed_floor": 1e-6, "vh_threshold": 0.05,
            "transition_band": None}


def classify_phase(E_mean, V_H, flow, *, fixed_fraction=0.01, fixed_floor=1e-6,
                   vh_threshold=0.05, transition_band=None):
    """Phase of one run from its ``E-bar`` and ``V_H`` (criterion in the module docstring).

    Parameters
    ----------
    E_mean : float
        ``E-bar`` [U0^2] (paper eq. for ``E-bar``).
    V_H : float
        [a^2] (paper eq. for ``V_H``).
    flow : float
        ``u_inf`` [U0].
    fixed_fraction : float
        Fixed if ``E_mean < fixed_fraction * flow**2`` (default 0.01).
    fixed_floor : float
        Fixed if ``E_mean < fixed_floor`` [U0^2] (default 1e-6).
    vh_threshold : float
        Bubbling if ``V_H >= vh_threshold`` [a^2] (default 0.05).
    transition_band : float, optional
        Factor (> 1) of the "transition" band around ``vh_threshold``.

    Returns
    -------
    str
        ``"fixed"``, ``"channeling"``, ``"bubbling"`` (or ``"transition"``); ``"unknown"``
        when ``E_mean`` is NaN.
    """
    if E_mean is None or not np.isfinite(E_mean):
        return "unknown"
    if E_mean < fixed_floor or E_mean < fixed_fraction * flow ** 2:
        return FIXED
    if V_H is None or not np.isfinite(V_H):
        return "unknown"
    if transition_band is not None and transition_band > 1:
        if vh_threshold / transition_band <= V_H < vh_threshold * transition_band:
            return TRANSITION
    return BUBBLING if V_H >= vh_threshold else CHANNELING


def classify_table(E_mean, V_H, flow, **kwargs):
    """Vectorized :func:`classify_phase`.

    Parameters
    ----------
    E_mean, V_H, flow : array_like, shape (n,)
    **kwargs
        Thresholds of :func:`classify_phase`.

    Returns
    -------
    ndarray of str, shape (n,)
    """
    e, v, u = (np.broadcast_to(np.asarray(a, float), np.shape(E_mean)) for a in
               (E_mean, V_H, flow))
    return np.array([classify_phase(float(a), float(b), float(c), **kwargs)
                     for a, b, c in zip(np.ravel(e), np.ravel(v), np.ravel(u))], dtype=object)


def is_fluidized(phase):
    """True for channeling, transition and bubbling (array or scalar)."""
    return np.isin(np.asarray(phase, dtype=object), FLUIDIZED)
