"""Phases of a whole grid of runs from their measured distributions (paper Sec. III A).

:func:`~ase_fluidbed.analysis.phases.classify_phase` labels one run against fixed
thresholds.  Here the thresholds are *learned from the grid*: each is put where the
measured distribution of a feature over the grid's points splits into two groups, by
Otsu's method (N. Otsu, *IEEE Trans. Syst. Man Cybern.* 9, 62 (1979): the cut that
maximizes the between-class variance of a histogram), and reported with its
separability ``eta = sigma_between^2 / sigma_total^2`` (1 for two sharp groups, ~0.64
for a flat distribution), so a reader can judge from the histograms whether the grid
really has two groups.  No threshold is taken from the paper's answer.

Features (one value per point; seeds averaged first):

1. ``log_e = log10(E-bar / u_inf^2)``.  A resting bed has rms speeds far below the flow
   (only settling and collision jitter); a fluidized one moves at speeds of order
   ``u_inf``.  Below the Otsu cut of ``log_e`` over all points: **fixed**.
2. Among fluidized points, channeling against bubbling **line by line** in ``u_inf``,
   the paper's own way (Sec. III A, Fig. 6: "V_H is small in the channeling phase and
   large in the bubbling phase", transition "around St = 5" at ``u_inf = 0.3``): on
   each line the hinge fit of :mod:`ase_fluidbed.analysis.transition` locates the
   ``St*`` where ``V_H(St)`` leaves its plateau.  ``St < St* e^(-band sigma)``:
   **channeling**; ``St > St* e^(band sigma)``: **bubbling**; between: **transition**
   (the paper's triangles, Fig. 1).  A line whose ``V_H(St)`` shows no resolved break
   (too few points, or one power law fits as well) stays **fluidized** (unresolved).
   One threshold on ``V_H`` over the whole grid would not do: on the full grid ``V_H``
   grows with ``u_inf`` at fixed ``St`` as steeply as with ``St``, and its grid-wide
   histogram has one group (its Otsu separability is reported).
3. Reported beside them, without a vote: Otsu cuts of ``log_vh`` and of ``gap`` =
   ``void_gap_height`` (the mean height [a] to which the void rooted at the
   distributor reaches into the bed, :mod:`ase_fluidbed.analysis.voids`; the paper's
   gap that "may grow into a bubble ... or may construct a channel"), the bubble flux
   ``log_flux = log10(bubble rate x median climb)`` and the fraction of frames with a
   spanning channel (``void_channel_fraction``).  In the paper's words "it is hard to
   distinguish the channeling phase from the bubbling phase" from snapshots; on the
   full grid the gap shrinks steadily with ``St`` on every line instead of falling
   into two groups.

Units: ``E`` in ``U0^2``, ``V_H`` in ``a^2``, rates in ``1/(a/U0)``, climbs in ``a``.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .phases import BUBBLING, CHANNELING, FIXED, FLUIDIZED_UNRESOLVED, TRANSITION
from .transition import hinge_fit

#: Separability a cut needs to count as a split into two groups: a single Gaussian
#: group gives 2/pi = 0.64 at its best cut, a uniform one 0.75; two groups separated by
#: three of their widths give ~0.9.
ETA_MIN = 0.8

#: Values a cut needs: below this a histogram cannot show two groups (two points always
#: "split" with eta = 1).
MIN_VALUES = 8

#: Floor added before taking logs of a feature that can be exactly 0 (no bubble at all).
FLUX_FLOOR = 1e-4


class Cut(NamedTuple):
    """An Otsu threshold on one feature."""

    feature: str
    threshold: float
    """In the feature's units (a log10 for the ``log_*`` features)."""
    eta: float
    """Separability ``sigma_between^2 / sigma_total^2`` at the cut (NaN: < 2 values)."""
    values: np.ndarray
    """The values the cut was learned from (for the report's histogram)."""


class GridPhases(NamedTuple):
    """Result of :func:`classify_grid`."""

    phase: np.ndarray
    """(n,) ``"fixed"``, ``"channeling"``, ``"transition"``, ``"bubbling"`` or
    ``"unknown"``."""
    features: dict
    """``log_e``, ``log_vh``, ``gap``, ``log_flux``, ``channel_fraction``: (n,) arrays."""
    cuts: dict
    """``{"log_e": Cut, "log_vh": Cut, "gap": Cut, "log_flux": Cut}`` (only ``log_e``
    votes; the others are reported)."""
    reason: np.ndarray
    """(n,) a short why per point."""
    lines: dict
    """``{u_inf: HingeFit}`` for every line with fluidized points
    (:func:`ase_fluidbed.analysis.transition.hinge_fit`)."""


def otsu_threshold(values, bins=64):
    """Otsu's threshold of a 1D sample and its separability.

    Parameters
    ----------
    values : array_like
        Finite values (others are dropped).
    bins : int
        Histogram bins over the sample's range (default 64).

    Returns
    -------
    threshold, eta : float
        The cut maximizing the between-class variance (a bin edge, placed midway in the
        widest empty stretch when a range of cuts is equally good) and
        ``sigma_between^2 / sigma_total^2`` there.  NaN, NaN for fewer than 2 distinct
        values.
    """
    v = np.asarray(values, float).ravel()
    v = v[np.isfinite(v)]
    if len(np.unique(v)) < 2:
        return float("nan"), float("nan")
    h, edges = np.histogram(v, bins=int(bins))
    centres = 0.5 * (edges[1:] + edges[:-1])
    w0 = np.cumsum(h)[:-1].astype(float)
    w1 = len(v) - w0
    s0 = np.cumsum(h * centres)[:-1]
    m0 = s0 / np.where(w0 > 0, w0, 1)
    m1 = (np.sum(h * centres) - s0) / np.where(w1 > 0, w1, 1)
    between = np.where((w0 > 0) & (w1 > 0), w0 * w1 * (m0 - m1) ** 2, 0.0) / len(v) ** 2
    best = between.max()
    ties = np.flatnonzero(between >= best * (1 - 1e-12))
    # equal scores come from empty bins between the groups: cut in their middle
    k = ties[len(ties) // 2]
    thr = float(edges[k + 1]) if len(ties) == 1 else float(
        0.5 * (edges[ties[0] + 1] + edges[ties[-1] + 1]))
    total = float(np.var(centres[np.repeat(np.arange(len(h)), h)]))
    return thr, float(best / total) if total > 0 else float("nan")


def _splits(cut):
    return bool(np.isfinite(cut.threshold) and np.isfinite(cut.eta) and cut.eta >= ETA_MIN
                and len(cut.values) >= MIN_VALUES)


def _cut(name, values):
    thr, eta = otsu_threshold(values)
    v = np.asarray(values, float)
    return Cut(name, thr, eta, v[np.isfinite(v)])


def phase_features(table):
    """The features of the module docstring from a (seed-aggregated) summary table.

    Parameters
    ----------
    table : dict of str -> array_like
        Columns ``flow``, ``E_mean``, ``V_H`` and the ``void_*`` columns of
        :func:`~ase_fluidbed.analysis.summary.summarize_run`.

    Returns
    -------
    dict of str -> ndarray
    """
    n = len(np.asarray(table["flow"]))

    def col(k):
        v = table.get(k)
        return np.full(n, np.nan) if v is None else np.asarray(v, float)

    u = col("flow")
    e = col("E_mean")
    with np.errstate(divide="ignore", invalid="ignore"):
        log_e = np.log10(np.where(e > 0, e, np.nan) / u ** 2)
        log_e = np.where(e == 0, -np.inf, log_e)
        vh = col("V_H")
        log_vh = np.log10(np.where(vh > 0, vh, np.nan))
        flux = col("void_bubble_rate") * np.clip(col("void_rise_distance"), 0.0, None)
        flux = np.where(col("void_bubble_rate") == 0, 0.0, flux)
        log_flux = np.log10(flux + FLUX_FLOOR)
    return {"log_e": log_e, "log_vh": log_vh, "gap": col("void_gap_height"),
            "log_flux": log_flux, "channel_fraction": col("void_channel_fraction")}


def classify_grid(table, *, band=1.0):
    """Fixed / channeling / transition / bubbling for every point of a grid.

    Parameters
    ----------
    table : dict of str -> array_like
        One row per point (average seeds first,
        :func:`~ase_fluidbed.analysis.summary.aggregate_points`): ``flow``, ``stokes``,
        ``E_mean``, ``V_H``, ``V_H_err`` (and, reported only, ``void_gap_height``,
        ``void_bubble_rate``, ``void_rise_distance``, ``void_channel_fraction``).
    band : float
        Points within ``band`` errors of their line's ``St*`` (in ``ln St``) are
        transition points (default 1).

    Returns
    -------
    GridPhases
    """
    f = phase_features(table)
    n = len(f["log_e"])
    le = np.where(np.isneginf(f["log_e"]), np.nan, f["log_e"])
    floor = np.nanmin(le) - 1.0 if np.isfinite(le).any() else -10.0
    le = np.where(np.isneginf(f["log_e"]), floor, le)
    cut_e = _cut("log_e", le)
    phase = np.array(["unknown"] * n, dtype=object)
    reason = np.array(["no E-bar"] * n, dtype=object)
    known = np.isfinite(le)
    fixed = known & (le < cut_e.threshold) if _splits(cut_e) else np.zeros(n, bool)
    phase[fixed] = FIXED
    reason[fixed] = "log10(E/u^2) below its cut"
    fl = known & ~fixed
    cuts = {"log_e": cut_e, "log_vh": _cut("log_vh", f["log_vh"][fl]),
            "gap": _cut("gap", f["gap"][fl]), "log_flux": _cut("log_flux", f["log_flux"][fl])}
    flow = np.asarray(table["flow"], float)
    st = np.asarray(table["stokes"], float)
    vh = np.asarray(table["V_H"], float)
    ve = np.asarray(table.get("V_H_err", np.full(n, np.nan)), float)
    lines = {}
    for u in np.unique(np.round(flow[fl], 10)):
        on = fl & np.isclose(flow, u, rtol=1e-9)
        h = hinge_fit(st[on], vh[on], ve[on])
        lines[float(u)] = h
        for i in np.flatnonzero(on):
            if not h.supported:
                phase[i], reason[i] = FLUIDIZED_UNRESOLVED, f"u_inf = {u:g} line: {h.reason}"
                continue
            z = math.log(st[i] / h.st_transition) / h.sigma_ln
            where = f"St* = {h.st_transition:.3g} (sigma_ln {h.sigma_ln:.2f}) on u_inf = {u:g}"
            if z < -band:
                phase[i], reason[i] = CHANNELING, "V_H plateau: below " + where
            elif z > band:
                phase[i], reason[i] = BUBBLING, "V_H rising: above " + where
            else:
                phase[i], reason[i] = TRANSITION, "within the error of " + where
    return GridPhases(phase, f, cuts, reason, lines)
