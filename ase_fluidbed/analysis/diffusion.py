"""Self-diffusion of the mobile spheres via MDAnalysis' ``EinsteinMSD``.

``EinsteinMSD`` needs unwrapped coordinates -- which is what ase_fluidbed stores
(H5MD positions, in-memory frames).  Planar scenes use ``msd_type="xz"`` (the two
in-plane directions, ``MSD = 4 D t``), 3D scenes ``"xyz"`` (``MSD = 6 D t``).

Units: MDAnalysis reports lag times "in ps" and MSD "in Å^2"; with our files the
numbers are reduced -- lag times in ``a/U0``, MSD in ``a^2``, ``D`` in ``a U0``.

The fit (:func:`fit_diffusion`) is a pure array kernel: least squares of
``MSD = 2 d D t + c`` over a window of lag times (the "linear part": past the short
ballistic/inertial regime, before the poorly averaged long lags).  Its ``D_err`` is the
regression standard error; MSD points at neighbouring lags are strongly correlated, so
treat it as a lower bound on the true statistical error.

The paper's own estimator, the zero-frequency power of the velocities, is
:func:`zero_frequency_diffusion` (one window; its segment-averaged form, per component,
is :mod:`ase_fluidbed.analysis.transport`), cross-checked by :func:`msd_diffusion`
(the EinsteinMSD slope of the same arrays, through :func:`einstein_msd`: one MSD path).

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

from .trajectory import _NAMES, components_name, inplane_components

_DIMS = {"x": 1, "y": 1, "z": 1, "xy": 2, "xz": 2, "yz": 2, "xyz": 3}


class MSDResult(NamedTuple):
    """Mean squared displacement and the diffusion coefficient fitted to it."""

    lagtimes: np.ndarray
    """(n_lags,) lag times, units ``a/U0`` (first entry 0)."""
    msd: np.ndarray
    """(n_lags,) MSD averaged over spheres and time origins, units ``a^2``."""
    D: float
    """Fitted diffusion coefficient, units ``a U0`` (``a^2 / (a/U0)``)."""
    D_err: float
    """Regression standard error of ``D`` (lower bound, see module docstring)."""
    msd_type: str
    """Components used (``"xz"`` planar, ``"xyz"`` 3D, or as requested)."""
    fit_window: tuple
    """``(t_min, t_max)`` of the lag times used in the fit, units ``a/U0``."""


def fit_diffusion(lagtimes, msd, dim, fit_range=None, fit_fraction=(0.1, 0.5)):
    """Fit ``MSD = 2 dim D t + c`` on the linear part (pure array kernel).

    Parameters
    ----------
    lagtimes : ndarray, shape (n_lags,)
        Lag times, units ``a/U0``.
    msd : ndarray, shape (n_lags,)
        MSD, units ``a^2``.
    dim : int
        Number of components in the MSD (2 for ``"xz"``, 3 for ``"xyz"``).
    fit_range : (float, float), optional
        Lag-time window ``[t_min, t_max]``, units ``a/U0``.
    fit_fraction : (float, float)
        Used when ``fit_range`` is None: the window as fractions of the largest lag
        time (default 10 % to 50 %).

    Returns
    -------
    D : float
        Units ``a U0``.
    D_err : float
        Standard error of the slope / (2 dim).
    window : (float, float)
        The lag-time window actually used.

    Raises
    ------
    ValueError
        Fewer than 2 lag times in the window.
    """
    t = np.asarray(lagtimes, float)
    m = np.asarray(msd, float)
    if fit_range is None:
        tmax = t.max() if len(t) else 0.0
        fit_range = (fit_fraction[0] * tmax, fit_fraction[1] * tmax)
    lo, hi = float(fit_range[0]), float(fit_range[1])
    sel = (t >= lo) & (t <= hi) & (t > 0)
    if sel.sum() < 2:
        span = f"{t.min()}..{t.max()}" if len(t) else "none"
        raise ValueError(f"only {int(sel.sum())} lag times in the fit window [{lo}, {hi}] "
                         f"(lag times {span}); use more frames or a wider fit_range")
    ts, ms = t[sel], m[sel]
    A = np.stack([ts, np.ones_like(ts)], axis=1)
    coef, *_ = np.linalg.lstsq(A, ms, rcond=None)
    resid = ms - A @ coef
    dof = max(1, len(ts) - 2)
    cov = np.linalg.inv(A.T @ A) * (resid @ resid) / dof
    slope, slope_err = coef[0], np.sqrt(max(cov[0, 0], 0.0))
    return float(slope / (2 * dim)), float(slope_err / (2 * dim)), (float(ts[0]), float(ts[-1]))


def _universe(source, times=None):
    if hasattr(source, "trajectory") and hasattr(source, "select_atoms"):
        return source
    from ..io.mdanalysis import to_universe
    if isinstance(source, (str, os.PathLike)):
        return to_universe(source)
    return to_universe(source, times=times)


def einstein_msd(source, *, msd_type="auto", select=None, fft=None, times=None,
                 fit_range=None, fit_fraction=(0.1, 0.5), start=None, stop=None, step=None):
    """MSD of the mobile spheres (``EinsteinMSD``) and the fitted diffusion coefficient.

    Parameters
    ----------
    source : str/PathLike (H5MD), sequence of ase.Atoms, or MDAnalysis.Universe
        A run with unwrapped positions (what :class:`~ase_fluidbed.io.H5MDWriter` and the
        dynamics produce).
    msd_type : str
        ``"auto"`` (``"xz"`` if all selected spheres share one ``y`` in the first frame,
        else ``"xyz"``) or any ``EinsteinMSD`` type (``"x"``, ``"xz"``, ``"xyz"``...).
    select : str, optional
        MDAnalysis selection (default ``"type mobile"``: the mobile spheres of
        :func:`~ase_fluidbed.io.to_universe`).
    fft : bool, optional
        FFT algorithm (needs the ``tidynamics`` package); default: use it if installed.
    times : array_like, shape (F,), optional
        Reduced times of in-memory frames (default ``atoms.info["time"]``).
    fit_range, fit_fraction
        Fit window, see :func:`fit_diffusion`.
    start, stop, step : int, optional
        Frame range passed to ``EinsteinMSD.run``.

    Returns
    -------
    MSDResult
        ``lagtimes`` (n_lags,) [a/U0], ``msd`` (n_lags,) [a^2], ``D`` [a U0],
        ``D_err``, ``msd_type``, ``fit_window``.
    """
    from MDAnalysis.analysis.msd import EinsteinMSD

    from ..io.mdanalysis import MOBILE_SELECTION
    from .structure import is_planar

    u = _universe(source, times)
    select = MOBILE_SELECTION if select is None else select
    ag = u.select_atoms(select)
    if ag.n_atoms == 0:
        raise ValueError(f"selection {select!r} picks no sphere")
    if msd_type == "auto":
        # planar = one y for all selected spheres; look at first, middle and last frame
        # (a single frame can be degenerate, e.g. every walker starting at one point).
        n = u.trajectory.n_frames
        planar = True
        for k in sorted({0, n // 2, n - 1}):
            u.trajectory[k]
            planar &= is_planar(ag.positions)
        u.trajectory[0]
        msd_type = "xz" if planar else "xyz"
    if msd_type.lower() not in _DIMS:
        raise ValueError(f"msd_type must be 'auto' or one of {sorted(_DIMS)}, got {msd_type!r}")
    if fft is None:
        # EinsteinMSD's FFT path needs tidynamics (not a dependency); the windowed
        # O(F^2 N) algorithm gives the same numbers
        import importlib.util
        fft = importlib.util.find_spec("tidynamics") is not None
    m = EinsteinMSD(ag, select="all", msd_type=msd_type, fft=fft)
    m.run(start=start, stop=stop, step=step)
    msd = np.asarray(m.results.timeseries, float)
    lag = getattr(m.results, "delta_t_values", None)
    if lag is None:   # MDAnalysis < 2.9 has no delta_t_values: lag = k * frame interval
        lag = np.arange(len(msd)) * (m.times[1] - m.times[0] if len(m.times) > 1 else 0.0)
    lag = np.asarray(lag, float)
    D, D_err, window = fit_diffusion(lag, msd, _DIMS[msd_type.lower()], fit_range,
                                     fit_fraction)
    return MSDResult(lag, msd, D, D_err, msd_type, window)


def diffusion_coefficient(source, **kwargs):
    """Shortcut: ``einstein_msd(source, **kwargs).D`` (units ``a U0``)."""
    return einstein_msd(source, **kwargs).D


# ----------------------------------------------- the paper's zero-frequency D_p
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

    Uses :func:`einstein_msd` (``MSD = 2 d D t`` fitted between ``fit_fraction`` of the
    largest lag) on an in-memory Universe built from the arrays.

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
        r = einstein_msd(u, msd_type=msd_type, select="all", fft=False,
                         fit_fraction=fit_fraction)
    return float(r.D), float(r.D_err)
