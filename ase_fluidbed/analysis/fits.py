"""Fits of the paper's laws to a table of runs, with covariance errors (Sec. III--IV).

=======================================  =============================================
:func:`fit_energy_flow`                  eq. (6)  ``E-bar = A_E (u_inf - u_c)`` above ``u_c``
:func:`fit_arrhenius`                    eq. (13) ``mu_e ∝ exp(eps/u_inf)``;
                                         eq. (16) ``C4/C2^2 ∝ exp(eps'/u_inf)``
:func:`fit_log_height`                   eq. (18) ``H-bar = C_H ln St + D_H`` (bubbling)
:func:`fit_linear`                       ``C_H(u_inf)`` linear (Fig. 15)
:func:`transition_stokes`                ``St`` of the channel--bubble transition from
                                         ``V_H(St)`` (Fig. 6)
:func:`fit_all`                          everything above on a summary table ->
                                         ``fits.json`` content
=======================================  =============================================

Errors
------
All fits use :func:`scipy.optimize.curve_fit` with ``sigma`` = the per-point errors of
the summary table and ``absolute_sigma=True``; the parameter errors are the square
roots of the covariance diagonal, multiplied by ``sqrt(chi2/dof)`` when that Birge ratio
exceeds 1 (the point errors are then too small to explain the scatter, which is common
for blocking errors of short runs).  Without point errors the covariance is scaled by
the residuals (``absolute_sigma=False``).  Non-finite or non-positive point errors are
replaced by the median of the valid ones, and every error is floored at ``1e-3`` of the
largest ``|y|`` so that no single point gets an absurd weight.  A fit needs more points
than parameters (``dof >= 1``); otherwise the result carries ``value=None`` (or the
exactly determined value with ``error=None``) and a ``reason`` -- never a placeholder.

Logarithms are natural: the paper rewrites eq. (18) as ``St = exp((H-bar - D_H)/C_H)``
(eq. 18), so ``log`` there is ``ln``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..io.records import jsonable as _jsonable
from .phases import BUBBLING, CHANNELING, FIXED, FLUIDIZED

from .paper import FIT_KEYS, PAPER  # noqa: F401 - the fits report against these


@dataclass
class FitResult:
    """Outcome of one fit.

    ``params``/``errors`` map parameter names to floats (``errors`` values may be None);
    ``reason`` is None for a successful fit, else why it failed or why errors are
    missing.
    """

    name: str
    model: str
    params: dict = field(default_factory=dict)
    errors: dict = field(default_factory=dict)
    cov: np.ndarray | None = None
    chi2: float = float("nan")
    dof: int = 0
    n_points: int = 0
    x: np.ndarray | None = None
    y: np.ndarray | None = None
    yerr: np.ndarray | None = None
    condition: dict = field(default_factory=dict)
    reason: str | None = None
    func: object = None

    @property
    def ok(self):
        """True if every parameter has a value and an error."""
        return bool(self.params) and all(self.errors.get(k) is not None for k in self.params)

    def predict(self, x):
        """Model evaluated at ``x`` with the fitted parameters (NaN if none)."""
        x = np.asarray(x, float)
        if self.func is None or not self.params:
            return np.full_like(x, np.nan)
        return self.func(x, *self.params.values())

    def entry(self, param, extra=None):
        """``{"value", "error", "reason", ...}`` of one parameter for ``fits.json``."""
        v = self.params.get(param)
        e = self.errors.get(param)
        out = {"value": None if v is None or not np.isfinite(v) else float(v),
               "error": None if e is None or not np.isfinite(e) else float(e),
               "reason": self.reason,
               "model": self.model, "n_points": int(self.n_points),
               "condition": _jsonable(self.condition),
               "chi2_red": (float(self.chi2 / self.dof) if self.dof > 0
                            and np.isfinite(self.chi2) else None),
               "params": {k: {"value": _f(self.params.get(k)), "error": _f(self.errors.get(k))}
                          for k in self.params},
               # the parameters' covariance, rows and columns in the order of "params"
               "cov": (None if self.cov is None or not np.all(np.isfinite(self.cov))
                       else np.asarray(self.cov, float).tolist())}
        if out["value"] is None and out["reason"] is None:
            out["reason"] = "fit failed"
        if extra:
            out.update(extra)
        return out


def _f(v):
    return None if v is None or not np.isfinite(v) else float(v)


# ------------------------------------------------------------------- machinery
def _clean(x, y, yerr):
    x = np.asarray(x, float).ravel()
    y = np.asarray(y, float).ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    if yerr is not None:
        yerr = np.asarray(yerr, float).ravel()
        yerr = np.broadcast_to(yerr, x.shape) if yerr.size == 1 else yerr
    x, y = x[ok], y[ok]
    if yerr is not None:
        yerr = yerr[ok]
    return x, y, yerr


def _sigma(yerr, y):
    """Usable sigma (see module docstring) or None."""
    if yerr is None or len(y) == 0:
        return None
    s = np.array(yerr, float)
    good = np.isfinite(s) & (s > 0)
    if not good.any():
        return None
    s[~good] = np.median(s[good])
    floor = 1e-3 * np.max(np.abs(y)) if np.max(np.abs(y)) > 0 else 0.0
    return np.maximum(s, floor) if floor > 0 else s


def _curve_fit(name, model, func, x, y, yerr, p0, names, *, bounds=(-np.inf, np.inf),
               condition=None):
    from scipy.optimize import curve_fit

    res = FitResult(name, model, n_points=len(x), x=x, y=y, yerr=yerr,
                    condition=dict(condition or {}), func=func)
    k = len(names)
    if len(x) < k:
        res.reason = f"{len(x)} usable point(s) for {k} parameters"
        return res
    sigma = _sigma(yerr, y)
    try:
        popt, pcov = curve_fit(func, x, y, p0=p0, sigma=sigma,
                               absolute_sigma=sigma is not None, bounds=bounds,
                               maxfev=20000)
    except (RuntimeError, ValueError, TypeError) as exc:
        res.reason = f"curve_fit failed: {exc}"
        return res
    resid = (y - func(x, *popt)) / (sigma if sigma is not None else 1.0)
    res.chi2 = float(resid @ resid)
    res.dof = len(x) - k
    res.params = dict(zip(names, map(float, popt)))
    if res.dof < 1:
        res.errors = dict.fromkeys(names)
        res.reason = (f"exactly determined ({len(x)} points, {k} parameters): no degree "
                      "of freedom left to estimate an error")
        return res
    if sigma is not None:
        birge = math.sqrt(res.chi2 / res.dof)
        if birge > 1:
            pcov = pcov * birge ** 2
    if not np.all(np.isfinite(pcov)):
        res.errors = dict.fromkeys(names)
        res.reason = "covariance could not be estimated (degenerate points)"
        return res
    res.cov = pcov
    res.errors = dict(zip(names, map(float, np.sqrt(np.clip(np.diag(pcov), 0, None)))))
    return res


# ---------------------------------------------------------------------- models
def linear_above(u, A_E, u_c):
    """Eq. (6) on the fluidized side only: ``A_E (u - u_c)``."""
    return A_E * (np.asarray(u, float) - u_c)


def piecewise_energy(u, A_E, u_c):
    """Full eq. (6): ``0`` for ``u < u_c``, ``A_E (u - u_c)`` above."""
    return A_E * np.clip(np.asarray(u, float) - u_c, 0.0, None)


def arrhenius(u, A, eps):
    """Eqs. (13)/(16): ``A exp(eps / u)``."""
    return A * np.exp(eps / np.asarray(u, float))


def log_height(st, C_H, D_H):
    """Eq. (18): ``C_H ln(St) + D_H``."""
    return C_H * np.log(np.asarray(st, float)) + D_H


def line(x, slope, intercept):
    """``slope x + intercept``."""
    return slope * np.asarray(x, float) + intercept


def proportional(x, slope):
    """``slope x``."""
    return slope * np.asarray(x, float)


# ------------------------------------------------------------------------ fits
def fit_energy_flow(flow, E_mean, E_err=None, phase=None, *, method="fluidized",
                    condition=None):
    """Fit eq. (6), ``E-bar(u_inf) = A_E (u_inf - u_c)`` for ``u_inf > u_c``.

    Parameters
    ----------
    flow : array_like, shape (n,)
        ``u_inf`` [U0].
    E_mean, E_err : array_like, shape (n,)
        ``E-bar`` and its error [U0^2].
    phase : array_like of str, shape (n,), optional
        Phases (:mod:`~ase_fluidbed.analysis.phases`).
    method : {"fluidized", "piecewise"}
        ``"fluidized"`` (default): fit the straight line to the fluidized points only
        (phase not ``"fixed"``; without phases, points with ``E-bar > 0``), so that the
        fixed points, whose ``E-bar`` is zero within noise, do not bend it.
        ``"piecewise"``: fit the full model ``A_E max(u - u_c, 0)`` to all points (fixed
        ones included), which uses the fixed points to bound ``u_c`` from below and does
        not depend on the phase threshold.
    condition : dict, optional
        Stored in the result (e.g. ``{"stokes": 10}``).

    Returns
    -------
    FitResult
        Parameters ``A_E`` [U0] and ``u_c`` [U0].
    """
    x, y, e = _clean(flow, E_mean, E_err)
    ph = None
    if phase is not None:
        ph = np.asarray(phase, dtype=object).ravel()
        ph = ph[np.isfinite(np.asarray(flow, float).ravel()) &
                np.isfinite(np.asarray(E_mean, float).ravel())]
    if method == "fluidized":
        sel = np.isin(ph, FLUIDIZED) if ph is not None else y > 0
        x, y = x[sel], y[sel]
        e = None if e is None else e[sel]
        if len(x) >= 2 and np.ptp(x) > 0:
            a, b = np.polyfit(x, y, 1)
            p0 = (a, -b / a if a != 0 else x.min())
        else:
            p0 = (1.0, 0.0)
        return _curve_fit("energy_flow", "E = A_E (u - u_c), fluidized points",
                          linear_above, x, y, e, p0, ("A_E", "u_c"), condition=condition)
    if method == "piecewise":
        if len(x) >= 2 and np.ptp(x) > 0:
            hi = y > 0.1 * np.max(y) if np.max(y) > 0 else np.ones_like(y, bool)
            if hi.sum() >= 2 and np.ptp(x[hi]) > 0:
                a, b = np.polyfit(x[hi], y[hi], 1)
                p0 = (max(a, 1e-12), float(np.clip(-b / a if a else x.min(), x.min(), x.max())))
            else:
                p0 = (1.0, float(x.min()))
        else:
            p0 = (1.0, 0.0)
        lo_u = float(x.min() - np.ptp(x)) if len(x) else -np.inf
        hi_u = float(x.max()) if len(x) else np.inf
        p0 = (p0[0], float(np.clip(p0[1], lo_u, hi_u)))
        return _curve_fit("energy_flow", "E = A_E max(u - u_c, 0), all points",
                          piecewise_energy, x, y, e, p0, ("A_E", "u_c"),
                          bounds=((0.0, lo_u), (np.inf, hi_u)), condition=condition)
    raise ValueError(f"method must be 'fluidized' or 'piecewise', got {method!r}")


def fit_arrhenius(flow, y, yerr=None, *, name="arrhenius", param="eps", condition=None):
    """Fit ``y = A exp(eps / u_inf)`` (eq. 13 for ``mu_e``, eq. 16 for ``C4/C2^2``).

    The starting point comes from a straight line of ``ln y`` against ``1/u_inf`` over
    the positive points; the fit itself is on ``y`` (so points with ``y <= 0``, possible
    for ``C4/C2^2``, keep their weight).

    Parameters
    ----------
    flow : array_like, shape (n,)
        ``u_inf`` [U0] (> 0; pass fluidized points only).
    y, yerr : array_like, shape (n,)
    name : str
    param : str
        Name of the exponent in the result (``"epsilon"``, ``"epsilon_prime"``).
    condition : dict, optional

    Returns
    -------
    FitResult
        Parameters ``A`` and ``param`` [U0].
    """
    x, y, e = _clean(flow, y, yerr)
    keep = x > 0
    x, y = x[keep], y[keep]
    e = None if e is None else e[keep]
    pos = y > 0
    if pos.sum() >= 2 and np.ptp(1 / x[pos]) > 0:
        slope, icpt = np.polyfit(1 / x[pos], np.log(y[pos]), 1)
        p0 = (math.exp(icpt), slope)
    else:
        p0 = (float(np.mean(y)) if len(y) else 1.0, 0.1)
    return _curve_fit(name, f"y = A exp({param} / u)", arrhenius, x, y, e, p0,
                      ("A", param), condition=condition)


def fit_log_height(stokes, H_mean, H_err=None, *, condition=None):
    """Fit eq. (18), ``H-bar(St) = C_H ln(St) + D_H`` (pass bubbling points only).

    Parameters
    ----------
    stokes : array_like, shape (n,)
        ``St`` (> 0).
    H_mean, H_err : array_like, shape (n,)
        [a].
    condition : dict, optional

    Returns
    -------
    FitResult
        Parameters ``C_H`` [a] and ``D_H`` [a] (``D_H`` = height at ``St = 1``).
    """
    x, y, e = _clean(stokes, H_mean, H_err)
    keep = x > 0
    x, y = x[keep], y[keep]
    e = None if e is None else e[keep]
    p0 = np.polyfit(np.log(x), y, 1) if len(x) >= 2 and np.ptp(x) > 0 else (1.0, 0.0)
    return _curve_fit("log_height", "H = C_H ln(St) + D_H", log_height, x, y, e,
                      tuple(p0), ("C_H", "D_H"), condition=condition)


def fit_linear(x, y, yerr=None, *, through_origin=False, name="linear", condition=None):
    """Straight line ``slope x + intercept`` (or ``slope x``), e.g. ``C_H(u_inf)``
    (Fig. 15: "C_H is linear for u_inf").

    Returns
    -------
    FitResult
        Parameters ``slope`` (and ``intercept``).
    """
    x, y, e = _clean(x, y, yerr)
    if through_origin:
        p0 = (float(np.sum(x * y) / np.sum(x * x)) if len(x) and np.any(x) else 1.0,)
        return _curve_fit(name, "y = slope x", proportional, x, y, e, p0, ("slope",),
                          condition=condition)
    p0 = tuple(np.polyfit(x, y, 1)) if len(x) >= 2 and np.ptp(x) > 0 else (1.0, 0.0)
    return _curve_fit(name, "y = slope x + intercept", line, x, y, e, p0,
                      ("slope", "intercept"), condition=condition)


def _crossing(ls, lv, lthr):
    for i in range(len(ls) - 1):
        if lv[i] < lthr <= lv[i + 1]:
            return ls[i] + (lthr - lv[i]) * (ls[i + 1] - ls[i]) / (lv[i + 1] - lv[i]), i
    return None, None


def _hinge_result(res, st, vh, ve):
    from .transition import hinge_fit

    h = hinge_fit(st, vh, ve)
    res.condition.update({"plateau": _f(h.plateau), "slope": _f(h.slope),
                          "slope_err": _f(h.slope_err), "p_break": _f(h.p_break),
                          "first_rising": _f(h.first_rising),
                          "sigma_ln": _f(h.sigma_ln)})
    res.chi2, res.dof = h.chi2, h.dof
    if not h.supported:
        res.reason = h.reason
        return res
    res.params = {"st_transition": h.st_transition}
    res.errors = {"st_transition": h.st_transition * h.sigma_ln}
    return res


def transition_stokes(stokes, V_H, V_H_err=None, phase=None, *, method="hinge",
                      n_mc=2000, seed=0, condition=None):
    """``St`` of the channel--bubble transition from ``V_H(St)`` at one ``u_inf``
    (paper Fig. 6: "transition around St = 5" at ``u_inf = 0.3``).

    Methods
    -------
    ``"hinge"`` (default)
        Where ``V_H(St)`` leaves its small-``St`` plateau: the broken-line fit of
        :func:`ase_fluidbed.analysis.transition.hinge_fit` (``phase`` only drops fixed
        points).  No value, with a reason, when the break is not resolved.
    ``"geometric-mean"``
        The channeling plateau ``V_c`` and bubbling plateau ``V_b`` are the geometric
        means of ``V_H`` over the channeling and the bubbling points (with ``phase``),
        or over the lowest and highest third in ``St`` (without).  The transition is the
        first upward crossing of ``sqrt(V_c V_b)`` by ``V_H(St)``, interpolated linearly
        in ``(ln St, ln V_H)`` between neighbouring points.
    ``"steepest"``
        The geometric midpoint of the two neighbouring points between which
        ``ln V_H`` rises most steeply against ``ln St``.

    Error (in ``ln St``, converted to ``St`` by ``St* sigma_ln``): the Monte-Carlo
    scatter of the crossing when ``V_H`` is redrawn from log-normal distributions with
    the given errors (``n_mc`` draws), combined in quadrature with the grid resolution
    ``Delta ln St / sqrt(12)`` of the bracketing pair (the crossing is only known to lie
    somewhere between two simulated ``St``).

    Parameters
    ----------
    stokes, V_H, V_H_err : array_like, shape (n,)
        ``St``, ``V_H`` [a^2] and its error at one ``u_inf``.
    phase : array_like of str, shape (n,), optional
    method : {"hinge", "geometric-mean", "steepest"}
    n_mc : int
    seed : int
    condition : dict, optional

    Returns
    -------
    FitResult
        Parameter ``st_transition`` (and ``V_c``, ``V_b``, ``threshold`` in
        ``condition``).
    """
    st = np.asarray(stokes, float).ravel()
    vh = np.asarray(V_H, float).ravel()
    ve = None if V_H_err is None else np.broadcast_to(np.asarray(V_H_err, float), st.shape)
    ph = None if phase is None else np.asarray(phase, dtype=object).ravel()
    ok = np.isfinite(st) & np.isfinite(vh) & (st > 0) & (vh > 0)
    if ph is not None:
        ok &= ph != FIXED
    order = np.argsort(st[ok])
    st, vh = st[ok][order], vh[ok][order]
    ve = None if ve is None else ve[ok][order]
    ph = None if ph is None else ph[ok][order]
    res = FitResult("st_transition", f"V_H(St) crossing, {method}", n_points=len(st),
                    x=st, y=vh, yerr=ve, condition=dict(condition or {}))
    if len(st) < 2:
        res.reason = f"{len(st)} fluidized point(s) with V_H > 0; need >= 2"
        return res
    if method == "hinge":
        return _hinge_result(res, st, vh, ve)
    ls = np.log(st)

    def locate(v):
        lv = np.log(v)
        if method == "steepest":
            slopes = np.diff(lv) / np.diff(ls)
            i = int(np.argmax(slopes))
            if slopes[i] <= 0:
                return None, None, None
            return 0.5 * (ls[i] + ls[i + 1]), i, None
        if ph is not None:
            low, high = v[ph == CHANNELING], v[ph == BUBBLING]
        else:
            k = max(1, len(v) // 3)
            low, high = v[:k], v[-k:]
        if len(low) == 0 or len(high) == 0:
            return None, None, "needs both channeling and bubbling points"
        lthr = 0.5 * (np.mean(np.log(low)) + np.mean(np.log(high)))
        if np.mean(np.log(high)) <= np.mean(np.log(low)):
            return None, None, "V_H of the bubbling points is not above the channeling ones"
        x, i = _crossing(ls, lv, lthr)
        return x, i, None if x is not None else "V_H never crosses the plateau mean"

    if method not in ("geometric-mean", "steepest"):
        raise ValueError(f"method must be 'hinge', 'geometric-mean' or 'steepest', "
                         f"got {method!r}")
    x0, i0, why = locate(vh)
    if x0 is None:
        res.reason = why or "V_H does not rise with St"
        return res
    grid = (ls[i0 + 1] - ls[i0]) / math.sqrt(12.0)
    mc = 0.0
    if ve is not None and np.any(np.isfinite(ve) & (ve > 0)) and n_mc > 0:
        rng = np.random.default_rng(seed)
        s = np.where(np.isfinite(ve) & (ve > 0), ve / vh, 0.0)
        draws = []
        for _ in range(int(n_mc)):
            x, _, _ = locate(vh * np.exp(rng.normal(0.0, 1.0, vh.shape) * s))
            if x is not None:
                draws.append(x)
        if len(draws) >= 10:
            mc = float(np.std(draws))
    sig = math.hypot(grid, mc)
    value = float(np.exp(x0))
    res.params = {"st_transition": value}
    res.errors = {"st_transition": value * sig}
    res.dof = len(st) - 1
    res.condition.update({"bracket": [float(st[i0]), float(st[i0 + 1])],
                          "sigma_ln_grid": float(grid), "sigma_ln_mc": float(mc)})
    if method == "geometric-mean":
        if ph is not None:
            low, high = vh[ph == CHANNELING], vh[ph == BUBBLING]
        else:
            k = max(1, len(vh) // 3)
            low, high = vh[:k], vh[-k:]
        vc, vb = float(np.exp(np.mean(np.log(low)))), float(np.exp(np.mean(np.log(high))))
        res.condition.update({"V_c": vc, "V_b": vb, "threshold": math.sqrt(vc * vb)})
    return res


# -------------------------------------------------------------------- fit_all
def _col(table, name, n):
    v = table.get(name)
    if v is None:
        return np.full(n, np.nan)
    return np.asarray(v)


def _pick(values, ref, ok_counts, min_points):
    """Value in ``values`` closest (log scale) to ``ref`` with enough points."""
    cands = [v for v in values if ok_counts.get(v, 0) >= min_points and v > 0]
    if not cands:
        return None
    return min(cands, key=lambda v: (abs(math.log(v / ref)), v))


def _round(v):
    return float(f"{float(v):.10g}")


def fit_all(table, *, stokes_ref=10.0, flow_ref=0.3, energy_method="fluidized",
            transition_method="hinge", min_points=3, aggregate=True):
    """All fits of the paper on a summary table (one row per run).

    Reference conditions follow the paper's figures: ``u_c``, ``A_E``, ``epsilon``,
    ``epsilon'`` at ``St = stokes_ref`` (10; Figs. 5, 10, 12); ``st_transition``,
    ``C_H``, ``D_H`` at ``u_inf = flow_ref`` (0.3; Figs. 6, 14).  When the table has no
    such value with enough points, the nearest one (log scale) that has is used, and
    the ``condition`` of each entry says which.

    Parameters
    ----------
    table : dict of str -> array_like
        Columns of ``summary.csv`` (:func:`ase_fluidbed.analysis.summary.read_table`):
        at least ``flow``, ``stokes``, ``E_mean``, ``E_err``, ``H_mean``, ``H_err``,
        ``V_H``, ``V_H_err``, ``mu_e``, ``mu_e_err``, ``c4c2``, ``c4c2_err``, ``phase``
        (rows with a ``status`` other than ``"ok"`` are dropped).
    stokes_ref, flow_ref : float
    energy_method : {"fluidized", "piecewise"}
        See :func:`fit_energy_flow`.
    transition_method : {"hinge", "geometric-mean", "steepest"}
    min_points : int
        Points a reference condition needs (default 3, one more than two parameters).
    aggregate : bool
        Average seeds at equal ``(u_inf, St)`` first
        (:func:`ase_fluidbed.analysis.summary.aggregate_points`).

    Returns
    -------
    fits : dict
        ``{key: entry}`` for the keys of :data:`FIT_KEYS`, each entry
        ``{"value", "error", "reason", "condition", "n_points", "params", "paper", ...}``
        (``value``/``error`` None with a ``reason`` when impossible).  ``u_c`` carries
        ``by_stokes`` (the fit at every ``St``), ``st_transition`` carries ``by_flow``
        (the transition on every ``u_inf`` line with enough fluidized points), ``C_H``
        carries ``vs_flow`` (``C_H`` at every ``u_inf`` and the linear fit ``C_H(u_inf)``).
    results : dict of str -> FitResult
        The fit objects (``"energy_flow"``, ``"mu_flow"``, ``"c4c2_flow"``,
        ``"height_stokes"``, ``"transition"``, ``"C_H_flow"``, ``"energy_flow@St=..."``).
    """
    from .summary import aggregate_points

    t = aggregate_points(table) if aggregate else dict(table)
    n = len(np.asarray(t.get("flow", [])))
    flow = np.asarray(t.get("flow", np.zeros(0)), float)
    st = np.asarray(t.get("stokes", np.zeros(0)), float)
    phase = np.asarray(t.get("phase", np.array([""] * n, object)), dtype=object)
    if "status" in t:
        keep = np.asarray(t["status"], dtype=object) == "ok"
    else:
        keep = np.ones(n, bool)
    fl = np.isin(phase, FLUIDIZED)
    col = {k: _col(t, k, n).astype(float) for k in
           ("E_mean", "E_err", "H_mean", "H_err", "V_H", "V_H_err", "mu_e", "mu_e_err",
            "c4c2", "c4c2_err")}
    fits, results = {}, {}
    stokes_vals = sorted({_round(s) for s in st[keep]})
    flow_vals = sorted({_round(u) for u in flow[keep]})

    def at_st(s):
        return keep & np.isclose(st, s, rtol=1e-9)

    def at_u(u):
        return keep & np.isclose(flow, u, rtol=1e-9)

    def none_entry(reason, **cond):
        return {"value": None, "error": None, "reason": reason, "condition": cond,
                "n_points": 0}

    # --- eq. 6 at every St, reference at stokes_ref
    counts = {}
    by_st = []
    for s in stokes_vals:
        m = at_st(s) & (fl if energy_method == "fluidized" else True)
        counts[s] = int(m.sum())
        r = fit_energy_flow(flow[at_st(s)], col["E_mean"][at_st(s)], col["E_err"][at_st(s)],
                            phase[at_st(s)], method=energy_method, condition={"stokes": s})
        results[f"energy_flow@St={s:g}"] = r
        by_st.append({"stokes": s, "u_c": _f(r.params.get("u_c")),
                      "u_c_err": _f(r.errors.get("u_c")), "A_E": _f(r.params.get("A_E")),
                      "A_E_err": _f(r.errors.get("A_E")), "n_points": r.n_points,
                      "reason": r.reason})
    s_ref = _pick(stokes_vals, stokes_ref, counts, min_points)
    if s_ref is None:
        why = (f"no St with >= {min_points} "
               f"{'fluidized ' if energy_method == 'fluidized' else ''}points in u_inf")
        fits["u_c"] = none_entry(why, stokes_reference=stokes_ref)
        fits["A_E"] = none_entry(why, stokes_reference=stokes_ref)
    else:
        r = results[f"energy_flow@St={s_ref:g}"]
        r.condition["stokes_reference"] = stokes_ref
        results["energy_flow"] = r
        fits["u_c"] = r.entry("u_c", {"by_stokes": by_st})
        fits["A_E"] = r.entry("A_E")

    # --- eqs. 13 and 16 at stokes_ref, fluidized points
    for key, ycol, name in (("epsilon", "mu_e", "mu_flow"),
                            ("epsilon_prime", "c4c2", "c4c2_flow")):
        cnt = {s: int((at_st(s) & fl & np.isfinite(col[ycol])).sum()) for s in stokes_vals}
        s_ref2 = _pick(stokes_vals, stokes_ref, cnt, min_points)
        if s_ref2 is None:
            fits[key] = none_entry(f"no St with >= {min_points} fluidized points with finite "
                                   f"{ycol}", stokes_reference=stokes_ref)
            continue
        m = at_st(s_ref2) & fl & np.isfinite(col[ycol])
        if ycol == "mu_e":
            m &= col[ycol] > 0
        r = fit_arrhenius(flow[m], col[ycol][m], col[ycol + "_err"][m], name=name,
                          param=key, condition={"stokes": s_ref2,
                                                "stokes_reference": stokes_ref})
        results[name] = r
        fits[key] = r.entry(key)

    # --- V_H(St) transition at flow_ref
    cnt = {u: int((at_u(u) & fl & np.isfinite(col["V_H"])).sum()) for u in flow_vals}
    u_ref = _pick(flow_vals, flow_ref, cnt, min_points)
    if u_ref is None:
        fits["st_transition"] = none_entry(f"no u_inf with >= {min_points} fluidized points "
                                           "in St", flow_reference=flow_ref)
    else:
        m = at_u(u_ref) & fl
        r = transition_stokes(st[m], col["V_H"][m], col["V_H_err"][m], phase[m],
                              method=transition_method,
                              condition={"flow": u_ref, "flow_reference": flow_ref})
        results["transition"] = r
        by_flow = []
        for u in flow_vals:
            if cnt.get(u, 0) < min_points:
                continue
            m = at_u(u) & fl
            ru = transition_stokes(st[m], col["V_H"][m], col["V_H_err"][m], phase[m],
                                   method=transition_method, condition={"flow": u})
            results[f"transition@u={u:g}"] = ru
            by_flow.append({"flow": u, "st_transition": _f(ru.params.get("st_transition")),
                            "st_transition_err": _f(ru.errors.get("st_transition")),
                            "bracket": ru.condition.get("bracket"), "reason": ru.reason})
        fits["st_transition"] = r.entry("st_transition", {"by_flow": by_flow})

    # --- eq. 18 at every u_inf (bubbling points), reference at flow_ref
    ch_rows = []
    cnt = {}
    for u in flow_vals:
        m = at_u(u) & (phase == BUBBLING) & np.isfinite(col["H_mean"])
        cnt[u] = int(m.sum())
        r = fit_log_height(st[m], col["H_mean"][m], col["H_err"][m], condition={"flow": u})
        results[f"height_stokes@u={u:g}"] = r
        if r.params:
            ch_rows.append((u, r.params["C_H"], r.errors.get("C_H")))
    u_ref = _pick(flow_vals, flow_ref, cnt, min_points)
    if u_ref is None:
        why = f"no u_inf with >= {min_points} bubbling points in St"
        fits["C_H"] = none_entry(why, flow_reference=flow_ref)
        fits["D_H"] = none_entry(why, flow_reference=flow_ref)
    else:
        r = results[f"height_stokes@u={u_ref:g}"]
        r.condition["flow_reference"] = flow_ref
        results["height_stokes"] = r
        good = [(u, c, e) for u, c, e in ch_rows if e is not None]
        if len(good) >= 2:
            cu = fit_linear([g[0] for g in good], [g[1] for g in good],
                            [g[2] for g in good], name="C_H_flow")
            results["C_H_flow"] = cu
            vs = {"flows": [g[0] for g in good], "C_H": [g[1] for g in good],
                  "C_H_err": [g[2] for g in good],
                  "slope": {"value": _f(cu.params.get("slope")),
                            "error": _f(cu.errors.get("slope"))},
                  "intercept": {"value": _f(cu.params.get("intercept")),
                                "error": _f(cu.errors.get("intercept"))},
                  "reason": cu.reason}
        else:
            vs = {"flows": [g[0] for g in good], "C_H": [g[1] for g in good],
                  "C_H_err": [g[2] for g in good], "slope": None, "intercept": None,
                  "reason": f"C_H with an error at {len(good)} u_inf value(s); need >= 2"}
        fits["C_H"] = r.entry("C_H", {"vs_flow": vs})
        fits["D_H"] = r.entry("D_H")

    for k in FIT_KEYS:
        fits[k]["paper"] = PAPER[k]
    return {k: fits[k] for k in FIT_KEYS}, results
