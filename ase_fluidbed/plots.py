"""Matplotlib versions of the paper's figures (Ichiki & Hayakawa, Figs. 1--15).

Every function returns a :class:`matplotlib.figure.Figure` (built without pyplot, so
no global state and no display is needed; saving uses Agg) and takes the summary table
(``dict`` of columns, :func:`ase_fluidbed.analysis.summary.read_table`), the ``fits``
dict of :func:`ase_fluidbed.analysis.fits.fit_all` (the ``fits.json`` content) and/or a
trajectory (path or :class:`~ase_fluidbed.analysis.timeseries.Trajectory`).

=========================  ======  ==================================================
function                   figure  content
=========================  ======  ==================================================
plot_phase_diagram         1       phases in (u_inf, St), u_c line, transition area
plot_snapshots             2, 3    bed snapshots (spheres of radius 1 in x--z)
plot_energy_time           4       E(t) and the window Delta T
plot_energy_flow           5       E-bar(u_inf) with eq. (6)
plot_vh_stokes             6       V_H(St) with the transition St
plot_energy_stokes         7       E-bar(St)
plot_convection            8, 9    snapshot with velocity arrows
plot_mu_flow               10      mu_e(u_inf) with eq. (13)
plot_mu_stokes             11      mu_e(St)
plot_c4c2_flow             12      C4/C2^2(u_inf) with eq. (16)
plot_c4c2_stokes           13      C4/C2^2(St)
plot_height_stokes         14      H-bar(St) with eq. (18)
plot_ch_flow               15      C_H(u_inf), linear
plot_velocity_distribution (III B) P(U_x) with a Gaussian of the same C2
=========================  ======  ==================================================

:func:`make_figures` writes them all for a sweep folder.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

MARKERS = {  # the paper's Fig. 1 symbols
    "fixed": dict(marker="o", mfc="k", mec="k", label="fixed"),
    "channeling": dict(marker="s", mfc="none", mec="C0", label="channeling"),
    "transition": dict(marker="^", mfc="none", mec="C2", label="transition"),
    "bubbling": dict(marker="o", mfc="none", mec="C3", label="bubbling"),
    # fluidized, but no resolved channel-bubble break on its u_inf line (analysis.classify)
    "fluidized": dict(marker="x", mfc="none", mec="0.4", label="fluidized, C/B not resolved"),
    "unknown": dict(marker="$?$", mfc="0.5", mec="0.5", label="unknown"),
}


def _figure(ncols=1, nrows=1, size=(5.0, 3.8), **kw):
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _table(table):
    from .analysis.summary import aggregate_points, read_table

    if isinstance(table, (str, os.PathLike)):
        table = read_table(table)
    return aggregate_points(table)


def _arr(t, k, n=None):
    n = len(t.get("flow", [])) if n is None else n
    v = t.get(k)
    return np.full(n, np.nan) if v is None else np.asarray(v, float)


def _phases(t):
    n = len(t.get("flow", []))
    p = t.get("phase")
    return np.array(["unknown"] * n, object) if p is None else \
        np.array([x if x in MARKERS else "unknown" for x in p], object)


def nearest_value(values, ref):
    """The value in ``values`` closest to ``ref`` on a log scale (None if empty)."""
    vals = sorted({float(f"{v:.10g}") for v in np.asarray(values, float)
                   if np.isfinite(v) and v > 0})
    if not vals:
        return None
    return min(vals, key=lambda v: abs(math.log(v / ref)))


def _slice(t, *, flow=None, stokes=None):
    """Mask of the rows at one flow or one St (nearest available)."""
    if flow is not None:
        u = nearest_value(t["flow"], flow)
        return np.isclose(np.asarray(t["flow"], float), u if u else np.nan), u
    s = nearest_value(t["stokes"], stokes)
    return np.isclose(np.asarray(t["stokes"], float), s if s else np.nan), s


def _ref(fits, key, name, default):
    try:
        v = fits[key]["condition"][name]
        return float(v) if v is not None else default
    except (KeyError, TypeError, ValueError):
        return default


def _points(ax, x, y, yerr, phase):
    for ph, style in MARKERS.items():
        m = (phase == ph) & np.isfinite(x) & np.isfinite(y)
        if m.any():
            ax.errorbar(x[m], y[m], yerr=None if yerr is None else yerr[m], ls="none",
                        ms=6, capsize=2, ecolor=style["mec"], **style)


def _legend(ax):
    h, lab = ax.get_legend_handles_labels()
    if h:
        ax.legend(fontsize=8)


def _fmt(v, e=None, nd=3):
    if v is None or not np.isfinite(v):
        return "n/a"
    if e is None or not np.isfinite(e):
        return f"{v:.{nd}g}"
    return f"{v:.{nd}g} ± {e:.2g}"


def _entry(fits, key):
    if not fits or key not in fits:
        return None, None
    e = fits[key]
    return e.get("value"), e.get("error")


def _param(fits, key, name):
    try:
        p = fits[key]["params"][name]
        return p["value"], p["error"]
    except (KeyError, TypeError):
        return None, None


# ------------------------------------------------------------------- Fig. 1
def plot_phase_diagram(table, fits=None):
    """Fig. 1: observed phases in the ``(u_inf, St)`` plane (fixed ●, channeling □,
    bubbling ○, transition △), the fluidization line ``u_c`` (solid; eq. 6 fitted at
    every ``St`` where possible, else the reference ``u_c`` as a vertical line) and the
    channel--bubble transition area (dotted: between the largest channeling ``St``
    below the smallest bubbling ``St`` at each ``u_inf``)."""
    t = _table(table)
    fig, ax = _figure(size=(6.4, 3.8))
    ax = ax[0, 0]
    u, s, ph = _arr(t, "flow"), _arr(t, "stokes"), _phases(t)
    _points(ax, u, s, None, ph)
    ax.set_xscale("linear")
    ax.set_yscale("log")
    ax.set_xlabel(r"$u^\infty$  [$U_0$]")
    ax.set_ylabel(r"$St$")
    # u_c line
    by = (fits or {}).get("u_c", {}).get("by_stokes") or []
    pts = [(b["u_c"], b["stokes"]) for b in by if b.get("u_c") is not None
           and b.get("u_c_err") is not None]
    if len(pts) >= 2:
        pts.sort(key=lambda p: p[1])
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "k-", lw=1.2, label=r"$u_c$")
    else:
        v, _ = _entry(fits, "u_c")
        if v is not None:
            ax.axvline(v, color="k", lw=1.2, label=r"$u_c$")
    # transition area
    lo, hi = [], []
    for uu in sorted(set(u[np.isfinite(u)])):
        m = np.isclose(u, uu)
        sb = s[m & (ph == "bubbling")]
        if not len(sb):
            continue
        sc = s[m & (ph == "channeling") & (s < sb.min())]
        if len(sc):
            lo.append((uu, sc.max()))
            hi.append((uu, sb.min()))
    if lo:
        ax.plot(*zip(*lo), "k:", lw=1.0, label="transition area")
        ax.plot(*zip(*hi), "k:", lw=1.0)
    # outside the axes: the grid fills the plane and a legend inside hides points
    h, _ = ax.get_legend_handles_labels()
    if h:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.set_title("phase diagram (Fig. 1)", fontsize=10)
    return fig


# ---------------------------------------------------------------- snapshots
def _traj(source, frames=None):
    from .analysis.trajectory import Trajectory, as_trajectory, load_trajectory

    if isinstance(source, (str, os.PathLike)):
        return load_trajectory(source, frames=frames)
    tr = as_trajectory(source)
    if frames is not None:
        idx = np.atleast_1d(np.arange(len(tr.times))[frames])
        tr = Trajectory(tr.times[idx], tr.positions[idx], tr.velocities[idx], tr.mobile,
                        tr.radius, tr.box, None if tr.steps is None else tr.steps[idx],
                        tr.metadata)
    return tr


def _times_in(path_or_traj):
    from .analysis.trajectory import as_trajectory

    if isinstance(path_or_traj, (str, os.PathLike)):
        import h5py

        from .io.h5md import GROUP
        with h5py.File(path_or_traj, "r") as f:
            g = f[GROUP] if GROUP in f else f["particles"][list(f["particles"])[0]]
            return np.asarray(g["position/time"][()], float)
    return np.asarray(as_trajectory(path_or_traj).times, float)


def _draw_bed(ax, pos, mobile, radius, lx, images=1, velocities=None, scale=None,
              z_top=None):
    from matplotlib.collections import EllipseCollection

    r = np.ones(len(pos)) if radius is None else np.asarray(radius, float)
    x = np.mod(pos[:, 0], lx) if lx else pos[:, 0]
    z = pos[:, 2]
    for k in range(int(images)):
        off = k * (lx or 0.0)
        for mask, fc in ((mobile, "none"), (~mobile, "0.3")):
            if not mask.any():
                continue
            ec = EllipseCollection(2 * r[mask], 2 * r[mask], np.zeros(mask.sum()),
                                   units="xy", offsets=np.c_[x[mask] + off, z[mask]],
                                   offset_transform=ax.transData, facecolors=fc,
                                   edgecolors="k", linewidths=0.5)
            ax.add_collection(ec)
        if velocities is not None:
            v = velocities[mobile]
            ax.quiver(x[mobile] + off, z[mobile], v[:, 0], v[:, 2], angles="xy",
                      scale_units="xy", scale=1.0 / scale, width=0.003, color="C3")
    ax.set_aspect("equal")
    ax.set_xlim(0, (lx or (x.max() + 1)) * images)
    # panels of one figure share z_top, so that heights compare between them
    ax.set_ylim(0, z_top if z_top is not None else max(z.max() + 2, 10))


def plot_snapshots(source, times=None, *, n=4, interval=20.0, images=1, title=None):
    """Figs. 2--3: snapshots of a bed, spheres as circles of radius ``a`` in x--z
    (mobile open, fixed grey), x wrapped into the periodic cell; every panel has the
    same axes and equal aspect (z up to the highest sphere of all panels).

    Parameters
    ----------
    source : path or Trajectory
    times : sequence of float, optional
        Times [a/U0] to show (nearest frames).  Default: ``n`` frames ``interval`` apart
        (the paper: 20 time units) ending at the last frame.
    n : int
    interval : float
        [a/U0]
    images : int
        Periodic images side by side in x (1 or 2).
    title : str, optional
    """
    allt = _times_in(source)
    if times is None:
        times = [allt[-1] - interval * (n - 1 - k) for k in range(n)]
    idx = sorted({int(np.argmin(np.abs(allt - tt))) for tt in times})
    tr = _traj(source, frames=idx)
    lx = float(tr.box[0]) if tr.box is not None else None
    width = (lx or np.ptp(tr.positions[..., 0]) + 2) * images
    zmax = max(float(np.nanmax(tr.positions[..., 2])) + 2, 10.0)
    pw = 2.2 * images                                    # inches per panel
    fig, axes = _figure(ncols=len(idx), size=(pw * len(idx) + 0.6,
                                              pw * zmax / width + 1.0))
    for k, ax in enumerate(axes[0]):
        _draw_bed(ax, tr.positions[k], tr.mobile, tr.radius, lx, images, z_top=zmax)
        ax.set_title(f"t = {tr.times[k]:.0f}", fontsize=9)
        ax.set_xlabel("x [a]")
        if k == 0:
            ax.set_ylabel("z [a]")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_convection(source, frame=-1, *, images=2, scale=10.0, title=None):
    """Figs. 8--9: one snapshot with the sphere velocities as arrows (quiver), two
    periodic images in x.

    Parameters
    ----------
    source : path or Trajectory
    frame : int
    images : int
    scale : float
        Arrow length [a] per unit velocity [U0]; keep it equal between figures to
        compare convection strengths ("the scale of the velocities are the same").
    """
    tr = _traj(source, frames=[frame])
    lx = float(tr.box[0]) if tr.box is not None else None
    fig, ax = _figure(size=(3.2 * images + 0.5, 4.5))
    ax = ax[0, 0]
    _draw_bed(ax, tr.positions[0], tr.mobile, tr.radius, lx, images,
              velocities=tr.velocities[0], scale=scale)
    ax.set_xlabel("x [a]")
    ax.set_ylabel("z [a]")
    ax.set_title(title or f"t = {tr.times[0]:.0f}, arrows: {scale:g} a per U0", fontsize=9)
    return fig


# -------------------------------------------------------------------- Fig. 4
def plot_energy_time(source, window=None, *, title=None):
    """Fig. 4: ``E(t)`` with the window ``Delta T`` of regular behaviour shaded.

    Parameters
    ----------
    source : path, Trajectory, or (times, E) pair
    window : Window, optional
        Default: :func:`~ase_fluidbed.analysis.timeseries.regular_window`.
    """
    from .analysis.windows import energy_series, regular_window, smooth_series

    if isinstance(source, tuple) and len(source) == 2:
        t, E = (np.asarray(a, float) for a in source)
    elif isinstance(source, (str, os.PathLike)):
        from .io import read_h5md_observables

        obs = read_h5md_observables(source)
        t, E = obs["time"], obs["E"]
    else:
        tr = _traj(source)
        t, E = tr.times, energy_series(tr.velocities, tr.mobile)
    w = window or regular_window(t, E)
    fig, ax = _figure(size=(6, 3.5))
    ax = ax[0, 0]
    ax.plot(t, E, lw=0.6, color="0.4", label="E(t)")
    width = max(1, int(round(w.smooth / ((t[-1] - t[0]) / (len(t) - 1))))) if w.smooth else 1
    ax.plot(t, smooth_series(E, width), lw=1.2, color="C0", label="smoothed")
    ax.axvspan(w.t_start, w.t_end, color="C1", alpha=0.15,
               label=rf"$\Delta\mathcal{{T}}$ ({w.method})")
    if np.isfinite(w.t_peak):
        ax.axvline(w.t_peak, color="C3", ls="--", lw=0.8, label="first peak")
    ax.set_xlabel(r"$t$  [$a/U_0$]")
    ax.set_ylabel(r"$E(t)$  [$U_0^2$]")
    ax.set_title(title or "E(t) (Fig. 4)", fontsize=10)
    _legend(ax)
    return fig


# -------------------------------------------------- averages against u or St
def _vs(table, xcol, ycol, ecol, *, flow=None, stokes=None, logx=False, logy=False,
        xlabel="", ylabel="", title="", fluidized_only=False):
    t = _table(table)
    m, val = _slice(t, flow=flow, stokes=stokes)
    if fluidized_only:
        m = m & (_phases(t) != "fixed")
    fig, ax = _figure()
    ax = ax[0, 0]
    x, y = _arr(t, xcol)[m], _arr(t, ycol)[m]
    e = _arr(t, ecol)[m] if ecol else None
    _points(ax, x, y, e, _phases(t)[m])
    if logx:
        ax.set_xscale("log")
    if logy and np.any(y > 0):
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    cond = (rf"$u^\infty$ = {val:g}" if flow is not None else rf"$St$ = {val:g}") \
        if val is not None else "no data"
    ax.set_title(f"{title}, {cond}", fontsize=10)
    return fig, ax, x


def plot_energy_flow(table, fits=None, *, stokes=None, error="err"):
    """Fig. 5: ``E-bar(u_inf)`` at ``St`` = ``stokes`` (default: the fit's, else 10)
    with the fit of eq. (6).  ``error="std"`` draws the standard deviation of ``E(t)``
    as the paper's error bars, ``"err"`` the error of the mean."""
    stokes = stokes or _ref(fits, "u_c", "stokes", 10.0)
    fig, ax, x = _vs(table, "flow", "E_mean", "E_std" if error == "std" else "E_err",
                     stokes=stokes, xlabel=r"$u^\infty$  [$U_0$]",
                     ylabel=r"$\bar E$  [$U_0^2$]", title="Fig. 5")
    A, Ae = _param(fits, "u_c", "A_E")
    uc, uce = _param(fits, "u_c", "u_c")
    if A is not None and uc is not None and len(x):
        xx = np.linspace(min(np.nanmin(x), uc), np.nanmax(x), 200)
        ax.plot(xx, A * np.clip(xx - uc, 0, None), "k-", lw=1,
                label=rf"$A_E$={_fmt(A, Ae)}, $u_c$={_fmt(uc, uce)}")
    _legend(ax)
    return fig


def plot_vh_stokes(table, fits=None, *, flow=None):
    """Fig. 6: ``V_H(St)`` at ``u_inf`` = ``flow`` (default 0.3) with the transition
    ``St`` (shaded: its error) and the hinge fit of
    :func:`ase_fluidbed.analysis.transition.hinge_fit` (or the two plateaus of the
    geometric-mean method)."""
    flow = flow or _ref(fits, "st_transition", "flow", 0.3)
    fig, ax, x = _vs(table, "stokes", "V_H", "V_H_err", flow=flow, logx=True, logy=True,
                     xlabel=r"$St$", ylabel=r"$V_H$  [$a^2$]", title="Fig. 6")
    v, e = _entry(fits, "st_transition")
    if v is not None:
        ax.axvline(v, color="k", ls="--", lw=1, label=f"transition St = {_fmt(v, e)}")
        c = fits["st_transition"].get("condition", {})
        if c.get("sigma_ln"):
            ax.axvspan(v * np.exp(-c["sigma_ln"]), v * np.exp(c["sigma_ln"]), color="0.85",
                       zorder=0)
        if c.get("plateau") and c.get("slope") is not None:
            xx = np.geomspace(np.nanmin(x), np.nanmax(x), 200)
            ax.plot(xx, c["plateau"] * (np.maximum(xx, v) / v) ** c["slope"], "k-", lw=1,
                    label=rf"hinge: slope {_fmt(c['slope'], c.get('slope_err'))}")
        if c.get("threshold"):
            ax.axhline(c["threshold"], color="0.5", ls=":", lw=1,
                       label=r"$\sqrt{V_c V_b}$")
    _legend(ax)
    return fig


def plot_energy_stokes(table, fits=None, *, flow=None):
    """Fig. 7: ``E-bar(St)`` at ``u_inf`` = ``flow`` (default 0.3)."""
    flow = flow or _ref(fits, "st_transition", "flow", 0.3)
    fig, ax, _ = _vs(table, "stokes", "E_mean", "E_err", flow=flow, logx=True,
                     xlabel=r"$St$", ylabel=r"$\bar E$  [$U_0^2$]", title="Fig. 7")
    _legend(ax)
    return fig


def _arrhenius_curve(ax, fits, key, x, label):
    A, _ = _param(fits, key, "A")
    eps, epse = _param(fits, key, key)
    if A is not None and eps is not None and len(x) and np.nanmin(x) > 0:
        xx = np.linspace(np.nanmin(x), np.nanmax(x), 200)
        ax.plot(xx, A * np.exp(eps / xx), "k-", lw=1, label=f"{label} = {_fmt(eps, epse)}")


def plot_mu_flow(table, fits=None, *, stokes=None):
    """Fig. 10: ``mu_e(u_inf)`` at ``St`` = ``stokes`` (default 10) with eq. (13);
    fluidized points only (``D_p -> 0`` in the fixed phase).  Figs. 11--13 likewise."""
    stokes = stokes or _ref(fits, "epsilon", "stokes", 10.0)
    fig, ax, x = _vs(table, "flow", "mu_e", "mu_e_err", stokes=stokes, logy=True,
                     xlabel=r"$u^\infty$  [$U_0$]", ylabel=r"$\mu_e = u^\infty / D_p$",
                     title="Fig. 10", fluidized_only=True)
    _arrhenius_curve(ax, fits, "epsilon", x, r"$\varepsilon$")
    _legend(ax)
    return fig


def plot_mu_stokes(table, fits=None, *, flow=None):
    """Fig. 11: ``mu_e(St)`` at ``u_inf`` = ``flow`` (default 0.3)."""
    flow = flow or _ref(fits, "st_transition", "flow", 0.3)
    fig, ax, _ = _vs(table, "stokes", "mu_e", "mu_e_err", flow=flow, logx=True, logy=True,
                     xlabel=r"$St$", ylabel=r"$\mu_e$", title="Fig. 11", fluidized_only=True)
    _legend(ax)
    return fig


def plot_c4c2_flow(table, fits=None, *, stokes=None):
    """Fig. 12: ``C4/C2^2(u_inf)`` at ``St`` = ``stokes`` (default 10) with eq. (16)."""
    stokes = stokes or _ref(fits, "epsilon_prime", "stokes", 10.0)
    fig, ax, x = _vs(table, "flow", "c4c2", "c4c2_err", stokes=stokes,
                     xlabel=r"$u^\infty$  [$U_0$]", ylabel=r"$C_4 / C_2^2$",
                     title="Fig. 12", fluidized_only=True)
    _arrhenius_curve(ax, fits, "epsilon_prime", x, r"$\varepsilon'$")
    ax.axhline(0, color="0.7", lw=0.6)
    _legend(ax)
    return fig


def plot_c4c2_stokes(table, fits=None, *, flow=None):
    """Fig. 13: ``C4/C2^2(St)`` at ``u_inf`` = ``flow`` (default 0.3)."""
    flow = flow or _ref(fits, "st_transition", "flow", 0.3)
    fig, ax, _ = _vs(table, "stokes", "c4c2", "c4c2_err", flow=flow, logx=True,
                     xlabel=r"$St$", ylabel=r"$C_4 / C_2^2$", title="Fig. 13", fluidized_only=True)
    ax.axhline(0, color="0.7", lw=0.6)
    _legend(ax)
    return fig


def plot_height_stokes(table, fits=None, *, flow=None):
    """Fig. 14: ``H-bar(St)`` at ``u_inf`` = ``flow`` (default 0.3) with eq. (18)
    fitted to the bubbling points."""
    flow = flow or _ref(fits, "C_H", "flow", 0.3)
    fig, ax, x = _vs(table, "stokes", "H_mean", "H_err", flow=flow, logx=True,
                     xlabel=r"$St$", ylabel=r"$\bar H$  [$a$]", title="Fig. 14")
    C, Ce = _param(fits, "C_H", "C_H")
    D, De = _param(fits, "C_H", "D_H")
    if C is not None and D is not None and len(x):
        xx = np.geomspace(np.nanmin(x), np.nanmax(x), 200)
        ax.plot(xx, C * np.log(xx) + D, "k-", lw=1,
                label=rf"$C_H$={_fmt(C, Ce)}, $D_H$={_fmt(D, De)}")
    _legend(ax)
    return fig


def plot_ch_flow(fits):
    """Fig. 15: ``C_H(u_inf)`` (eq. 18 at every ``u_inf``) with its straight line."""
    fig, ax = _figure()
    ax = ax[0, 0]
    vs = ((fits or {}).get("C_H") or {}).get("vs_flow") or {}
    u = np.asarray(vs.get("flows") or [], float)
    c = np.asarray(vs.get("C_H") or [], float)
    e = np.asarray([np.nan if v is None else v for v in (vs.get("C_H_err") or [])], float)
    if len(u):
        ax.errorbar(u, c, yerr=e if len(e) == len(u) else None, fmt="o", mfc="none",
                    capsize=2, label=r"$C_H$ (bubbling fits)")
        sl, ic = vs.get("slope"), vs.get("intercept")
        if sl and ic and sl.get("value") is not None and ic.get("value") is not None:
            xx = np.linspace(0, u.max() * 1.05, 50)
            ax.plot(xx, sl["value"] * xx + ic["value"], "k-", lw=1,
                    label=f"slope {_fmt(sl['value'], sl.get('error'))}")
    else:
        ax.text(0.5, 0.5, "no u_inf with a C_H fit", ha="center", transform=ax.transAxes)
    ax.set_xlabel(r"$u^\infty$  [$U_0$]")
    ax.set_ylabel(r"$C_H$  [$a$]")
    ax.set_title("Fig. 15", fontsize=10)
    _legend(ax)
    return fig


def plot_velocity_distribution(source, window=None, *, bins=60, title=None):
    """``P(U_x)`` over ``Delta T`` (Sec. III B), log scale, with the Gaussian of the
    same mean and ``C2`` and the value of ``C4/C2^2``."""
    from .analysis.statistics import non_gaussian_parameter, velocity_distribution
    from .analysis.windows import energy_series, regular_window

    tr = _traj(source)
    w = window or regular_window(tr.times, energy_series(tr.velocities, tr.mobile))
    v = tr.velocities[w.i_start:w.i_end]
    d = velocity_distribution(v, tr.mobile, bins=bins)
    ng = non_gaussian_parameter(v, tr.mobile)
    fig, ax = _figure()
    ax = ax[0, 0]
    m = d.density > 0
    ax.errorbar(d.centers[m], d.density[m], yerr=d.error[m], fmt=".", ms=3,
                label=rf"$C_4/C_2^2$ = {_fmt(ng.c4c2, ng.error)}")
    if ng.C2 > 0:
        xx = np.linspace(d.edges[0], d.edges[-1], 300)
        ax.plot(xx, np.exp(-(xx - ng.mean) ** 2 / (2 * ng.C2)) / np.sqrt(2 * np.pi * ng.C2),
                "k--", lw=1, label="Gaussian, same $C_2$")
    ax.set_yscale("log")
    ax.set_xlabel(r"$U_x$  [$U_0$]")
    ax.set_ylabel(r"$P(U_x)$")
    ax.set_title(title or "velocity distribution", fontsize=10)
    _legend(ax)
    return fig


# ------------------------------------------------------------ make them all
FIGURES = {
    "fig01_phase_diagram": "Phase diagram in (u∞, St) (paper Fig. 1)",
    "fig02_snapshots_channeling": "Snapshots, channeling phase (Fig. 2: St = 0.5, u∞ = 0.15)",
    "fig03_snapshots_bubbling": "Snapshots, bubbling phase (Fig. 3: St = 10, u∞ = 0.15)",
    "fig04_energy_time": "E(t) and the window ΔT (Fig. 4: St = 20, u∞ = 0.3)",
    "fig05_energy_flow": "Ē(u∞) with eq. (6) (Fig. 5: St = 10)",
    "fig06_vh_stokes": "V_H(St) (Fig. 6: u∞ = 0.3)",
    "fig07_energy_stokes": "Ē(St) (Fig. 7: u∞ = 0.3)",
    "fig08_convection_st10": "Convection, velocity arrows (Fig. 8: u∞ = 0.3, St = 10)",
    "fig09_convection_st100": "Convection, velocity arrows (Fig. 9: u∞ = 0.3, St = 100)",
    "fig10_mu_flow": "μ_e(u∞) with eq. (13) (Fig. 10: St = 10)",
    "fig11_mu_stokes": "μ_e(St) (Fig. 11: u∞ = 0.3)",
    "fig12_c4c2_flow": "C4/C2²(u∞) with eq. (16) (Fig. 12: St = 10)",
    "fig13_c4c2_stokes": "C4/C2²(St) (Fig. 13: u∞ = 0.3)",
    "fig14_height_stokes": "H̄(St) with eq. (18) (Fig. 14: u∞ = 0.3)",
    "fig15_ch_flow": "C_H(u∞) (Fig. 15)",
    "fig16_velocity_distribution": "P(U_x) (Sec. III B: u∞ = 0.3, St = 10)",
}


def find_point(table, flow, stokes, phase=None, results_dir=None):
    """Trajectory path of the run nearest to ``(flow, stokes)`` (log distance), among
    rows with status ok, an existing trajectory file and (optionally) ``phase``.

    Returns
    -------
    (path, flow, stokes) or None
    """
    t = table
    n = len(t.get("flow", []))
    if not n or "trajectory" not in t:
        return None
    u, s = np.asarray(t["flow"], float), np.asarray(t["stokes"], float)
    st = np.asarray(t.get("status", np.array(["ok"] * n, object)), object)
    ph = np.asarray(t.get("phase", np.array([None] * n, object)), object)
    best = None
    for i in range(n):
        if st[i] != "ok" or (phase is not None and ph[i] != phase):
            continue
        if not (u[i] > 0 and s[i] > 0):
            continue
        p = t["trajectory"][i]
        if p is None:
            continue
        path = Path(results_dir) / p if results_dir is not None and not os.path.isabs(p) \
            else Path(p)
        if not path.exists():
            continue
        d = abs(math.log(u[i] / flow)) + abs(math.log(s[i] / stokes))
        if best is None or d < best[0]:
            best = (d, path, float(u[i]), float(s[i]))
    return None if best is None else best[1:]


def make_figures(results_dir, table=None, fits=None, *, fmt="png", dpi=120):
    """Write every figure of the paper for a sweep folder to ``results_dir/figures``.

    Parameters
    ----------
    results_dir : str or os.PathLike
        Sweep folder with ``summary.csv`` (and the points' trajectories).
    table : dict, optional
        Summary table (default: read ``summary.csv``).
    fits : dict, optional
        ``fits.json`` content (default: computed with
        :func:`~ase_fluidbed.analysis.fits.fit_all`).
    fmt : str
    dpi : int

    Returns
    -------
    dict of str -> dict
        ``{name: {"path": relative path or None, "caption": str, "note": str}}``; a
        figure that cannot be drawn (e.g. no trajectory of the right phase) has
        ``path=None`` and the reason in ``note``.
    """
    from .analysis.fits import fit_all
    from .analysis.summary import read_table

    rd = Path(results_dir)
    if table is None:
        table = read_table(rd / "summary.csv")
    if fits is None:
        fits, _ = fit_all(table)
    figdir = rd / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    out = {}

    def save(name, make, note=""):
        try:
            fig = make()
        except Exception as exc:  # noqa: BLE001 - one bad figure must not stop the rest
            out[name] = {"path": None, "caption": FIGURES[name],
                         "note": f"not drawn: {type(exc).__name__}: {exc}"}
            return
        path = figdir / f"{name}.{fmt}"
        fig.savefig(path, dpi=dpi)
        out[name] = {"path": os.path.relpath(path, rd), "caption": FIGURES[name],
                     "note": note}

    def traj_fig(name, flow, stokes, phase, make):
        hit = find_point(table, flow, stokes, phase, rd) or \
            (find_point(table, flow, stokes, None, rd) if phase else None)
        if hit is None:
            kept = figdir / f"{name}.{fmt}"
            if kept.exists():
                # trajectories are not kept with committed results: keep the figure drawn
                # where they were
                out[name] = {"path": os.path.relpath(kept, rd), "caption": FIGURES[name],
                             "note": "kept from the run that had the trajectories"}
                return
            out[name] = {"path": None, "caption": FIGURES[name],
                         "note": "not drawn: no trajectory available"
                                 + (f" in the {phase} phase" if phase else "")}
            return
        path, u, s = hit
        save(name, lambda: make(path, u, s), f"run used: u∞ = {u:g}, St = {s:g}")

    save("fig01_phase_diagram", lambda: plot_phase_diagram(table, fits))
    traj_fig("fig02_snapshots_channeling", 0.15, 0.5, "channeling",
             lambda p, u, s: plot_snapshots(p, title=f"u∞={u:g}, St={s:g}"))
    traj_fig("fig03_snapshots_bubbling", 0.15, 10.0, "bubbling",
             lambda p, u, s: plot_snapshots(p, title=f"u∞={u:g}, St={s:g}"))
    traj_fig("fig04_energy_time", 0.3, 20.0, None,
             lambda p, u, s: plot_energy_time(p, title=f"E(t), u∞={u:g}, St={s:g}"))
    save("fig05_energy_flow", lambda: plot_energy_flow(table, fits))
    save("fig06_vh_stokes", lambda: plot_vh_stokes(table, fits))
    save("fig07_energy_stokes", lambda: plot_energy_stokes(table, fits))
    traj_fig("fig08_convection_st10", 0.3, 10.0, None,
             lambda p, u, s: plot_convection(p, title=f"u∞={u:g}, St={s:g}"))
    traj_fig("fig09_convection_st100", 0.3, 100.0, None,
             lambda p, u, s: plot_convection(p, title=f"u∞={u:g}, St={s:g}"))
    save("fig10_mu_flow", lambda: plot_mu_flow(table, fits))
    save("fig11_mu_stokes", lambda: plot_mu_stokes(table, fits))
    save("fig12_c4c2_flow", lambda: plot_c4c2_flow(table, fits))
    save("fig13_c4c2_stokes", lambda: plot_c4c2_stokes(table, fits))
    save("fig14_height_stokes", lambda: plot_height_stokes(table, fits))
    save("fig15_ch_flow", lambda: plot_ch_flow(fits))
    traj_fig("fig16_velocity_distribution", 0.3, 10.0, None,
             lambda p, u, s: plot_velocity_distribution(p, title=f"u∞={u:g}, St={s:g}"))
    return out
