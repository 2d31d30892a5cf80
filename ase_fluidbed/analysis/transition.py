"""The channel--bubble transition on one ``u_inf`` line, from ``V_H(St)`` (paper Sec. III A).

The paper's operational definition (Sec. III A, Fig. 6): "We expect that V_H is small in
the channeling phase and large in the bubbling phase ... for u_inf = 0.3 the transition
is observed around St = 5".  Along a line of fixed ``u_inf`` the measured ``V_H(St)``
has that shape -- a plateau at small ``St`` and a power-law rise beyond -- while ``V_H``
also grows steeply with ``u_inf`` at fixed ``St``, so one threshold on ``V_H`` over the
whole grid cannot separate the phases.  The transition is therefore located line by
line, by a *hinge* (broken-line) fit in log--log coordinates,

    ln V_H = c + b * max(0, ln St - ln St*),                                    (H)

plateau ``c`` for ``St < St*`` and slope ``b`` above.  For each trial ``ln St*`` the
model is linear in ``(c, b)``; weighted least squares (weights ``1/sigma_ln^2``,
``sigma_ln = V_H_err / V_H``) gives ``chi2(ln St*)``, minimized on a fine grid of
``ln St*`` with at least two points on each side of the break.

A break is *supported* when the hinge beats the straight line ``ln V_H = c + b ln St``
(the same number of points, one parameter fewer) at ``p < P_BREAK`` and the rise is
resolved, ``b > 3 sigma_b``.  The statistic is ``F = (chi2_line - chi2_hinge) /
(chi2_hinge / dof)`` (residual variance from the hinge fit, so error bars that are too
small do not make every kink significant); its p-value comes from a parametric bootstrap
under the fitted line with the break searched again in every draw, because the break
was searched for and the two models are not nested, so F(1, dof) does not apply.  The error of
``ln St*`` is the half-width of the profile interval ``chi2(ln St*) <= chi2_min + s^2``,
``s^2 = max(1, chi2_min / dof)`` (Birge-scaled Delta chi2 = 1), combined in quadrature
with the grid resolution ``Delta ln St / sqrt(12)`` of the two simulated ``St`` that
bracket the break: eq. (H) interpolates between them by assuming the rise continues
straight down to the plateau, which the points do not test.

The hinge gives the *onset* of the rise.  The paper reads its Fig. 6 on a grid of ``St``
("the transition is observed around St = 5"), which is the first simulated ``St`` whose
``V_H`` is large.  :func:`first_above_plateau` makes that reading with a stated test:
the first point above the hinge's break whose ``ln V_H`` exceeds the plateau by
``n_sigma`` combined errors.  Both are reported; they are different quantities of the
same curve, and on a grid as coarse as the paper's they can lie a grid step apart.

Units: ``St`` dimensionless, ``V_H`` in ``a^2``.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

#: p-value (bootstrap of F) below which the hinge is preferred to a straight line.
P_BREAK = 0.01

#: Points a line needs: two on each side of the break and one degree of freedom.
MIN_LINE_POINTS = 5

#: Relative error assumed for ``V_H`` where a point has none (blocking failed).
DEFAULT_REL_ERR = 0.3

#: Floor of the relative error of ``V_H``.  A blocking error below 0.1 % of a variance
#: from a few thousand a/U0 means the estimate degenerated (a series at rest, a constant
#: segment), and weights 1e30 apart would leave the weighted least squares with no
#: significant digits.
MIN_REL_ERR = 1e-3

#: Draws of the parametric bootstrap behind ``HingeFit.p_break``: at p ~ P_BREAK its
#: Monte-Carlo error is sqrt(p (1 - p) / 2000) ~ 0.0022; the generator's fixed seed makes
#: the same data give the same p, so a borderline line is decided the same way each run.
BOOTSTRAP_DRAWS = 2000

#: Combined errors by which a point must exceed the plateau to be read as on the rise:
#: the verdicts' "differs" level (one-sided p ~ 1e-3), so a reading is as strict as a claim.
RISE_SIGMA = 3.0


class HingeFit(NamedTuple):
    """Result of :func:`hinge_fit` (NaN fields where ``reason`` says why)."""

    st_transition: float
    """``St*`` of eq. (H)."""
    sigma_ln: float
    """Error of ``ln St*`` (profile half-width and grid resolution in quadrature)."""
    plateau: float
    """``exp(c)``: ``V_H`` [a^2] below ``St*``."""
    slope: float
    """``b = d ln V_H / d ln St`` above ``St*``."""
    slope_err: float
    first_rising: float
    """The smallest simulated ``St`` above ``St*`` (the first point on the rise)."""
    chi2: float
    dof: int
    p_break: float
    """p-value of the hinge against a straight line (small: a break), from a parametric
    bootstrap of the F statistic under the line (:func:`_p_break_bootstrap`)."""
    supported: bool
    n_points: int
    reason: str | None
    p_break_f: float = float("nan")
    """The same statistic's p-value from F(1, dof), which assumes a break fixed in advance
    and nested models; on this grid it is conservative (see :func:`_p_break_bootstrap`);
    kept for comparison."""


def _wls(X, y, w):
    """Weighted least squares: coefficients, their covariance and chi2."""
    A = X * np.sqrt(w)[:, None]
    yy = y * np.sqrt(w)
    coef, *_ = np.linalg.lstsq(A, yy, rcond=None)
    r = yy - A @ coef
    cov = np.linalg.pinv(A.T @ A)
    return coef, cov, float(r @ r)


def _hinge_chi2(x, w, grid, Y):
    """Weighted residual sums of the hinge at every trial break, for many data vectors.

    With ``A_k`` the weighted two-column design of break ``grid[k]`` and ``y`` weighted,
    ``chi2_k(y) = |y|^2 - b^T (A_k^T A_k)^-1 b`` with ``b = A_k^T y``: a cost of
    ``K B n`` instead of ``K B n^2`` for projectors.

    Parameters
    ----------
    x, w : ndarray, shape (n,)
        ``ln St`` and the weights ``1 / sigma_ln^2``.
    grid : ndarray, shape (K,)
        Trial ``ln St*``.
    Y : ndarray, shape (B, n)
        Data vectors ``ln V_H``, already multiplied by ``sqrt(w)``.

    Returns
    -------
    ndarray, shape (B, K)
    """
    sw = np.sqrt(w)
    A = np.stack([np.broadcast_to(sw, (len(grid), len(x))),
                  np.clip(x[None, :] - grid[:, None], 0.0, None) * sw], axis=2)   # (K, n, 2)
    G = np.einsum("kni,knj->kij", A, A)
    det = G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] ** 2
    Ginv = np.stack([np.stack([G[:, 1, 1], -G[:, 0, 1]], -1),
                     np.stack([-G[:, 0, 1], G[:, 0, 0]], -1)], 1) / det[:, None, None]
    b = np.einsum("kni,bn->bki", A, Y)
    return np.einsum("bn,bn->b", Y, Y)[:, None] - np.einsum("bki,kij,bkj->bk", b, Ginv, b)


def _p_break_bootstrap(x, y, w, grid, F_obs, *, n_boot=None, rng=None):
    """p-value of ``F_obs`` under the straight line, with the break searched again on
    ``grid`` in every draw.

    Lines ``ln V_H`` are drawn from the weighted straight-line fit with Gaussian errors
    ``sqrt(s^2 / w)`` (``s^2`` its Birge factor, at least 1).  Neither F(1, dof) nor any
    closed form applies: the break is searched for, and the two models are not nested
    (the hinge is flat below ``x[1]``, the line is not), so under a sloped line F is often
    clipped to 0 and F(1, dof) is *conservative* -- on the paper's St grid with
    ``sigma_ln = 0.1`` it rejects a flat line at nominal 1 % in 0.4 % of draws.  The
    bootstrap gives the test its stated size.

    Parameters
    ----------
    x, y, w : ndarray, shape (n,)
        ``ln St``, ``ln V_H`` and the weights ``1 / sigma_ln^2``.
    grid : ndarray, shape (K,)
        The trial breaks of :func:`hinge_fit`.
    F_obs : float
        The statistic of the data.
    n_boot : int, optional
        Draws (default :data:`BOOTSTRAP_DRAWS`).
    rng : numpy.random.Generator, optional
        Default ``default_rng(0)``: the same data give the same p.

    Returns
    -------
    float
        ``(1 + #{F* >= F_obs}) / (n_boot + 1)``.
    """
    n = len(x)
    dof = n - 3
    n_boot = BOOTSTRAP_DRAWS if n_boot is None else int(n_boot)
    rng = np.random.default_rng(0) if rng is None else rng
    sw = np.sqrt(w)
    A = np.column_stack([np.ones(n), x]) * sw[:, None]
    coef = np.linalg.lstsq(A, y * sw, rcond=None)[0]
    r = y * sw - A @ coef
    s2 = max(1.0, float(r @ r) / (n - 2))
    Y = (A @ coef)[None, :] + math.sqrt(s2) * rng.standard_normal((n_boot, n))
    fit_l = np.linalg.lstsq(A, Y.T, rcond=None)[0]
    chi_l = np.sum((Y.T - A @ fit_l) ** 2, axis=0)
    chi_h = _hinge_chi2(x, w, grid, Y).min(axis=1)
    F = np.maximum(chi_l - chi_h, 0.0) / np.maximum(chi_h / dof, 1e-300)
    return float((1 + np.count_nonzero(F >= F_obs)) / (n_boot + 1))


def _break_sigma(x, grid, chi, chi2, s2, xb):
    """Error of ``ln St*``: the profile half-width at ``chi2 + s^2`` with the resolution
    ``Delta ln St / sqrt(12)`` of the bracketing pair, in quadrature."""
    inside = grid[chi <= chi2 + s2]
    sigma_fit = max(0.5 * float(inside.max() - inside.min()), float(grid[1] - grid[0]))
    j = int(np.clip(np.searchsorted(x, xb), 1, len(x) - 1))
    return math.hypot(sigma_fit, float(x[j] - x[j - 1]) / math.sqrt(12.0))


def _break_p_values(x, y, w, grid, chi2, dof):
    """``(p_bootstrap, p_F)`` of the hinge's improvement over one power law."""
    from scipy.stats import f as f_dist

    chi2_line = _wls(np.column_stack([np.ones(len(x)), x]), y, w)[2]
    if chi2_line <= 1e-12 * len(x):        # one power law fits exactly: nothing to break
        return 1.0, 1.0
    F = max(chi2_line - chi2, 0.0) / max(chi2 / dof, 1e-300)
    return _p_break_bootstrap(x, y, w, grid, F), float(f_dist.sf(F, 1, dof))


def _nan(n, reason):
    nan = float("nan")
    return HingeFit(nan, nan, nan, nan, nan, nan, nan, 0, nan, False, n, reason)


def hinge_fit(stokes, V_H, V_H_err=None, *, n_grid=400):
    """Fit eq. (H) of the module docstring to one ``u_inf`` line.

    Parameters
    ----------
    stokes : array_like, shape (n,)
        ``St`` of the line's fluidized points (> 0).
    V_H : array_like, shape (n,)
        Variance of the centre-of-mass height [a^2] (> 0; others are dropped).
    V_H_err : array_like, shape (n,), optional
        Its errors; missing or non-positive ones get :data:`DEFAULT_REL_ERR` of ``V_H``.
    n_grid : int
        Trial values of ``ln St*`` between the second and the second-to-last point.

    Returns
    -------
    HingeFit
    """
    st, y, rel = _line_points(stokes, V_H, V_H_err)
    n = len(st)
    if n < MIN_LINE_POINTS:
        return _nan(n, f"{n} point(s) with V_H > 0; the hinge needs >= {MIN_LINE_POINTS}")
    x = np.log(st)
    w = 1.0 / rel ** 2
    if np.ptp(x) <= 0:
        return _nan(n, "all points at one St")
    # the break must leave two points on each side (a plateau and a rise of >= 2 points)
    grid = np.linspace(x[1], x[-2], int(n_grid))
    chi = _hinge_chi2(x, w, grid, (y * np.sqrt(w))[None, :])[0]
    xb = float(grid[int(np.argmin(chi))])
    coef, cov, chi2 = _wls(np.column_stack([np.ones(n), np.clip(x - xb, 0.0, None)]), y, w)
    dof = n - 3
    s2 = max(1.0, chi2 / dof)
    sigma_ln = _break_sigma(x, grid, chi, chi2, s2, xb)
    b, b_err = float(coef[1]), float(math.sqrt(cov[1, 1] * s2))
    p, p_f = _break_p_values(x, y, w, grid, chi2, dof)
    supported = bool(p < P_BREAK and b > 3.0 * b_err)
    reason = None
    if not supported:
        reason = (f"no resolved break: V_H(St) is as well described by one power law "
                  f"(bootstrap p = {p:.2g})" if p >= P_BREAK else
                  f"the rise above the break is not resolved (slope {b:.2g} +- {b_err:.2g})")
    first = float(st[x > xb].min())
    return HingeFit(float(math.exp(xb)), sigma_ln, float(math.exp(coef[0])), b, b_err,
                    first, chi2, dof, p, supported, n, reason, p_f)


def _line_points(stokes, V_H, V_H_err):
    """One line's usable points, sorted in St: ``St``, ``ln V_H`` and the relative errors
    of :func:`_rel_errors` (points with St or V_H not positive and finite dropped)."""
    st = np.asarray(stokes, float).ravel()
    vh = np.asarray(V_H, float).ravel()
    ve = (np.full_like(vh, np.nan) if V_H_err is None
          else np.broadcast_to(np.asarray(V_H_err, float), vh.shape))
    ok = np.isfinite(st) & (st > 0) & np.isfinite(vh) & (vh > 0)
    o = np.argsort(st[ok])
    return st[ok][o], np.log(vh[ok][o]), _rel_errors(ve[ok][o], vh[ok][o])


def _rel_errors(err, value):
    """Relative errors ``err / value``, floored at :data:`MIN_REL_ERR`; missing or
    non-positive ones are :data:`DEFAULT_REL_ERR`."""
    rel = np.asarray(err, float) / np.asarray(value, float)
    return np.where(np.isfinite(rel) & (rel > 0), np.maximum(rel, MIN_REL_ERR),
                    DEFAULT_REL_ERR)


def hinge_curve(fit, stokes):
    """``V_H`` [a^2] of eq. (H) at ``stokes`` (shape of ``stokes``) for a :class:`HingeFit`."""
    x = np.log(np.asarray(stokes, float))
    return fit.plateau * np.exp(fit.slope * np.clip(x - math.log(fit.st_transition), 0.0, None))


class RiseReading(NamedTuple):
    """Result of :func:`first_above_plateau` (NaN fields where ``reason`` says why)."""

    first: float
    """The smallest simulated ``St`` above the break whose ``ln V_H`` exceeds the plateau
    by ``n_sigma`` combined errors."""
    previous: float
    """The simulated ``St`` just below ``first``: the transition lies in (previous, first]."""
    plateau: float
    """Weighted geometric mean of ``V_H`` [a^2] over the points below the break."""
    z_first: float
    """Excess of ``ln V_H(first)`` over the plateau, in combined errors."""
    reason: str | None


def first_above_plateau(stokes, V_H, V_H_err=None, st_break=float("nan"), *,
                        n_sigma=RISE_SIGMA):
    """Read the transition from a grid of ``St`` as the paper reads its Fig. 6.

    The plateau is the weighted mean ``c`` of ``ln V_H`` over the points with
    ``St <= st_break`` (eq. (H) puts a point at the break on the plateau; the comparison
    allows for ``exp(ln St)`` round-off), weights ``1/sigma_ln^2``; its scatter beyond the
    errors sets a Birge factor ``s^2 = max(1, chi2/dof)`` applied to the point errors.  A
    point above the break is on the rise when ``(ln V_H - c) / sqrt(s^2 sigma_ln^2 +
    sigma_c^2) > n_sigma``; the first such point is returned.

    Parameters
    ----------
    stokes, V_H, V_H_err : array_like, shape (n,)
        One ``u_inf`` line's fluidized points: ``St``, ``V_H`` [a^2] and its error
        (missing errors get :data:`DEFAULT_REL_ERR`).
    st_break : float
        Where the plateau ends: the hinge's ``St*`` (:func:`hinge_fit`).
    n_sigma : float
        Combined errors a point must exceed the plateau by (:data:`RISE_SIGMA`).

    Returns
    -------
    RiseReading
        The bracket ``(previous, first]`` of the transition, the plateau and the excess
        of ``first``; NaN with a ``reason`` when there is no plateau or no such point.
    """
    nan = float("nan")
    st, y, rel = _line_points(stokes, V_H, V_H_err)
    if not (np.isfinite(st_break) and st_break > 0):
        return RiseReading(nan, nan, nan, nan, "no break to read above")
    below = st <= st_break * (1.0 + 1e-9)
    if below.sum() < 2:
        return RiseReading(nan, nan, nan, nan,
                           f"{int(below.sum())} point(s) below the break; a plateau needs 2")
    w = 1.0 / rel[below] ** 2
    c = float(np.sum(w * y[below]) / np.sum(w))
    s2 = max(1.0, float(np.sum(w * (y[below] - c) ** 2)) / (below.sum() - 1))
    var_c = s2 / float(np.sum(w))
    z = (y - c) / np.sqrt(s2 * rel ** 2 + var_c)
    hits = np.nonzero(~below & (z > n_sigma))[0]
    if not len(hits):
        return RiseReading(nan, nan, float(np.exp(c)), nan,
                           f"no point above the break exceeds the plateau by {n_sigma:g} sigma")
    i = int(hits[0])
    return RiseReading(float(st[i]), float(st[i - 1]), float(np.exp(c)), float(z[i]), None)
