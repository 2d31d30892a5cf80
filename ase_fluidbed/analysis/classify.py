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
2. Among fluidized points, two views of the channel--bubble distinction:
   ``log_vh = log10 V_H`` (the paper's own indicator, Fig. 6: every bubble rising through
   the bed lifts the centre of mass) and ``gap`` = ``void_gap_height``, the mean height
   [a] to which the void rooted at the distributor reaches into the bed
   (:mod:`ase_fluidbed.analysis.voids`).  The paper's mechanism (Sec. III A): the gap
   between the fixed and the mobile spheres "may grow into a bubble and propagate
   upward through the particles, or may construct a channel" -- in a channeling bed
   the gap stands as a path of fluid up into the bed (a tall gap), in a bubbling bed it
   detaches as bubbles (a short one).  Each feature gets its own Otsu cut over the
   fluidized points.  V_H above and gap below their cuts: **bubbling**; V_H below and
   gap above: **channeling**; the two views disagree, or ``V_H`` lies within ``band``
   errors of its cut: **transition** (the paper's triangles, Fig. 1).
   The bubble flux ``log_flux = log10(bubble rate x median climb)`` is reported as a
   third feature but does not vote: measured along u∞ = 0.2 of the full grid, small
   closed voids detach from the standing gap of a channeling bed more often than the
   large bubbles of a bubbling bed are tracked (flux 0.4-0.6 at St <= 2 against 0.08
   at St = 10), so the flux does not order the phases.
3. The fraction of frames with a spanning channel (``void_channel_fraction``) is
   reported beside them, not voted with: in the paper's own words "it is hard to
   distinguish the channeling phase from the bubbling phase" from snapshots.

Units: ``E`` in ``U0^2``, ``V_H`` in ``a^2``, rates in ``1/(a/U0)``, climbs in ``a``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .phases import BUBBLING, CHANNELING, FIXED, FLUIDIZED_UNRESOLVED, TRANSITION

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
    """``{"log_e": Cut, "log_vh": Cut, "gap": Cut, "log_flux": Cut}`` (the last is
    reported, not voted)."""
    reason: np.ndarray
    """(n,) a short why per point."""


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


def _names(*cuts):
    return " and ".join(c.feature for c in cuts if _splits(c))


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
        :func:`~ase_fluidbed.analysis.summary.aggregate_points`): ``flow``, ``E_mean``,
        ``V_H``, ``V_H_err``, ``void_gap_height`` (and, reported only,
        ``void_bubble_rate``, ``void_rise_distance``, ``void_channel_fraction``).
    band : float
        A point whose ``V_H`` lies within ``band`` of its errors of the ``V_H`` cut is
        a transition point (default 1).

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
    cut_v = _cut("log_vh", f["log_vh"][fl])
    cut_b = _cut("gap", f["gap"][fl])
    cut_f = _cut("log_flux", f["log_flux"][fl])
    vh = np.asarray(table["V_H"], float)
    ve = np.asarray(table.get("V_H_err", np.full(n, np.nan)), float)
    for i in np.flatnonzero(fl):
        votes = []
        near = False
        if _splits(cut_v) and np.isfinite(f["log_vh"][i]):
            votes.append(f["log_vh"][i] > cut_v.threshold)
            thr = 10.0 ** cut_v.threshold
            near = bool(np.isfinite(ve[i]) and abs(vh[i] - thr) <= band * ve[i])
        if _splits(cut_b) and np.isfinite(f["gap"][i]):
            votes.append(f["gap"][i] < cut_b.threshold)      # a short gap: bubbling
        if not votes:
            phase[i], reason[i] = FLUIDIZED_UNRESOLVED, "neither feature splits in two"
        elif near:
            phase[i], reason[i] = TRANSITION, "V_H within its error of the cut"
        elif all(votes):
            phase[i], reason[i] = BUBBLING, "bubbling side of " + _names(cut_v, cut_b)
        elif not any(votes):
            phase[i], reason[i] = CHANNELING, "channeling side of " + _names(cut_v, cut_b)
        else:
            phase[i] = TRANSITION
            reason[i] = "V_H and the distributor gap disagree"
    return GridPhases(phase, f, {"log_e": cut_e, "log_vh": cut_v, "gap": cut_b,
                                 "log_flux": cut_f}, reason)
