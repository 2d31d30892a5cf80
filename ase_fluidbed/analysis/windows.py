"""Time series of a run (paper Sec. III A): ``E(t)``, ``H(t)``, the window ``Delta T`` of
regular behaviour, window averages with blocking errors, and ``V_H``.

Units: ``E`` in ``U0^2``, ``H`` in ``a``, ``V_H`` in ``a^2``, times in ``a/U0``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .observables import kinetic_energy, mean_height
from .statistics import block_average


# -------------------------------------------------------------- E(t) and H(t)
def energy_series(velocities, mobile=None):
    """``E(t) = (1/N_M) sum_alpha |U^alpha(t)|^2`` (paper Sec. III A, no factor 1/2).

    Parameters
    ----------
    velocities : array_like, shape (T, N, 3)  [U0]
    mobile : array_like of bool, shape (N,), optional

    Returns
    -------
    ndarray, shape (T,)  [U0^2]
    """
    return np.asarray(kinetic_energy(velocities, mobile), float)


def height_series(positions, mobile=None):
    """``H(t) = (1/N_M) sum_alpha z^alpha(t)`` (paper Sec. III A, eq. for ``H``).

    Parameters
    ----------
    positions : array_like, shape (T, N, 3)  [a]
    mobile : array_like of bool, shape (N,), optional

    Returns
    -------
    ndarray, shape (T,)  [a]
    """
    return np.asarray(mean_height(positions, mobile), float)


# ---------------------------------------------------------- window of regularity
class Window(NamedTuple):
    """The window ``Delta T`` of regular behaviour found by :func:`regular_window`."""

    t_start: float
    """[a/U0]"""
    t_end: float
    """[a/U0]"""
    i_start: int
    """First frame index in the window."""
    i_end: int
    """One past the last frame index (``times[i_start:i_end]``)."""
    method: str
    """``"peak-min"``, ``"peak-relax"``, ``"no-peak"`` or ``"given"``, with
    ``"+clamped"`` appended when the minimum length forced an earlier start."""
    t_peak: float
    """Time of the first major peak of smoothed ``E`` (NaN if none)."""
    t_min: float
    """Time of the minimum following it (NaN if none)."""
    smooth: float
    """Smoothing width used [a/U0]."""

    @property
    def length(self):
        """``Delta T`` [a/U0]."""
        return self.t_end - self.t_start


def smooth_series(x, width):
    """Centred moving average over ``width`` samples (odd; edges: nearest value).

    Parameters
    ----------
    x : array_like, shape (T,)
    width : int

    Returns
    -------
    ndarray, shape (T,)
    """
    from scipy.ndimage import uniform_filter1d

    width = int(max(1, width))
    if width % 2 == 0:
        width += 1
    return uniform_filter1d(np.asarray(x, float), size=width, mode="nearest")


def regular_window(times, energy, *, smooth=None, peak_prominence=0.2, noise_factor=4.0,
                   min_fraction=0.25, min_length=None, fallback_fraction=0.2):
    """Window ``Delta T`` of regular behaviour of ``E(t)`` (paper Sec. III A: "regular
    behavior after the minimum point following the first peak of E(t)").

    Algorithm
    ---------
    1. Smooth ``E`` with a centred moving average of width ``smooth`` (default 5 % of
       the run, at least 3 samples) so that sampling noise and the fast oscillations of
       individual bubbles do not make spurious peaks.
    2. Major peaks: local maxima of the smoothed series (:func:`scipy.signal.find_peaks`)
       with prominence at least ``peak_prominence * (max - min)`` of the smoothed series
       *and* height above ``median_late + noise_factor * sigma_late``, where
       ``median_late`` is the median of the smoothed series over the second half of the
       run (taken as regular) and ``sigma_late`` its robust standard deviation
       (1.4826 x median absolute deviation, insensitive to a transient there).  The first
       condition keeps minor wiggles out, the second keeps a stationary noisy series
       from yielding a "peak" at all.  The first major peak is the start-up peak (the
       bed lifting off when the flow is switched on, Fig. 4).
    3. The following minimum: the first local minimum after that peak with the same
       prominence threshold (``"peak-min"``); if ``E`` relaxes to its plateau without a
       clear undershoot, the first time after the peak where the smoothed ``E`` falls to
       the median of the remaining series (``"peak-relax"``).
    4. Fallback when no major peak exists (monotonic rise or decay, fixed phase, pure
       noise): the window starts after the first ``fallback_fraction`` of the run
       (``"no-peak"``).
    5. Minimum length: the window is at least ``max(min_fraction * duration,
       min_length)`` long; a later start is moved earlier to meet it (``"+clamped"``).
    The window always ends at the last frame.

    Parameters
    ----------
    times : array_like, shape (T,)
        [a/U0], increasing.
    energy : array_like, shape (T,)
        ``E(t)`` [U0^2].
    smooth : float, optional
        Smoothing width [a/U0].
    peak_prominence : float
        Relative prominence of a "major" peak (default 0.2).
    noise_factor : float
        Height of a major peak above the late-time median of smoothed ``E``, in units of
        its late-time standard deviation (default 4).
    min_fraction : float
        Minimum window length as a fraction of the run (default 0.25).
    min_length : float, optional
        Minimum window length [a/U0].
    fallback_fraction : float
        Transient discarded when no peak is found (default 0.2).

    Returns
    -------
    Window
    """
    from scipy.signal import find_peaks

    t = np.asarray(times, float)
    e = np.asarray(energy, float)
    n = len(t)
    if n < 2 or len(e) != n:
        raise ValueError(f"need at least 2 frames with one E each, got {n} times, "
                         f"{len(e)} energies")
    duration = t[-1] - t[0]
    dt = duration / (n - 1)
    if smooth is None:
        smooth = max(0.05 * duration, 3 * dt)
    width = int(round(smooth / dt)) if dt > 0 else 1
    es = smooth_series(e, max(width, 1))
    rng = float(np.nanmax(es) - np.nanmin(es))
    t_peak = t_min = np.nan
    start = None
    method = "no-peak"
    if rng > 0 and np.isfinite(rng):
        late = es[n // 2:]
        prom = peak_prominence * rng
        med = float(np.median(late))
        height = med + noise_factor * 1.4826 * float(np.median(np.abs(late - med)))
        peaks, _ = find_peaks(es, prominence=prom, height=height)
        if len(peaks):
            p = int(peaks[0])
            t_peak = float(t[p])
            minima, _ = find_peaks(-es, prominence=prom)
            minima = minima[minima > p]
            if len(minima):
                m = int(minima[0])
                method = "peak-min"
            else:
                level = np.median(es[p:])
                below = np.nonzero(es[p:] <= level)[0]
                m = p + int(below[0]) if len(below) else p
                method = "peak-relax"
            t_min = float(t[m])
            start = m
    if start is None:
        start = int(np.searchsorted(t, t[0] + fallback_fraction * duration))
    need = max(min_fraction * duration, min_length or 0.0)
    need = min(need, duration)
    latest = int(np.searchsorted(t, t[-1] - need, side="right")) - 1
    latest = max(latest, 0)
    if start > latest:
        start = latest
        method += "+clamped"
    start = int(min(max(start, 0), n - 2))
    return Window(float(t[start]), float(t[-1]), start, n, method, t_peak, t_min,
                  float(smooth))


def given_window(times, t_start=None, t_end=None):
    """:class:`Window` for an explicit interval ``[t_start, t_end]`` [a/U0]."""
    t = np.asarray(times, float)
    t0 = t[0] if t_start is None else float(t_start)
    t1 = t[-1] if t_end is None else float(t_end)
    i0 = int(np.searchsorted(t, t0 - 1e-12 * max(1.0, abs(t0))))
    i1 = int(np.searchsorted(t, t1 + 1e-12 * max(1.0, abs(t1)), side="right"))
    if i1 - i0 < 2:
        raise ValueError(f"window [{t0}, {t1}] holds {i1 - i0} frames; need >= 2")
    return Window(float(t[i0]), float(t[i1 - 1]), i0, i1, "given", np.nan, np.nan, 0.0)


# -------------------------------------------------------------- window averages
class Average(NamedTuple):
    """A window average with its blocking error."""

    mean: float
    error: float
    """Flyvbjerg--Petersen standard error of ``mean``."""
    std: float
    """Standard deviation of the series over the window (the paper's Fig. 5 error
    bars are this)."""
    converged: bool


def window_average(series, window=None):
    """Time average over ``Delta T`` (paper eqs. for ``E-bar`` and ``H-bar``), with
    the blocking error of :func:`~ase_fluidbed.analysis.statistics.block_average`.

    The time integral ``(1/Delta T) int dt`` is the mean of equally spaced samples.

    Parameters
    ----------
    series : array_like, shape (T,)
    window : Window, optional
        Default: all frames.

    Returns
    -------
    Average
    """
    x = np.asarray(series, float)
    if window is not None:
        x = x[window.i_start:window.i_end]
    b = block_average(x)
    return Average(b.mean, b.error, float(np.std(x)) if len(x) else np.nan, b.converged)


def height_variance(heights, window=None):
    """``V_H = (1/Delta T) int_{Delta T} (H(t) - H-bar)^2 dt`` (paper Sec. III A, eq. for
    ``V_H``), with the blocking error of the series ``(H - H-bar)^2``.

    Parameters
    ----------
    heights : array_like, shape (T,)
        ``H(t)`` [a].
    window : Window, optional

    Returns
    -------
    Average
        ``mean`` is ``V_H`` [a^2]; ``std`` the standard deviation of ``(H - H-bar)^2``.
    """
    h = np.asarray(heights, float)
    if window is not None:
        h = h[window.i_start:window.i_end]
    return window_average((h - h.mean()) ** 2)


# ----------------------------------------------------------------- diffusion
