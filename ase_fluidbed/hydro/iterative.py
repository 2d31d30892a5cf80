"""Preconditioned conjugate gradients with a stale Cholesky factor as preconditioner.

Along a trajectory the mobile-sphere resistance ``R_MM`` changes a little from step to
step: the far field ``(M^inf)^-1`` smoothly, the lubrication ``R_lub`` sharply but only in
the few pairs whose gaps changed much.  The Cholesky factor of an earlier ``R_MM`` is
then an excellent preconditioner: ``P^-1 R_MM`` is the identity plus a perturbation of
low effective rank, so conjugate gradients (Hestenes & Stiefel 1952; Saad 2003, Alg. 9.1)
converges in a few iterations, each one dense matrix–vector product and two triangular
solves — ``O(n^2)`` against the ``O(n^3 / 3)`` of a fresh factorization.
"""
from __future__ import annotations

import numba as nb
import numpy as np
from scipy.linalg import lapack


@nb.njit(cache=True)
def mirror_upper(a):
    """Copy the upper triangle of the square matrix ``a`` onto its lower one, in place.

    For the triangle-only outputs of LAPACK (``potri``) and of the planar far-field table.
    """
    n = a.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            a[j, i] = a[i, j]


PRECISIONS = ("double", "single")
"""Arithmetic of a factorization (LAPACK ``dpotrf`` / ``spotrf``)."""


def cholesky_factor(a, precision="double"):
    """Upper Cholesky factor ``U`` (``a = U^T U``) of an SPD matrix, shape ``(n, n)``.

    Reads the upper triangle of ``a`` (LAPACK ``potrf``).  ``precision="single"``
    factorizes a float32 copy (``spotrf``, ~1.8x faster at n ~ 500 here): good enough as
    a preconditioner, where only the iteration count depends on it, as long as
    ``cond(a) * 6e-8 << 1``.  Raises ``numpy.linalg.LinAlgError`` when ``a`` is not
    positive definite (in that precision).

    The factorization runs as the *lower* ``L L^T`` of the column-major copy of ``a^T``
    (the same numbers: ``a``'s upper triangle) and returns ``U = L^T`` as a row-major view:
    OpenBLAS's lower column-major ``potrf`` is ~1.4x faster than the upper one on the
    row-major array at n = 512 (1.5 against 2.1 ms double, 0.85 against 1.7 ms single,
    ``benchmarks/bench_performance.py`` machine), and the copy into column-major order is
    the one ``potrf`` makes of a row-major input anyway.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    dtype = np.float32 if precision == "single" else np.float64
    lt = np.array(np.asarray(a).T, dtype=dtype, order="F")
    potrf = lapack.spotrf if precision == "single" else lapack.dpotrf
    low, info = potrf(lt, lower=1, clean=0, overwrite_a=1)
    if info != 0:
        raise np.linalg.LinAlgError(
            f"matrix is not positive definite ({precision} precision potrf info = {info})")
    return low.T


def cholesky_solve(u, b):
    """Solve ``U^T U x = b`` for the factor of :func:`cholesky_factor`; ``b`` shape ``(n,)``.

    Solves in the factor's precision; returns float64.  ``u.T`` is handed to LAPACK as the
    lower factor, which is column-major (no copy) for the factors of :func:`cholesky_factor`.
    """
    if u.dtype == np.float32:
        x, info = lapack.spotrs(u.T, np.asarray(b, np.float32), lower=1)
        x = x.astype(np.float64)
    else:
        x, info = lapack.dpotrs(u.T, b, lower=1)
    if info != 0:  # pragma: no cover - only for malformed arguments
        raise ValueError(f"LAPACK potrs failed (info = {info})")
    return x


def preconditioned_cg(a, b, factor, *, x0=None, rtol=1e-8, maxiter=50):
    """Conjugate gradients for the SPD system ``a x = b``, preconditioned by ``factor``.

    Parameters
    ----------
    a : ndarray, shape (n, n)
        Symmetric positive-definite matrix (here ``R_MM`` [6 pi mu a]).
    b : ndarray, shape (n,)
        Right-hand side (force [6 pi mu a U0]).
    factor : ndarray, shape (n, n)
        Upper Cholesky factor of an SPD approximation of ``a`` (:func:`cholesky_factor`).
    x0 : ndarray, shape (n,), optional
        Starting guess (the previous step's solution); zero if None.
    rtol : float
        Stop when ``||b - a x||_2 <= rtol ||b||_2``.
    maxiter : int
        Largest number of iterations.

    Returns
    -------
    x : ndarray, shape (n,)
        The last iterate.
    iterations : int
        Iterations done (0 when ``x0`` already met ``rtol``).
    converged : bool
        Whether ``rtol`` was met.
    """
    b = np.asarray(b, float)
    b_norm = float(np.linalg.norm(b))
    if b_norm == 0.0:
        return np.zeros_like(b), 0, True
    x = np.zeros_like(b) if x0 is None else np.array(x0, float, copy=True)
    goal = rtol * b_norm
    r = b - a @ x if x0 is not None else b.copy()
    if np.linalg.norm(r) <= goal:
        return x, 0, True
    z = cholesky_solve(factor, r)
    p = z.copy()
    rz = float(r @ z)
    for k in range(1, maxiter + 1):
        ap = a @ p
        pap = float(p @ ap)
        if not pap > 0.0:
            # a is not SPD along p (or p vanished): stop and let the caller refactor
            return x, k, False
        alpha = rz / pap
        x += alpha * p
        r -= alpha * ap
        if np.linalg.norm(r) <= goal:
            return x, k, True
        z = cholesky_solve(factor, r)
        rz_new = float(r @ z)
        p *= rz_new / rz
        p += z
        rz = rz_new
    return x, maxiter, False
