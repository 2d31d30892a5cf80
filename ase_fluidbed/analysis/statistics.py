"""Error estimates and velocity statistics (paper Sec. III B), pure array functions.

What is here
------------
:func:`block_average`
    Mean of a correlated time series with the Flyvbjerg--Petersen blocking error
    (H. Flyvbjerg & H. G. Petersen, J. Chem. Phys. 91, 461 (1989)), the block level
    chosen automatically by the criterion of Lee, Kent, Rios, Needs, PRB 83, 245111 (2011)
    (the rule used by ``pyblock``).
:func:`block_jackknife`
    Delete-one-block jackknife of any function of per-block sums (for nonlinear
    estimators such as ``C4/C2^2``).
:func:`cumulants`
    ``<U_x>``, ``C2``, ``C4`` exactly as written in the paper (Sec. III B, the equations
    for ``C_4(U_x)`` and ``C_2(U_x)``).
:func:`non_gaussian_parameter`
    ``C4/C2^2`` of one velocity component pooled over mobile spheres and frames, with a
    block-jackknife error.
:func:`velocity_distribution`
    The histogram ``P(U_x)`` with Poisson errors.

Units: whatever the input has (velocities in ``U0``; ``C2`` in ``U0^2``, ``C4`` in
``U0^4``; the ratio ``C4/C2^2`` is dimensionless).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


# ----------------------------------------------------------------------- blocking
class BlockAverage(NamedTuple):
    """Result of :func:`block_average`."""

    mean: float
    """Sample mean of the series."""
    error: float
    """Standard error of the mean at the chosen block level (NaN for < 2 samples)."""
    block_size: int
    """Samples per block at the chosen level (1 = samples treated as independent)."""
    converged: bool
    """True if the Lee et al. criterion was met; False means the series is too short
    for its correlation time and ``error`` is the largest estimate over the levels with
    at least 4 blocks (a conservative fallback, likely still an underestimate)."""
    levels: np.ndarray
    """(n_levels, 4) rows ``[block_size, n_blocks, error, error_of_error]``."""


def blocking_levels(x):
    """Flyvbjerg--Petersen blocking transformation of a series.

    At each level the series is replaced by the means of consecutive pairs (an odd last
    sample is dropped) and the standard error of the mean is estimated as if the blocks
    were independent: ``err_k = sqrt(c0_k / (n_k - 1))`` with ``c0_k`` the (1/n) variance
    of the ``n_k`` block means, and its own uncertainty ``err_k / sqrt(2 (n_k - 1))``.

    Parameters
    ----------
    x : array_like, shape (n,)

    Returns
    -------
    ndarray, shape (n_levels, 4)
        Rows ``[block_size, n_blocks, error, error_of_error]``, block sizes 1, 2, 4, ...
        while at least 2 blocks remain.
    """
    x = np.asarray(x, float).ravel()
    rows = []
    size = 1
    while len(x) >= 2:
        n = len(x)
        c0 = np.var(x)
        err = np.sqrt(c0 / (n - 1))
        rows.append((size, n, err, err / np.sqrt(2.0 * (n - 1))))
        m = n // 2
        x = 0.5 * (x[0:2 * m:2] + x[1:2 * m:2])
        size *= 2
    return np.array(rows, float).reshape(-1, 4)


def resolved_from_zero(value, error, n_sigma=2.0):
    """Whether an estimate ``value +- error`` excludes 0 by more than ``n_sigma`` errors.

    A relative difference to an estimate that does not (a settled bed's D_x of
    round-off) is a number without meaning.  False when either is None or not finite.
    """
    if value is None or error is None:
        return False
    value, error = float(value), float(error)
    return bool(np.isfinite(value) and np.isfinite(error) and abs(value) > n_sigma * error)


def block_average(x, min_blocks=4):
    """Mean of a correlated series with its Flyvbjerg--Petersen blocking error.

    The block level is the smallest ``k`` (block size ``B = 2^k``) such that
    ``B^3 > 2 n (err_k / err_0)^4`` (Lee et al. 2011; ``err_k / err_0`` squared
    approximates the statistical inefficiency ``1 + 2 tau_int``, so the rule asks for
    blocks much longer than the correlation time while keeping enough of them).  If no
    level with at least ``min_blocks`` blocks satisfies it, the largest error over those
    levels is returned with ``converged=False``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Time series sampled at equal intervals (e.g. ``E(t)`` over the window).
    min_blocks : int
        Fewest blocks a level may have to be used (default 4).

    Returns
    -------
    BlockAverage
    """
    x = np.asarray(x, float).ravel()
    n = len(x)
    if n == 0:
        return BlockAverage(np.nan, np.nan, 0, False, np.zeros((0, 4)))
    mean = float(np.mean(x))
    if n < 2:
        return BlockAverage(mean, np.nan, 1, False, np.zeros((0, 4)))
    lev = blocking_levels(x)
    err0 = lev[0, 2]
    if not np.isfinite(err0) or err0 == 0.0:
        return BlockAverage(mean, float(err0), 1, True, lev)
    usable = lev[:, 1] >= min_blocks
    if not usable.any():
        usable[0] = True
    for k in range(len(lev)):
        if not usable[k]:
            break
        if lev[k, 0] ** 3 > 2.0 * n * (lev[k, 2] / err0) ** 4:
            return BlockAverage(mean, float(lev[k, 2]), int(lev[k, 0]), True, lev)
    k = int(np.argmax(np.where(usable, lev[:, 2], -np.inf)))
    return BlockAverage(mean, float(lev[k, 2]), int(lev[k, 0]), False, lev)


def block_jackknife(sums, estimator):
    """Delete-one-block jackknife of an estimator built from additive block sums.

    Parameters
    ----------
    sums : ndarray, shape (B, m)
        Per-block additive statistics (e.g. counts and power sums) of ``B`` contiguous
        blocks.
    estimator : callable
        ``estimator(total) -> float`` with ``total`` of shape (m,), the sums over blocks.

    Returns
    -------
    value : float
        ``estimator`` of all blocks.
    error : float
        Jackknife standard error ``sqrt((B-1)/B sum_i (theta_i - theta_bar)^2)``
        (NaN for ``B < 2``).
    """
    sums = np.asarray(sums, float)
    total = sums.sum(axis=0)
    value = float(estimator(total))
    b = len(sums)
    if b < 2:
        return value, float("nan")
    theta = np.array([estimator(total - s) for s in sums], float)
    theta = theta[np.isfinite(theta)]
    if len(theta) < 2:
        return value, float("nan")
    err = np.sqrt((len(theta) - 1) / len(theta) * np.sum((theta - theta.mean()) ** 2))
    return value, float(err)


# --------------------------------------------------------------------- cumulants
def _moments_from_sums(s):
    n = s[0]
    if n <= 0:
        return (np.nan,) * 4
    return s[1] / n, s[2] / n, s[3] / n, s[4] / n


def _c2_c4(m1, m2, m3, m4):
    c2 = m2 - m1 ** 2
    c4 = m4 - 3.0 * m2 ** 2 - 4.0 * m1 * m3 + 12.0 * m1 ** 2 * m2 - 6.0 * m1 ** 4
    return c2, c4


def cumulants(samples):
    """``<U_x>``, ``C2`` and ``C4`` of a sample, with the paper's formulas (Sec. III B).

    ``C4 = <U^4> - 3<U^2>^2 - 4<U><U^3> + 12<U>^2<U^2> - 6<U>^4`` and
    ``C2 = <U^2> - <U>^2``, ``< >`` the plain average over all samples.

    Parameters
    ----------
    samples : array_like, any shape
        Velocity components [U0], pooled.

    Returns
    -------
    mean, C2, C4 : float
        Units ``U0``, ``U0^2``, ``U0^4``.
    """
    x = np.asarray(samples, float).ravel()
    m1, m2, m3, m4 = (np.mean(x ** k) for k in (1, 2, 3, 4))
    c2, c4 = _c2_c4(m1, m2, m3, m4)
    return float(m1), float(c2), float(c4)


class NonGaussian(NamedTuple):
    """Result of :func:`non_gaussian_parameter`."""

    c4c2: float
    """``C4 / C2^2`` (0 Gaussian, 3 two-sided exponential/Laplace)."""
    error: float
    """Delete-one-block jackknife error of ``c4c2``."""
    mean: float
    """``<U_x>`` [U0]."""
    C2: float
    """[U0^2]"""
    C4: float
    """[U0^4]"""
    n_samples: int
    n_blocks: int


def non_gaussian_parameter(velocities, mobile=None, *, component=0, n_blocks=20):
    """Non-Gaussian parameter ``C4/C2^2`` of ``P(U_x)`` (paper Sec. III B, eqs. for
    ``C_4``, ``C_2``; Figs. 12--13) with a block-jackknife error.

    ``< >`` averages over all mobile spheres and all frames given (pass the frames of
    the regular window ``Delta T``).  The error comes from deleting one of ``n_blocks``
    contiguous *time* blocks at a time, which keeps the correlations between spheres and
    between nearby frames inside a block.

    Parameters
    ----------
    velocities : array_like, shape (T, N, 3) or (T, N)
        Velocities [U0] (or one component already selected, shape (T, N)).
    mobile : array_like of bool, shape (N,), optional
        Mobile-sphere mask (default: all).
    component : int
        Cartesian component (0 = x, the paper's ``U_x``) when ``velocities`` is (T, N, 3).
    n_blocks : int
        Time blocks for the jackknife (default 20; fewer if there are fewer frames).

    Returns
    -------
    NonGaussian
    """
    u = np.asarray(velocities, float)
    if u.ndim == 3:
        u = u[..., component]
    if u.ndim != 2:
        raise ValueError(f"velocities must be (T, N, 3) or (T, N), got shape {u.shape}")
    if mobile is not None:
        u = u[:, np.asarray(mobile, bool)]
    t = u.shape[0]
    nb = int(max(1, min(n_blocks, t)))
    edges = np.linspace(0, t, nb + 1).astype(int)
    sums = np.empty((nb, 5))
    for b in range(nb):
        x = u[edges[b]:edges[b + 1]].ravel()
        sums[b] = (x.size, x.sum(), (x ** 2).sum(), (x ** 3).sum(), (x ** 4).sum())

    def ratio(s):
        c2, c4 = _c2_c4(*_moments_from_sums(s))
        return c4 / c2 ** 2 if c2 > 0 else np.nan

    value, err = block_jackknife(sums, ratio)
    moments = _moments_from_sums(sums.sum(axis=0))
    c2, c4 = _c2_c4(*moments)
    return NonGaussian(value, err, float(moments[0]), float(c2), float(c4),
                       int(sums[:, 0].sum()), nb)


# ---------------------------------------------------------------- distribution
class Distribution(NamedTuple):
    """Result of :func:`velocity_distribution`."""

    centers: np.ndarray
    """(bins,) bin centres [U0] (or [sqrt(C2)] when standardized)."""
    density: np.ndarray
    """(bins,) ``P(U_x)``, normalized to unit area."""
    error: np.ndarray
    """(bins,) Poisson error of ``density`` (sqrt(count) / (n width))."""
    edges: np.ndarray
    """(bins + 1,) bin edges."""
    n_samples: int


def velocity_distribution(velocities, mobile=None, *, component=0, bins=60, range=None,
                          standardize=False):
    """Histogram ``P(U_x)`` of one velocity component (paper Sec. III B).

    Parameters
    ----------
    velocities : array_like, shape (T, N, 3) or (T, N)
        Velocities [U0] over the frames to pool (the regular window).
    mobile : array_like of bool, shape (N,), optional
    component : int
        0 = x (the paper's ``U_x``).
    bins : int or array_like
        Number of bins or bin edges.
    range : (float, float), optional
        Histogram range (default: the data range, or +-5 when standardized).
    standardize : bool
        Histogram ``(U_x - <U_x>) / sqrt(C2)`` instead of ``U_x`` (to compare shapes with
        a unit Gaussian).

    Returns
    -------
    Distribution
    """
    u = np.asarray(velocities, float)
    if u.ndim == 3:
        u = u[..., component]
    if mobile is not None:
        u = u[:, np.asarray(mobile, bool)]
    x = u.ravel()
    if standardize:
        sd = x.std()
        x = (x - x.mean()) / (sd if sd > 0 else 1.0)
        if range is None:
            range = (-5.0, 5.0)
    counts, edges = np.histogram(x, bins=bins, range=range)
    width = np.diff(edges)
    n = max(int(x.size), 1)
    dens = counts / (n * width)
    err = np.sqrt(counts) / (n * width)
    return Distribution(0.5 * (edges[1:] + edges[:-1]), dens, err, edges, int(x.size))
