"""Time series of a fluidized-bed run (paper Sec. III): ``E(t)``, ``H(t)``, the window
``Delta T`` of regular behaviour, window averages, ``V_H``, ``D_p`` and ``mu_e``.

All kernels are pure array functions on

* ``times`` (T,) [a/U0], equally spaced (a few functions accept unequal spacing, see
  each docstring),
* ``positions`` (T, N, 3) [a], **unwrapped** centres,
* ``velocities`` (T, N, 3) [U0],
* ``mobile`` (N,) bool (True for mobile spheres; fixed distributor spheres are False).

:func:`load_trajectory` is the thin loader from an H5MD file written by
:class:`ase_fluidbed.io.H5MDWriter` (``/particles/trajectory/{position,velocity}``,
``fixed``, ``radius``, ``box/edges``).

Diffusion coefficient ``D_p`` -- the normalization used here
------------------------------------------------------------
The paper (Sec. III B) defines ``D_p = (1/2)(1/N_M) sum_alpha |U~^alpha(omega=0)|^2``
with ``U~`` "the Fourier transform calculated by the standard FFT".  We fix the
transform as

    U~_c^alpha(0) = (1/sqrt(T)) * integral_{Delta T} U_c^alpha(t) dt
                  = Delta r_c^alpha / sqrt(T)          (component c, window length T)

so that, by the Wiener--Khinchin theorem, ``<|U~_c(0)|^2> -> S_c(0) = 2 D_c`` for
``T >> tau`` (``S_c`` the velocity power spectrum, ``D_c = int_0^inf <U_c(0)U_c(t)> dt``
the Green--Kubo diffusion coefficient of component ``c``, i.e. ``MSD_c(t) = 2 D_c t``).
The paper's literal expression sums ``|U~|^2`` over the ``d`` components used and so
equals ``d * D`` for isotropic diffusion.  **We report the per-dimension coefficient**

    D_p = (1/(2 d)) (1/N_M) sum_alpha sum_{c in comps} |U~_c^alpha(0)|^2

which obeys ``MSD(t) = 2 d D_p t`` for the ``d`` components summed in the MSD -- the
convention of MDAnalysis' ``EinsteinMSD`` and of :mod:`ase_fluidbed.analysis.diffusion`
(``"xz"``: ``MSD = 4 D t``).  ``D_p_paper = d * D_p`` is returned as well; the two
differ by a constant factor (2 in planar scenes), which rescales ``mu_e`` but leaves the
Arrhenius exponent ``epsilon`` of eq. (12) unchanged.  Components: ``x, z`` for planar
scenes (all spheres at one ``y``), ``x, y, z`` otherwise.  Note that ``z`` is bounded by
the bed, so its zero-frequency power (and ``D_p_z``) decreases as the window grows;
``x`` is unbounded (periodic, unwrapped).

Mean drift: by default (``remove_drift="com"``) the instantaneous centre-of-mass velocity
of the mobile spheres is subtracted from every sphere before the transform, i.e. each
displacement is taken relative to the bed's centre of mass.  A uniform drift ``v`` of the
whole bed would otherwise add ``v^2 T / (2d)`` to ``D_p``, growing with ``T``.  For
``N_M`` independent spheres this lowers ``D_p`` by the factor ``1 - 1/N_M`` (0.4 % for
the paper's ``N_M = 256``); ``remove_drift=None`` gives the raw value.  At zero
frequency, subtracting the instantaneous centre-of-mass velocity and subtracting its
time average are the same operation (both remove ``Delta r_cm / sqrt(T)``).

Integral of the velocity: ``method="fft"`` uses the zero-frequency bin of the FFT of the
*sampled* velocities, ``dt * sum_k U_k`` (T = n dt), literally the paper's recipe; it
is biased when the sampling interval is not short compared with the velocity correlation
time (collisions, small ``St``).  ``method="displacement"`` uses the exact integral,
the displacement of the unwrapped positions over the window.  ``method="auto"`` (default)
uses the displacement when positions are given.

Errors of ``D_p``: the zero-frequency periodogram is not a consistent estimator (its
relative scatter does not shrink with ``T``); the noise is beaten down by the average
over spheres.  ``D_p_err`` is the larger of (i) the scatter of the per-sphere values,
``std_alpha(D^alpha)/sqrt(N_M)`` (exact for independent spheres) and (ii) the scatter
``std_b(D_b)`` of the same estimator evaluated on ``n_blocks`` sub-windows -- each an
independent realization of a single-window estimate, which includes the correlations
between spheres (collective convection) that (i) misses.
"""
from __future__ import annotations

import os
import warnings
from typing import NamedTuple

import numpy as np

from .observables import kinetic_energy, mean_height
from .statistics import block_average


# ---------------------------------------------------------------------- loading
class Trajectory(NamedTuple):
    """Arrays of one run (reduced units)."""

    times: np.ndarray
    """(T,) [a/U0]"""
    positions: np.ndarray
    """(T, N, 3) unwrapped centres [a]"""
    velocities: np.ndarray
    """(T, N, 3) [U0]"""
    mobile: np.ndarray
    """(N,) bool"""
    radius: np.ndarray | None = None
    """(N,) [a]"""
    box: np.ndarray | None = None
    """(3,) periodic lengths ``(Lx, Ly, Lz)`` [a] (last frame), None in free space"""
    steps: np.ndarray | None = None
    """(T,) integration step of each frame"""
    metadata: dict | None = None
    """Run settings stored in the file (``/parameters`` attribute ``metadata``)."""


def load_trajectory(path, frames=None):
    """Read a run from an H5MD file into a :class:`Trajectory`.

    Parameters
    ----------
    path : str or os.PathLike
        File written by :class:`ase_fluidbed.io.H5MDWriter` (particle group
        ``/particles/trajectory``; any other H5MD ``/particles/<group>`` is read too,
        with no fixed spheres and radius 1 when it lacks ``fixed``/``radius``).
    frames : slice, int or sequence of int, optional
        Frames to read (default all).  A slice is read as a hyperslab (fast).

    Returns
    -------
    Trajectory
        Velocities are zeros when the file has none.

    Raises
    ------
    FileNotFoundError, OSError, ValueError
        Missing or unreadable file, or no frames.
    """
    from ..io.h5md import read_h5md_arrays

    d = read_h5md_arrays(path, frames)
    return Trajectory(d["times"], d["positions"], d["velocities"], ~d["fixed"], d["radius"],
                      d["box"], d["steps"], d["metadata"])


def as_trajectory(source):
    """Coerce a path, :class:`Trajectory`, dict or tuple into a :class:`Trajectory`.

    Parameters
    ----------
    source : str, os.PathLike, Trajectory, dict or tuple
        A path is loaded with :func:`load_trajectory`; a dict needs keys ``times``,
        ``positions``, ``velocities`` and optionally ``mobile`` (default all), ``box``;
        a tuple is ``(times, positions, velocities[, mobile])``.

    Returns
    -------
    Trajectory
    """
    if isinstance(source, Trajectory):
        return source
    if isinstance(source, (str, os.PathLike)):
        return load_trajectory(source)
    if isinstance(source, dict):
        d = dict(source)
    else:
        items = tuple(source)
        keys = ("times", "positions", "velocities", "mobile")
        d = dict(zip(keys, items))
    t = np.asarray(d["times"], float)
    pos = np.asarray(d["positions"], float)
    vel = np.asarray(d["velocities"], float)
    if pos.ndim != 3 or pos.shape[-1] != 3 or vel.shape != pos.shape or len(t) != len(pos):
        raise ValueError(f"need times (T,), positions and velocities (T, N, 3); got "
                         f"{t.shape}, {pos.shape}, {vel.shape}")
    mob = d.get("mobile")
    mob = np.ones(pos.shape[1], bool) if mob is None else np.asarray(mob, bool)
    return Trajectory(t, pos, vel, mob, d.get("radius"), d.get("box"), d.get("steps"),
                      d.get("metadata"))


# ------------------------------------------------------------------ components
_NAMES = "xyz"


def inplane_components(positions, mobile=None, atol=1e-6):
    """Cartesian components that move: ``(0, 2)`` (x, z) for a planar scene, else
    ``(0, 1, 2)``.

    Planar = every mobile sphere at one ``y`` (within ``atol`` [a]) in the first and
    last frames (the paper's bed is confined to the vertical x--z plane, Sec. II).

    Parameters
    ----------
    positions : array_like, shape (T, N, 3)
    mobile : array_like of bool, shape (N,), optional

    Returns
    -------
    tuple of int
    """
    p = np.asarray(positions, float)
    if mobile is not None:
        p = p[:, np.asarray(mobile, bool)]
    y = p[[0, -1], :, 1]
    return (0, 2) if np.ptp(y) <= atol else (0, 1, 2)


def components_name(components):
    """``(0, 2) -> "xz"`` (the MDAnalysis ``msd_type`` spelling)."""
    return "".join(_NAMES[c] for c in components)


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
class Diffusion(NamedTuple):
    """Result of :func:`zero_frequency_diffusion` (see the module docstring)."""

    D_p: float
    """Per-dimension diffusion coefficient [a U0] (``MSD = 2 d D_p t``)."""
    error: float
    """``max(sphere_error, block_error)``."""
    sphere_error: float
    """``std_alpha(D^alpha) / sqrt(N_M)``."""
    block_error: float
    """``std_b(D_b)`` over sub-windows (NaN with fewer than 2 blocks)."""
    D_paper: float
    """The paper's literal sum over components, ``d * D_p``."""
    per_component: dict
    """``{"x": D_x, "z": D_z, ...}``: ``(1/2)(1/N_M) sum_alpha |U~_c^alpha(0)|^2``."""
    per_sphere: np.ndarray
    """(N_M,) per-sphere ``D^alpha``."""
    components: tuple
    method: str
    """``"fft"`` or ``"displacement"``."""
    drift: str
    T: float
    """Window length used [a/U0]."""


def _integrals(times, positions, velocities, method):
    """Per-sphere ``int U dt`` over all given frames, shape (N, 3), and the length T."""
    t = np.asarray(times, float)
    n = len(t)
    if method == "displacement":
        return positions[-1] - positions[0], float(t[-1] - t[0])
    dts = np.diff(t)
    dt = (t[-1] - t[0]) / (n - 1)
    if np.allclose(dts, dt, rtol=1e-6, atol=1e-12 * max(1.0, abs(dt))):
        # zero-frequency bin of the FFT: sum_k U_k (rfft()[0]), times dt; T = n dt
        return dt * np.fft.rfft(velocities, axis=0)[0].real, float(n * dt)
    # unequal spacing: trapezoid rule over [t0, t_{n-1}]
    return np.trapezoid(velocities, t, axis=0), float(t[-1] - t[0])


def zero_frequency_diffusion(times, velocities, mobile=None, *, positions=None,
                             components="auto", remove_drift="com", method="auto",
                             n_blocks=8):
    """``D_p`` from the zero-frequency Fourier component of each sphere's velocity
    (paper Sec. III B, eq. for ``D_p``), per-dimension normalization.

    ``D_p = (1/(2d)) (1/N_M) sum_alpha sum_c |U~_c^alpha(0)|^2`` with
    ``U~_c(0) = (1/sqrt(T)) int U_c dt`` over the frames given (pass the frames of
    ``Delta T``); see the module docstring for why this makes ``MSD = 2 d D_p t``, for
    the drift removal and for the error.

    Parameters
    ----------
    times : array_like, shape (T,)
        [a/U0]; equally spaced for ``method="fft"`` (else the trapezoid rule is used).
    velocities : array_like, shape (T, N, 3)
        [U0]
    mobile : array_like of bool, shape (N,), optional
    positions : array_like, shape (T, N, 3), optional
        Unwrapped centres [a], for ``method="displacement"``/``"auto"`` and for
        ``components="auto"``.
    components : "auto" or sequence of int
        ``"auto"``: ``(0, 2)`` planar, ``(0, 1, 2)`` otherwise
        (:func:`inplane_components`; without positions: components whose velocity is not
        identically zero).
    remove_drift : {"com", None}
        Subtract the centre-of-mass velocity of the mobile spheres (default) or nothing.
    method : {"auto", "fft", "displacement"}
    n_blocks : int
        Sub-windows for ``block_error`` (default 8).

    Returns
    -------
    Diffusion
    """
    u = np.asarray(velocities, float)
    t = np.asarray(times, float)
    if u.ndim != 3 or len(t) != len(u):
        raise ValueError(f"velocities must be (T, N, 3) matching times (T,); got {u.shape}, "
                         f"{t.shape}")
    if len(t) < 2:
        raise ValueError("need at least 2 frames")
    mob = np.ones(u.shape[1], bool) if mobile is None else np.asarray(mobile, bool)
    u = u[:, mob]
    x = None if positions is None else np.asarray(positions, float)[:, mob]
    if method == "auto":
        method = "displacement" if x is not None else "fft"
    if method not in ("fft", "displacement"):
        raise ValueError(f"method must be 'auto', 'fft' or 'displacement', got {method!r}")
    if method == "displacement" and x is None:
        raise ValueError("method='displacement' needs positions")
    if isinstance(components, str):
        if components != "auto":
            components = tuple(_NAMES.index(c) for c in components)
        elif x is not None:
            components = inplane_components(x)
        else:
            components = tuple(c for c in range(3) if np.any(u[..., c] != 0)) or (0, 1, 2)
    comps = tuple(int(c) for c in components)
    d = len(comps)
    if remove_drift not in ("com", None, "none"):
        raise ValueError(f"remove_drift must be 'com' or None, got {remove_drift!r}")

    def estimate(sl):
        ts = t[sl]
        us = u[sl]
        xs = None if x is None else x[sl]
        integ, T = _integrals(ts, xs, us, method)          # (N_M, 3)
        if remove_drift == "com":
            integ = integ - integ.mean(axis=0)      # int (U - U_cm) dt
        integ = integ[:, comps]
        power = integ ** 2 / T                              # |U~_c(0)|^2, (N_M, d)
        per_sphere = power.sum(axis=1) / (2.0 * d)
        return per_sphere, power, T

    full = slice(0, len(t))
    per_sphere, power, T = estimate(full)
    D = float(per_sphere.mean())
    nm = len(per_sphere)
    s_err = float(per_sphere.std(ddof=1) / np.sqrt(nm)) if nm > 1 else np.nan
    nb = int(min(n_blocks, len(t) // 2))
    b_err = np.nan
    if nb >= 2:
        edges = np.linspace(0, len(t), nb + 1).astype(int)
        db = [estimate(slice(edges[i], edges[i + 1]))[0].mean() for i in range(nb)]
        b_err = float(np.std(db, ddof=1))
    err = float(np.nanmax([s_err, b_err])) if np.isfinite([s_err, b_err]).any() else np.nan
    per_comp = {_NAMES[c]: float(power[:, k].mean() / 2.0) for k, c in enumerate(comps)}
    drift = "none" if remove_drift in (None, "none") else remove_drift
    return Diffusion(D, err, s_err, b_err, D * d, per_comp, per_sphere, comps, method, drift,
                     T)


def effective_viscosity(flow, D_p, D_p_err=np.nan):
    """``mu_e = u_inf / D_p`` (paper eq. 11, the Einstein relation with ``kT -> u_inf``).

    Parameters
    ----------
    flow : float
        ``u_inf`` [U0].
    D_p, D_p_err : float
        [a U0].

    Returns
    -------
    mu_e, mu_e_err : float
        [1/a]; ``mu_e_err = mu_e * D_p_err / D_p`` (``u_inf`` is exact).  NaN for
        ``D_p <= 0``.
    """
    if not np.isfinite(D_p) or D_p <= 0:
        return float("nan"), float("nan")
    mu = flow / D_p
    return float(mu), float(abs(mu) * D_p_err / D_p)


def msd_diffusion(times, positions, mobile=None, *, components="auto", max_frames=1000,
                  fit_fraction=(0.1, 0.5), remove_drift=None):
    """Diffusion coefficient from the long-time slope of MDAnalysis' ``EinsteinMSD``
    (cross-check of :func:`zero_frequency_diffusion`).

    Uses :func:`ase_fluidbed.analysis.diffusion.einstein_msd` (``MSD = 2 d D t`` fitted
    between ``fit_fraction`` of the largest lag) on an in-memory Universe built from the
    arrays; if that module is unavailable, ``EinsteinMSD`` directly with the same fit.

    Parameters
    ----------
    times : array_like, shape (T,)
        Equally spaced [a/U0].
    positions : array_like, shape (T, N, 3)
        Unwrapped [a].
    mobile : array_like of bool, shape (N,), optional
    components : "auto" or sequence of int
    max_frames : int
        Frames are strided down to at most this many (``EinsteinMSD`` without
        ``tidynamics`` costs ``O(T^2 N)``).
    fit_fraction : (float, float)
    remove_drift : {None, "com"}
        ``"com"`` subtracts the centre-of-mass displacement of the mobile spheres first
        (to compare with ``zero_frequency_diffusion(remove_drift="com")``).

    Returns
    -------
    D, D_err : float
        [a U0]; ``D_err`` is the regression error (a lower bound).
    """
    import MDAnalysis as mda
    from MDAnalysis.coordinates.memory import MemoryReader

    t = np.asarray(times, float)
    x = np.asarray(positions, float)
    mob = np.ones(x.shape[1], bool) if mobile is None else np.asarray(mobile, bool)
    x = x[:, mob]
    if components == "auto":
        components = inplane_components(x)
    msd_type = components_name(components)
    stride = max(1, int(np.ceil(len(t) / max_frames)))
    t, x = t[::stride], x[::stride]
    if remove_drift == "com":
        x = x - x.mean(axis=1, keepdims=True)
    dt = float((t[-1] - t[0]) / (len(t) - 1))
    n = x.shape[1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe.empty(n, n_residues=1, atom_resindex=np.zeros(n, int),
                               trajectory=False)
        u.load_new(x.astype(np.float32), format=MemoryReader, order="fac", dt=dt)
        u.add_TopologyAttr("types", np.array(["mobile"] * n, object))
        try:
            from .diffusion import einstein_msd
        except ImportError:   # pragma: no cover - diffusion.py is part of the package
            einstein_msd = None
        if einstein_msd is not None:
            r = einstein_msd(u, msd_type=msd_type, select="all", fft=False,
                             fit_fraction=fit_fraction)
            return float(r.D), float(r.D_err)
        from MDAnalysis.analysis.msd import EinsteinMSD   # pragma: no cover

        m = EinsteinMSD(u.atoms, select="all", msd_type=msd_type, fft=False)
        m.run()
        msd = np.asarray(m.results.timeseries, float)
        lag = np.arange(len(msd)) * dt
        sel = (lag >= fit_fraction[0] * lag[-1]) & (lag <= fit_fraction[1] * lag[-1])
        p, cov = np.polyfit(lag[sel], msd[sel], 1, cov=True)
        d = len(msd_type)
        return float(p[0] / (2 * d)), float(np.sqrt(cov[0, 0]) / (2 * d))
