"""Terminal velocities of the full model ``R = (M^inf)^-1 + R_lub`` without dense matrices.

Units: lengths in ``a``, velocities in ``U0``, forces in ``6 pi mu a U0``, resistance in
``6 pi mu a``.

For large 3D beds the dense path (:mod:`.resistance`) needs ``(M^inf)^-1`` — ``O(N^2)``
memory and ``O(N^3)`` time.  Here ``M^inf`` enters only through its product with a
vector (spectral Ewald, :class:`~.spectral_ewald.SpectralEwaldMobility`, ``O(N log N)``)
and ``R_lub`` as a sparse matrix (:func:`~.lubrication.lubrication_sparse`, ``O(N)``).

Formulation
-----------
With ``W = U - u`` the velocities relative to the flow ``u = u^inf e_z``, force balance
``[(M^inf)^-1 + R_lub] W = F`` (paper eqs. A6–A8) multiplied by ``M^inf`` reads

    W + M^inf (R_lub W - F) = 0,

a well-posed mobility form: no inverse of ``M^inf`` appears (Sierou & Brady 2001 solve
the resistance form with nested iterations instead).  The mobile spheres carry the known
force ``F_M = gravity e_z`` and an unknown ``W_M``; the fixed spheres a known
``W_F = U_F - u`` and an unknown force ``F_F``.  The ``3N`` equations in the ``3N``
unknowns ``(W_M, F_F)`` are solved by GMRES (Saad & Schultz 1986), preconditioned with
the same equations at ``M^inf ~ m0 I``:

    (I + m0 R_lub,MM) W_M = r_M,      F_F = R_lub,FM W_M - r_F / m0,

one sparse LU factorization (SuperLU) per solve.  The preconditioned operator is the
identity plus ``M^inf / m0 - I`` on the range of ``R_lub``, whose eigenvalues stay
``O(1)`` however close the spheres are, so the iteration count does not grow with the
lubrication stiffness (``1 / min_gap``).  The stiff modes of ``R_lub`` are the relative
motions of nearly touching pairs, on which the RPY far field has the mobility
``1 - m(2)``: 0.375 along and 0.5625 across the line of centres; ``m0 = 0.5`` sits between
them (on the N = 1000 bed of ``benchmarks/bench_matrix_free.py``, GMRES iterations to
1e-6: 43 at ``m0 = 1``, 34 at 0.6, 38 at 0.5, 37 at 0.4 — flat around the choice).

The result is the dense path's answer to within the spectral Ewald accuracy ``tol`` and
the GMRES tolerance (``tests/test_matrix_free.py``; cost against ``N`` and the dense
path in ``benchmarks/bench_matrix_free.py``).
"""
from __future__ import annotations

import numpy as np

from .lubrication import DEFAULT_CUTOFF, DEFAULT_MIN_GAP, lubrication_sparse
from .spectral_ewald import SpectralEwaldMobility
from .validation import DEFAULT_OVERLAP_TOL, check_cell, check_overlaps, check_positions


def matrix_free_terminal_velocities(positions, cell, fixed, *, flow=0.0, gravity=-1.0,
                                    tol=1e-6, lub_cutoff=DEFAULT_CUTOFF,
                                    min_gap=DEFAULT_MIN_GAP, overlap_tol=DEFAULT_OVERLAP_TOL,
                                    fixed_velocity=None, gmres_tol=1e-8, restart=60,
                                    maxiter=20, operator=None, self_mobility=0.5,
                                    lubrication=True, x0=None):
    """Terminal velocities of eq. (2) with ``R = (M^inf)^-1 + R_lub``, matrix-free.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres [a] in a periodic orthorhombic cell (3D scenes; planar scenes are
        cheaper on the dense 2N path of :mod:`.resistance`).
    cell : array_like, shape (3,)
        Periodic lengths [a].
    fixed : array_like of bool, shape (N,) or None
        Fixed-sphere mask (they hold still against the flow).
    flow : float
        ``u^inf`` along +z [U0].
    gravity : float
        Gravity force along z on each mobile sphere [6 pi mu a U0].
    tol : float
        Spectral Ewald accuracy of ``M^inf`` products.
    lub_cutoff, min_gap, overlap_tol : float
        As for :class:`~.resistance.HydroSettings` [a] (``overlap_tol=None``: not checked).
    fixed_velocity : array_like, shape (3,) or (N_F, 3), optional
        Velocity of the fixed spheres [U0] (default 0).
    gmres_tol : float
        Relative residual ``||b - A x|| / ||b||`` of the GMRES solve.
    restart, maxiter : int
        GMRES restart length and number of restart cycles.
    operator : SpectralEwaldMobility, optional
        An operator built for this cell and ``tol`` (reused along a trajectory).
    self_mobility : float
        ``m0`` of the preconditioner [1/(6 pi mu a)] (see the module docstring).
    lubrication : bool
        Include ``R_lub`` (``False``: the far field only).
    x0 : ndarray, shape (3N,), optional
        Starting guess of the unknowns ``(W_M, F_F)`` — ``info["solution"]`` of an earlier
        solve with the same fixed spheres (a warm start along a trajectory).

    Returns
    -------
    velocities : ndarray, shape (N, 3)
        ``V`` [U0]; fixed spheres carry their prescribed velocity.
    info : dict
        ``iterations`` (GMRES inner iterations), ``fixed_forces`` (``F_F = [R W]_F``,
        shape ``(N_F, 3)`` [6 pi mu a U0]: the force the fixed spheres exert on the fluid,
        i.e. the force their supports exert on them, minus the hydrodynamic force
        ``HydroSolution.forces_at`` reports),
        ``residual`` (the true relative residual ``||b - A x|| / ||b||``),
        ``lubrication_nonzeros`` (stored entries of the sparse ``R_lub``) and ``solution``
        (the unknowns ``(W_M, F_F)``, for ``x0``).

    Raises
    ------
    RuntimeError
        If GMRES does not reach ``gmres_tol``.
    """
    from ..threads import kernel_threads, limit_threads

    pos = check_positions(positions)
    with limit_threads(kernel_threads(3 * pos.shape[0])):
        return _solve(pos, cell, fixed, flow, gravity, tol, lub_cutoff, min_gap, overlap_tol,
                      fixed_velocity, gmres_tol, restart, maxiter, operator, self_mobility,
                      lubrication, x0)


def _solve(pos, cell, fixed, flow, gravity, tol, lub_cutoff, min_gap, overlap_tol,
           fixed_velocity, gmres_tol, restart, maxiter, operator, self_mobility, lubrication,
           x0):
    from scipy.sparse import identity
    from scipy.sparse.linalg import LinearOperator, gmres, splu

    cell = check_cell(cell)
    if cell is None:
        raise ValueError("the matrix-free solve needs a periodic cell (spectral Ewald)")
    n = pos.shape[0]
    fixed = np.zeros(n, bool) if fixed is None else np.asarray(fixed, bool).reshape(n)
    mob = ~fixed
    if not mob.any():
        raise ValueError("all spheres are fixed: there is nothing to move")
    if not (np.isfinite(flow) and np.isfinite(gravity)):
        raise ValueError(f"flow and gravity must be finite, got {flow!r}, {gravity!r}")
    if not (0 < gmres_tol < 1):
        raise ValueError(f"gmres_tol must be in (0, 1), got {gmres_tol!r}")
    op = operator or SpectralEwaldMobility(cell, tol)
    if lubrication:
        lub = lubrication_sparse(pos, cell, cutoff=lub_cutoff, min_gap=min_gap,
                                 overlap_tol=overlap_tol).tocsr()
    else:
        from scipy.sparse import csr_matrix

        if overlap_tol is not None:
            check_overlaps(pos, cell, overlap_tol)
        lub = csr_matrix((3 * n, 3 * n))
    rows_m = (np.flatnonzero(mob)[:, None] * 3 + np.arange(3)).ravel()
    rows_f = (np.flatnonzero(fixed)[:, None] * 3 + np.arange(3)).ravel()
    nm, nf = rows_m.size, rows_f.size

    real_pairs = op.real_space_pairs(pos)  # the spheres stand still during the solve

    def residual(w, f):
        """``W + M (R_lub W - F)`` for full (3N,) vectors."""
        g = lub @ w - f
        return w + op.matvec(pos, g.reshape(n, 3), pairs=real_pairs).ravel()

    def unpack(z):
        w = np.zeros(3 * n)
        f = np.zeros(3 * n)
        w[rows_m] = z[:nm]
        f[rows_f] = z[nm:]
        return w, f

    # the known parts: W_F = U_F - u on the fixed spheres, F_M = gravity on the mobile ones
    w0 = np.zeros((n, 3))
    if nf:
        uf = np.zeros((nf // 3, 3))
        if fixed_velocity is not None:
            uf[:] = np.asarray(fixed_velocity, float)
        w0[fixed] = uf
        w0[fixed, 2] -= flow
    f0 = np.zeros((n, 3))
    f0[mob, 2] = gravity
    rhs = -residual(w0.ravel(), f0.ravel())
    order = np.concatenate([rows_m, rows_f])  # equation rows in the order of the unknowns

    def apply(z):
        w, f = unpack(z)
        return residual(w, f)[order]

    m0 = float(self_mobility)
    lub_mm = lub[rows_m][:, rows_m]
    lub_fm = lub[rows_f][:, rows_m]
    lu = splu((identity(nm, format="csc") + m0 * lub_mm).tocsc())

    def precondition(r):
        wm = lu.solve(r[:nm])
        ff = lub_fm @ wm - r[nm:] / m0
        return np.concatenate([wm, ff])

    count = [0]

    def callback(_):
        count[0] += 1

    a_op = LinearOperator((3 * n, 3 * n), matvec=apply, dtype=float)
    m_op = LinearOperator((3 * n, 3 * n), matvec=precondition, dtype=float)
    if x0 is not None:
        x0 = np.asarray(x0, float).ravel()
        if x0.shape != (3 * n,):
            raise ValueError(f"x0 must have shape ({3 * n},), got {x0.shape}")
    z, info = gmres(a_op, rhs[order], x0=x0, M=m_op, rtol=gmres_tol, atol=0.0,
                    restart=restart, maxiter=maxiter, callback=callback,
                    callback_type="pr_norm")
    # the true residual (GMRES monitors its preconditioned one): one more product
    b = rhs[order]
    true_res = float(np.linalg.norm(b - apply(z)) / max(np.linalg.norm(b), 1e-300))
    if info != 0 or true_res > 10 * gmres_tol:
        raise RuntimeError(f"GMRES did not reach gmres_tol={gmres_tol:g} in {count[0]} "
                           f"iterations (residual {true_res:.2e}); raise maxiter or loosen "
                           "gmres_tol")
    v = np.zeros((n, 3))
    v[mob] = z[:nm].reshape(-1, 3)
    v[mob, 2] += flow
    v[fixed] = w0[fixed]
    v[fixed, 2] += flow
    return v, dict(iterations=count[0], residual=true_res, fixed_forces=z[nm:].reshape(-1, 3),
                   lubrication_nonzeros=int(lub.nnz), solution=z)
