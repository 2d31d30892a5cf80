"""Sections of a sweep report beyond the fits table: the grid's phase classification with
the distributions its cuts come from, the paper's claims with verdicts, and the
sensitivity of the results to the numerics (lubrication range, fast vs paper preset).

Pure functions from tables and dicts to markdown lines; :func:`ase_fluidbed.report.write_report`
assembles them.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .analysis.classify import ETA_MIN, MIN_VALUES, classify_grid
from .analysis.paper import PAPER
from .analysis.phases import FIXED, PHASES
from .analysis.statistics import resolved_from_zero
from .analysis.summary import aggregate_points, point_key as _key
from .analysis.verdicts import (ch_proportional_to_flow, compare_value,
                                energy_linear_above_uc, energy_peak_near_transition,
                                height_fit_jointly, height_flat_in_channeling, transition_near,
                                transition_read_near, uc_independent_of_stokes)


def classify_table(table, *, band=1.0):
    """Classify a per-run table by the grid-level cuts of its seed-aggregated points.

    Returns
    -------
    table : dict
        A copy with ``phase`` replaced by the grid's phase of the run's point and the
        per-run criterion kept as ``phase_run``.
    agg : dict
        The seed-aggregated table (one row per point) with the same ``phase``.
    grid : GridPhases
        Of ``agg``.
    """
    if "phase_run" in table:          # a table the report stamped before
        table = dict(table, phase=np.asarray(table["phase_run"], dtype=object))
    # a point has no per-run label: the seeds' phase_run stays in the per-run table
    agg = aggregate_points({k: v for k, v in table.items() if k != "phase_run"})
    grid = classify_grid(agg, band=band)
    agg = dict(agg, phase=grid.phase, phase_reason=grid.reason)
    lookup = {_key(u, s): p for u, s, p in zip(agg["flow"], agg["stokes"], grid.phase)}
    t = dict(table)
    n = len(np.asarray(t["flow"]))
    prev = t.get("phase_run", t.get("phase", [None] * n))   # a rerun keeps the per-run one
    t["phase_run"] = np.asarray(prev, dtype=object)
    ok = np.asarray(t.get("status", ["ok"] * n), dtype=object) == "ok"
    t["phase"] = np.array([lookup.get(_key(u, s)) if k else None
                           for u, s, k in zip(t["flow"], t["stokes"], ok)], dtype=object)
    return t, agg, grid


def _hinge_dict(h):
    return {"st_transition": h.st_transition, "sigma_ln": h.sigma_ln, "plateau": h.plateau,
            "slope": h.slope, "slope_err": h.slope_err, "first_rising": h.first_rising,
            "chi2": h.chi2, "dof": h.dof,
            "p_break": h.p_break, "supported": h.supported, "n_points": h.n_points,
            "reason": h.reason}


def phases_record(agg, grid):
    """``phases.json`` content: the cuts, every line's hinge fit and every point's
    features and phase."""
    cuts = {k: {"threshold": c.threshold, "eta": c.eta, "n_values": int(len(c.values)),
                "splits": bool(np.isfinite(c.eta) and c.eta >= ETA_MIN
                               and len(c.values) >= MIN_VALUES),
                "votes": k == "log_e"}
            for k, c in grid.cuts.items()}
    pts = []
    for i in range(len(grid.phase)):
        pts.append({"flow": float(agg["flow"][i]), "stokes": float(agg["stokes"][i]),
                    "n_seeds": int(agg.get("n_seeds", np.ones(len(grid.phase)))[i]),
                    "phase": grid.phase[i], "reason": grid.reason[i],
                    **{k: float(v[i]) for k, v in grid.features.items()}})
    return {"method": "fixed: Otsu cut of log10(E/u^2) over the grid; channeling/bubbling: "
                      "hinge fit of V_H(St) on each u_inf line (analysis.classify, "
                      "analysis.transition)",
            "eta_min": ETA_MIN, "cuts": cuts,
            "lines": [{"flow": u, **_hinge_dict(h)} for u, h in sorted(grid.lines.items())],
            "points": pts}


def phase_section(agg, grid):
    """Markdown: the cuts, the hinge fits, the counts per phase and the phase diagram."""
    c = grid.cuts
    L = ["## Phases from structure\n",
         "Each point's seeds are averaged first. **Fixed** against fluidized: a threshold "
         "learned from the grid itself (`analysis.classify`: Otsu's cut of the histogram "
         "of log10(Ē/u∞²), separability η = between-class / total variance; used only when "
         f"η ≥ {ETA_MIN:g}, i.e. the values really fall into two groups — one Gaussian "
         f"group gives 0.64 — and it rests on at least {MIN_VALUES} points). "
         "**Channeling** against **bubbling**: line by line in u∞, as the paper does "
         "(Fig. 6), where V_H(St) leaves its small-St plateau — the hinge fit "
         "ln V_H = c + b·max(0, ln St − ln St*) (`analysis.transition`), accepted when it "
         "beats one power law (p < 0.01, a parametric bootstrap of the F statistic under the "
         "line, the break searched again in each draw) with a resolved rise (b > 3σ). "
         "Points more "
         "than 1σ (in ln St) below St* are channeling, above it bubbling, within it "
         "transition; a line without a resolved break stays 'fluidized'. The other "
         "features are reported, without a vote; their histograms are in "
         "`figures/phase_features.png`, the fits in `figures/vh_lines.png`.\n",
         "| feature | points | Otsu cut | η | role |", "|---|---|---|---|---|"]
    names = {"log_e": "log10(Ē/u∞²), all points",
             "log_vh": "log10 V_H, fluidized points",
             "gap": "distributor gap height [a], fluidized points",
             "log_flux": "log10(bubble rate × climb), fluidized points"}
    for k in ("log_e", "log_vh", "gap", "log_flux"):
        ok = np.isfinite(c[k].eta) and c[k].eta >= ETA_MIN
        enough = len(c[k].values) >= MIN_VALUES
        if k == "log_e":
            role = "votes (fixed)" if ok and enough else (
                "no vote: one group" if enough else f"no vote: < {MIN_VALUES} points")
        else:
            role = "reported" + (" (two groups)" if ok and enough else " (one group)")
        L.append(f"| {names[k]} | {len(c[k].values)} | {c[k].threshold:.3g} | "
                 f"{c[k].eta:.3f} | {role} |")
    L += ["\nHinge fits of V_H(St), one per u∞ line:\n",
          "| u∞ | points | St* | ×÷ (e^σ) | plateau V_H [a²] | slope b | p (bootstrap) | "
          "χ²/dof | break |", "|---|---|---|---|---|---|---|---|---|"]
    for u, h in sorted(grid.lines.items()):
        red = h.chi2 / h.dof if h.dof > 0 else float("nan")
        brk = "yes" if h.supported else f"no: {h.reason}"
        if h.n_points < 5:
            L.append(f"| {u:g} | {h.n_points} | — | — | — | — | — | — | no: {h.reason} |")
            continue
        L.append(f"| {u:g} | {h.n_points} | {h.st_transition:.3g} | "
                 f"{math.exp(h.sigma_ln):.2f} | {h.plateau:.3g} | "
                 f"{h.slope:.2f} ± {h.slope_err:.2f} | {h.p_break:.2g} | {red:.2f} | {brk} |")
    counts = {p: int(np.sum(grid.phase == p)) for p in (*PHASES, "unknown")}
    L.append("\nPoints per phase: " + ", ".join(f"{p} {n}" for p, n in counts.items() if n)
             + ".\n")
    flows = sorted({float(u) for u in agg["flow"]})
    sts = sorted({float(s) for s in agg["stokes"]})
    sym = {"fixed": "F", "channeling": "C", "transition": "T", "bubbling": "B",
           "fluidized": "f", "unknown": "?"}
    look = {_key(u, s): p for u, s, p in zip(agg["flow"], agg["stokes"], grid.phase)}
    L.append("Phase diagram (F fixed, C channeling, T transition, B bubbling, "
             "f fluidized unresolved, · not run), rows u∞, columns St:\n")
    L.append("| u∞ \\ St | " + " | ".join(f"{s:g}" for s in sts) + " |")
    L.append("|---|" + "---|" * len(sts))
    for u in reversed(flows):
        L.append(f"| {u:g} | " + " | ".join(sym.get(look.get(_key(u, s)), "·")
                                             for s in sts) + " |")
    L.append("")
    return L


def transition_definitions_section(agg, grid):
    """Markdown: the channel--bubble transition St of each line with a resolved break,
    by four definitions of the same V_H(St) curve (the paper defines none: "the
    transition is observed around St = 5", Fig. 6)."""
    from .analysis.fits import transition_stokes

    rows = []
    for u, h in sorted(grid.lines.items()):
        if not h.supported:
            continue
        line = _line(agg, u)
        on = np.asarray(line["phase"], dtype=object) != FIXED
        st, vh, ve = (np.asarray(line[k], float)[on] for k in ("stokes", "V_H", "V_H_err"))
        ph = np.asarray(line["phase"], dtype=object)[on]
        cells = [f"{h.st_transition:.3g} ×÷ {math.exp(h.sigma_ln):.2f}"]
        for method in ("steepest", "geometric-mean"):
            e = transition_stokes(st, vh, ve, ph, method=method).entry("st_transition")
            v, err = e.get("value"), e.get("error")
            # the error is St* sigma_ln of a log-scale quantity: shown as a factor
            cells.append(f"{v:.3g} ×÷ {math.exp(err / v):.2f}" if v is not None and err
                         else _num(v) if v is not None else f"— ({e.get('reason')})")
        r = _line_reading(line, h)
        cells.append(f"({r.previous:g}, {r.first:g}] ({r.z_first:.1f}σ)"
                     if r is not None and r.reason is None
                     else f"— ({getattr(r, 'reason', 'no points')})")
        rows.append(f"| {u:g} | " + " | ".join(cells) + " |")
    if not rows:
        return []
    return ["The transition St by its definition, on the lines with a resolved break "
            "(the paper names St = 5 at u∞ = 0.3 without defining it): the **onset** of "
            "the rise (the hinge St*, used by the classification and `fits.json`); the "
            "**steepest** rise (geometric midpoint of the neighbours with the largest "
            "d ln V_H / d ln St); the **mid-rise** crossing of √(V_channel V_bubble); and "
            "the **reading on the grid** as the paper reads its Fig. 6: the bracket "
            "(previous, first] of the first simulated St whose V_H exceeds the plateau by "
            "3 combined σ (`analysis.transition.first_above_plateau`).\n",
            "| u∞ | onset (hinge) | steepest rise | mid-rise crossing | read on the grid |",
            "|---|---|---|---|---|", *rows, ""]


def _line(agg, flow):
    m = np.isclose(np.asarray(agg["flow"], float), flow)
    o = np.argsort(np.asarray(agg["stokes"], float)[m])
    return {k: np.asarray(v)[m][o] for k, v in agg.items()}


def claims(fits, results, agg, *, flow_ref=0.3, grid=None):
    """Every claim of the paper with our value, sigma-distance and verdict
    (:mod:`ase_fluidbed.analysis.verdicts`); ``grid`` (:func:`classify_table`'s), when
    given, supplies each line's hinge fit instead of fitting it again."""
    out = [uc_independent_of_stokes((fits.get("u_c") or {}).get("by_stokes")),
           energy_linear_above_uc(results.get("energy_flow"))]
    st_t = fits.get("st_transition") or {}
    readings = {}
    for u in (0.2, 0.3, 0.4):
        line = _line(agg, u)
        if not len(line.get("stokes", [])):
            continue
        hinge = _hinge_of(grid, u)
        tr = st_t if math.isclose(u, flow_ref) else _line_transition(line, hinge)
        c = energy_peak_near_transition(line["stokes"], line["E_mean"], line["E_err"],
                                        tr.get("value"), tr.get("error"))
        # the paper shows Ē(St) at u = 0.3 only (Fig. 7); the other lines extend it
        c["claim"] += f" (u∞ = {u:g})" + ("" if math.isclose(u, flow_ref)
                                          else ", beyond the paper's Fig. 7")
        r = readings[u] = _line_reading(line, hinge)
        if r is not None and r.reason is None:
            c["reason"] += ("; the grid reading puts the transition in "
                            f"({r.previous:g}, {r.first:g}]")
        out.append(c)
    out.append(transition_near(st_t))
    ref = next((r for u, r in readings.items() if math.isclose(u, flow_ref)), None)
    if ref is None:
        ref = _line_reading(_line(agg, flow_ref), _hinge_of(grid, flow_ref))
    out.append(transition_read_near(ref))
    out.append(compare_value("epsilon", fits.get("epsilon") or {}))
    out.append(compare_value("epsilon_prime", fits.get("epsilon_prime") or {}))
    line = _line(agg, flow_ref)
    if len(line.get("stokes", [])):
        out.append(height_flat_in_channeling(line["stokes"], line["H_mean"], line["H_err"],
                                             line["phase"],
                                             c_h=(fits.get("C_H") or {}).get("value")))
    out.append(compare_value("C_H", fits.get("C_H") or {}))
    d_h = compare_value("D_H", fits.get("D_H") or {})
    # H has an origin the paper does not state; ours is where the distributor sits
    d_h["reason"] += ("; H is the mean z of the mobile centres, with the distributor's "
                      "centres at z = 1 a (`scenes.distributor_positions`); the paper states "
                      "no origin, and a shift of it moves D_H one for one, not C_H")
    out.append(d_h)
    out.append(height_fit_jointly(fits.get("C_H") or {}))
    out.append(ch_proportional_to_flow((fits.get("C_H") or {}).get("vs_flow")))
    return out


def note_epsilon_window(rows, scan):
    """Append to the ε claim of ``rows`` (from :func:`claims`) the span of ε over the
    estimator windows of ``scan`` (:func:`epsilon_window_scan`): the paper does not state
    the window of its D_p, and ε depends on it more than on our error."""
    vals = [(k, v) for k in ("x", "x+z") for v in ((scan or {}).get(k) or {}).get("eps", [])
            if v is not None and math.isfinite(v)]
    if not vals:
        return rows
    lo, hi = min(v for _, v in vals), max(v for _, v in vals)
    t = (scan or {}).get("lengths") or []
    for r in rows:
        if r["claim"] == "epsilon":
            r["reason"] += (f"; the paper does not state its D_p window: over segments of "
                            f"{min(t):g}–{max(t):g} a/U0, from D_x or D_x + D_z, ε spans "
                            f"{lo:+.3f} … {hi:+.3f} (section 'ε and the window')")
    return rows


def _hinge_of(grid, flow):
    """The hinge fit :func:`~ase_fluidbed.analysis.classify.classify_grid` made of the
    ``flow`` line (None without a grid or a line)."""
    lines = getattr(grid, "lines", None) or {}
    return next((h for u, h in lines.items() if math.isclose(u, flow)), None)


def _line_reading(line, hinge=None):
    """The grid reading of one line's transition, above the line's own hinge St* (not
    the fits' choice of method or line; ``hinge``, that fit if already made); None
    without a resolved break."""
    from .analysis.transition import first_above_plateau, hinge_fit

    if not len(line.get("stokes", [])):
        return None
    on = np.asarray(line["phase"], dtype=object) != FIXED
    st, vh, ve = (np.asarray(line[k], float)[on] for k in ("stokes", "V_H", "V_H_err"))
    h = hinge_fit(st, vh, ve) if hinge is None else hinge
    if not h.supported:
        return None
    return first_above_plateau(st, vh, ve, h.st_transition)


def _line_transition(line, hinge=None):
    """``{"value", "error", ...}`` of one line's transition St (the hinge's St* and
    St* sigma_ln); ``hinge``, the line's fit if already made."""
    if hinge is not None:
        if not hinge.supported:
            return {"value": None, "error": None, "reason": hinge.reason}
        return {"value": hinge.st_transition,
                "error": hinge.st_transition * hinge.sigma_ln, "reason": None}
    from .analysis.fits import transition_stokes

    r = transition_stokes(line["stokes"], line["V_H"], line.get("V_H_err"), line["phase"])
    return r.entry("st_transition")


def _num(v, e=None):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, str):
        return v
    s = f"{v:.4g}"
    return s + (f" ± {e:.2g}" if e is not None and math.isfinite(e) else "")


def claims_section(rows):
    """Markdown table of :func:`claims`."""
    L = ["## The paper's claims: verdicts\n",
         "Reproduced: within 2 combined σ (or χ² p > 0.01); differs: beyond 3 σ "
         "(p < 0.001); marginal: between; not resolved: our error is too large to tell, or "
         "the quantity could not be measured (reason given).\n",
         "| claim | paper | this work | σ | verdict | why |", "|---|---|---|---|---|---|"]
    for r in rows:
        z = "—" if r["sigma"] is None else f"{r['sigma']:+.2f}"
        L.append(f"| {r['claim']} | {_num(r['paper'])} | {_num(r['ours'], r['error'])} | "
                 f"{z} | **{r['verdict']}** | {r['reason']} |")
    L.append("")
    return L


def lubrication_claims_lines(block, fits):
    """Markdown: what the lubrication range's measured effect at (u_inf 0.3, St 10) means
    for the claims resting on each observable.

    Parameters
    ----------
    block : dict
        ``bench_throughput.json["lubrication"]``: setting -> ``{"rows": [...]}``.
    fits : dict
        ``fits.json`` (``D_H``, ``C_H``, ``A_E`` entries with ``value``).
    """
    def meaningful(r):
        # beds at rest carry no relative; one to a base unresolved from 0 means nothing
        b = r.get("base") or {}
        rel = r.get("relative")
        return (not r.get("rest") and rel is not None and math.isfinite(rel)
                and resolved_from_zero(b.get("value"), b.get("error")))

    by = {}
    for name, res in (block or {}).items():
        for r in res.get("rows", []):
            if meaningful(r):
                by.setdefault(r["key"], []).append((name, r))
    if not by:
        return []

    def span(key):
        rows = by.get(key) or []
        if not rows:
            return None
        name, r = max(rows, key=lambda x: abs(x[1]["relative"]))
        return name, r

    L = ["What the range does to the claims (one point, (0.3, 10); the grid's fits would "
         "need the range varied over the grid, which was not run):"]
    e = span("E_mean")
    if e:
        L.append(f"- Ē, and with it A_E of eq. (6), moves by up to "
                 f"{100 * e[1]['relative']:+.0f} % ({e[0]}, {e[1]['z']:+.1f} σ); a change of "
                 "Ē's scale alone leaves u_c (where Ē vanishes) and the St of Ē's peak "
                 "where they are.")
    h = span("H_mean")
    dh = (fits or {}).get("D_H") or {}
    if h and dh.get("value") is not None:
        shift = h[1]["value"]["value"] - h[1]["base"]["value"]
        paper = PAPER["D_H"]["value"]
        L.append(f"- H̄ moves by at most {shift:+.2f} a ({h[0]}, {h[1]['z']:+.1f} σ), against "
                 f"our D_H − the paper's = {dh['value'] - paper:+.2f} a: the range does not "
                 "explain the D_H (eq. 18) difference.")
    for key, what in (("D_x", "μ_e = u∞/D_x and ε of eq. (13)"),
                      ("c4c2", "ε′ of eq. (16)")):
        r = span(key)
        if r:
            L.append(f"- {r[1]['observable']}, behind {what}: up to "
                     f"{100 * r[1]['relative']:+.0f} % ({r[0]}, {r[1]['z']:+.1f} σ); an "
                     "Arrhenius exponent moves only if the change depends on u∞.")
    L.append("")
    return L


def numerics_section(bench_json, fits=None):
    """Markdown: lubrication-range sensitivity and fast-vs-paper at the grid's corners,
    from ``benchmarks/results/bench_throughput.json`` (``lubrication``, ``corners``);
    with ``fits``, what the range's effect means for the claims
    (:func:`lubrication_claims_lines`)."""
    p = Path(bench_json)
    if not p.exists():
        return ["## Sensitivity to the numerics\n", f"`{p}` not found.\n"]
    d = json.loads(p.read_text())
    L = ["## Sensitivity to the numerics\n",
         f"From `{p.name}` (`benchmarks/bench_throughput.py`, runs of "
         "`benchmarks/accuracy_runs.py`: seeds × 1000 a/U0 after a 400 a/U0 transient, each "
         "value the mean over seeds with the larger of the blocking and seed-scatter "
         "errors).\n"]
    # at the corners: the preset's rule (0.35 at 1 <= St < 10, 0.25 below) and 0.5 at every
    # St (the grid's first run); bench_throughput.md has the other steps
    corners = {k: v for k, v in (d.get("corners") or {}).items()
               if k in ("fast", "fast:timestep=0.5") and v.get("rows")}
    for title, block in (("Lubrication range against the fast preset's 4 a, "
                          "u∞ = 0.3, St = 10", d.get("lubrication") or {}),
                         ("Fast preset against the paper preset at the grid's corners "
                          "(`fast`: the preset's step rule, 0.25 a/U0 at St < 1, 0.5 at "
                          "St ≥ 10; `fast:timestep=0.5`: 0.5 a/U0 at every St, the step of "
                          "the grid's first run at St < 10)", corners)):
        if not block:
            L.append(f"{title}: not run.\n")
            continue
        L.append(f"**{title}**\n")
        L.append("| setting | u∞ | St | observable | value | base | relative | z |")
        L.append("|---|---|---|---|---|---|---|---|")
        for name, res in block.items():
            for r in res.get("rows", []):
                L.append(f"| {name} | {r['flow']:g} | {r['stokes']:g} | {r['observable']} | "
                         f"{_num(r['value']['value'], r['value']['error'])} | "
                         f"{_num(r['base']['value'], r['base']['error'])} | "
                         f"{_relative(r)} | {r['z']:+.2f} |")
            if res.get("chi2") is not None:
                L.append(f"| {name}: χ² = {res['chi2']:.3g} for {res['n']} differences "
                         f"(p = {res['p_value']:.3g}), largest |z| {res['max_abs_z']:.2f} "
                         "| | | | | | | |")
        L.append("")
        if block is d.get("lubrication") and fits is not None:
            L += lubrication_claims_lines(block, fits)
    return L


def _relative(row):
    # a bed at rest in both settings: Ē, V_H, D_x are round-off, their ratio says nothing
    if row.get("rest"):
        return "at rest in both"
    base = row.get("base") or {}
    if not resolved_from_zero(base.get("value"), base.get("error")):
        # it printed +1.5e9 % for a settled bed's D_x; z still tells
        return "— (base not resolved from 0 at 2σ)"
    return f"{100 * row['relative']:+.1f} %"


def mixed_settings_lines(table, key="settings.run.dt"):
    """Markdown: the runs per value of the setting ``key`` and the points whose seeds were
    run with different values of it (their seed average mixes two models, and the
    difference inflates the seed scatter instead of showing as a bias).

    Parameters
    ----------
    table : dict of str -> array_like
        The per-run table (:func:`~ase_fluidbed.analysis.summary.read_table`).
    key : str
        A column of it.
    """
    if key not in table:
        return []
    vals = np.asarray(table[key], dtype=object)
    ok = np.asarray(table.get("status", ["ok"] * len(vals)), dtype=object) == "ok"
    counts = {}
    groups = {}
    for u, st, v, k in zip(table["flow"], table["stokes"], vals, ok):
        if not k:
            continue
        counts[v] = counts.get(v, 0) + 1
        groups.setdefault(_key(u, st), set()).add(v)
    name = key.rsplit(".", 1)[-1]
    L = [f"Runs by {name}: " + ", ".join(f"{_fmt_value(v)}: {n}"
                                         for v, n in sorted(counts.items(), key=str)) + "."]
    mixed = sorted(k for k, g in groups.items() if len(g) > 1)
    if mixed:
        L.append(f"**{len(mixed)} point(s) average seeds run at different {name}**: "
                 + ", ".join(f"(u∞ {u:g}, St {s:g}: "
                             + "/".join(_fmt_value(v) for v in sorted(groups[(u, s)], key=str))
                             + ")" for u, s in mixed)
                 + ": their seed averages mix both settings.")
    L.append("")
    return L


def _fmt_value(v):
    try:
        return f"{float(v):g}"
    except (TypeError, ValueError):
        return str(v)


def seed_scatter_section(table):
    """Markdown: the seed scatter against the in-run errors
    (:func:`~ase_fluidbed.analysis.summary.seed_scatter_check`)."""
    from .analysis.summary import seed_scatter_check

    res = seed_scatter_check(table)
    if not res:
        return []
    names = {"E_mean": "Ē", "H_mean": "H̄", "V_H": "V_H", "D_x": "D_x", "c4c2": "C4/C2²"}
    L = ["## Seed scatter against the in-run errors\n",
         "On the fluidized points with several seeds: r = (standard deviation of the seeds) "
         "/ (rms of their in-run errors). With right in-run errors (n − 1) r² is χ² with "
         "n − 1 dof, whose median over these points gives the expected median of r "
         f"({next(iter(res.values()))['expected_median']:.2f} here); the observed over the "
         "expected median is the factor by which the in-run errors fall short (bootstrap "
         "error over the points). A one-seed point's error is an in-run error: read it "
         "with this factor.\n",
         "| observable | points | median r | factor |", "|---|---|---|---|"]
    for c, r in res.items():
        L.append(f"| {names.get(c, c)} | {r['points']} | {r['median_ratio']:.2f} | "
                 f"{r['factor']:.2f} ± {r['factor_err']:.2f} |")
    L.append("")
    return L


def collision_health_section(table):
    """Markdown: runs whose collision step hit its event cap or needed its overlap projection.

    From each run's ``settings.result.capped_steps`` / ``projected_steps``
    (:func:`~ase_fluidbed.runner.simulate_point`; runs recorded before these counters
    existed have none).  A capped step finishes on the chords with the overlaps projected
    away, which is not eq. (1)'s elastic contact: such a run is not the model.
    """
    n = len(table.get("flow", []))
    cap = table.get("settings.result.capped_steps")
    proj = table.get("settings.result.projected_steps")
    if cap is None and proj is None:
        return []

    def ints(col):
        out = np.full(n, -1)
        for i, v in enumerate(col if col is not None else []):
            try:
                out[i] = int(float(v)) if v is not None and float(v) == float(v) else -1
            except (TypeError, ValueError):
                out[i] = -1
        return out

    c, p = ints(cap), ints(proj)
    known = (c >= 0) | (p >= 0)
    bad = [i for i in range(n) if c[i] > 0 or p[i] > 0]
    text = (f"**Collision step health.** {int(known.sum())} of {n} runs record their capped "
            f"and projected steps; ")
    if bad:
        text += "these had some: " + ", ".join(
            f"u∞ {float(table['flow'][i]):g} St {float(table['stokes'][i]):g} seed "
            f"{int(float(table['seed'][i]))} ({max(c[i], 0)} capped, {max(p[i], 0)} projected)"
            for i in bad) + ".\n"
    else:
        text += "none had any.\n"
    return [text]


def diffusion_convergence_section(points_dir, table):
    """Markdown: does ``D_x(T_s)`` still move at the segment length used?

    From each run's ``series.npz`` scan (``T_s = ΔT/8 … ΔT/64``): the change from
    ``ΔT/16`` to ``ΔT/8`` in units of the larger of the two errors.  A bed whose x motion
    is still sub-diffusive at ``ΔT/8`` (convection rolls that carry spheres back, hops
    between rolls) has a ``D_x`` that keeps falling with ``T_s``: neither it nor the
    EinsteinMSD slope over the window is the long-time coefficient there.
    """
    from .analysis.phases import FLUIDIZED

    rows = []
    ph = {(_key(u, s), int(sd)): p for u, s, sd, p in
          zip(table["flow"], table["stokes"], table["seed"], table["phase"])}
    for f in sorted(Path(points_dir).glob("*/series.npz")):
        with np.load(f) as z:
            if "D_scan_x" not in z.files:
                continue
            d, e, ts = z["D_scan_x"], z["D_scan_x_err"], z["D_scan_length"]
        name = f.parent.name
        try:
            u = float(name.split("_")[0][1:])
            st = float(name.split("_")[1][2:])
            sd = int(name.split("_seed")[1])
        except (IndexError, ValueError):
            continue
        if ph.get((_key(u, st), sd)) not in FLUIDIZED or not d[1] > 0:
            continue
        z = (d[0] - d[1]) / max(e[0], e[1])
        rows.append((u, st, sd, float(ts[0]), float(d[0]), float(d[1]), float(z)))
    if not rows:
        return []
    moving = [r for r in rows if r[6] < -2]
    L = ["**Is D_x converged in T_s?** "
         f"Over {len(rows)} fluidized runs, D_x(ΔT/8) lies more than 2 σ below "
         f"D_x(ΔT/16) in {len(moving)}"
         + (": " + ", ".join(f"u∞ {u:g} St {st:g} seed {sd} ({d1:.3g} → {d0:.3g})"
                             for u, st, sd, _, d0, d1, _ in moving[:12])
            + (" …" if len(moving) > 12 else "") if moving else "")
         + ". There the x motion is still sub-diffusive at the longest segments the "
           "window allows (convection rolls carry spheres back; the long-time "
           "coefficient comes from hops between rolls), so D_x is an upper bound and the "
           "EinsteinMSD slope over the window, lower still, is not converged either.\n"]
    return L


def _window_series(points_dir, flow, stokes):
    """``(lengths, Dx, Dx_err, Dz, Dz_err)`` of every seed of one point that has them."""
    out = []
    for f in sorted(Path(points_dir).glob(f"u{flow:g}_St{stokes:g}_seed*/series.npz")):
        with np.load(f) as z:
            if "D_window_x" in z.files:
                out.append(tuple(np.asarray(z[k], float) for k in (
                    "D_window_length", "D_window_x", "D_window_x_err", "D_window_z",
                    "D_window_z_err")))
    return out


def _seed_mean(values, errors):
    """Mean over seeds; error the larger of the propagated one and the seed scatter."""
    v, e = np.asarray(values, float), np.asarray(errors, float)
    prop = np.sqrt(np.sum(e ** 2, axis=0)) / len(v)
    if len(v) < 2:
        return v[0], prop
    return v.mean(axis=0), np.maximum(prop, v.std(axis=0, ddof=1) / np.sqrt(len(v)))


def epsilon_window_scan(points_dir, agg, *, stokes=10.0):
    """epsilon of eq. (13) against the window of the zero-frequency estimator.

    For every fluidized point at ``stokes`` the ``D_window_*`` arrays of its seeds'
    ``series.npz`` (:func:`ase_fluidbed.analysis.transport.zero_frequency_scan`) give
    ``D_x(T_s)`` and ``D_z(T_s)``; ``mu_e = u_inf / D`` is fitted to ``A exp(eps/u_inf)``
    (:func:`ase_fluidbed.analysis.fits.fit_arrhenius`) at every ``T_s`` with
    ``D = D_x`` (the unbounded component, what the fits use) and with ``D = D_x + D_z``
    (the paper's ``(1/2)|U~(0)|^2`` of the vector velocity, whose ``z`` part depends on
    the window).

    Returns
    -------
    dict or None
        ``{"stokes", "flows", "lengths", "x": {"eps", "err"}, "x+z": {"eps", "err"}}``
        (lists over ``lengths``); None when no point has the arrays.
    """
    from .analysis.fits import fit_arrhenius
    from .analysis.phases import FLUIDIZED

    flow = np.asarray(agg["flow"], float)
    st = np.asarray(agg["stokes"], float)
    ph = np.asarray(agg["phase"], dtype=object)
    pts = []
    for u in sorted(flow[np.isclose(st, stokes) & np.isin(ph, FLUIDIZED)]):
        seeds = _window_series(points_dir, u, stokes)
        if seeds and all(np.array_equal(s[0], seeds[0][0]) for s in seeds):
            dx, dxe = _seed_mean([s[1] for s in seeds], [s[2] for s in seeds])
            dz, dze = _seed_mean([s[3] for s in seeds], [s[4] for s in seeds])
            pts.append((u, seeds[0][0], dx, dxe, dz, dze))
    if len(pts) < 3:
        return None
    lengths = pts[0][1]
    pts = [p for p in pts if np.array_equal(p[1], lengths)]
    if len(pts) < 3 or not len(lengths):
        return None
    u = np.array([p[0] for p in pts])
    out = {"stokes": float(stokes), "flows": u.tolist(), "lengths": lengths.tolist(),
           "x": {"eps": [], "err": []}, "x+z": {"eps": [], "err": []}}
    for j in range(len(lengths)):
        for key, with_z in (("x", False), ("x+z", True)):
            D = np.array([p[2][j] + (p[4][j] if with_z else 0.0) for p in pts])
            De = np.array([math.hypot(p[3][j], p[5][j] if with_z else 0.0) for p in pts])
            r = fit_arrhenius(u, u / D, u / D * De / D, param="eps")
            out[key]["eps"].append(r.params.get("eps"))
            out[key]["err"].append(r.errors.get("eps"))
    return out


def epsilon_window_section(scan, paper=(0.113, 0.017)):
    """Markdown: :func:`epsilon_window_scan` as a table with where it meets the paper."""
    head = "## ε and the window of the D_p estimator\n"
    if scan is None:
        return [head, "No point at St = 10 has the `D_window_*` arrays in its series.npz.\n"]
    L = [head,
         "The paper's D_p = ½⟨|Ũ(ω = 0)|²⟩ sums the components of U over its window ΔT, "
         "which it does not state. z is bounded, so its zero-frequency power depends on "
         "the window: it grows while the window is shorter than the time a sphere takes to "
         "cross the bed and falls as 1/T beyond. Below, ε of eq. (13) fitted at St = "
         f"{scan['stokes']:g} over u∞ = {', '.join(f'{u:g}' for u in scan['flows'])} with "
         "Bartlett segments of length T_s, from D_x alone (what the fits above use) and "
         "from the paper's vector estimator D_x + D_z (`figures/epsilon_window.png`).\n",
         "| T_s [a/U0] | ε from D_x | ε from D_x + D_z (paper's estimator) |",
         "|---|---|---|"]
    near = {"x": [], "x+z": []}
    for j, T in enumerate(scan["lengths"]):
        cells = []
        for key in ("x", "x+z"):
            v, e = scan[key]["eps"][j], scan[key]["err"][j]
            cells.append(_num(v, e))
            if v is not None and e is not None and abs(v - paper[0]) <= 2 * math.hypot(
                    e, paper[1]):
                near[key].append(T)
        L.append(f"| {T:g} | {cells[0]} | {cells[1]} |")

    def where(key):
        ts = near[key]
        return ("at T_s = " + ", ".join(f"{t:g}" for t in ts) + " a/U0") if ts else \
            "at no T_s"

    L.append(f"\nThe paper's ε = {paper[0]:g} ± {paper[1]:g} is met (within 2 combined σ) "
             f"by the vector estimator {where('x+z')}, and by D_x {where('x')}.\n")
    return L


def _fit_line(flow, e_mean, e_err, phase, method):
    """Eq. (6) fitted to one St line: ``{A_E, u_c: (value, error), chi2_dof, n}`` or None."""
    from .analysis.fits import fit_energy_flow

    r = fit_energy_flow(flow, e_mean, e_err, phase, method=method)
    if not r.ok:
        return None
    return dict(A_E=(r.params["A_E"], r.errors["A_E"]), u_c=(r.params["u_c"], r.errors["u_c"]),
                chi2_dof=r.chi2 / r.dof if r.dof else None, n=r.n_points)


def _shared_points(agg, tall):
    """Index pairs ``(i in tall, j in agg)`` of the points both tables have."""
    grid_at = {_key(u, s): j for j, (u, s) in enumerate(zip(agg["flow"], agg["stokes"]))}
    return [(i, grid_at[_key(u, s)]) for i, (u, s) in enumerate(zip(tall["flow"], tall["stokes"]))
            if _key(u, s) in grid_at]


def _cell_table_rows(agg, tall, shared):
    """Markdown rows: Ē and H̄ of each shared point in both cells, and their σ-distance."""
    def z(a, ea, b, eb):
        s = math.hypot(ea, eb)
        return f"{(b - a) / s:+.1f}" if s > 0 else "—"

    rows = []
    for i, j in shared:
        cells = []
        for k, ek in (("E_mean", "E_err"), ("H_mean", "H_err")):
            a, ea, b, eb = (float(agg[k][j]), float(agg[ek][j]), float(tall[k][i]),
                            float(tall[ek][i]))
            cells += [_num(a, ea), _num(b, eb), z(a, ea, b, eb)]
        rows.append(f"| {float(tall['flow'][i]):g} | {float(tall['stokes'][i]):g} | "
                    f"{int(agg['n_seeds'][j])}, {int(tall['n_seeds'][i])} | "
                    + " | ".join(cells) + " |")
    return rows


def _refit_lines(agg, tall, shared, method):
    """Eq. (6) per St of the shared points: on the grid, then with the tall cell's Ē, errors
    and phases in place of the grid's at those points."""
    lines = []
    for st in sorted({float(tall["stokes"][i]) for i, _ in shared}):
        on = np.isclose(np.asarray(agg["stokes"], float), st)
        flow = np.asarray(agg["flow"], float)[on]
        e, ee = (np.asarray(agg[k], float)[on].copy() for k in ("E_mean", "E_err"))
        phase = np.asarray(agg["phase"], object)[on].copy()
        before = _fit_line(flow, e, ee, phase, method)
        for i, _ in shared:
            if np.isclose(float(tall["stokes"][i]), st):
                m = np.isclose(flow, float(tall["flow"][i]))
                e[m], ee[m] = float(tall["E_mean"][i]), float(tall["E_err"][i])
                if "phase" in tall:
                    phase[m] = tall["phase"][i]
        after = _fit_line(flow, e, ee, phase, method)
        for name, f in (("the grid alone", before), ("the tall cell's points in", after)):
            if f is None:
                lines.append(f"- Eq. (6) at St = {st:g}, {name}: no fit.")
                continue
            lines.append(f"- Eq. (6) at St = {st:g}, {name}: A_E = {_num(*f['A_E'])} U0, "
                         f"u_c = {_num(*f['u_c'])} U0, χ²/dof = {_num(f['chi2_dof'])} "
                         f"({f['n']} points).")
    return lines


def cell_height_section(agg, tall_table, *, cell="(34, 2, 200)", source="results/tall_cell",
                        method="fluidized"):
    """The grid's points against the same points run in a taller cell, and eq. (6) refitted.

    In the paper's cell (L_z = 100 a, periodic in z) a bed expanded by a large u_inf reaches
    the underside of the distributor's periodic image and may pack against it; a taller cell
    tells what the bed does with room above.  For every point of ``tall_table`` (seeds
    aggregated here as in the grid) this gives Ē and H̄ in both cells and their σ-distance,
    then the Ē(u_inf) line of eq. (6) at that St fitted once on the grid and once with the
    tall cell's values (and phases) in place of the grid's at the points both have.

    Parameters
    ----------
    agg : dict of str -> ndarray
        The grid's seed-aggregated points (:func:`~ase_fluidbed.analysis.aggregate_points`).
    tall_table : dict of str -> array_like
        Per-run summary table of the taller cell's runs.
    cell, source : str
        The taller cell and where its runs are, for the text.
    method : {"fluidized", "piecewise"}
        How eq. (6) treats fixed points, as in the report's own fit
        (:func:`~ase_fluidbed.analysis.fits.fit_energy_flow`).

    Returns
    -------
    list of str
        Markdown lines (none when no point is shared).
    """
    tall = aggregate_points(tall_table)
    shared = _shared_points(agg, tall)
    if not shared:
        return []
    L = [f"## Room above the bed: the paper's cell against a cell {cell}\n",
         "The cell is periodic in z, so a bed expanded to L_z = 100 a meets the underside of "
         f"the distributor's periodic image. The same points run in a taller cell (`{source}`; "
         "seeds aggregated as in the grid):\n",
         "| u∞ | St | seeds (grid, tall) | Ē grid | Ē tall | σ | H̄ grid [a] | H̄ tall [a] | σ |",
         "|---|---|---|---|---|---|---|---|---|"]
    L += _cell_table_rows(agg, tall, shared)
    L.append("")
    L += _refit_lines(agg, tall, shared, method)
    L.append("")
    return L
