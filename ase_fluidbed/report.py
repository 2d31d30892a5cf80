"""Report of a sweep: ``fits.json``, the figures and ``report.md`` (paper vs this run).

``write_report(results_dir)`` reads ``results_dir/summary.csv`` (written by
:func:`ase_fluidbed.sweep.run_sweep`), fits the paper's laws
(:func:`ase_fluidbed.analysis.fits.fit_all`), writes

* ``results_dir/fits.json``: ``{"u_c", "A_E", "st_transition", "epsilon",
  "epsilon_prime", "C_H", "D_H"}``, each ``{"value", "error", "reason", ...}`` with
  ``value``/``error`` null and a ``reason`` when the fit is impossible on the points
  available;
* ``results_dir/points.csv``: one row per ``(u_inf, St)``, seeds averaged, with the
  grid's phase; ``results_dir/phases.json``: the phase cuts and every point's features;
* ``results_dir/figures/*.png`` (:func:`ase_fluidbed.plots.make_figures`);
* ``results_dir/report.md``: the comparison table *quantity | paper | this run ± error
  | settings*, the methods, the ``D_p``/MSD cross-check, the figures, every point and
  every failure.
"""
from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

from .analysis.fits import FIT_KEYS, PAPER, fit_all
from .analysis.summary import read_table
from .io.records import atomic_write_text
from .io.records import jsonable as _jsonable

LABELS = {
    "u_c": ("u_c (eq. 6)", "U0"),
    "A_E": ("A_E (eq. 6)", "U0"),
    "st_transition": ("St of the channel–bubble transition at u∞ = 0.3 (Fig. 6)", ""),
    "epsilon": ("ε of μ_e ∝ exp(ε/u∞) (eq. 13)", "U0"),
    "epsilon_prime": ("ε′ of C4/C2² ∝ exp(ε′/u∞) (eq. 16)", "U0"),
    "C_H": ("C_H of H̄ = C_H ln St + D_H (eq. 18)", "a"),
    "D_H": ("D_H of H̄ = C_H ln St + D_H (eq. 18)", "a"),
}


def _fmt(v, e=None):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    s = f"{v:.4g}"
    if e is not None and math.isfinite(e):
        s += f" ± {e:.2g}"
    return s


def _paper_cell(key):
    p = PAPER[key]
    if p["value"] is None:
        return p["note"]
    s = f"{p['value']:g}" + (f" ± {p['error']:g}" if p["error"] is not None else "")
    return f"{s} ({p['note']})"


def _cond_cell(entry):
    c = entry.get("condition") or {}
    parts = []
    for k, label in (("stokes", "St"), ("flow", "u∞")):
        if k in c and c[k] is not None:
            ref = c.get(f"{k}_reference")
            s = f"{label} = {c[k]:g}"
            if ref is not None and not math.isclose(ref, c[k]):
                s += f" (nearest to the paper's {ref:g})"
            parts.append(s)
        elif f"{k}_reference" in c:
            parts.append(f"{label} = {c[f'{k}_reference']:g} wanted")
    if entry.get("n_points"):
        parts.append(f"{entry['n_points']} points")
    if entry.get("model"):
        parts.append(entry["model"])
    if entry.get("chi2_red") is not None:
        parts.append(f"χ²/dof = {entry['chi2_red']:.3g}")
    if "bracket" in c:
        parts.append(f"between St = {c['bracket'][0]:g} and {c['bracket'][1]:g}")
    return "; ".join(parts)


def _run_settings(t):
    """``{setting: distinct values}`` over the runs, knob names under today's names
    (records written before the renaming say ``tol``, ``cg_tol``: :mod:`.aliases`)."""
    from .aliases import KNOB_ALIASES

    out = {}
    for col in sorted(k for k in t if k.startswith("settings.run.")):
        name = col.removeprefix("settings.run.")
        if name.startswith("knobs."):
            knob = name.removeprefix("knobs.")
            name = "knobs." + KNOB_ALIASES.get(knob, knob)
        vals = out.setdefault(name, [])
        vals.extend(v for v in _unique(t, col) if v not in vals)
    return dict(sorted(out.items()))


def _unique(t, col):
    v = t.get(col)
    if v is None:
        return []
    vals = []
    for x in v:
        if x is None or (isinstance(x, float) and not math.isfinite(x)):
            continue
        if x not in vals:
            vals.append(x)
    return vals


def write_fits(results_dir, fits):
    """Write ``fits.json`` atomically; returns its path."""
    path = Path(results_dir) / "fits.json"
    atomic_write_text(path, json.dumps(_jsonable(fits), indent=1) + "\n")
    return path


def write_report(results_dir, *, table=None, stokes_ref=10.0, flow_ref=0.3,
                 energy_method="fluidized", figures=True, numerics=None, tall_cell=None):
    """Fit, plot and write ``report.md`` for a sweep folder.

    Parameters
    ----------
    results_dir : str or os.PathLike
        Folder with ``summary.csv`` (e.g. ``results/paper_full``).
    table : dict, optional
        Summary table (default: read ``summary.csv``).
    stokes_ref, flow_ref : float
        Reference ``St`` (10) and ``u_inf`` (0.3) of the paper's figures.
    energy_method : {"fluidized", "piecewise"}
        How eq. (6) treats fixed-phase points (:func:`~ase_fluidbed.analysis.fits.fit_energy_flow`).
    figures : bool
        Draw the figures (default True).
    numerics : str or os.PathLike, optional
        ``bench_throughput.json`` whose lubrication-range and corner comparisons the
        report quotes (default: none).
    tall_cell : str or os.PathLike, optional
        Sweep folder of some of the grid's points run in a taller cell (its
        ``summary.csv``; ``results/tall_cell``): compared point by point, and eq. (6)
        refitted with them (:func:`~ase_fluidbed.report_sections.cell_height_section`).

    Phases are those of the grid (:func:`ase_fluidbed.report_sections.classify_table`):
    ``summary.csv`` gets them in its ``phase`` column (the per-run criterion moves to
    ``phase_run``) and ``phases.json`` the cuts they come from; the fits use them.

    Returns
    -------
    pathlib.Path
        ``results_dir/report.md``.
    """
    from . import __version__

    from .report_sections import (cell_height_section, claims, claims_section, classify_table,
                                  collision_health_section, epsilon_window_scan,
                                  epsilon_window_section, mixed_settings_lines, numerics_section,
                                  phase_section,
                                  note_epsilon_window, phases_record, seed_scatter_section,
                                  transition_definitions_section)

    rd = Path(results_dir)
    t = read_table(rd / "summary.csv") if table is None else table
    t, agg, grid = classify_table(t)
    _restamp_phases(rd / "summary.csv", t)
    atomic_write_text(rd / "phases.json",
                      json.dumps(_jsonable(phases_record(agg, grid)), indent=1) + "\n")
    _write_points(rd / "points.csv", agg)
    fits, results = fit_all(t, stokes_ref=stokes_ref, flow_ref=flow_ref,
                            energy_method=energy_method)
    verdicts = claims(fits, results, agg, flow_ref=flow_ref, grid=grid)
    fits["claims"] = verdicts
    eps_scan = epsilon_window_scan(rd / "points", agg, stokes=stokes_ref)
    fits["epsilon"]["by_window"] = eps_scan
    note_epsilon_window(verdicts, eps_scan)
    write_fits(rd, fits)
    figs = {}
    if figures:
        from .plots import make_figures
        from .report_figures import structure_figures

        figs = make_figures(rd, t, fits)
        figs.update(structure_figures(rd, t, grid, agg=agg, eps_scan=eps_scan))

    n = len(t.get("flow", []))
    status = np.asarray(t.get("status", np.array(["ok"] * n, object)), object)
    n_ok = int(np.sum(status == "ok"))
    synthetic = any(str(v).lower() in ("true", "1", "1.0") for v in
                    (list(t.get("synthetic", [])) + list(t.get("settings.result.synthetic", [])))
                    if v is not None)
    L = []
    L.append(f"# Fluidized-bed sweep report: `{rd.name}`\n")
    if synthetic:
        L.append("> **SYNTHETIC DATA.** Some or all rows come from "
                 "`ase_fluidbed.sweep.synthetic_simulate_point` (a pipeline test, not a "
                 "simulation). Nothing below is a physical result.\n")
    L.append(f"Generated {time.strftime('%Y-%m-%d %H:%M:%S')} by ase_fluidbed "
             f"{__version__}; runs made with version(s) "
             f"{', '.join(map(str, _unique(t, 'package_version'))) or 'unknown'}.\n")
    L.append(f"Points: {n} ({n_ok} ok, {n - n_ok} failed). "
             f"u∞ = {', '.join(f'{v:g}' for v in sorted(_unique(t, 'flow')))}; "
             f"St = {', '.join(f'{v:g}' for v in sorted(_unique(t, 'stokes')))}; "
             f"seeds = {', '.join(f'{int(v)}' for v in sorted(_unique(t, 'seed')))}.\n")
    run_settings = _run_settings(t)
    if run_settings:
        L.append("Run settings: " + "; ".join(
            f"{k} = {', '.join(_fmt_setting(v) for v in vals) or 'default'}"
            for k, vals in run_settings.items()) + ".\n")
    L.extend(mixed_settings_lines(t))
    L.extend(collision_health_section(t))
    L += claims_section(verdicts)
    L += phase_section(agg, grid)
    L += transition_definitions_section(agg, grid)
    L.append("## Paper vs this run\n")
    L.append("| quantity | paper | this run ± error | settings |")
    L.append("|---|---|---|---|")
    for k in FIT_KEYS:
        e = fits[k]
        label, unit = LABELS[k]
        if e.get("value") is None:
            run = f"— ({e.get('reason')})"
        else:
            run = _fmt(e["value"], e.get("error")) + (f" {unit}" if unit else "")
            if e.get("error") is None and e.get("reason"):
                run += f" (no error: {e['reason']})"
        L.append(f"| {label} | {_paper_cell(k)} | {run} | {_cond_cell(e)} |")
    L.append("")
    read = next((c for c in verdicts if c["claim"].endswith("read on the grid")), None)
    if read is not None and read.get("ours") is not None:
        L.append("St of the transition above is the onset of the V_H rise (hinge); read on "
                 f"the grid as the paper reads Fig. 6 it is {read['ours']:g}: "
                 f"{read['reason']} (table 'The transition St by its definition').\n")
    ch = (fits["C_H"].get("vs_flow") or {})
    if ch.get("slope"):
        L.append(f"C_H(u∞) linear fit over u∞ = {', '.join(f'{u:g}' for u in ch['flows'])}: "
                 f"slope {_fmt(ch['slope']['value'], ch['slope'].get('error'))} a/U0, "
                 f"intercept {_fmt(ch['intercept']['value'], ch['intercept'].get('error'))} a"
                 " (paper, Fig. 15: C_H approximately proportional to u∞).\n")
    elif ch:
        L.append(f"C_H(u∞): {ch.get('reason')}.\n")
    by = fits["u_c"].get("by_stokes") or []
    if by:
        L.append("u_c and A_E at every St (eq. 6; the paper finds u_c independent of St): "
                 + "; ".join(f"St {b['stokes']:g}: u_c = {_fmt(b['u_c'], b['u_c_err'])}, "
                             f"A_E = {_fmt(b['A_E'], b['A_E_err'])}" for b in by) + ".\n")
    bf = fits["st_transition"].get("by_flow") or []
    if bf:
        L.append("Channel–bubble transition on every u∞ line (where V_H(St) leaves its "
                 "plateau, hinge fit): " + "; ".join(
                     f"u∞ {b['flow']:g}: "
                     + (f"St = {_fmt(b['st_transition'], b['st_transition_err'])}"
                        if b["st_transition"] is not None else f"— ({b['reason']})")
                     for b in bf) + ".\n")
    L += _methods(t)
    L += _msd_check(t)
    from .report_sections import diffusion_convergence_section

    L += seed_scatter_section(t)
    L += diffusion_convergence_section(rd / "points", t)
    L += epsilon_window_section(eps_scan, (PAPER["epsilon"]["value"], PAPER["epsilon"]["error"]))
    if tall_cell is not None:
        tall_csv = Path(tall_cell) / "summary.csv"
        if not tall_csv.exists():
            raise FileNotFoundError(f"tall_cell={str(tall_cell)!r} has no summary.csv")
        L += cell_height_section(agg, read_table(tall_csv), source=str(tall_cell),
                                 method=energy_method)
    if numerics is not None:
        L += numerics_section(numerics, fits=fits)
    if figs:
        L.append("## Figures\n")
        for name, f in figs.items():
            if f["path"]:
                L.append(f"![{f['caption']}]({f['path']})\n")
                L.append(f"*{f['caption']}*" + (f" — {f['note']}" if f["note"] else "") + "\n")
            else:
                L.append(f"- {f['caption']}: {f['note']}\n")
    L += _points(t)
    path = rd / "report.md"
    atomic_write_text(path, "\n".join(L) + "\n")
    return path


def _write_points(path, agg):
    """``points.csv``: one row per (u_inf, St), seeds averaged (``n_seeds``), with the
    grid's phase -- the numbers the fits and figures use."""
    from .analysis.summary import SUMMARY_COLUMNS
    from .io.records import write_table

    n = len(agg.get("flow", []))
    rows = [{k: (v[i].item() if isinstance(v[i], np.generic) else v[i])
             for k, v in agg.items() if not k.startswith("settings.")} for i in range(n)]
    write_table(rows, path, leading=("flow", "stokes", "n_seeds", "phase",
                                     *[c for c in SUMMARY_COLUMNS
                                       if c not in ("flow", "stokes", "seed", "phase")]))


def stamp_grid_phases(summary_csv):
    """Write the grid's phases (:func:`~ase_fluidbed.report_sections.classify_table`) into
    a ``summary.csv`` in place, keeping each run's own criterion as ``phase_run``.

    A table rebuilt from the points' ``summary.json`` carries the per-run criterion only;
    stamping it makes the table say what the report says, also before a report is made.

    Parameters
    ----------
    summary_csv : str or Path

    Returns
    -------
    dict
        The stamped table (:func:`~ase_fluidbed.analysis.summary.read_table` columns).
    """
    from .report_sections import classify_table

    path = Path(summary_csv)
    t, _, _ = classify_table(read_table(path))
    _restamp_phases(path, t)
    return t


def _restamp_phases(path, table):
    """Write the grid's ``phase`` (and the per-run ``phase_run``) into ``summary.csv``."""
    import csv
    import io

    path = Path(path)
    if not path.exists():
        return
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows or "phase" not in rows[0]:
        return
    head, body = rows[0], rows[1:]
    if "phase_run" not in head:
        head = head[: head.index("phase") + 1] + ["phase_run"] + head[head.index("phase") + 1:]
        body = [r[: rows[0].index("phase") + 1] + [r[rows[0].index("phase")]]
                + r[rows[0].index("phase") + 1:] for r in body]
    ip, ir = head.index("phase"), head.index("phase_run")
    iu, isx, isd = head.index("flow"), head.index("stokes"), head.index("seed")
    look = {(float(u), float(s), sd): (p, pr) for u, s, sd, p, pr in
            zip(table["flow"], table["stokes"],
                [str(_seed(x)) for x in table.get("seed", [None] * len(table["flow"]))],
                table["phase"], table["phase_run"])}
    for r in body:
        try:
            key = (float(r[iu]), float(r[isx]), str(_seed(float(r[isd]) if r[isd] else None)))
        except ValueError:
            continue
        if key in look:
            r[ip] = look[key][0] or ""
            r[ir] = look[key][1] or ""
    buf = io.StringIO()
    csv.writer(buf).writerows([head] + body)
    atomic_write_text(path, buf.getvalue())


def _fmt_setting(v):
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _methods(t):
    def first(col, default="?"):
        v = _unique(t, col)
        return _fmt_setting(v[0]) if v else default

    return [
        "## Methods\n",
        "- **Window ΔT** (`analysis.timeseries.regular_window`): E(t) smoothed by a centred "
        "moving average (default 5 % of the run); the first major peak (relative "
        "prominence ≥ 0.2 of the smoothed range and ≥ 4 robust σ above the late-time "
        "median) and the next minimum start ΔT; without a peak the first 20 % are "
        "discarded; ΔT is at least 25 % of the run. Window methods used here: "
        f"{', '.join(map(str, _unique(t, 'window_method'))) or '—'}.",
        "- **Errors of averages**: Flyvbjerg–Petersen blocking with the Lee et al. "
        "(2011) block-size rule (Ē, H̄, V_H); delete-one-block jackknife over 20 time "
        "blocks (C4/C2²); Ē's paper-style error bar is E_std in `summary.csv`. A point "
        "of n seeds takes the mean and the larger of the propagated error and the seed "
        "scatter/√n (`analysis.summary.aggregate_points`): with n = 3 that scatter has "
        "2 degrees of freedom and is itself uncertain by ~50 %; a one-seed point carries "
        "the in-run error alone, which misses a seed-to-seed spread beyond it.",
        "- **D_p** (`analysis.transport`): the paper's zero-frequency estimator "
        "|Ũ_c(0)|² = (∫U_c dt)²/T averaged Bartlett-style over 8 consecutive segments of "
        "ΔT (T_s = ΔT/8, a few hundred a/U0: longer than the overshoot of the x "
        "displacement by the convection rolls), per component: D_x (x periodic and "
        "unbounded: a true diffusion coefficient) and D_z (z bounded by gravity: its ω = 0 "
        "power falls as 1/T_s, reported at the same T_s, not used in fits). "
        "D_p = D_x in a planar bed (the mean of the horizontal components in 3D); its "
        "error is the scatter of the 8 segment values/√8. μ_e = u∞/D_p (eq. 11). The "
        "single-window estimator of earlier reports is kept as D_p_window; D(T_s) at "
        "T_s = ΔT/8 … ΔT/64 is in each point's series.npz. The bed's centre-of-mass "
        f"velocity is subtracted. Components of the runs: {first('components')}.",
        "- **Phases** (`analysis.classify`, section *Phases from structure*): cuts learned "
        "from the grid's own distributions; the per-run criterion of `analysis.phases` "
        "(V_H ≥ "
        f"{first('settings.analysis.phase.vh_threshold', '0.05')} a²) is kept as "
        "`phase_run` in `summary.csv`.",
        "- **Voids** (`analysis.voids`): solid-fraction field on a 1 a grid (Gaussian "
        "kernel 1.5 a), voids where φ < half the bed's modal φ, bubbles = closed voids of "
        "≥ 2 disc areas off the distributor, channels = voids joining the freeboard to the "
        "distributor; bubbles tracked frame to frame (1 a/U0) by nearest centroid.",
        "- **Fits** (`analysis.fits`): `curve_fit` with the point errors as σ "
        "(absolute), errors from the covariance inflated by √(χ²/dof) when > 1; eq. 6 on "
        "the fluidized points; Arrhenius fits on fluidized points; eq. 18 on bubbling "
        "points (natural log); transition St* on each u∞ line where V_H(St) leaves its "
        "plateau: the hinge fit ln V_H = c + b·max(0, ln St − ln St*) (`analysis.transition`"
        "; error = Birge-scaled Δχ² = 1 profile ⊕ the bracketing grid step/√12 in ln St), "
        "the same fit that classifies the fluidized points.\n",
    ]


def _msd_check(t):
    from .analysis.phases import FLUIDIZED

    d, dm, de, dme = (np.asarray(t.get(k, []), float)
                      for k in ("D_p", "D_msd", "D_p_err", "D_msd_err"))
    if not len(d) or not len(dm):
        return []
    ph = np.asarray(t.get("phase", [None] * len(d)), dtype=object)
    m = np.isfinite(d) & np.isfinite(dm) & (dm > 0) & (d > 0) & np.isin(ph, FLUIDIZED)
    head = "## D_p against the EinsteinMSD slope\n"
    if not m.any():
        return [head, "No fluidized run has both.\n"]
    r = d[m] / dm[m]
    pull = (d[m] - dm[m]) / np.hypot(de[m], dme[m])
    pull = pull[np.isfinite(pull)]
    return [head,
            f"Over {int(m.sum())} fluidized runs: D_p / D_msd median {np.median(r):.3g} "
            f"(range {r.min():.3g}–{r.max():.3g}); (D_p − D_msd)/combined error: mean "
            f"{pull.mean() if len(pull) else float('nan'):+.2f}, std "
            f"{pull.std() if len(pull) else float('nan'):.2f} (1 if the errors are right "
            "and the two agree), |z| > 3 in "
            f"{int(np.sum(abs(pull) > 3))} run(s). D_msd: MDAnalysis EinsteinMSD of the x "
            "displacements over ΔT, MSD = 2 D t fitted between 10 % and 50 % of the longest "
            "lag, centre-of-mass drift removed the same way, error from 4 sub-windows. "
            "Per run: `D_msd_ratio`, `D_msd_sigma` in `summary.csv`; "
            "`figures/diffusion_checks.png`.\n"]


def _points(t):
    n = len(t.get("flow", []))
    if not n:
        return []

    def g(col, i):
        v = t.get(col)
        return None if v is None else v[i]

    L = ["## Points\n",
         "| u∞ | St | seed | status | phase | Ē ± err | H̄ ± err | V_H ± err | D_p ± err | "
         "D_p/D_msd (σ) | μ_e ± err | C4/C2² ± err | ΔT (start) | steps | s (last call) |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for i in range(n):
        if g("status", i) != "ok":
            L.append(f"| {g('flow', i):g} | {g('stokes', i):g} | {_seed(g('seed', i))} | "
                     f"{g('status', i)} | — | {g('error', i)} | | | | | | | | | |")
            continue
        L.append(
            f"| {g('flow', i):g} | {g('stokes', i):g} | {_seed(g('seed', i))} | ok | "
            f"{g('phase', i)} | {_fmt(g('E_mean', i), g('E_err', i))} | "
            f"{_fmt(g('H_mean', i), g('H_err', i))} | {_fmt(g('V_H', i), g('V_H_err', i))} | "
            f"{_fmt(g('D_p', i), g('D_p_err', i))} | {_ratio(g('D_msd_ratio', i), g('D_msd_sigma', i)) if g('phase', i) != 'fixed' else '—'} | "
            f"{_fmt(g('mu_e', i), g('mu_e_err', i))} | "
            f"{_fmt(g('c4c2', i), g('c4c2_err', i))} | {_fmt(g('time_window', i))} "
            f"({_fmt(g('t_start', i))}) | {_fmt(g('steps', i))} | {_fmt(g('seconds', i))} |")
    L.append("")
    return L


def _ratio(r, z):
    if r is None or z is None or not (math.isfinite(r) and math.isfinite(z)):
        return "—"
    return f"{r:.3g} ({z:+.1f})"


def _seed(v):
    try:
        return str(int(v))
    except (TypeError, ValueError):
        return "—"


def main(argv=None):
    """``python -m ase_fluidbed.report [results_dir]``"""
    import sys

    args = sys.argv[1:] if argv is None else argv
    rd = args[0] if args else os.path.join("results", "paper_full")
    print(write_report(rd))
    return 0


if __name__ == "__main__":   # pragma: no cover
    raise SystemExit(main())
