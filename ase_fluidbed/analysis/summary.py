"""One row of observables per run, and the results table (``summary.csv``).

:func:`summarize_run` turns one trajectory (H5MD file or arrays) into a flat dict of
window averages with errors (paper Sec. III): ``E-bar``, ``H-bar``, ``V_H``, ``D_p``,
``mu_e``, ``C4/C2^2``, the phase, and the window ``Delta T`` they were taken over.
:func:`write_table` / :func:`read_table` store such rows as CSV (nested ``settings``
flattened to ``settings.<key>`` columns); :func:`aggregate_points` averages seeds.

Units: reduced (``E`` in ``U0^2``, ``H`` in ``a``, ``V_H`` in ``a^2``, ``D_p`` in
``a U0``, ``mu_e`` in ``1/a``, times in ``a/U0``).
"""
from __future__ import annotations

import math
import os
import warnings

import numpy as np

from ..io import records
from ..io.records import atomic_write_text, read_table  # noqa: F401 - re-exported
from .phases import DEFAULTS as PHASE_DEFAULTS
from .phases import classify_phase
from .diffusion import effective_viscosity, msd_diffusion, zero_frequency_diffusion
from .statistics import non_gaussian_parameter
from .trajectory import as_trajectory, components_name, inplane_components
from .transport import diffusion_by_component, segment_length_scan, zero_frequency_scan
from .windows import (energy_series, given_window, height_series, height_variance,
                      regular_window, window_average)

#: Scalars of :func:`~ase_fluidbed.analysis.voids.void_statistics` kept in the summary
#: (as ``void_<name>``; NaN for 3D scenes, where the planar void analysis does not apply).
VOID_SCALARS = ("bed_fraction", "threshold", "bubble_rate", "bubbles_per_frame",
                "bubble_area", "rise_velocity", "lifetime", "rise_distance",
                "channel_fraction", "channel_persistence", "channel_longest", "gap_height")
#: Arrays of the void analysis written to the series file (``void_<name>``).
VOID_ARRAYS = ("track_area", "track_rise", "track_lifetime", "track_climb", "track_z0",
               "frame_times", "frame_bubbles", "frame_channel", "frame_gap", "phi_hist")

#: Columns every summary has, in table order (``settings.*`` and extras follow).
SUMMARY_COLUMNS = (
    "flow", "stokes", "seed", "status", "phase",
    "E_mean", "E_err", "E_std", "H_mean", "H_err", "H_std", "V_H", "V_H_err",
    "D_p", "D_p_err", "D_x", "D_x_err", "D_z", "D_z_err", "D_segment", "D_n_segments",
    "tau_x", "tau_z", "D_x_bias", "D_msd", "D_msd_err", "D_msd_ratio", "D_msd_sigma",
    "D_p_window", "D_p_window_err", "D_p_sphere_err", "D_p_block_err", "D_p_paper",
    "D_p_x", "D_p_y", "D_p_z", "D_p_fft",
    "mu_e", "mu_e_err", "c4c2", "c4c2_err", "Ux_mean", "C2", "C4",
    "time_window", "t_start", "t_end", "t_peak", "t_min", "window_method",
    "n_frames", "n_window_frames", "n_mobile", "components", "sample_interval_observed",
    "steps", "seconds", "package_version", "error",
) + tuple(f"void_{k}" for k in VOID_SCALARS)

#: Columns that carry an error column ``<name>_err`` (averaged over seeds accordingly).
VALUE_ERRORS = {"E_mean": "E_err", "H_mean": "H_err", "V_H": "V_H_err", "D_p": "D_p_err",
                "D_x": "D_x_err", "D_z": "D_z_err", "mu_e": "mu_e_err", "c4c2": "c4c2_err",
                "D_msd": "D_msd_err", "D_p_window": "D_p_window_err"}


def _version():
    try:
        from .. import __version__
        return __version__
    except ImportError:  # pragma: no cover
        return "unknown"


def _num(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def summarize_run(source, flow, stokes, *, seed=None, window=None, window_kwargs=None,
                  components="auto", remove_drift="com", d_method="auto", n_blocks=20,
                  msd=True, msd_max_frames=1000, phase_kwargs=None, seconds=None,
                  steps=None, settings=None, voids=True, void_interval=1.0,
                  series_path=None, msd_blocks=4):
    """Observables of one run with errors (paper Sec. III A--B).

    Steps: ``E(t)``, ``H(t)`` from the mobile spheres; the window ``Delta T``
    (:func:`~ase_fluidbed.analysis.timeseries.regular_window`, or ``window``); window
    averages with blocking errors; ``V_H``; the diffusion coefficient per component by
    Bartlett segment averaging of the paper's zero-frequency estimator
    (:func:`~ase_fluidbed.analysis.transport.diffusion_by_component`): ``D_x`` and
    ``D_z`` apart, ``D_p`` the mean over the unbounded (horizontal) components — ``D_x``
    in a planar bed — which is what ``mu_e = u_inf / D_p`` (eq. 11) and the fits use;
    with ``msd=True`` the ``EinsteinMSD`` slope ``D_msd`` of the same components over
    the same window, its error from the scatter over ``msd_blocks`` sub-windows, and the
    ratio ``D_p / D_msd`` with its distance in combined sigmas; the single-window
    estimator of earlier versions as ``D_p_window``
    (:func:`~ase_fluidbed.analysis.timeseries.zero_frequency_diffusion`, x and z
    together); ``C4/C2^2`` of ``U_x`` (Sec. III B, block jackknife); the void statistics
    of a planar bed (:func:`~ase_fluidbed.analysis.voids.void_statistics_of_frames`,
    ``void_*`` keys); the phase (:func:`~ase_fluidbed.analysis.phases.classify_phase`).

    Parameters
    ----------
    source : str, os.PathLike, Trajectory, dict or tuple
        H5MD file or arrays (see :func:`~ase_fluidbed.analysis.timeseries.as_trajectory`).
    flow : float
        ``u_inf`` [U0].
    stokes : float
        ``St``.
    seed : int, optional
    window : (float, float) or Window, optional
        Explicit ``Delta T`` [a/U0] instead of the automatic one.
    window_kwargs : dict, optional
        Passed to :func:`~ase_fluidbed.analysis.timeseries.regular_window`.
    components : "auto" or sequence of int
        Components for ``D_p`` (auto: x, z planar; x, y, z otherwise).
    remove_drift : {"com", None}
        Centre-of-mass drift handling for ``D_p`` (default: subtracted).
    d_method : {"auto", "fft", "displacement"}
        Integral of the velocity for ``D_p``; ``D_p_fft`` (sampled velocities) is always
        reported too.
    n_blocks : int
        Time blocks of the ``C4/C2^2`` jackknife (default 20).
    msd : bool
        Compute ``D_msd`` with MDAnalysis (default True; failures give NaN + warning).
    msd_max_frames : int
        Stride the window down to this many frames for the MSD.
    phase_kwargs : dict, optional
        Thresholds of :func:`~ase_fluidbed.analysis.phases.classify_phase`.
    seconds : float, optional
        Wall time of the run [s].
    steps : int, optional
        Integration steps of the run (default: from the file's step counter).
    settings : dict, optional
        Run settings, stored under ``"settings"``.
    voids : bool
        Void statistics of a planar bed (default True; skipped for 3D scenes).
    void_interval : float
        Frame spacing [a/U0] the void tracking uses (every n-th frame, n >= 1).
    series_path : str or os.PathLike, optional
        Write the time series and per-track arrays here (``.npz``: ``t``, ``E``, ``H``
        of the whole run, ``D_x_segments``, ``D_z_segments`` and the ``void_*`` arrays
        of :data:`VOID_ARRAYS`) -- the committed record from which window choices and
        void thresholds can be revisited without the trajectory.
    msd_blocks : int
        Sub-windows for the error of ``D_msd`` (default 4).

    Returns
    -------
    dict
        Keys of :data:`SUMMARY_COLUMNS` (None where undefined) plus ``"settings"``
        (run settings, analysis settings under ``"analysis"``).  ``time_window`` is the
        length of ``Delta T`` [a/U0].

    Raises
    ------
    ValueError
        Fewer than 8 frames or no mobile sphere.
    """
    tr = as_trajectory(source)
    t = np.asarray(tr.times, float)
    mob = np.asarray(tr.mobile, bool)
    if len(t) < 8:
        raise ValueError(f"run has {len(t)} frames; need at least 8 for window averages")
    if not mob.any():
        raise ValueError("no mobile sphere")
    E = energy_series(tr.velocities, mob)
    H = height_series(tr.positions, mob)
    if window is None:
        w = regular_window(t, E, **(window_kwargs or {}))
    elif hasattr(window, "i_start"):
        w = window
    else:
        w = given_window(t, *window)
    sl = slice(w.i_start, w.i_end)
    Ea = window_average(E, w)
    Ha = window_average(H, w)
    Va = height_variance(H, w)
    comps = inplane_components(tr.positions, mob) if components == "auto" else \
        tuple(components)
    horiz = tuple(c for c in comps if c != 2) or comps
    dp = zero_frequency_diffusion(t[sl], tr.velocities[sl], mob, positions=tr.positions[sl],
                                  components=comps, remove_drift=remove_drift,
                                  method=d_method)
    dp_fft = zero_frequency_diffusion(t[sl], tr.velocities[sl], mob, components=comps,
                                      remove_drift=remove_drift, method="fft", n_blocks=0)
    try:
        seg = diffusion_by_component(t[sl], tr.positions[sl], tr.velocities[sl], mob,
                                     components=comps, remove_drift=remove_drift)
        per = np.mean([seg["xyz"[c]].per_segment for c in horiz], axis=0)
        D_h, D_h_err = float(per.mean()), float(per.std(ddof=1) / np.sqrt(len(per)))
    except ValueError as exc:     # a window too short for 8 segments of >= 2 frames
        warnings.warn(f"no segment-averaged D: {exc}", RuntimeWarning, stacklevel=2)
        seg, D_h, D_h_err = {}, float("nan"), float("nan")
    first = seg.get("xyz"[horiz[0]])
    mu, mu_err = effective_viscosity(flow, D_h, D_h_err)
    ng = non_gaussian_parameter(tr.velocities[sl], mob, component=0, n_blocks=n_blocks)
    d_msd = d_msd_err = None
    if msd:
        try:
            d_msd, d_msd_err = _msd_with_blocks(t[sl], tr.positions[sl], mob, horiz,
                                                msd_max_frames, remove_drift, msd_blocks)
        except Exception as exc:  # noqa: BLE001 - a cross-check must not kill the summary
            warnings.warn(f"EinsteinMSD cross-check failed: {exc}", RuntimeWarning,
                          stacklevel=2)
    ratio = sigma = None
    if d_msd is not None and d_msd > 0:
        ratio = D_h / d_msd
        sigma = (D_h - d_msd) / math.hypot(D_h_err, d_msd_err or 0.0) \
            if math.hypot(D_h_err, d_msd_err or 0.0) > 0 else None
    vstats = None
    if voids:
        try:
            vstats = _void_summary(t[sl], tr, mob, comps, void_interval)
        except Exception as exc:  # noqa: BLE001 - structure must not cost the run's summary
            warnings.warn(f"void statistics failed: {exc}", RuntimeWarning, stacklevel=2)
    pk = {**PHASE_DEFAULTS, **(phase_kwargs or {})}
    phase = classify_phase(Ea.mean, Va.mean, flow, **pk)
    if steps is None and tr.steps is not None and len(tr.steps):
        steps = int(tr.steps[-1])
    dts = np.diff(t)
    analysis = {"window": None if window is None else [w.t_start, w.t_end],
                "window_kwargs": window_kwargs or {}, "components": components_name(comps),
                "remove_drift": dp.drift, "d_method": dp.method, "n_blocks": n_blocks,
                "msd": bool(msd), "msd_max_frames": msd_max_frames, "phase": pk,
                "window_smooth": w.smooth, "voids": bool(voids),
                "void_interval": void_interval, "msd_blocks": msd_blocks,
                "D_estimator": "bartlett-segments"}
    out = {
        "flow": float(flow), "stokes": float(stokes),
        "seed": None if seed is None else int(seed), "status": "ok", "phase": phase,
        "E_mean": _num(Ea.mean), "E_err": _num(Ea.error), "E_std": _num(Ea.std),
        "H_mean": _num(Ha.mean), "H_err": _num(Ha.error), "H_std": _num(Ha.std),
        "V_H": _num(Va.mean), "V_H_err": _num(Va.error),
        "D_p": _num(D_h), "D_p_err": _num(D_h_err),
        **{f"D_{k}{e}": _num(getattr(seg[k], a)) if k in seg else None
           for k in "xz" for e, a in (("", "D"), ("_err", "error"))},
        "D_segment": _num(first.segment_length) if first else None,
        "D_n_segments": int(first.n_segments) if first else None,
        "tau_x": _num(seg["x"].tau) if "x" in seg else None,
        "tau_z": _num(seg["z"].tau) if "z" in seg else None,
        "D_x_bias": _num(seg["x"].bias) if "x" in seg else None,
        "D_msd_ratio": _num(ratio), "D_msd_sigma": _num(sigma),
        "D_p_window": _num(dp.D_p), "D_p_window_err": _num(dp.error),
        "D_p_sphere_err": _num(dp.sphere_error), "D_p_block_err": _num(dp.block_error),
        "D_p_paper": _num(dp.D_paper),
        "D_p_x": _num(dp.per_component.get("x")), "D_p_y": _num(dp.per_component.get("y")),
        "D_p_z": _num(dp.per_component.get("z")), "D_p_fft": _num(dp_fft.D_p),
        "D_msd": _num(d_msd), "D_msd_err": _num(d_msd_err),
        "mu_e": _num(mu), "mu_e_err": _num(mu_err),
        "c4c2": _num(ng.c4c2), "c4c2_err": _num(ng.error), "Ux_mean": _num(ng.mean),
        "C2": _num(ng.C2), "C4": _num(ng.C4),
        "time_window": _num(w.length), "t_start": _num(w.t_start), "t_end": _num(w.t_end),
        "t_peak": _num(w.t_peak), "t_min": _num(w.t_min), "window_method": w.method,
        "n_frames": int(len(t)), "n_window_frames": int(w.i_end - w.i_start),
        "n_mobile": int(mob.sum()), "components": components_name(comps),
        "sample_interval_observed": _num(np.median(dts)) if len(dts) else None,
        "steps": None if steps is None else int(steps),
        "seconds": _num(seconds), "package_version": _version(), "error": None,
        "settings": {**(settings or {}), "analysis": analysis},
    }
    out.update({f"void_{k}": _num(vstats[k]) if vstats else None for k in VOID_SCALARS})
    if series_path is not None:
        try:
            scan = segment_length_scan(t[sl], tr.positions[sl], mob, component=horiz[0],
                                       remove_drift=remove_drift) if seg else None
        except ValueError:          # a window too short for 64 segments
            scan = None
        window_scan = None
        if seg and {"x", "z"} <= set(seg):
            window_scan = zero_frequency_scan(t[sl], tr.positions[sl], mob, components=(0, 2),
                                              remove_drift=remove_drift)
        _write_series(series_path, t, E, H, seg, vstats, scan, window_scan)
    return out


def _msd_with_blocks(t, x, mob, comps, max_frames, remove_drift, n_blocks):
    """``EinsteinMSD`` slope over the window; error: the larger of the regression error
    and the scatter of the slopes over ``n_blocks`` sub-windows, ``std / sqrt(n)``."""
    d, d_err = msd_diffusion(t, x, mob, components=comps, max_frames=max_frames,
                             remove_drift=remove_drift)
    edges = np.linspace(0, len(t), int(n_blocks) + 1).astype(int)
    if n_blocks >= 2 and edges[1] - edges[0] >= 16:
        per = [msd_diffusion(t[a:b], x[a:b], mob, components=comps,
                             max_frames=max(16, max_frames // n_blocks),
                             remove_drift=remove_drift)[0]
               for a, b in zip(edges[:-1], edges[1:])]
        d_err = max(d_err, float(np.std(per, ddof=1) / np.sqrt(len(per))))
    return d, d_err


def _void_summary(t, tr, mob, comps, interval):
    """Void statistics of the window's frames of a planar bed (None for 3D scenes)."""
    from .voids import void_statistics_of_frames

    if 1 in comps or len(t) < 4 or tr.box is None:
        return None
    i0 = int(np.searchsorted(tr.times, t[0] - 1e-9))
    dt = float(np.median(np.diff(t)))
    every = max(1, int(round(interval / dt))) if dt > 0 else 1
    idx = np.arange(i0, i0 + len(t))[::every]
    bottom = float(tr.positions[0][~mob, 2].max()) if (~mob).any() else 0.0
    return void_statistics_of_frames(tr.times[idx], tr.positions[idx][:, mob],
                                     float(tr.box[0]), bottom=bottom)


def _write_series(path, t, E, H, seg, vstats, scan=None, window_scan=None):
    arrays = {"t": np.asarray(t, np.float32), "E": np.asarray(E, np.float32),
              "H": np.asarray(H, np.float32)}
    for k, v in seg.items():
        arrays[f"D_{k}_segments"] = np.asarray(v.per_segment, np.float64)
    if scan is not None:
        arrays["D_scan_length"], arrays["D_scan_x"], arrays["D_scan_x_err"] = scan
    if window_scan is not None:
        arrays.update(window_scan_arrays(*window_scan))
    for k in VOID_ARRAYS if vstats else ():
        v = np.asarray(vstats[k])
        arrays[f"void_{k}"] = v.astype(np.float32) if v.dtype.kind == "f" else v
    tmp = os.fspath(path) + f".tmp-{os.getpid()}.npz"
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def window_scan_arrays(lengths, D, errors):
    """Series-file arrays of :func:`~ase_fluidbed.analysis.transport.zero_frequency_scan`
    (components x and z): ``D_window_length`` [a/U0], ``D_window_x``, ``D_window_x_err``,
    ``D_window_z``, ``D_window_z_err`` [a U0]."""
    return {"D_window_length": np.asarray(lengths, np.float64),
            "D_window_x": D[0], "D_window_x_err": errors[0],
            "D_window_z": D[1], "D_window_z_err": errors[1]}


def table_columns(rows):
    """Column order of a summary table: :data:`SUMMARY_COLUMNS`, the other keys, then
    ``settings.*`` (:func:`ase_fluidbed.io.records.table_columns`)."""
    return records.table_columns(rows, SUMMARY_COLUMNS)


def write_table(rows, path):
    """Summary rows to CSV, atomically, :data:`SUMMARY_COLUMNS` first
    (:func:`ase_fluidbed.io.records.write_table`)."""
    records.write_table(rows, path, SUMMARY_COLUMNS)


def rows_to_table(rows):
    """Summary dicts -> columns as :func:`read_table` would give them."""
    return records.rows_to_table(rows, SUMMARY_COLUMNS)


def point_key(flow, stokes):
    """The ``(u_inf, St)`` of a grid point as a hashable key, rounded to 10 significant
    digits so that values written and read back (or averaged) as floats land on one key."""
    return (float(f"{float(flow):.10g}"), float(f"{float(stokes):.10g}"))


def aggregate_points(table):
    """Average rows with equal ``(flow, stokes)`` (several seeds) into one row each.

    Only rows with ``status == "ok"`` (when the column exists) are used.  For a value
    ``X`` with error column ``X_err`` (:data:`VALUE_ERRORS`) over ``n`` seeds: mean of
    ``X``; error ``max(sqrt(sum err_i^2) / n, std(X) / sqrt(n))`` (the propagated
    errors, or the seed-to-seed scatter if that is larger).  Other numeric columns:
    mean.  ``phase``: the most frequent (ties: the later in fixed, channeling,
    transition, bubbling).  Other text columns: the first.  A ``n_seeds`` column is
    added.

    Parameters
    ----------
    table : dict of str -> array_like

    Returns
    -------
    dict of str -> ndarray
    """
    from .phases import PHASES

    t = {k: np.asarray(v) for k, v in table.items()}
    if not t or "flow" not in t:
        return t
    n = len(t["flow"])
    ok = np.ones(n, bool)
    if "status" in t:
        ok = np.asarray(t["status"], dtype=object) == "ok"
    flow = np.asarray(t["flow"], float)
    st = np.asarray(t["stokes"], float)
    keys = []
    groups = {}
    for i in np.nonzero(ok)[0]:
        k = point_key(flow[i], st[i])
        if k not in groups:
            groups[k] = []
            keys.append(k)
        groups[k].append(i)
    errs = set(VALUE_ERRORS.values())
    out = {c: [] for c in t}
    out["n_seeds"] = []
    for k in keys:
        idx = np.array(groups[k])
        out["n_seeds"].append(len(idx))
        for c, v in t.items():
            vals = v[idx]
            if c in errs:
                continue
            if v.dtype == object:
                if c == "phase":
                    labels = [x for x in vals if x is not None]
                    if labels:
                        cnt = {p: labels.count(p) for p in set(labels)}
                        best = max(cnt.values())
                        order = {p: i for i, p in enumerate(PHASES)}
                        out[c].append(max((p for p in cnt if cnt[p] == best),
                                          key=lambda p: order.get(p, -1)))
                    else:
                        out[c].append(None)
                else:
                    out[c].append(vals[0])
                continue
            vals = vals.astype(float)
            if c in ("flow", "stokes"):
                # the group's key, not a mean: three seeds of 0.1 average to 0.10000000000000002,
                # which a later set of flows would count as a second line
                out[c].append(k[0] if c == "flow" else k[1])
                continue
            fin = vals[np.isfinite(vals)]
            m = float(fin.mean()) if len(fin) else np.nan
            out[c].append(m)
            if c in VALUE_ERRORS and VALUE_ERRORS[c] in t:
                e = np.asarray(t[VALUE_ERRORS[c]], float)[idx]
                e = e[np.isfinite(vals)]
                nn = len(fin)
                if nn == 0:
                    err = np.nan
                else:
                    prop = np.sqrt(np.nansum(e ** 2)) / nn if np.isfinite(e).any() else np.nan
                    scat = np.std(fin, ddof=1) / np.sqrt(nn) if nn > 1 else np.nan
                    err = float(np.nanmax([prop, scat])) if np.isfinite([prop, scat]).any() \
                        else np.nan
                out[VALUE_ERRORS[c]].append(err)
    res = {}
    for c, v in out.items():
        if not v and c in errs and c not in t:
            continue
        if len(v) != len(keys):
            continue
        res[c] = np.array(v, dtype=object if t.get(c, np.zeros(0)).dtype == object else float)
    return res


def seed_scatter_check(table, columns=("E_mean", "H_mean", "V_H", "D_x", "c4c2"),
                       min_seeds=3, n_boot=2000, seed=0):
    """Do the in-run errors account for the seed-to-seed scatter?

    For each point with at least ``min_seeds`` ok runs (fixed beds left out: their
    values are round-off), ``r = s / sigma_run``: the seeds' sample standard deviation
    over the root-mean-square of their in-run errors.  If the in-run errors are right,
    ``(n - 1) r^2`` follows chi^2 with ``n - 1`` degrees of freedom, so the median of
    ``r`` is ``sqrt(median(chi^2_{n-1}) / (n - 1))`` (0.83 for n = 3; over points with
    different n, the median of the mixture); the ratio of the observed to this median
    estimates the factor by which the in-run errors are too small.

    Parameters
    ----------
    table : dict of str -> array_like
        Per-run columns (:func:`read_table`).
    columns : sequence of str
        Value columns with an error column in :data:`VALUE_ERRORS`.
    min_seeds : int
        Runs a point needs to enter (>= 2).
    n_boot, seed : int
        Bootstrap draws over the points for ``factor_err``, and their generator's seed.

    Returns
    -------
    dict of str -> dict
        Per column: ``points``, ``median_ratio``, ``expected_median``, ``factor``,
        ``factor_err``.
    """
    from scipy import optimize, stats

    if int(min_seeds) < 2:
        raise ValueError(f"min_seeds must be >= 2 (a scatter needs two runs), got {min_seeds}")
    rng = np.random.default_rng(seed)
    t = {k: np.asarray(v) for k, v in table.items()}
    if "flow" not in t or "stokes" not in t:
        return {}
    n = len(t.get("flow", []))
    ok = (np.asarray(t["status"], dtype=object) == "ok") if "status" in t else np.ones(n, bool)
    if "phase" in t:
        ok &= np.asarray(t["phase"], dtype=object) != "fixed"
    groups = {}
    for i in np.nonzero(ok)[0]:
        groups.setdefault(point_key(t["flow"][i], t["stokes"][i]), []).append(i)
    out = {}
    for c in columns:
        if c not in t or VALUE_ERRORS.get(c) not in t:
            continue
        v_all, e_all = t[c].astype(float), t[VALUE_ERRORS[c]].astype(float)
        ratios, dof = [], []
        for idx in groups.values():
            v, e = v_all[idx], e_all[idx]
            m = np.isfinite(v) & np.isfinite(e) & (e > 0)
            if m.sum() >= min_seeds:
                ratios.append(np.std(v[m], ddof=1) / np.sqrt(np.mean(e[m] ** 2)))
                dof.append(int(m.sum()) - 1)
        if not ratios:
            continue
        # the median of r over points with different seed counts: of the mixture of
        # sqrt(chi^2_k / k) laws, P(r <= m) = mean_i F_{k_i}(k_i m^2) = 1/2
        k = np.asarray(dof, float)
        expected = float(optimize.brentq(
            lambda m: float(np.mean(stats.chi2.cdf(k * m * m, k))) - 0.5, 1e-6, 10.0))
        r = np.asarray(ratios)
        med = float(np.median(r))
        # the median's error: a bootstrap over the points
        boot = np.median(rng.choice(r, size=(n_boot, len(r))), axis=1)
        out[c] = {"points": len(r), "median_ratio": med, "expected_median": expected,
                  "factor": med / expected, "factor_err": float(np.std(boot)) / expected}
    return out
