"""Terminal velocities of the full model ``R = (M^inf)^-1 + R_lub`` without dense matrices.

Units: lengths in ``a``, velocities in ``U0``, forces in ``6 pi mu a U0``, resistance in
``6 pi mu a``.  Generalized vectors are interleaved over the ``nc`` components solved:
``(0, 1, 2)`` in 3D, ``(0, 2)`` for planar scenes (all spheres at one ``y``; the ``xy`` and
``yz`` couplings cancel, see :mod:`.resistance`, and ``V_y = 0``).

For large beds the dense path (:mod:`.resistance`) needs ``(M^inf)^-1`` — ``O(N^2)``
memory and ``O(N^3)`` time.  Here ``M^inf`` enters only through its product with a
vector (:class:`~.fast_ewald.FastEwaldMobility`, ``O(N log N)``) and ``R_lub`` as a
sparse matrix (:func:`~.lubrication.lubrication_sparse`, ``O(N)``).

Formulation
-----------
With ``W = U - u`` the velocities relative to the flow ``u = u^inf e_z``, force balance
``[(M^inf)^-1 + R_lub] W = F`` (paper eqs. A6–A8) is, with the far-field force
``lambda = F - R_lub W``, the saddle-point system of Fiore & Swan (J. Fluid Mech. 878,
544, 2019, eq. 2.16) ``M lambda = W``, ``lambda + R_lub W = F``.  Eliminating
``lambda`` leaves the mobility form

    W + M^inf (R_lub W - F) = 0,

no inverse of ``M^inf`` needed.  The mobile spheres carry the known force
``F_M = gravity e_z`` and an unknown ``W_M``; the fixed spheres a known ``W_F = U_F - u``
and an unknown force ``F_F``.  The equations in ``(W_M, F_F)`` are solved by GMRES (Saad &
Schultz 1986) with the preconditioner of the same equations at an approximate mobility
``M~`` and near field ``R~`` (Fiore & Swan 2019, sec. 3.2):

* ``M~ = m0 I + U C U^T``: the self part plus the long-wave part of the reciprocal sum,
  the modes ``|k| < long_wave`` (:func:`long_wave_basis`, rank at most
  :data:`LONG_WAVE_MAX_RANK`).  The long-wave modes of ``M^inf`` have mobilities
  ``~ 1 + 4.5 phi / (k a)^2`` (3D; larger still in a planar layer) that grow like the cell
  side squared; ``R_lub`` does not annihilate a rigid translation of a pair (the two-body
  remainder ``X11 + X12`` is small but nonzero), so without them ``M R_lub`` has large
  eigenvalues on smooth fields and the iterations grow with ``N``;
* ``R~``: in the ``m0`` term the near field pruned to ``prune`` (a sparse Cholesky factor
  of ``R~_MM + I / m0``, :class:`~.near_field.NearFieldFactor`, ordering and symbolic
  factor reused while its pair list is), in the long-wave term the full ``R_lub``;
* the low-rank term is added by Woodbury's identity (``rank`` sparse solves per
  factorization, one ``rank x rank`` LU; :meth:`MatrixFreeSolver._long_wave`);
* ``fixed_block="dense"``: the fixed spheres' own dense Ewald mobility ``M_FF`` instead
  of ``m0 I`` (factored once per trajectory; they never move; the long-wave term then
  covers the mobile spheres only) — measured worse in 3D beds (43 against 38 iterations
  at N = 1000 without the long-wave term), kept as an option.

The stiff modes of ``R_lub`` (relative motion of nearly touching pairs, mobility
``1 - m(2)``: 0.375 along and 0.5625 across the line of centres) are inverted exactly at
``M ~ m0 I``, ``m0 = 0.5``, so the iteration count does not grow with ``1 / min_gap``.
Pairs farther apart than ``prune`` = 2.1 a (gap 0.1 a) are soft enough for GMRES: they
cost no iterations and, kept, fill the factor (:data:`.near_field.DEFAULT_PRUNE`).
Measured (``benchmarks/bench_matrix_free.py``, Ewald tolerance 1e-6, GMRES to 1e-7, the
defaults; ``results/bench_matrix_free*.json``): 3D phi = 0.3, N = 1000 / 2000 / 4000 /
8000 / 16000: 27 / 27 / 30 / 31 / 40 iterations; phi = 0.1: 13 / 15 / 17 and phi = 0.45
(a jittered FCC lattice): 27 / 36 / 43 at N = 1000 / 2000 / 4000; planar beds (area
fraction 0.4) of 1064 / 2128 / 4256 spheres: 24 / 32 / 40 (rank 300; 22 / 28 / 34 at
600).  Without the long-wave term (``M~ = m0 I``) 3D phi = 0.3 took 43 at N = 1000 and
53 at 2000.  Above ~6000 3D spheres the rank cap (100 modes) keeps only
``|k| < 0.44/a`` at N = 10^4 and ``0.37/a`` at 16000, so the band between the cap and
``long_wave`` is left to GMRES, which is where the iterations still grow.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..aliases import MATRIX_FREE_ALIASES, accepts_aliases
from .fast_ewald import FastEwaldMobility
from .lubrication import DEFAULT_CUTOFF, DEFAULT_MIN_GAP, lubrication_sparse
from .near_field import DEFAULT_PRUNE, DEFAULT_SKIN, NearFieldFactor
from .pairs import VerletPairs
from .validation import DEFAULT_OVERLAP_TOL, check_cell, check_overlaps, check_positions

FIXED_BLOCKS = ("dense", "self")
#: Wavenumber [1/a] of the preconditioner's long-wave correction: modes below it have far-field
#: mobilities ``~ 1 + 4.5 phi / k^2`` (3D) that ``m0 I`` misses; the rank grows like ``V k^3``.
DEFAULT_LONG_WAVE = 0.5
#: Largest rank of that correction (the modes of smallest |k| first, two columns each in
#: 3D: the directions transverse to k): it costs ``rank`` sparse solves per factorization.
#: Measured on whole steps at N = 16000 (3D, fast preset): rank 400 / 600 / 800 take
#: 28.0 / 26.4 / 23.8 GMRES iterations and 7.5 / 8.3 / 9.7 s a step; at N = 4000
#: (``benchmarks/bench_knobs.py``) rank 0 / 200 / 400 take 39.8 / 20.8 / 20.4 iterations
#: and 254 / 185 / 191 Cholesky(798) a step, 600 the same as 400 (fewer modes exist).
LONG_WAVE_MAX_RANK = 400
#: The same for planar scenes.  Its set-up costs ``N rank^2``: measured on the wide bed of
#: 4096 + 160 spheres (fast preset, whole steps), rank 600 / 300 / 200 take 26 / 32 / 37
#: GMRES iterations and 2.3 / 1.3 / 1.3 s a step; 3D beds of 4000 and 10^4 spheres step
#: as fast at 600 as at 300 (19 / 19 and 21 / 27 iterations).
LONG_WAVE_MAX_RANK_PLANAR = 300
#: Largest number of fixed-sphere unknowns whose dense mobility the preconditioner factors
#: (5000: a 200 MB matrix, factored once per trajectory); above it ``m0 I`` is used.
FIXED_DENSE_MAX = 5000


def _lu_solve(lu, b):
    from scipy.linalg import lu_solve

    return lu_solve(lu, b, check_finite=False)


def _rows(mask, nc):
    return (np.flatnonzero(mask)[:, None] * nc + np.arange(nc)).ravel()


@dataclass
class _LongWave:
    """The preconditioner's long-wave term (:meth:`MatrixFreeSolver._long_wave`)."""

    trig_m: np.ndarray  # (N_M, 2K) cos / sin of each mode at the mobile spheres
    trig_f: np.ndarray | None  # the same at the fixed spheres, where they join the term
    dirs: np.ndarray  # (2K, nc, d) each column's directions (transverse to k in 3D)
    bu: np.ndarray  # (nc N_M, 2 d K) B^-1 U_M
    c: np.ndarray  # (2 d K, 2 d K) the modes' weights
    lu: tuple  # LU factors of I + C G


def _trig_table(positions, k):
    """``(N, 2K)``: ``cos(k.x)`` and ``sin(k.x)`` of each mode, interleaved per mode."""
    phase = positions @ k.T
    return np.stack([np.cos(phase), np.sin(phase)], axis=-1).reshape(positions.shape[0], -1)


def _basis_t(trig, dirs, z):
    """``U^T z`` for ``z`` of shape ``(nc N,)``; columns ordered (mode, cos/sin, direction).

    ``dirs`` (2K, nc, d): the directions of each trigonometric column (see
    :func:`long_wave_modes`), so ``U[(i, a), (j, q)] = trig[i, j] dirs[j, a, q]``.
    """
    a = trig.T @ z.reshape(-1, dirs.shape[1])
    return np.einsum("ja,jaq->jq", a, dirs).ravel()


def _basis(trig, dirs, t):
    """``U t`` for ``t`` of shape ``(2 d K,)``, as ``(nc N,)``."""
    return (trig @ np.einsum("jaq,jq->ja", dirs, t.reshape(dirs.shape[0], -1))).ravel()


def _basis_matrix(trig, dirs):
    """The dense ``U``, shape ``(nc N, 2 d K)`` (rows interleaved over components)."""
    n, m = trig.shape
    nc, d = dirs.shape[1:]
    # Fortran order: the sparse solvers take it without a copy (CHOLMOD's 600-column solve
    # at N = 16000: 0.53 s from C order, 0.40 s from Fortran order)
    u = np.zeros((n * nc, m * d), order="F")
    for a in range(nc):
        for q in range(d):
            u[a::nc, q::d] = trig * dirs[:, a, q]
    return u


class MatrixFreeSolver:
    """Matrix-free terminal velocities along a trajectory (one cell, one set of knobs).

    Parameters
    ----------
    cell : array_like, shape (3,)
        Periodic lengths [a].
    components : tuple of int
        ``(0, 1, 2)`` or ``(0, 2)`` (planar scenes).
    ewald_tol : float
        Ewald accuracy of the ``M^inf`` products (and of ``M_FF``) [1/(6 pi mu a)].
        ``tol``: accepted alias of ``ewald_tol``.
    n : int
        Number of spheres (balances the Ewald splitting).
    lubrication : bool
        Include ``R_lub``.
    lub_cutoff, min_gap : float
        Lubrication range and smallest gap [a] (:mod:`.lubrication`).
    backend : str
        NUFFT backend of the far field (:mod:`.nufft`).
    prune : float
        Range [a] of the preconditioner's near field.
    self_mobility : float
        ``m0`` [1/(6 pi mu a)].
    factor_method : "auto" | "cholmod" | "splu"
        Sparse factorization of the preconditioner (:class:`~.near_field.NearFieldFactor`).
    fixed_block : "dense" | "self"
        The preconditioner's mobility of the fixed spheres: their dense ``M^inf_FF`` (up to
        :data:`FIXED_DENSE_MAX` unknowns) or ``m0 I``.
    solve_rtol : float
        Relative residual ``||b - A x|| / ||b||`` (dimensionless) at which GMRES stops.
        ``gmres_tol``: accepted alias of ``solve_rtol``.
    restart, maxiter : int
        GMRES restart length and number of restart cycles.
    pair_skin : float
        Verlet skin [a] of the lubrication pair list.
    prune_skin : float
        Verlet skin [a] of the preconditioner's pair list (its candidates are all factored,
        so it is kept narrow; :data:`.near_field.DEFAULT_SKIN`).
    long_wave : float
        Wavenumber [1/a] below which the reciprocal-space part of ``M^inf`` enters the
        preconditioner's ``M~_MM`` exactly (a low-rank term, by Woodbury's identity with the
        sparse factor; :func:`long_wave_basis`); 0: ``M~_MM = m0 I`` only.

    Attributes
    ----------
    ewald_tol, solve_rtol : float
        As given (``tol``, ``gmres_tol``: their read-only aliases).
    """

    @accepts_aliases({k: MATRIX_FREE_ALIASES[k] for k in ("tol", "gmres_tol")},
                     "MatrixFreeSolver")
    def __init__(self, cell, *, components=(0, 1, 2), ewald_tol=1e-6, n=1000, lubrication=True,
                 lub_cutoff=DEFAULT_CUTOFF, min_gap=DEFAULT_MIN_GAP, backend="auto",
                 prune=DEFAULT_PRUNE, self_mobility=0.5, factor_method="auto",
                 fixed_block="self", solve_rtol=1e-8, restart=60, maxiter=20, pair_skin=0.5,
                 nthreads=1, long_wave=DEFAULT_LONG_WAVE, prune_skin=DEFAULT_SKIN):
        cell = check_cell(cell)
        if cell is None:
            raise ValueError("the matrix-free solve needs a periodic cell (spectral Ewald)")
        if not (0 < solve_rtol < 1):
            raise ValueError(f"solve_rtol (alias gmres_tol) must be in (0, 1), got "
                             f"{solve_rtol!r}")
        if fixed_block not in FIXED_BLOCKS:
            raise ValueError(f"fixed_block must be one of {FIXED_BLOCKS}, got {fixed_block!r}")
        if not self_mobility > 0:
            raise ValueError(f"self_mobility must be positive, got {self_mobility!r}")
        self.cell = cell
        self.components = tuple(components)
        self.nc = len(self.components)
        self.ewald_tol = float(ewald_tol)
        self.lubrication = bool(lubrication)
        self.lub_cutoff, self.min_gap = float(lub_cutoff), float(min_gap)
        self.m0 = float(self_mobility)
        self.long_wave = float(long_wave)
        self.fixed_block = fixed_block
        self.solve_rtol, self.restart, self.maxiter = float(solve_rtol), int(restart), int(maxiter)
        self.operator = FastEwaldMobility(cell, ewald_tol, components=self.components,
                                          backend=backend, n=n, nthreads=nthreads)
        self.lub_pairs = VerletPairs(self.lub_cutoff, pair_skin)
        self.near_field = NearFieldFactor(min(prune, self.lub_cutoff), 1.0 / self.m0,
                                          min_gap=self.min_gap, components=self.components,
                                          method=factor_method, skin=prune_skin)
        self._ff = self._ff_key = None

    @property
    def tol(self):
        """Accepted alias of ``ewald_tol`` (read-only)."""
        return self.ewald_tol

    @property
    def gmres_tol(self):
        """Accepted alias of ``solve_rtol`` (read-only)."""
        return self.solve_rtol

    def _lubrication(self, pos, overlap_tol):
        n = pos.shape[0] * self.nc
        if not self.lubrication:
            from scipy.sparse import csr_matrix

            if overlap_tol is not None:
                check_overlaps(pos, self.cell, overlap_tol)
            return csr_matrix((n, n))
        return lubrication_sparse(pos, self.cell, cutoff=self.lub_cutoff, min_gap=self.min_gap,
                                  components=self.components, overlap_tol=overlap_tol,
                                  pairs=self.lub_pairs)

    def _fixed_solver(self, pos, fixed):
        """``r_F -> (M~_FF)^-1 r_F`` for the fixed spheres (dense factor, cached)."""
        nf = int(fixed.sum()) * self.nc
        if self.fixed_block == "self" or nf > FIXED_DENSE_MAX:
            return lambda r: r / self.m0
        from scipy.linalg import cho_factor, cho_solve

        from .ewald import periodic_mobility

        pf = np.ascontiguousarray(pos[fixed])
        key = (pf.tobytes(), self.ewald_tol)
        if self._ff_key != key:
            m = periodic_mobility(pf, self.cell, tol=self.ewald_tol, components=self.components)
            self._ff = cho_factor(m, lower=True, check_finite=False)
            self._ff_key = key
        return lambda r: cho_solve(self._ff, r, check_finite=False)

    @accepts_aliases({"overlap_tol": "max_input_overlap"}, "MatrixFreeSolver.solve")
    def solve(self, positions, fixed, *, flow=0.0, gravity=-1.0, fixed_velocity=None,
              max_input_overlap=DEFAULT_OVERLAP_TOL, x0=None):
        """Terminal velocities at ``positions``; see :func:`matrix_free_terminal_velocities`
        (``overlap_tol``: accepted alias of ``max_input_overlap``)."""
        pos = check_positions(positions)
        n, nc = pos.shape[0], self.nc
        fixed = np.zeros(n, bool) if fixed is None else np.asarray(fixed, bool).reshape(n)
        mob = ~fixed
        if not mob.any():
            raise ValueError("all spheres are fixed: there is nothing to move")
        if not (np.isfinite(flow) and np.isfinite(gravity)):
            raise ValueError(f"flow and gravity must be finite, got {flow!r}, {gravity!r}")
        lub = self._lubrication(pos, max_input_overlap).tocsr()
        self.operator.ensure_bound(pos)  # real-space pairs and NUFFT points, once per solve
        rows_m, rows_f = _rows(mob, nc), _rows(fixed, nc)
        nm = rows_m.size
        zc = self.components.index(2)
        op = self.operator

        def residual(w, f):
            """``W + M (R_lub W - F)`` for full ``(nc N,)`` vectors."""
            return w + op.apply((lub @ w - f).reshape(n, nc)).ravel()

        order = np.concatenate([rows_m, rows_f])

        def apply(z):
            w = np.zeros(nc * n)
            f = np.zeros(nc * n)
            w[rows_m] = z[:nm]
            f[rows_f] = z[nm:]
            return residual(w, f)[order]

        w0 = np.zeros((n, nc))
        if fixed.any():
            uf = np.zeros((int(fixed.sum()), 3))
            if fixed_velocity is not None:
                uf[:] = np.asarray(fixed_velocity, float)
            w0[fixed] = uf[:, list(self.components)]
            w0[fixed, zc] -= flow
        f0 = np.zeros((n, nc))
        f0[mob, zc] = gravity
        b = -residual(w0.ravel(), f0.ravel())[order]
        z, its = self._gmres(apply, b, self._preconditioner(pos, fixed, lub, rows_m, rows_f),
                             x0, n)
        v = np.zeros((n, 3))
        comps = list(self.components)
        v[np.ix_(np.flatnonzero(mob), comps)] = z[:nm].reshape(-1, nc)
        v[np.ix_(np.flatnonzero(fixed), comps)] = w0[fixed]
        v[:, 2] += flow
        if fixed.any() and fixed_velocity is not None:
            v[fixed] = np.broadcast_to(np.asarray(fixed_velocity, float), v[fixed].shape)
        its["fixed_forces"] = z[nm:].reshape(-1, nc)
        its["lubrication_nonzeros"] = int(lub.nnz)
        its["solution"] = z
        return v, its

    def _preconditioner(self, pos, fixed, lub, rows_m, rows_f):
        """``r -> z``: the equations at ``M~ = m0 I (+ M_FF) + U C U^T``, ``R~`` (module doc)."""
        nm = rows_m.size
        mob = ~fixed
        if self.lubrication:
            self.near_field.factor(pos, self.cell, mob)
            def bsolve(r):
                x = self.near_field.solve(r)  # a new array: scaled in place (600 columns
                x *= 1.0 / self.m0  # at N = 16000 are 230 MB)
                return x
        else:
            bsolve = lambda r: r  # noqa: E731
        fsolve = self._fixed_solver(pos, fixed) if rows_f.size else None
        lub_mm, lub_fm = lub[rows_m][:, rows_m], lub[rows_f][:, rows_m]
        lw = self._long_wave(pos, fixed, lub_mm, bsolve, fsolve)

        def precondition(r):
            rm, rf = r[:nm], r[nm:]
            y = bsolve(rm)
            if lw is None:
                wm, gf = y, (fsolve(rf) if rf.size else rf)
            else:
                rhs = _basis_t(lw.trig_m, lw.dirs, lub_mm @ y)
                if lw.trig_f is not None:
                    rhs += _basis_t(lw.trig_f, lw.dirs, rf) / self.m0
                t = _lu_solve(lw.lu, lw.c @ rhs)
                wm = y - lw.bu @ t
                if lw.trig_f is not None:
                    gf = (rf - _basis(lw.trig_f, lw.dirs, t)) / self.m0
                else:
                    gf = fsolve(rf) if rf.size else rf
            return np.concatenate([wm, lub_fm @ wm - gf]) if rf.size else wm

        return precondition

    def _long_wave(self, pos, fixed, lub_mm, bsolve, fsolve):
        """Woodbury factors of the long-wave term ``U C U^T`` of ``M~`` (None if off).

        With ``t = C U^T (R W - F)`` the preconditioner's equations read
        ``(I + m0 R~_MM) W_M = r_M - U_M t``, ``M~_FF g_F = r_F - U_F t`` (``g_F = R_FM W_M -
        F_F``), closed by the ``rank x rank`` system ``(I + C G) t = C (U_M^T R B^-1 r_M +
        U_F^T M~_FF^-1 r_F)``, ``G = U_M^T R B^-1 U_M + U_F^T M~_FF^-1 U_F``.  The fixed rows
        join only with ``fixed_block="self"`` (a dense ``M_FF`` has its long waves already;
        ``"dense"`` above :data:`FIXED_DENSE_MAX` falls back to ``m0 I`` without them).

        ``U`` is never stored: a column is one mode's ``cos`` or ``sin`` times a direction
        (two transverse to ``k`` in 3D, where the weight ``I - khat khat`` has rank 2;
        :func:`long_wave_modes`), so ``U^T z`` and ``U t`` are products with the ``(N, 2K)``
        trigonometric table, and ``R_MM U`` costs one sparse product per component with that
        table.  Only ``B^-1 U_M`` is a dense ``(nc N_M, rank)`` array.
        """
        if self.long_wave <= 0:
            return None
        from scipy.linalg import lu_factor

        p = self.operator.params
        k, dirs, c = long_wave_modes(p.cell, p.xi, self.long_wave, self.components)
        if not k.shape[0]:
            return None
        nc, mob = self.nc, ~fixed
        dirs = np.repeat(dirs, 2, axis=0)  # the cos and the sin column of each mode
        trig_m = _trig_table(pos[mob], k)
        self_ff = fsolve is not None and self.fixed_block == "self"
        trig_f = _trig_table(pos[fixed], k) if self_ff else None
        bu = bsolve(_basis_matrix(trig_m, dirs))
        # G in single precision: it only shapes the preconditioner, whose LU stays a fixed
        # linear map, so GMRES's answer is unchanged; the products take half the memory
        # traffic (measured at N = 16000, rank 600: R U 0.40 -> 0.13 s, U^T R B^-1 U 0.80 ->
        # 0.42 s).  G's relative error is 5e-7 in a bed without near contacts; the stiff
        # parts of R U and B^-1 U cancel only to ~6e-8 / gap, so at gaps of 1e-6 a the
        # LU of I + C G is off by ~7e-4: a slightly weaker preconditioner, the same answer
        trig32, dirs32 = trig_m.astype(np.float32), dirs.astype(np.float32)
        ru = np.zeros((trig_m.shape[0] * nc,) + dirs.shape[::2], np.float32)
        for a in range(nc):  # R_MM U: the component-a part of a column meets R's a-th columns
            ru += (lub_mm[:, a::nc].astype(np.float32) @ trig32)[:, :, None] * dirs32[:, a]
        # U_M^T R_MM B^-1 U_M (R symmetric)
        g = (ru.reshape(ru.shape[0], -1).T @ bu.astype(np.float32)).astype(float)
        if trig_f is not None:  # U_F^T U_F: cos/sin overlaps times direction overlaps
            g += np.einsum("jk,jaq,kar->jqkr", trig_f.T @ trig_f, dirs, dirs).reshape(
                g.shape) / self.m0
        return _LongWave(trig_m, trig_f, dirs, bu, c,
                         lu_factor(np.eye(g.shape[0]) + c @ g, check_finite=False))

    def _gmres(self, apply, b, precondition, x0, n):
        from scipy.sparse.linalg import LinearOperator, gmres

        size = b.size
        count = [0]

        def callback(_):
            count[0] += 1

        a_op = LinearOperator((size, size), matvec=apply, dtype=float)
        m_op = LinearOperator((size, size), matvec=precondition, dtype=float)
        if x0 is not None:
            x0 = np.asarray(x0, float).ravel()
            if x0.shape != (size,):
                raise ValueError(f"x0 must have shape ({size},), got {x0.shape}")
        z, info = gmres(a_op, b, x0=x0, M=m_op, rtol=self.solve_rtol, atol=0.0,
                        restart=self.restart, maxiter=self.maxiter, callback=callback,
                        callback_type="pr_norm")
        # the true residual (GMRES monitors its preconditioned one): one more product
        true_res = float(np.linalg.norm(b - apply(z)) / max(np.linalg.norm(b), 1e-300))
        if info != 0 or true_res > 10 * self.solve_rtol:
            raise RuntimeError(f"GMRES did not reach solve_rtol={self.solve_rtol:g} in "
                               f"{count[0]} iterations (residual {true_res:.2e}); raise "
                               "maxiter or loosen solve_rtol")
        return z, dict(iterations=count[0], residual=true_res)


def long_wave_basis(positions, cell, xi, k_max, components=(0, 1, 2)):
    """Low-rank long-wave part of the reciprocal Ewald sum, ``M_lw = U C U^T``.

    ``M_lw = sum_{0 < |k| < k_max} m(k) (I - khat khat) e^{i k (x_i - x_j)}`` (Beenakker 1986
    eq. 7; planar: the ``k_y``-summed multiplier of :func:`.fast_ewald.planar_multiplier` on
    the in-plane modes ``k != 0``; the uniform in-plane ``k = 0`` term of the ``k_y != 0``
    modes is left out), written over the half space as ``2 m(k) (I - khat khat)
    [cos_i cos_j + sin_i sin_j]``.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Centres [a].
    cell : tuple of float
        Periodic lengths [a].
    xi : float
        Ewald splitting parameter [1/a].
    k_max : float
        Largest wavenumber kept [1/a] (at most :data:`LONG_WAVE_MAX_RANK` columns, planar
        :data:`LONG_WAVE_MAX_RANK_PLANAR`, the smallest ``|k|`` first).
    components : tuple of int

    Returns
    -------
    u : ndarray, shape (nc N, 2 d K)
        Columns ``cos(k.x) e`` and ``sin(k.x) e`` for the ``d`` directions ``e`` of each
        mode (:func:`long_wave_modes`; interleaved rows).
    c : ndarray, shape (2 d K, 2 d K)
        Block-diagonal weights [1/(6 pi mu a)].
    """
    k, dirs, c = long_wave_modes(cell, xi, k_max, components)
    trig = _trig_table(np.asarray(positions, float), k)
    return _basis_matrix(trig, np.repeat(dirs, 2, axis=0)), c


def long_wave_modes(cell, xi, k_max, components=(0, 1, 2)):
    """The modes of :func:`long_wave_basis` and their weights (no positions needed).

    Parameters
    ----------
    cell : tuple of float
        Periodic lengths [a].
    xi : float
        Ewald splitting parameter [1/a].
    k_max : float
        Largest wavenumber kept [1/a].
    components : tuple of int

    Returns
    -------
    k : ndarray, shape (K, 3)
        Half-space wavevectors [1/a], smallest ``|k|`` first (at most ``cap / (2 d)``).
    dirs : ndarray, shape (K, nc, d)
        Orthonormal directions spanning each mode's weight: in 3D the two transverse to
        ``k`` (``d = 2``; the weight ``m(k) (I - khat khat)`` has no longitudinal part, so a
        Cartesian basis would spend a third of the rank on nothing), planar the
        Cartesian ``x, z`` (the ``k_y``-summed multiplier has full rank).
    c : ndarray, shape (2 d K, 2 d K)
        Block-diagonal weights [1/(6 pi mu a)], ordered (mode, cos/sin, direction).
    """
    from scipy.linalg import block_diag

    from .ewald import _kvectors, reciprocal_weight

    comps = list(components)
    nc = len(comps)
    d = 2
    lengths = np.asarray(cell, float)
    k = _kvectors(tuple(map(float, lengths)), float(k_max))
    if nc == 2:
        k = k[k[:, 1] == 0.0]
    cap = LONG_WAVE_MAX_RANK_PLANAR if nc == 2 else LONG_WAVE_MAX_RANK
    k = k[np.argsort(np.einsum("ij,ij->i", k, k), kind="stable")][:cap // (2 * d)]
    if not k.shape[0]:
        return np.zeros((0, 3)), np.zeros((0, nc, d)), np.zeros((0, 0))
    volume = float(np.prod(lengths))
    if nc == 2:  # the k_y-summed multiplier at each in-plane mode
        q_max = int(k_max * lengths[1] / (2 * np.pi)) + 8
        kk = k[:, None, :] + (2 * np.pi / lengths[1]) * np.arange(-q_max, q_max + 1)[
            None, :, None] * np.array([0.0, 1.0, 0.0])
        dirs = np.broadcast_to(np.eye(2), (k.shape[0], 2, 2)).copy()
    else:
        kk = k[:, None, :]
        dirs = _transverse(k)
    k2 = np.einsum("kqi,kqi->kq", kk, kk)
    proj = np.eye(3) - kk[..., :, None] * kk[..., None, :] / k2[..., None, None]
    w = np.einsum("kq,kqab->kab", reciprocal_weight(k2, xi, volume),
                  proj[..., comps, :][..., :, comps])
    w = np.einsum("kaq,kab,kbr->kqr", dirs, w, dirs)
    # the cos and the sin block of each mode, each 2 m(k) (I - khat khat) on its directions
    return k, dirs, block_diag(*np.repeat(2.0 * w, 2, axis=0))


def _transverse(k):
    """``(K, 3, 2)``: two orthonormal vectors perpendicular to each ``k``."""
    khat = k / np.linalg.norm(k, axis=1, keepdims=True)
    # the Cartesian axis least aligned with k, crossed with k: never degenerate
    ref = np.eye(3)[np.argmin(np.abs(khat), axis=1)]
    e1 = np.cross(khat, ref)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return np.stack([e1, np.cross(khat, e1)], axis=-1)


@accepts_aliases(MATRIX_FREE_ALIASES, "matrix_free_terminal_velocities")
def matrix_free_terminal_velocities(positions, cell, fixed, *, flow=0.0, gravity=-1.0,
                                    ewald_tol=1e-6, lub_cutoff=DEFAULT_CUTOFF,
                                    min_gap=DEFAULT_MIN_GAP,
                                    max_input_overlap=DEFAULT_OVERLAP_TOL,
                                    fixed_velocity=None, solve_rtol=1e-8, lubrication=True,
                                    x0=None, planar=False, solver=None, **knobs):
    """Terminal velocities of eq. (2) with ``R = (M^inf)^-1 + R_lub``, matrix-free.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres [a] in a periodic orthorhombic cell.
    cell : array_like, shape (3,)
        Periodic lengths [a].
    fixed : array_like of bool, shape (N,) or None
        Fixed-sphere mask (they hold still against the flow).
    flow : float
        ``u^inf`` along +z [U0].
    gravity : float
        Gravity force along z on each mobile sphere [6 pi mu a U0].
    ewald_tol : float
        Ewald accuracy of the ``M^inf`` products [1/(6 pi mu a)].  ``tol``: accepted
        alias of ``ewald_tol``.
    lub_cutoff, min_gap, max_input_overlap : float
        As for :class:`~.resistance.HydroSettings` [a] (``max_input_overlap=None``: not
        checked).  ``overlap_tol``: accepted alias of ``max_input_overlap``.
    fixed_velocity : array_like, shape (3,) or (N_F, 3), optional
        Velocity of the fixed spheres [U0] (default 0).
    solve_rtol : float
        Relative residual (dimensionless) at which GMRES stops.  ``gmres_tol``: accepted
        alias of ``solve_rtol``.
    lubrication : bool
        Include ``R_lub`` (``False``: the far field only).
    x0 : ndarray, optional
        Starting guess of the unknowns ``(W_M, F_F)`` — ``info["solution"]`` of an earlier
        solve with the same fixed spheres (a warm start along a trajectory).
    planar : bool
        Solve the ``(x, z)`` problem of a planar scene (``2N`` unknowns, 2D transforms).
    solver : MatrixFreeSolver, optional
        A solver built for this cell and these knobs (reused along a trajectory); the
        knobs above other than ``flow``, ``gravity``, ``fixed_velocity``,
        ``max_input_overlap`` and ``x0`` are then its own.
    **knobs
        Further :class:`MatrixFreeSolver` parameters (``backend``, ``prune``,
        ``self_mobility``, ``factor_method``, ``fixed_block``, ``restart``, ``maxiter``).

    Returns
    -------
    velocities : ndarray, shape (N, 3)
        ``V`` [U0]; fixed spheres carry their prescribed velocity (``V_y = 0`` if planar).
    info : dict
        ``iterations`` (GMRES inner iterations), ``residual`` (the true relative
        residual), ``fixed_forces`` (``F_F = [R W]_F``, shape ``(N_F, nc)``
        [6 pi mu a U0]: the force the fixed spheres exert on the fluid, minus the
        hydrodynamic force ``HydroSolution.forces_at`` reports), ``lubrication_nonzeros``
        and ``solution`` (the unknowns, for ``x0``).

    Raises
    ------
    RuntimeError
        If GMRES does not reach ``solve_rtol``.
    """
    from ..threads import kernel_threads, limit_threads

    pos = check_positions(positions)
    if solver is None:
        solver = MatrixFreeSolver(cell, components=(0, 2) if planar else (0, 1, 2),
                                  ewald_tol=ewald_tol, n=pos.shape[0], lubrication=lubrication,
                                  lub_cutoff=lub_cutoff, min_gap=min_gap,
                                  solve_rtol=solve_rtol, **knobs)
    elif knobs:
        raise TypeError(f"{sorted(knobs)} are the solver's own; build the solver with them")
    with limit_threads(kernel_threads(len(solver.components) * pos.shape[0])):
        return solver.solve(pos, fixed, flow=flow, gravity=gravity,
                            fixed_velocity=fixed_velocity, max_input_overlap=max_input_overlap,
                            x0=x0)
