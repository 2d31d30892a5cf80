"""Self-diffusion per component with a segment-averaged zero-frequency estimator.

The paper (Sec. III B) defines the diffusion coefficient from the zero-frequency Fourier
component of each sphere's velocity over the window ``Delta T``,
``D = (1/2)(1/N_M) sum_alpha |U~^alpha(omega = 0)|^2`` (the equation after eq. 12 of its
source).  With ``U~_c(0) = (1/sqrt T) int U_c dt`` this is one periodogram bin: its
expectation tends to ``S_c(0) = 2 D_c`` (Wiener--Khinchin), but its scatter does not
shrink as ``T`` grows — it is not a consistent estimator.  Bartlett's method (Bartlett
1948, *Nature* 161, 686; Welch 1967, *IEEE Trans. Audio Electroacoust.* 15, 70, without
overlap) cuts the window into ``n`` segments of length ``T_s`` and averages the ``n``
periodograms: the scatter falls like ``1/sqrt(n)`` while the bias stays small as long as
``T_s`` is much longer than the velocity correlation time ``tau``:

    <|U~_c(0)|^2>_{T_s} = 2 D_c (1 - (tau/T_s)(1 - exp(-T_s/tau)))

for an exponential velocity autocorrelation, i.e. a relative bias ``~ -tau/T_s``.

In a bed the autocorrelation of ``U_x`` is not exponential: the convection rolls carry
a sphere one way and then back, so ``C_x(t)`` has a negative tail and
``<(Delta x)^2> / (2 t)`` *overshoots* the long-time ``D_x`` at ``t ~ 100 a/U0`` before
it settles (measured at ``u_inf = 0.3, St = 1``: 0.49 at 150 a/U0, 0.43 at 500 a/U0).
A segment length set from the integral time ``tau`` (tens of a/U0) would therefore
report the overshoot.  The segments are instead as long as the window allows while
leaving enough of them for an error: ``T_s = window / 8`` by default (500 a/U0 for a
4000 a/U0 window), and :func:`segment_length_scan` gives ``D(T_s)`` at shorter
segments so the plateau can be checked.

Components are treated apart because they are different physics in a bed:

* ``x`` is periodic and unbounded (positions unwrapped): ``D_x`` is a true diffusion
  coefficient, the segment estimate converges to it as ``T_s >> tau``.
* ``z`` is bounded by gravity and the distributor: ``int U_z dt = Delta z`` stays bounded,
  so the zero-frequency power of ``U_z`` *vanishes* as the segment grows
  (``D_z(T_s) ~ <Delta z^2> / (2 T_s)``).  ``D_z`` is reported at the same ``T_s`` as
  ``D_x`` (and so depends on it); fits use ``D_x``.

Units: times ``a/U0``, positions ``a``, velocities ``U0``, ``D`` in ``a U0``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

_NAMES = "xyz"


class CorrelationTime(NamedTuple):
    """Velocity autocorrelation of one component (drift removed), see
    :func:`velocity_correlation_time`."""

    tau: float
    """Integral correlation time [a/U0]: ``int_0^{t_0} C(t) / C(0) dt`` up to the first
    zero crossing ``t_0`` of ``C``."""
    c0: float
    """``C(0) = <U_c^2>`` [U0^2]."""
    green_kubo: float
    """``C(0) tau`` [a U0]: the Green--Kubo estimate of ``D_c`` truncated at ``t_0``."""


class SegmentDiffusion(NamedTuple):
    """Result of :func:`segment_diffusion` for one component."""

    D: float
    """``(1 / (2 T_s)) < (Delta r_c)^2 >`` over spheres and segments [a U0]."""
    error: float
    """``std_s(D_s) / sqrt(n)``: the scatter of the per-segment estimates (each an
    average over the spheres, so correlated motion of the spheres is included)."""
    n_segments: int
    segment_length: float
    """``T_s`` [a/U0]."""
    tau: float
    """Velocity correlation time of this component [a/U0] (NaN if at rest)."""
    bias: float
    """Expected relative bias ``-(tau / T_s)(1 - exp(-T_s / tau))`` (exponential ACF)."""
    per_segment: np.ndarray
    """(n,) per-segment estimates ``D_s`` [a U0]."""
    component: str


def _drift_removed(x, remove_drift):
    if remove_drift == "com":
        return x - x.mean(axis=1, keepdims=True)
    if remove_drift in (None, "none"):
        return x
    raise ValueError(f"remove_drift must be 'com' or None, got {remove_drift!r}")


def velocity_correlation_time(times, velocities, mobile=None, *, component=0,
                              remove_drift="com", max_lag=None):
    """Integral time of the sphere-averaged velocity autocorrelation of one component.

    ``C(t) = < (U_c - U_c^cm)(t0) (U_c - U_c^cm)(t0 + t) >`` averaged over mobile spheres
    and origins ``t0`` (FFT, zero-padded: the unbiased estimator), integrated by the
    trapezoid rule up to its first zero crossing.

    Parameters
    ----------
    times : array_like, shape (T,)
        Equally spaced [a/U0].
    velocities : array_like, shape (T, N, 3)
        [U0].
    mobile : array_like of bool, shape (N,), optional
    component : int
        0, 1 or 2 (x, y, z).
    remove_drift : {"com", None}
        Subtract the instantaneous centre-of-mass velocity of the mobile spheres.
    max_lag : float, optional
        Largest lag [a/U0] (default: a quarter of the series).

    Returns
    -------
    CorrelationTime
        ``tau = NaN`` when the component does not move (``C(0) = 0``).
    """
    t = np.asarray(times, float)
    u = np.asarray(velocities, float)
    if u.ndim != 3 or len(t) != len(u) or len(t) < 4:
        raise ValueError(f"velocities must be (T >= 4, N, 3) matching times; got {u.shape}")
    mob = np.ones(u.shape[1], bool) if mobile is None else np.asarray(mobile, bool)
    uc = _drift_removed(u[:, mob, component], remove_drift)        # (T, N_M)
    n = len(t)
    dt = (t[-1] - t[0]) / (n - 1)
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(uc, n=nfft, axis=0)
    acf = np.fft.irfft((f * f.conj()).real, n=nfft, axis=0)[:n].mean(axis=1)
    acf /= np.arange(n, 0, -1)                  # unbiased: origins per lag
    c0 = float(acf[0])
    if not c0 > 0.0:
        return CorrelationTime(float("nan"), max(c0, 0.0), 0.0)
    kmax = n // 4 if max_lag is None else min(n - 1, int(round(max_lag / dt)))
    rho = acf[: kmax + 1] / c0
    neg = np.flatnonzero(rho <= 0.0)
    k0 = int(neg[0]) if len(neg) else len(rho) - 1
    tau = float(np.trapezoid(rho[: k0 + 1], dx=dt)) if k0 > 0 else 0.5 * dt
    return CorrelationTime(tau, c0, c0 * tau)


def segment_diffusion(times, positions, mobile=None, *, component=0, segment_length,
                      tau=float("nan"), remove_drift="com"):
    """Bartlett segment average of the zero-frequency estimator for one component.

    ``D_s = (1/(2 T_s)) (1/N_M) sum_alpha (Delta r_c^alpha)^2`` on each of the
    ``n = floor(T / T_s)`` consecutive segments (``Delta r`` the exact integral of the
    velocity over the segment, i.e. the displacement of the unwrapped centre, relative to
    the centre of mass by default); ``D = mean_s D_s``, error ``std_s(D_s)/sqrt(n)``
    (module docstring).

    Parameters
    ----------
    times : array_like, shape (T,)
        [a/U0] (equally spaced).
    positions : array_like, shape (T, N, 3)
        Unwrapped centres [a].
    mobile : array_like of bool, shape (N,), optional
    component : int
        0, 1 or 2.
    segment_length : float
        ``T_s`` [a/U0]; at least two frames apart and at most half the series.
    tau : float
        The component's velocity correlation time [a/U0], used only for ``bias``.
    remove_drift : {"com", None}

    Returns
    -------
    SegmentDiffusion
    """
    t = np.asarray(times, float)
    x = np.asarray(positions, float)
    if x.ndim != 3 or len(x) != len(t):
        raise ValueError(f"positions must be (T, N, 3) matching times; got {x.shape}")
    mob = np.ones(x.shape[1], bool) if mobile is None else np.asarray(mobile, bool)
    xc = _drift_removed(x[:, mob, component], remove_drift)         # (T, N_M)
    dt = (t[-1] - t[0]) / (len(t) - 1)
    k = int(round(segment_length / dt))
    n = (len(t) - 1) // k if k > 0 else 0
    if k < 2 or n < 2:
        raise ValueError(f"segment_length {segment_length} a/U0 gives {n} segments of "
                         f"{k} frames; need >= 2 segments of >= 2 frames")
    ends = np.arange(n + 1) * k
    disp = xc[ends[1:]] - xc[ends[:-1]]                             # (n, N_M)
    ts = k * dt
    per = (disp ** 2).mean(axis=1) / (2.0 * ts)
    err = float(per.std(ddof=1) / np.sqrt(n))
    bias = float("nan")
    if np.isfinite(tau) and tau > 0:
        bias = float(-(tau / ts) * (1.0 - np.exp(-ts / tau)))
    return SegmentDiffusion(float(per.mean()), err, int(n), float(ts), float(tau), bias,
                            per, _NAMES[component])


def diffusion_by_component(times, positions, velocities, mobile=None, *, components=(0, 2),
                           n_segments=8, remove_drift="com"):
    """``D_c`` of each component, with ``T_s = window / n_segments`` (module docstring).

    Parameters
    ----------
    times : array_like, shape (T,)
        [a/U0], equally spaced.
    positions : array_like, shape (T, N, 3)
        Unwrapped [a].
    velocities : array_like, shape (T, N, 3)
        [U0] (for the correlation times, which give the ``bias`` estimate).
    mobile : array_like of bool, shape (N,), optional
    components : sequence of int
        Default x and z (a planar bed).
    n_segments : int
        Number of segments (default 8: the error rests on 8 estimates, and each segment
        is as long as the window allows).
    remove_drift : {"com", None}

    Returns
    -------
    dict of str -> SegmentDiffusion
        Keyed ``"x"``, ``"z"``, ...
    """
    t = np.asarray(times, float)
    if int(n_segments) < 2:
        raise ValueError(f"n_segments must be >= 2, got {n_segments}")
    ts = float(t[-1] - t[0]) / int(n_segments)
    out = {}
    for c in components:
        ct = velocity_correlation_time(t, velocities, mobile, component=c,
                                       remove_drift=remove_drift)
        out[_NAMES[c]] = segment_diffusion(t, positions, mobile, component=c,
                                           segment_length=ts, tau=ct.tau,
                                           remove_drift=remove_drift)
    return out


def segment_length_scan(times, positions, mobile=None, *, component=0,
                        n_segments=(8, 16, 32, 64), remove_drift="com"):
    """``D_c(T_s)`` for ``T_s = window / n`` over ``n_segments``: the convergence check
    of :func:`diffusion_by_component` (a plateau means ``T_s`` is long enough).

    Returns
    -------
    lengths, D, errors : ndarray, shape (len(n_segments),)
        ``T_s`` [a/U0] and the estimates [a U0].
    """
    t = np.asarray(times, float)
    w = float(t[-1] - t[0])
    rows = [segment_diffusion(t, positions, mobile, component=component,
                              segment_length=w / n, remove_drift=remove_drift)
            for n in n_segments]
    return (np.array([r.segment_length for r in rows]), np.array([r.D for r in rows]),
            np.array([r.error for r in rows]))


#: Segment lengths [a/U0] of :func:`zero_frequency_scan`: from a few velocity
#: correlation times up to a fifth of a 4000 a/U0 window.
SCAN_LENGTHS = (25.0, 50.0, 100.0, 200.0, 400.0, 800.0)


def zero_frequency_scan(times, positions, mobile=None, *, lengths=SCAN_LENGTHS,
                        components=(0, 2), remove_drift="com"):
    """The paper's zero-frequency estimator per component at fixed segment lengths.

    The paper's ``D_p = (1/2)(1/N_M) sum_alpha |U~^alpha(0)|^2`` (Sec. III B, the
    equation after eq. 12) sums the components of ``U``, and its window is the run's
    ``Delta T``, which the paper does not state.  For the bounded ``z`` the value depends
    on that window (module docstring), and so does everything fitted to ``D_p``
    (``mu_e``, eq. 13).  This returns the Bartlett estimate of each component at
    absolute segment lengths ``T_s`` so a report can show that dependence: the paper's
    vector estimator at window ``T_s`` is ``D_x + D_z`` there (planar bed).

    Parameters
    ----------
    times : array_like, shape (T,)
        [a/U0], equally spaced.
    positions : array_like, shape (T, N, 3)
        Unwrapped centres [a].
    mobile : array_like of bool, shape (N,), optional
    lengths : sequence of float
        ``T_s`` [a/U0]; those that leave fewer than two segments are dropped.
    components : sequence of int
    remove_drift : {"com", None}

    Returns
    -------
    lengths : ndarray, shape (k,)
        The segment lengths used [a/U0].
    D, errors : ndarray, shape (len(components), k)
        :func:`segment_diffusion` estimates [a U0] and their segment-scatter errors.
    """
    t = np.asarray(times, float)
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    dt = span / (len(t) - 1) if len(t) > 1 else 0.0
    used = [float(L) for L in lengths if dt > 0 and 2 <= round(L / dt) and 2 * L <= span]
    D = np.full((len(components), len(used)), np.nan)
    E = np.full_like(D, np.nan)
    for j, L in enumerate(used):
        for i, c in enumerate(components):
            r = segment_diffusion(t, positions, mobile, component=c, segment_length=L,
                                  remove_drift=remove_drift)
            D[i, j], E[i, j] = r.D, r.error
    return np.array(used), D, E
