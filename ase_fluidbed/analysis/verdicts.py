"""The paper's claims, our number for each, its distance from the paper and a verdict.

Every claim of Ichiki & Hayakawa's Sec. III--IV is turned into a test on the fits of
:func:`~ase_fluidbed.analysis.fits.fit_all` and the seed-aggregated table:

=====================================  ==============================================
claim                                  test
=====================================  ==============================================
u_c independent of St                  chi^2 of the u_c(St) values about their mean
E-bar linear in u_inf above u_c        chi^2/dof of the eq. (6) fit at St = 10
E-bar(St) peaks near the transition    St of the largest E-bar against the transition
transition near St = 5 at u = 0.3      ln(St*/5) against its error (onset of the rise)
  ... read on the grid                 5 in the bracket of the first St above the plateau
epsilon = 0.113 +- 0.017 (eq. 13)      (ours - paper) / combined error
epsilon' = 0.175 +- 0.045 (eq. 16)     the same
H-bar flat in the channeling phase     slope of H-bar against ln St over channeling
C_H = 3.087 +- 0.055 (eq. 18)          (ours - paper) / combined error
D_H = 16.51 +- 0.14 (eq. 18)           the same
C_H and D_H together                   chi^2 of both with the fit's covariance
C_H proportional to u_inf              intercept of C_H(u_inf) against 0
=====================================  ==============================================

Verdicts: **reproduced** when the test is passed within 2 combined sigmas (or a chi^2
with p > 0.01), **differs** beyond 3 sigmas (p < 0.001), **marginal** in between, and
**not resolved** when our error is too large to tell (larger than the effect tested) or
the quantity could not be measured -- always with the reason.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import stats

from .fits import _sigma as _fit_sigma
from .fits import fit_linear
from .paper import PAPER, grid_sigma_ln
from .phases import CHANNELING

REPRODUCED, DIFFERS, MARGINAL, UNRESOLVED = ("reproduced", "differs", "marginal",
                                             "not resolved")


def _verdict_sigma(z):
    a = abs(z)
    return REPRODUCED if a < 2 else (DIFFERS if a > 3 else MARGINAL)


def _verdict_p(p):
    return REPRODUCED if p > 0.01 else (DIFFERS if p < 0.001 else MARGINAL)


def _claim(name, paper, ours, err, z, verdict, why):
    return {"claim": name, "paper": paper, "ours": ours, "error": err, "sigma": z,
            "verdict": verdict, "reason": why}


def compare_value(name, entry, paper=None):
    """Claim ``value = paper +- error`` against a fit entry of ``fits.json``.

    Parameters
    ----------
    name : str
    entry : dict
        ``{"value", "error", "reason"}``.
    paper : dict, optional
        ``{"value", "error"}`` (default: :data:`~ase_fluidbed.analysis.fits.PAPER` of
        ``name``).

    Returns
    -------
    dict
        ``claim, paper, ours, error, sigma, verdict, reason``.
    """
    p = PAPER[name] if paper is None else paper
    v, e = entry.get("value"), entry.get("error")
    if v is None or e is None:
        return _claim(name, p["value"], v, e, None, UNRESOLVED,
                      entry.get("reason") or "no error")
    comb = math.hypot(e, p.get("error") or 0.0)
    z = (v - p["value"]) / comb if comb > 0 else float("inf")
    if e > abs(p["value"]):
        return _claim(name, p["value"], v, e, z, UNRESOLVED,
                      f"our error {e:.3g} exceeds the paper's value")
    return _claim(name, p["value"], v, e, z, _verdict_sigma(z),
                  f"{z:+.2f} combined sigma")


def uc_independent_of_stokes(by_stokes):
    """Claim 'u_c is independent of St' from the eq. (6) fit at every St.

    Parameters
    ----------
    by_stokes : list of dict
        ``fits["u_c"]["by_stokes"]``: ``stokes, u_c, u_c_err``.
    """
    rows = [(b["stokes"], b["u_c"], b["u_c_err"]) for b in by_stokes or []
            if b.get("u_c") is not None and b.get("u_c_err")]
    if len(rows) < 2:
        return _claim("u_c independent of St", "independent", None, None, None,
                      UNRESOLVED, f"u_c with an error at {len(rows)} St value(s)")
    st, u, e = (np.array(c, float) for c in zip(*rows))
    w = 1 / e ** 2
    mean = float(np.sum(w * u) / np.sum(w))
    chi2 = float(np.sum(w * (u - mean) ** 2))
    p = float(stats.chi2.sf(chi2, len(u) - 1))
    slope = fit_linear(np.log(st), u, e, name="u_c_lnSt")
    extra = ""
    if slope.params:
        extra = (f"; slope du_c/dln St = {slope.params['slope']:.3g} +- "
                 f"{slope.errors.get('slope', float('nan')):.2g}")
    return _claim("u_c independent of St", "independent", mean,
                  float(1 / math.sqrt(np.sum(w))), None, _verdict_p(p),
                  f"this work: the weighted mean of u_c(St) (the St = 10 fit alone is in "
                  f"'Paper vs this run'); chi^2 = {chi2:.3g} for {len(u) - 1} dof "
                  f"(p = {p:.3g}) about the mean, {len(u)} St values{extra}; the u_c errors "
                  "are Birge-inflated where eq. (6) fits badly, so this test has low power")


def energy_linear_above_uc(fit_result):
    """Claim 'E-bar is linear in u_inf above u_c' from the eq. (6) FitResult."""
    r = fit_result
    if r is None or not r.params or r.dof < 1 or not np.isfinite(r.chi2):
        return _claim("E-bar linear in u_inf above u_c", "linear", None, None, None,
                      UNRESOLVED, getattr(r, "reason", None) or "no eq. (6) fit")
    p = float(stats.chi2.sf(r.chi2, r.dof))
    worst = ""
    sig = None if r.x is None else _fit_sigma(r.yerr, np.asarray(r.y, float))
    if sig is not None and len(r.x):
        # which points carry the chi^2 (with the sigmas the fit used): a misfit at one end
        # is not a curved law
        z = (np.asarray(r.y, float) - r.predict(r.x)) / sig
        k = np.argsort(-np.abs(z))[:2]
        worst = "; largest residuals " + ", ".join(
            f"u = {r.x[i]:g}: {z[i]:+.1f} sigma" for i in k if np.isfinite(z[i]))
    return _claim("E-bar linear in u_inf above u_c", "linear", float(r.chi2 / r.dof), None,
                  None, _verdict_p(p),
                  f"chi^2/dof = {r.chi2 / r.dof:.3g} ({r.dof} dof, p = {p:.3g}) over "
                  f"{r.n_points} fluidized points at St = {r.condition.get('stokes')}{worst}")


def energy_peak_near_transition(stokes, E_mean, E_err, st_transition, st_err):
    """Claim 'E-bar(St) peaks near the channel-bubble transition' on one u_inf line.

    The peak is the St of the largest E-bar; it agrees when it is one of the two grid
    values next to the transition St (within its error) or the transition lies in the
    peak's neighbouring grid interval.
    """
    st = np.asarray(stokes, float)
    e = np.asarray(E_mean, float)
    ok = np.isfinite(st) & np.isfinite(e)
    if ok.sum() < 3 or st_transition is None:
        return _claim("E-bar(St) peaks near the transition", "peak at transition", None,
                      None, None, UNRESOLVED,
                      "no transition located" if st_transition is None else
                      f"{int(ok.sum())} points")
    order = np.argsort(st[ok])
    st, e = st[ok][order], e[ok][order]
    err = np.asarray(E_err, float)[ok][order]
    k = int(np.argmax(e))
    lo, hi = st[max(k - 1, 0)], st[min(k + 1, len(st) - 1)]
    s_lo = st_transition - (st_err or 0.0)
    s_hi = st_transition + (st_err or 0.0)
    edge = k in (0, len(st) - 1)
    # is the maximum resolved from its neighbours?
    nb = [i for i in (k - 1, k + 1) if 0 <= i < len(st)]
    z = min((e[k] - e[i]) / math.hypot(err[k], err[i]) for i in nb)
    why = (f"largest E-bar {e[k]:.3g} at St = {st[k]:g} (next-highest neighbour "
           f"{z:.1f} sigma below); transition at St = {st_transition:.3g} +- "
           f"{st_err or 0:.2g}")
    if edge:
        return _claim("E-bar(St) peaks near the transition", "peak at transition",
                      float(st[k]), None, None, DIFFERS if z > 3 else UNRESOLVED,
                      why + "; the maximum is at the end of the St range")
    if z < 1:
        return _claim("E-bar(St) peaks near the transition", "peak at transition",
                      float(st[k]), None, None, UNRESOLVED, why + "; no resolved peak")
    near = s_hi >= lo and s_lo <= hi
    span = (f"St* +- sigma = [{s_lo:.3g}, {s_hi:.3g}] {'overlaps' if near else 'misses'} "
            f"the peak's neighbour interval [{lo:g}, {hi:g}]")
    return _claim("E-bar(St) peaks near the transition", "peak at transition",
                  float(st[k]), None, None, REPRODUCED if near else DIFFERS,
                  why + "; " + span)


def transition_near(entry, paper_st=5.0):
    """Claim 'the transition is observed around St = 5' at u_inf = 0.3."""
    v, e = entry.get("value"), entry.get("error")
    if v is None or not e:
        return _claim("transition near St = 5 (u = 0.3)", paper_st, v, e, None, UNRESOLVED,
                      entry.get("reason") or "no error")
    sig_ln = e / v
    # the paper gives no error, but reads St = 5 off its grid: that spacing is its error
    sig_paper = grid_sigma_ln(paper_st) or 0.0
    z = math.log(v / paper_st) / math.hypot(sig_ln, sig_paper)
    why = (f"ln(St*/5) = {math.log(v / paper_st):+.2f} against sigma_ln = {sig_ln:.2f} "
           f"(ours) ⊕ {sig_paper:.2f} (the paper's grid reading, no error stated; in "
           "quadrature)")
    first = (entry.get("condition") or {}).get("first_rising")
    if first is not None:
        # the hinge gives the onset of the rise; a reader of V_H on a grid of St calls the
        # first point of intermediate V_H the transition: say which point that is
        why += (f"; St* is the onset of the V_H rise extrapolated down to the plateau "
                f"(the first simulated St above it is {first:g}; see the grid reading)")
    return _claim("transition near St = 5 (u = 0.3)", paper_st, v, e, z, _verdict_sigma(z),
                  why)


def transition_read_near(reading, paper_st=5.0):
    """Claim 'the transition is observed around St = 5' at u_inf = 0.3, read as the paper
    reads its Fig. 6: the first simulated St whose V_H is above the channeling plateau
    (:func:`~ase_fluidbed.analysis.transition.first_above_plateau`).

    The paper's St = 5 is a point of a grid (0.1, 0.5, 1, 2, 5, 10, ...), so the reading
    is known only to the bracket ``(previous, first]``: reproduced when the paper's value
    lies in it, differs when it lies outside by a whole grid step or more, marginal else.
    """
    name = "transition near St = 5 (u = 0.3), read on the grid"
    first = getattr(reading, "first", None)
    if first is None or not math.isfinite(first):
        return _claim(name, paper_st, None, None, None, UNRESOLVED,
                      getattr(reading, "reason", None) or "no reading")
    prev = reading.previous
    why = (f"first simulated St with V_H above the plateau ({reading.plateau:.3g} a^2) "
           f"by {reading.z_first:.1f} sigma: {first:g}; the transition lies in "
           f"({prev:g}, {first:g}]")
    if prev < paper_st <= first:
        return _claim(name, paper_st, first, None, None, REPRODUCED,
                      why + "; the paper's St lies in it")
    # grid steps, in ln St, from the bracket to the paper's value
    step = math.log(first / prev)
    off = math.log(paper_st / first) if paper_st > first else math.log(prev / paper_st)
    return _claim(name, paper_st, first, None, None,
                  DIFFERS if off >= step * (1 - 1e-9) else MARGINAL,
                  why + f"; the paper's St lies {off / step:.2g} bracket widths outside")


def height_flat_in_channeling(stokes, H_mean, H_err, phase, c_h=None):
    """Claim 'H-bar is almost constant in the channeling phase' (Sec. IV, Fig. 14):
    the slope of H-bar against ln St over the channeling points of one line (``c_h``,
    our bubbling slope C_H [a] if given, is quoted beside it)."""
    ph = np.asarray(phase, dtype=object)
    m = (ph == CHANNELING) & np.isfinite(np.asarray(H_mean, float))
    if m.sum() < 3:
        return _claim("H-bar flat in the channeling phase", 0.0, None, None, None,
                      UNRESOLVED, f"{int(m.sum())} channeling point(s) on the line")
    r = fit_linear(np.log(np.asarray(stokes, float)[m]), np.asarray(H_mean, float)[m],
                   np.asarray(H_err, float)[m], name="H_lnSt_channeling")
    s, e = r.params.get("slope"), r.errors.get("slope")
    if s is None or not e:
        return _claim("H-bar flat in the channeling phase", 0.0, s, e, None, UNRESOLVED,
                      r.reason or "no slope error")
    z = s / e
    return _claim("H-bar flat in the channeling phase", 0.0, s, e, z, _verdict_sigma(z),
                  f"dH/dln St = {s:.3g} +- {e:.2g} a over {int(m.sum())} points"
                  + ("" if c_h is None else f" (bubbling: C_H = {c_h:.3g} a)"))


def height_fit_jointly(entry):
    """Claim 'H-bar = C_H ln St + D_H with C_H = 3.087 +- 0.055, D_H = 16.51 +- 0.14'
    (eq. 18, Fig. 14) as one test.

    The two fitted parameters are strongly correlated (D_H is the intercept at St = 1,
    outside the bubbling points), so their separate sigma-distances overstate the
    evidence.  ``chi^2 = d^T (C_ours + C_paper)^-1 d`` for 2 dof; the paper gives no
    covariance, so ``C_paper`` is taken diagonal, and, as a sensitivity, with our
    correlation (the same kind of fit has the same kind of correlation).

    Parameters
    ----------
    entry : dict
        The ``C_H`` entry of ``fits.json``: ``params`` (``C_H``, ``D_H`` with ``value``)
        and ``cov`` (rows and columns in the order of ``params``) [a^2].

    Returns
    -------
    dict
        ``claim, paper, ours, error, sigma, verdict, reason`` (verdict from the diagonal
        ``C_paper``).
    """
    name = "C_H and D_H jointly (eq. 18)"
    par = (entry or {}).get("params") or {}
    cov = (entry or {}).get("cov")
    if cov is None or "C_H" not in par or "D_H" not in par or \
            par["C_H"].get("value") is None or par["D_H"].get("value") is None:
        return _claim(name, None, None, None, None, UNRESOLVED, "no covariance of the fit")
    keys = list(par)
    i, j = keys.index("C_H"), keys.index("D_H")
    c = np.asarray(cov, float)[np.ix_([i, j], [i, j])]
    if not (np.all(np.isfinite(c)) and c[0, 0] > 0 and c[1, 1] > 0):
        return _claim(name, None, None, None, None, UNRESOLVED,
                      "the fit's covariance is degenerate")
    d = np.array([par["C_H"]["value"] - PAPER["C_H"]["value"],
                  par["D_H"]["value"] - PAPER["D_H"]["value"]])
    rho = float(c[0, 1] / math.sqrt(c[0, 0] * c[1, 1]))
    sp = np.array([PAPER["C_H"]["error"], PAPER["D_H"]["error"]])
    chi2 = float(d @ np.linalg.solve(c + np.diag(sp ** 2), d))
    paper_corr = np.outer(sp, sp) * np.array([[1.0, rho], [rho, 1.0]])
    chi2_corr = float(d @ np.linalg.solve(c + paper_corr, d))
    p = float(stats.chi2.sf(chi2, 2))
    return _claim(name, "3.087, 16.51", None, None, None, _verdict_p(p),
                  f"chi^2 = {chi2:.3g} for 2 dof (p = {p:.2g}); correlation of our C_H and "
                  f"D_H {rho:+.2f}; with the paper's errors given the same correlation "
                  f"chi^2 = {chi2_corr:.3g}")


def ch_proportional_to_flow(vs_flow):
    """Claim 'C_H is proportional to u_inf' (Fig. 15): the intercept of the linear fit
    of C_H(u_inf) against zero."""
    it = (vs_flow or {}).get("intercept")
    if not it or it.get("value") is None or not it.get("error"):
        return _claim("C_H proportional to u_inf", 0.0, None, None, None, UNRESOLVED,
                      (vs_flow or {}).get("reason") or "no C_H(u_inf) fit")
    z = it["value"] / it["error"]
    return _claim("C_H proportional to u_inf", 0.0, it["value"], it["error"], z,
                  _verdict_sigma(z),
                  f"intercept {it['value']:.3g} +- {it['error']:.2g} a over u_inf = "
                  + ", ".join(f"{u:g}" for u in vs_flow.get("flows", [])))
