"""Figures of the structure analysis: the distributions the phase cuts come from, bubble
statistics, solid-fraction maps with the detected voids, and the diffusion checks.

Each ``plot_*`` returns a :class:`matplotlib.figure.Figure` (no pyplot state), as in
:mod:`ase_fluidbed.plots`.  Units: ``a``, ``a/U0``, ``U0``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .analysis.phases import FLUIDIZED
from .plots import MARKERS, _figure, _legend

_FEATURE_LABELS = {"log_e": "log10(Ē / u∞²)", "log_vh": "log10(V_H / a²)",
                   "gap": "distributor gap height [a]",
                   "log_flux": "log10(bubble rate × climb / U0) (no vote)"}


def plot_phase_features(grid):
    """Histograms of the features of :func:`ase_fluidbed.analysis.classify.classify_grid`
    with the learned cuts (the justification of every phase threshold).

    Parameters
    ----------
    grid : GridPhases
    """
    fig, axes = _figure(4, 1, size=(15.0, 3.4))
    for ax, key in zip(axes[0], ("log_e", "log_vh", "gap", "log_flux")):
        cut = grid.cuts[key]
        v = cut.values
        if len(v):
            ax.hist(v, bins=min(40, max(8, len(v) // 2)), color="0.6", edgecolor="k")
        if np.isfinite(cut.threshold):
            ax.axvline(cut.threshold, color="C3", lw=2,
                       label=f"Otsu cut {cut.threshold:.2f} (η = {cut.eta:.2f})")
            ax.legend(fontsize=8)
        ax.set_xlabel(_FEATURE_LABELS[key])
        ax.set_ylabel("points")
        ax.set_title("all points" if key == "log_e" else "fluidized points", fontsize=9)
    return fig


def plot_vh_lines(agg, grid):
    """``V_H(St)`` on every ``u_inf`` line with its hinge fit and ``St*`` (the
    channeling/bubbling classification of :func:`ase_fluidbed.analysis.classify.classify_grid`).

    Parameters
    ----------
    agg : dict
        Seed-aggregated table (``flow``, ``stokes``, ``V_H``, ``V_H_err``).
    grid : GridPhases
        Of ``agg``.
    """
    from .analysis.transition import hinge_curve

    fig, axes = _figure(1, 1, size=(6.5, 4.6))
    ax = axes[0, 0]
    flow = np.asarray(agg["flow"], float)
    st = np.asarray(agg["stokes"], float)
    vh = np.asarray(agg["V_H"], float)
    ve = np.asarray(agg.get("V_H_err", np.full(len(vh), np.nan)), float)
    for k, (u, h) in enumerate(sorted(grid.lines.items())):
        c = f"C{k % 10}"
        m = np.isclose(flow, u) & np.isin(grid.phase, FLUIDIZED) & (vh > 0)
        o = np.argsort(st[m])
        for ph in np.unique(grid.phase[m]):
            q = grid.phase[m][o] == ph
            sty = MARKERS.get(ph, MARKERS["unknown"])
            ax.errorbar(st[m][o][q], vh[m][o][q], yerr=ve[m][o][q], marker=sty["marker"],
                        mfc="none" if sty["mfc"] == "none" else c, mec=c, color=c, ms=5,
                        capsize=2, ls="none")
        lab = f"u∞ = {u:g}"
        if h.supported:
            xx = np.geomspace(st[m].min(), st[m].max(), 100)
            ax.plot(xx, hinge_curve(h, xx), "-", color=c, lw=1)
            lab += f": St* = {h.st_transition:.2g} (×÷{np.exp(h.sigma_ln):.2g})"
            ax.plot([h.st_transition], [h.plateau], "v", color=c, ms=9, mfc="none")
        else:
            ax.plot(st[m][o], vh[m][o], ":", color=c, lw=1)
            lab += ": no resolved break"
        ax.plot([], [], "-", color=c, label=lab)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("St")
    ax.set_ylabel("V_H  [a²]")
    ax.set_title("V_H(St) per u∞ line, hinge fits (▽ = St*); markers: phase", fontsize=9)
    _legend(ax)
    return fig


def plot_epsilon_window(scan, paper=(0.113, 0.017)):
    """epsilon of eq. (13) against the window ``T_s`` of the zero-frequency estimator,
    from ``D_x`` and from the paper's ``D_x + D_z``
    (:func:`ase_fluidbed.report_sections.epsilon_window_scan`), with the paper's value."""
    if scan is None:
        raise FileNotFoundError("no series.npz with D_window_* arrays at St = 10")
    fig, axes = _figure(1, 1, size=(5.6, 4.0))
    ax = axes[0, 0]
    T = np.asarray(scan["lengths"], float)
    for k, (key, lab) in enumerate((("x", "D_x"), ("x+z", "D_x + D_z (paper's estimator)"))):
        v = np.array([np.nan if e is None else e for e in scan[key]["eps"]], float)
        e = np.array([np.nan if x is None else x for x in scan[key]["err"]], float)
        ax.errorbar(T * (1 + 0.03 * (2 * k - 1)), v, yerr=e, fmt="os"[k] + "-", ms=5,
                    capsize=3, color=f"C{k}", label=f"ε from {lab}")
    ax.axhspan(paper[0] - paper[1], paper[0] + paper[1], color="0.8", zorder=0,
               label=f"paper: {paper[0]:g} ± {paper[1]:g}")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xscale("log")
    ax.set_xticks(T)
    ax.set_xticklabels([f"{t:g}" for t in T])
    ax.minorticks_off()
    ax.set_xlabel("segment length T_s  [a/U0]")
    ax.set_ylabel("ε of μ_e ∝ exp(ε/u∞)  [U0]")
    ax.set_title(f"eq. (13) at St = {scan['stokes']:g}", fontsize=9)
    _legend(ax)
    return fig


def _series(points_dir, flow, stokes):
    """The series files of every seed of one point under ``points_dir``."""
    out = []
    for f in sorted(Path(points_dir).glob(f"u{flow:g}_St{stokes:g}_seed*/series.npz")):
        with np.load(f) as z:
            out.append({k: z[k] for k in z.files})
    return out


def plot_bubble_distributions(points_dir, flow=0.3, stokes=(1.0, 10.0, 100.0)):
    """Bubble area and rise-velocity distributions (tracked bubbles, seeds pooled).

    Parameters
    ----------
    points_dir : path
        ``<sweep>/points`` with the points' ``series.npz``.
    flow : float
    stokes : sequence of float
    """
    fig, axes = _figure(3, 1, size=(12.0, 3.4))
    drawn = 0
    for k, st in enumerate(stokes):
        ss = _series(points_dir, flow, st)
        area = np.concatenate([s.get("void_track_area", np.zeros(0)) for s in ss]) \
            if ss else np.zeros(0)
        rise = np.concatenate([s.get("void_track_rise", np.zeros(0)) for s in ss]) \
            if ss else np.zeros(0)
        climb = np.concatenate([s.get("void_track_climb", np.zeros(0)) for s in ss]) \
            if ss else np.zeros(0)
        if not len(area):
            continue
        drawn += 1
        lab = f"St = {st:g} ({len(area)} bubbles, {len(ss)} seeds)"
        kw = dict(histtype="step", density=True, lw=1.5, color=f"C{k}", label=lab)
        axes[0, 0].hist(area, bins=np.geomspace(2 * np.pi, max(4 * np.pi, area.max()), 30),
                        **kw)
        axes[0, 1].hist(rise[np.isfinite(rise)], bins=40, range=(-1.5, 3.0), **kw)
        axes[0, 2].hist(climb[np.isfinite(climb)], bins=40, range=(-10, 40), **kw)
    if not drawn:
        raise ValueError(f"no series.npz with bubble tracks at u∞ = {flow:g}")
    axes[0, 0].set_xscale("log")
    axes[0, 0].set_xlabel("bubble area [a²] (mean over its track)")
    axes[0, 1].set_xlabel("rise velocity [U0] (slope of the centroid height)")
    axes[0, 2].set_xlabel("height climbed while tracked [a]")
    for ax in axes[0]:
        ax.set_ylabel("density")
    axes[0, 0].legend(fontsize=7)
    axes[0, 0].set_title(f"u∞ = {flow:g}", fontsize=9)
    return fig


def plot_void_maps(source, *, times=None, n=4, interval=10.0, title=None):
    """Solid-fraction maps of a planar run with the detected bubbles (red), channels
    (blue) and the gap rooted at the distributor (green) outlined
    (:mod:`ase_fluidbed.analysis.voids`).

    Parameters
    ----------
    source : path or Trajectory
        A planar bed's trajectory.
    times : sequence of float, optional
        Frames to draw [a/U0] (default: ``n`` frames ``interval`` apart in the middle
        of the run).
    """
    from .analysis.trajectory import as_trajectory
    from .analysis.voids import (bed_solid_fraction, bubbles_and_channels, find_voids,
                                 solid_fraction, void_labels)

    tr = as_trajectory(source)
    t = np.asarray(tr.times, float)
    if times is None:
        mid = 0.5 * (t[0] + t[-1])
        times = mid + interval * (np.arange(n) - n // 2)
    idx = [int(np.argmin(abs(t - x))) for x in times]
    mob = np.asarray(tr.mobile, bool)
    lx = float(tr.box[0])
    bottom = float(tr.positions[0][~mob, 2].max()) if (~mob).any() else 0.0
    z_max = float(tr.positions[idx][:, mob, 2].max()) + 8.0
    fields = [solid_fraction(tr.positions[i][mob], lx, z_max=z_max) for i in idx]
    thr = 0.5 * bed_solid_fraction(np.array([f.phi for f in fields]))
    fig, axes = _figure(len(idx), 1, size=(3.0 * len(idx), 3.0 * z_max / lx + 1.0))
    for ax, i, f in zip(axes[0], idx, fields):
        ax.imshow(f.phi, origin="lower", extent=(0, lx, 0, z_max), vmin=0, vmax=0.9,
                  cmap="Greys")
        voids = find_voids(f, thr, bottom=bottom)
        bubbles, channels = bubbles_and_channels(voids)
        lab = void_labels(f, thr)
        xc = (np.arange(f.phi.shape[1]) + 0.5) * f.dx
        zc = (np.arange(f.phi.shape[0]) + 0.5) * f.dz
        gaps = [v for v in voids if v.touches_bottom and not v.open_top]
        for group, colour in ((bubbles, "C3"), (channels, "C0"), (gaps, "C2")):
            for v in group:
                ax.contour(xc, zc, (lab == v.label).astype(float), levels=[0.5],
                           colors=colour, linewidths=1.5)
        top = max([v.z_max - bottom for v in gaps], default=0.0)
        ax.set_title(f"t = {t[i]:.0f}: {len(bubbles)} bubble(s), {len(channels)} channel(s), "
                     f"gap {top:.0f} a", fontsize=8)
        ax.set_xlabel("x [a]")
    axes[0, 0].set_ylabel("z [a]")
    if title:
        fig.suptitle(title + f" — void threshold φ < {thr:.2f}", fontsize=9)
    return fig


def plot_diffusion_checks(table, points_dir=None, scan_points=((0.3, 1.0), (0.3, 10.0),
                                                                 (0.3, 100.0))):
    """``D_x`` (segment-averaged zero-frequency estimator) against the EinsteinMSD
    slope of the same runs, the distribution of their sigma-distance, and ``D_x(T_s)``
    for a few points (the plateau the segment length must reach).

    Parameters
    ----------
    table : dict
        Summary table, one row per run (``D_p``, ``D_p_err``, ``D_msd``, ``D_msd_err``,
        ``D_msd_sigma``, ``phase``).
    points_dir : path, optional
        ``<sweep>/points`` for the ``D(T_s)`` scans in the series files.
    """
    fig, axes = _figure(3, 1, size=(13.0, 3.8))
    d = np.asarray(table["D_p"], float)
    de = np.asarray(table["D_p_err"], float)
    m = np.asarray(table["D_msd"], float)
    me = np.asarray(table["D_msd_err"], float)
    ph = np.asarray(table.get("phase", [None] * len(d)), dtype=object)
    # a resting bed has no diffusion to compare: its D are round-off
    ok = np.isfinite(d) & np.isfinite(m) & (d > 0) & (m > 0) & np.isin(ph, FLUIDIZED)
    ax = axes[0, 0]
    for p, style in MARKERS.items():
        k = ok & (ph == p)
        if k.any():
            ax.errorbar(m[k], d[k], xerr=me[k], yerr=de[k], ls="none", ms=5, capsize=1,
                        ecolor=style["mec"], **style)
    if ok.any():
        lo, hi = min(d[ok].min(), m[ok].min()), max(d[ok].max(), m[ok].max())
        ax.plot([lo, hi], [lo, hi], "k--", lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("EinsteinMSD slope D_msd [a U0]")
    ax.set_ylabel("D_x, segment-averaged ω = 0 [a U0]")
    _legend(ax)
    s = np.asarray(table.get("D_msd_sigma", np.full(len(d), np.nan)), float)
    s = s[np.isfinite(s) & ok]
    ax = axes[0, 1]
    if len(s):
        ax.hist(s, bins=20, color="0.6", edgecolor="k")
        ax.set_title(f"{len(s)} runs: mean {s.mean():+.2f}, std {s.std():.2f}", fontsize=9)
    ax.set_xlabel("(D_x − D_msd) / combined error")
    ax.set_ylabel("runs")
    ax = axes[0, 2]
    for k, (u, st) in enumerate(scan_points):
        if points_dir is None:
            break
        for j, sr in enumerate(_series(points_dir, u, st)):
            if "D_scan_length" not in sr:
                continue
            ax.errorbar(sr["D_scan_length"], sr["D_scan_x"], yerr=sr["D_scan_x_err"],
                        color=f"C{k}", marker="o", ms=3, capsize=1,
                        label=f"u∞ = {u:g}, St = {st:g}" if j == 0 else None)
    ax.set_xscale("log")
    ax.set_xlabel("segment length T_s [a/U0]")
    ax.set_ylabel("D_x(T_s) [a U0]")
    _legend(ax)
    return fig
