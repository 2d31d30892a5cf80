"""Stokesian resistance ``R = (M^inf)^-1 + R_lub`` and terminal velocities (paper eqs. 2, A6–A8).

Units: lengths in ``a``, velocities in ``U0``, forces in ``6 pi mu a U0`` (gravity is
``-1`` along z), resistance in ``6 pi mu a``.  Generalized vectors are interleaved
``(x1, y1, z1, x2, ...)``.

Planar scenes
-------------
When every sphere has the same ``y`` in an orthorhombic (or unbounded) domain, each
lattice image at ``+n_y Ly`` has a mirror at ``-n_y Ly`` and each wavevector ``k_y`` one
at ``-k_y``, so all ``xy`` and ``yz`` couplings of ``M^inf`` and of ``R_lub`` cancel
exactly: the ``(x, z)`` problem decouples from ``y``.  Gravity and the flow have no ``y``
component, so the terminal velocities have ``V_y = 0`` and only the ``2N``-unknown
``(x, z)`` system is built and solved (``(2/3)^3 ~ 0.3`` of the dense cost).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ..aliases import accepts_aliases
from .ewald import free_space_mobility, periodic_mobility
from .planar_table import planar_periodic_mobility
from .iterative import (PRECISIONS, cholesky_factor, cholesky_solve, mirror_upper,
                        preconditioned_cg)
from .lubrication import lubrication_matrix
from .pairs import VerletPairs, max_displacement
from .dense_limits import MATRIX_FREE_GMRES_TOL, check_dense_fits
from .validation import check_cell, check_overlaps, check_positions
from .settings import HydroSettings, _components, far_field_method, is_planar, table_spacing_for

def _mobility(pos, cell, tol, xi, comps, settings=None, upper_only=False):
    method = "ewald" if settings is None else far_field_method(cell, comps, settings)
    if cell is None:
        if xi is not None:
            raise ValueError("xi (the Ewald splitting) needs a periodic cell; this scene has none")
        return free_space_mobility(pos, components=comps)
    if method == "table":
        spacing = settings.table_spacing or table_spacing_for(settings.ewald_tol)
        return planar_periodic_mobility(pos, cell, tol=tol, spacing=spacing,
                                        upper_only=upper_only)
    return periodic_mobility(pos, cell, tol=tol, xi=xi, components=comps)


def _spd_inverse(a, what, dtype=None):
    """Inverse of an SPD matrix via Cholesky (LAPACK potrf/potri in ``dtype``, default ``a``'s).

    Reads ``a``'s upper triangle; returns a float64 array.  As in
    :func:`~ase_fluidbed.hydro.iterative.cholesky_factor`, LAPACK works on the lower
    triangle of the column-major ``a^T`` (4.2 -> 3.7 ms for the paper bed's 532 x 532
    single-precision inversion).
    """
    lt = np.array(a.T, dtype=dtype, order="F")
    potrf, potri = lapack.get_lapack_funcs(("potrf", "potri"), (lt,))
    c, info = potrf(lt, lower=1, overwrite_a=1, clean=0)
    if info != 0:
        raise np.linalg.LinAlgError(
            f"{what} is not positive definite (Cholesky failed at column {info}); "
            "overlapping spheres or too loose an Ewald tolerance?")
    inv, info = potri(c, lower=1, overwrite_c=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"inverting {what} failed (LAPACK potri info={info})")
    # potri fills one triangle: the lower one of the column-major array, i.e. the upper
    # one of its row-major transpose (a sequential copy, then one mirroring pass)
    out = np.array(inv.T, dtype=np.float64)
    mirror_upper(out)
    return out


_TOL_ALIAS = {"tol": "ewald_tol"}


@accepts_aliases(_TOL_ALIAS, "mobility_matrix")
def mobility_matrix(positions, cell=None, *, ewald_tol=1e-10, xi=None):
    """Far-field RPY mobility ``M^inf`` of all spheres (Beenakker 1986 when periodic).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres [a].
    cell : array_like, shape (3,) or diagonal (3, 3), optional
        Orthorhombic periodic lengths [a]; ``None`` for free space.
    ewald_tol : float
        Ewald accuracy [1/(6 pi mu a)]; chooses the splitting parameter and cutoffs.
        ``tol``: accepted alias of ``ewald_tol``.
    xi : float, optional
        Override the Ewald splitting parameter [1/a] (for tests).

    Returns
    -------
    ndarray, shape (3N, 3N)
        Interleaved mobility [1/(6 pi mu a)]; an isolated sphere has ``M = I``.
    """
    pos = check_positions(positions)
    return _mobility(pos, check_cell(cell), ewald_tol, xi, (0, 1, 2))


def far_field_resistance(positions, cell, settings, comps):
    """``(M^inf)^-1`` in the components ``comps``, shape ``(nc N, nc N)`` [6 pi mu a].

    Inverted in ``settings.far_field_precision``; returned in double precision.
    """
    check_dense_fits(len(comps) * len(positions))
    # the inversion reads the upper triangle only
    m = _mobility(positions, cell, settings.ewald_tol, settings.xi, comps, settings,
                  upper_only=True)
    dtype = np.float32 if settings.far_field_precision == "single" else np.float64
    return _spd_inverse(m, "the far-field mobility M^inf", dtype)


def assemble_resistance(positions, cell, settings, comps, far_inverse=None, overlap_tol=None,
                        pairs=None):
    """``(M^inf)^-1 + R_lub`` in the components ``comps``, shape ``(nc N, nc N)``.

    ``far_inverse`` supplies a (possibly reused) ``(M^inf)^-1``; it is not modified.
    ``overlap_tol``: check overlaps on the lubrication pairs (``settings.lubrication``).
    ``pairs``: the lubrication pair provider (see :func:`lubrication_matrix`).
    """
    if far_inverse is None:
        r = far_field_resistance(positions, cell, settings, comps)
    else:
        r = np.array(far_inverse, copy=True)
    if settings.lubrication:
        lubrication_matrix(positions, cell, cutoff=settings.lub_cutoff,
                           min_gap=settings.min_gap, components=comps, out=r,
                           overlap_tol=overlap_tol, pairs=pairs)
    return r


@accepts_aliases(_TOL_ALIAS, "resistance_matrix")
def resistance_matrix(positions, cell=None, *, ewald_tol=1e-10, lubrication=True, **knobs):
    """Stokesian-dynamics resistance ``R = (M^inf)^-1 + R_lub`` (paper eq. A6).

    Tight defaults (``ewald_tol=1e-10``), independent of the calculator's presets.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres [a].
    cell : array_like, shape (3,), optional
        Orthorhombic periodic lengths [a]; ``None`` for free space.
    ewald_tol : float
        Ewald accuracy [1/(6 pi mu a)].  ``tol``: accepted alias of ``ewald_tol``.
    lubrication : bool
        Include ``R_lub``.
    **knobs
        Further :class:`HydroSettings` fields (``lub_cutoff``, ``min_gap``, ``xi``,
        ``max_input_overlap``, ...; their old names are accepted aliases).

    Returns
    -------
    ndarray, shape (3N, 3N)
        Interleaved resistance [6 pi mu a].
    """
    from ..threads import kernel_threads, limit_threads

    settings = HydroSettings(ewald_tol=ewald_tol, lubrication=lubrication, **knobs)
    pos = check_positions(positions)
    c = check_cell(cell)
    check_overlaps(pos, c, settings.max_input_overlap)
    with limit_threads(kernel_threads(3 * len(pos))):
        return assemble_resistance(pos, c, settings, (0, 1, 2))


@dataclass
class HydroSolution:
    """Result of one hydrodynamic solve at fixed positions.

    Attributes
    ----------
    terminal_velocities : ndarray, shape (N, 3)
        ``V`` of eq. (2) [U0]; fixed spheres carry their prescribed velocity.
    components : tuple of int
        Components solved (``(0, 2)`` for planar scenes).
    resistance : ndarray, shape (nc N, nc N), or None
        ``R = (M^inf)^-1 + R_lub`` in those components [6 pi mu a]; ``None`` from the
        matrix-free solve, which never forms it.
    fixed : ndarray of bool, shape (N,)
    flow : float
        ``u^inf`` [U0].
    """

    terminal_velocities: np.ndarray
    components: tuple
    resistance: np.ndarray
    fixed: np.ndarray
    flow: float
    r_mm: np.ndarray | None = None

    def forces_at(self, velocities):
        """Force on each sphere at velocities ``U`` (eq. A8 plus gravity).

        For a mobile sphere the total of hydrodynamic force and gravity,
        ``F_f + F_g = R_MM (V - U)`` — zero at the terminal velocity; for a fixed sphere
        the hydrodynamic force ``-[R_FM (U_M - u) + R_FF (U_F - u)]`` (what its support
        must hold).  Units ``6 pi mu a U0``; shape ``(N, 3)``; no ``y`` force in planar scenes.
        """
        if self.resistance is None:
            raise NotImplementedError(
                "forces need the resistance matrix, which the matrix-free solve "
                "(linear_solver='matrix_free') never forms; it gives terminal velocities "
                "only (what the dynamics uses). For forces use another linear_solver and, above "
                "the crossover, matrix_free_above=None.")
        u = np.asarray(velocities, float).reshape(-1, 3)
        n = u.shape[0]
        comps = list(self.components)
        nc = len(comps)
        mob = ~self.fixed
        im, ifx = _rows(mob, nc), _rows(self.fixed, nc)
        zc = comps.index(2)
        r = self.resistance
        forces = np.zeros((n, 3))
        dv = (self.terminal_velocities[mob] - u[mob])[:, comps].ravel()
        r_mm = self.r_mm if self.r_mm is not None else _block(r, im, im)
        forces[np.ix_(np.flatnonzero(mob), comps)] = (r_mm @ dv).reshape(-1, nc)
        if self.fixed.any():
            rel = u[:, comps].copy()
            rel[:, zc] -= self.flow
            ff = -(_block(r, ifx, im) @ rel[mob].ravel()
                   + _block(r, ifx, ifx) @ rel[self.fixed].ravel())
            forces[np.ix_(np.flatnonzero(self.fixed), comps)] = ff.reshape(-1, nc)
        return forces


def solve_terminal_velocities(positions, cell, fixed, settings, *, flow=0.0, gravity=-1.0,
                              fixed_velocity=None, check=True, far_inverse=None):
    """Terminal velocities of the mobile spheres (paper eqs. 2, A7–A8).

    Solves ``R_MM (V_M - u) + R_MF (U_F - u) = F_g`` for the mobile spheres, with
    ``u = flow e_z`` the fluid velocity without particles, ``U_F`` the fixed spheres'
    velocity (0 in the bed; nonzero only for the Galilean-invariance identity of Sec. III A)
    and ``F_g = gravity e_z`` on each mobile sphere.  ``R_MM`` is factorised by Cholesky.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Centres [a].
    cell : ndarray, shape (3,) or None
        Periodic lengths [a].
    fixed : ndarray of bool, shape (N,) or None
        Fixed-sphere mask.
    settings : HydroSettings
    flow : float
        ``u^inf`` along +z [U0].
    gravity : float
        Gravity force along z on each mobile sphere [6 pi mu a U0] (``-1`` in the paper).
    fixed_velocity : array_like, shape (3,) or (N_F, 3), optional
        Velocity of the fixed spheres [U0] (default 0).
    check : bool
        Validate the input (positions, cell, overlaps).
    far_inverse : ndarray, shape (nc N, nc N), optional
        A far-field resistance ``(M^inf)^-1`` to use instead of building one (the reuse of
        :class:`TerminalVelocitySolver`); the lubrication is always assembled anew.

    Returns
    -------
    HydroSolution
    """
    from ..threads import kernel_threads, limit_threads

    if check:
        positions = check_positions(positions)
        cell = check_cell(cell)
        check_overlaps(positions, cell, settings.max_input_overlap)
    with limit_threads(kernel_threads(len(_components(positions, settings.planar)) * len(positions))):
        return _solve_terminal_velocities(positions, cell, fixed, settings, flow, gravity,
                                          fixed_velocity, far_inverse)


@dataclass
class _LinearSystem:
    """``R_MM x = rhs`` for the mobile spheres' velocities relative to the flow."""

    r: np.ndarray
    r_mm: np.ndarray
    rhs: np.ndarray
    comps: tuple
    fixed: np.ndarray
    uf: np.ndarray
    flow: float

    def solution(self, rel):
        """Pack ``x`` (shape ``(nc N_M,)``) into a :class:`HydroSolution`."""
        comps, fixed, nc = self.comps, self.fixed, len(self.comps)
        rel_m = np.array(rel, float).reshape(-1, nc)
        rel_m[:, comps.index(2)] += self.flow
        v = np.zeros((fixed.size, 3))
        v[np.ix_(np.flatnonzero(~fixed), comps)] = rel_m
        v[fixed] = self.uf
        if not np.isfinite(v).all():
            bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
            raise FloatingPointError(
                f"terminal velocities are not finite for spheres {bad[:10].tolist()}")
        return HydroSolution(v, comps, self.r, fixed, self.flow, self.r_mm)


def _rows(mask, nc):
    """Rows of the spheres in ``mask`` in an interleaved ``nc``-component vector.

    A ``slice`` when those spheres are consecutive (scenes list the distributor first),
    so that blocks of ``R`` are views rather than gathered copies.
    """
    where = np.flatnonzero(mask)
    if where.size and where[-1] - where[0] + 1 == where.size:
        return slice(int(where[0]) * nc, (int(where[-1]) + 1) * nc)
    return (where[:, None] * nc + np.arange(nc)).ravel()


def _block(r, rows, cols):
    if isinstance(rows, slice) and isinstance(cols, slice):
        return r[rows, cols]
    rows = np.arange(r.shape[0])[rows] if isinstance(rows, slice) else rows
    cols = np.arange(r.shape[1])[cols] if isinstance(cols, slice) else cols
    return r[np.ix_(rows, cols)]


def _linear_system(positions, cell, fixed, settings, flow, gravity, fixed_velocity, far_inverse,
                   overlap_tol=None, pairs=None):
    if not np.isfinite(flow) or not np.isfinite(gravity):
        raise ValueError(f"flow and gravity must be finite, got {flow!r}, {gravity!r}")
    n = positions.shape[0]
    fixed = np.zeros(n, bool) if fixed is None else np.asarray(fixed, bool).reshape(n)
    mob = ~fixed
    if not mob.any():
        raise ValueError("all spheres are fixed: there is nothing to move")
    comps = _components(positions, settings.planar)
    nc = len(comps)
    r = assemble_resistance(positions, cell, settings, comps, far_inverse, overlap_tol, pairs)
    im, ifx = _rows(mob, nc), _rows(fixed, nc)
    zc = comps.index(2)

    uf = np.zeros((int(fixed.sum()), 3))
    if fixed_velocity is not None:
        uf[:] = np.asarray(fixed_velocity, float)
    rel_f = uf[:, list(comps)]
    rel_f[:, zc] -= flow
    rhs = np.zeros((int(mob.sum()), nc))
    rhs[:, zc] = gravity
    rhs = rhs.ravel()
    if fixed.any():
        rhs -= _block(r, im, ifx) @ rel_f.ravel()
    r_mm = _block(r, im, im) if fixed.any() else r
    return _LinearSystem(r, r_mm, rhs, comps, fixed, uf, float(flow))


def _factor_mm(r_mm):
    try:
        return cholesky_factor(r_mm)
    except np.linalg.LinAlgError as exc:
        raise np.linalg.LinAlgError(
            "the mobile-sphere resistance R_MM is not positive definite") from exc


def _solve_terminal_velocities(positions, cell, fixed, settings, flow, gravity, fixed_velocity,
                               far_inverse):
    system = _linear_system(positions, cell, fixed, settings, flow, gravity, fixed_velocity,
                            far_inverse)
    return system.solution(cholesky_solve(_factor_mm(system.r_mm), system.rhs))


LINEAR_SOLVERS = ("direct", "mixed", "cg", "matrix_free")


class TerminalVelocitySolver:
    """Terminal-velocity solves along a trajectory, reusing what is still valid.

    Two reuses, each behind its own knob (errors measured in
    ``benchmarks/bench_performance.py``):

    * **Far field.**  ``M^inf`` changes slowly (on the scale of the inter-sphere distance)
      while the lubrication changes fast (on the scale of the gaps).  ``(M^inf)^-1`` is
      rebuilt only when some sphere has moved more than ``refresh`` [a] since the last
      build (``refresh = 0``, the default, is the paper's model: rebuilt every call);
      ``R_lub`` is assembled at every call.
    * **Factorization.**  ``"direct"``: a double-precision Cholesky factorization of
      ``R_MM`` at every call.  ``"mixed"``: a single-precision factorization at every
      call (~1.6x cheaper), refined by conjugate gradients in double precision, started
      from the last solution, to the relative residual ``solve_rtol`` (mixed-precision
      iterative refinement; Higham 2002, ch. 12).  ``"cg"``: the factor is kept over
      several calls as a preconditioner
      (:func:`~ase_fluidbed.hydro.iterative.preconditioned_cg`); a solve that needs more
      than ``cg_refactor`` iterations triggers a fresh factorization for the next call.
      In both iterative modes a solve that does not converge in ``cg_maxiter``
      iterations is redone directly in double precision.
      ``"matrix_free"``: no dense matrix at all — spectral Ewald products of ``M^inf`` and
      a sparse ``R_lub`` in GMRES to the relative residual ``solve_rtol``, warm-started from
      the last solution (:mod:`~ase_fluidbed.hydro.matrix_free`; for large beds, where
      the dense path's ``O(N^2)`` memory and ``O(N^3)`` time do not fit).  No far-field
      matrix exists, so ``refresh`` and the far-field knobs of the settings other than
      ``ewald_tol`` are refused; planar scenes are solved in ``(x, z)`` with 2D transforms,
      GMRES stops at ``min(solve_rtol, 1e-7)`` (its residual, in velocities, leaves an error
      ~50x larger), the lubrication pairs come from the Verlet list, ``cg_maxiter`` does not apply
      (GMRES restarts every 60 iterations, at most 20 times) and a GMRES that does not
      converge raises ``RuntimeError`` (there is no dense fallback at the sizes this mode
      is for).  The solution carries no resistance matrix, so forces
      (``HydroSolution.forces_at``) are not available.

    Parameters
    ----------
    settings : HydroSettings
    refresh : float
        Largest displacement [a] of any sphere before ``M^inf`` is rebuilt.
    linear_solver : "direct" | "mixed" | "cg" | "matrix_free"
    solve_rtol : float
        Relative residual ``||b - R_MM x|| / ||b||`` (dimensionless) at which the
        iterations stop (for ``"matrix_free"``: of its GMRES).  ``cg_tol``: accepted
        alias of ``solve_rtol``.
    cg_refactor : int
        ``"cg"``: iterations above which the preconditioner is refactorized.
    cg_maxiter : int
        Iterations after which the solve falls back to a double factorization.
    cg_preconditioner : "single" | "double"
        ``"cg"``: precision of the preconditioner's factor.  Single (the default) halves
        the memory traffic of the two triangular solves per iteration and speeds up the
        factorization ~1.6x; the answer is set by ``solve_rtol`` either way.  A factor that
        fails in single precision (``cond(R_MM) >~ 1e7``) is redone in double.
    pair_skin : float
        Skin [a] of the Verlet list of the lubrication pairs
        (:class:`~ase_fluidbed.hydro.pairs.VerletPairs`): the same pairs at every call, a
        pair search only when a sphere has moved ``pair_skin / 2``.
    matrix_free_above : int or None
        Solved unknowns (``nc N``) from which the ``"matrix_free"`` path is taken whatever
        ``linear_solver`` says (periodic cells only; its far-field knobs then do not
        apply); None: never (:data:`~ase_fluidbed.hydro.dense_limits.MATRIX_FREE_CROSSOVER`
        is the measured crossover).  A dense solve whose matrices would not fit in the
        available memory raises ``MemoryError`` naming the matrix-free path.

    Attributes
    ----------
    builds, solves, factorizations, cg_iterations : int
        Far-field builds, solves, Cholesky factorizations of ``R_MM`` and CG iterations so far.
    solve_rtol : float
        As given (``cg_tol``: its read-only alias).
    """

    @accepts_aliases({"cg_tol": "solve_rtol"}, "TerminalVelocitySolver")
    def __init__(self, settings, refresh=0.0, *, linear_solver="direct", solve_rtol=1e-8,
                 cg_refactor=12, cg_maxiter=60, cg_preconditioner="single", pair_skin=0.5,
                 matrix_free_above=None):
        if matrix_free_above is not None and not int(matrix_free_above) >= 1:
            raise ValueError(f"matrix_free_above must be None or a positive number of "
                             f"unknowns, got {matrix_free_above!r}")
        self.matrix_free_above = None if matrix_free_above is None else int(matrix_free_above)
        if not (np.isfinite(refresh) and refresh >= 0):
            raise ValueError(f"far-field refresh distance must be >= 0 [a], got {refresh!r}")
        if linear_solver not in LINEAR_SOLVERS:
            raise ValueError(f"linear_solver must be one of {LINEAR_SOLVERS}, got {linear_solver!r}")
        if not (np.isfinite(solve_rtol) and 0 < solve_rtol < 1):
            raise ValueError(f"solve_rtol (alias cg_tol) must be in (0, 1), got {solve_rtol!r}")
        if not (int(cg_maxiter) >= 1 and 0 <= int(cg_refactor) <= int(cg_maxiter)):
            raise ValueError(f"need 0 <= cg_refactor <= cg_maxiter and cg_maxiter >= 1, got "
                             f"{cg_refactor!r}, {cg_maxiter!r}")
        if linear_solver == "matrix_free":
            ignored = [name for name, on in (
                ("refresh", float(refresh) != 0.0), ("xi", settings.xi is not None),
                ("far_field", settings.far_field != "auto"),
                ("table_spacing", settings.table_spacing is not None),
                ("far_field_precision", settings.far_field_precision != "double")) if on]
            if ignored:
                raise ValueError(f"linear_solver='matrix_free' forms no far-field matrix, so "
                                 f"{', '.join(ignored)} cannot apply; leave them at their "
                                 "defaults")
        if cg_preconditioner not in PRECISIONS:
            raise ValueError(f"cg_preconditioner must be one of {PRECISIONS}, got "
                             f"{cg_preconditioner!r}")
        self.settings = settings
        self.refresh = float(refresh)
        self.linear_solver = linear_solver
        self.solve_rtol = float(solve_rtol)
        self.cg_refactor = int(cg_refactor)
        self.cg_maxiter = int(cg_maxiter)
        self.cg_preconditioner = cg_preconditioner
        self.lubrication_pairs = VerletPairs(settings.lub_cutoff, pair_skin)
        self.builds = 0
        self.solves = 0
        self.factorizations = 0
        self.cg_iterations = 0
        self.reset()

    @property
    def cg_tol(self):
        """Accepted alias of ``solve_rtol`` (read-only)."""
        return self.solve_rtol

    def reset(self):
        """Forget the cached far field and factorization."""
        self._ref = self._key = self._far_inverse = None
        self._factor = self._factor_key = self._last_x = None
        self._x0 = None  # the warm start of the last iterative solve
        self._pending = {}  # state to rebuild at the next solve (restore)
        self._operator = self._operator_key = None  # the matrix-free spectral Ewald product
        self.lubrication_pairs.reset()

    def state(self):
        """What the next solves depend on besides the positions, as arrays.

        ``far_ref``: positions [a] the reused far field was built at (``refresh > 0``);
        ``pairs_ref``: positions the Verlet list was built at; ``warm_start``: the start of
        the last iterative solve.  :meth:`restore` rebuilds from these, so that a solve at
        the positions of the last solve repeats it bitwise.
        """
        out = {}
        if self.refresh > 0 and self._ref is not None:
            out["far_ref"] = self._ref.copy()
        if self.lubrication_pairs.reference is not None:
            out["pairs_ref"] = self.lubrication_pairs.reference.copy()
        if self._x0 is not None:
            out["warm_start"] = self._x0.copy()
        near = getattr(self._operator, "near_field", None)
        if near is not None and near.pairs.reference is not None:
            out["near_pairs_ref"] = near.pairs.reference.copy()
        return out

    def restore(self, state):
        """Forget everything, then rebuild what :meth:`state` recorded at the next solve."""
        self.reset()
        self._pending = {k: np.asarray(v) for k, v in (state or {}).items()}

    def solve(self, positions, cell, fixed, *, flow=0.0, gravity=-1.0, fixed_velocity=None,
              check=True):
        """Like :func:`solve_terminal_velocities`, with far-field and factor reuse.

        Runs under the thread policy of :mod:`ase_fluidbed.threads`.
        """
        from ..threads import kernel_threads, limit_threads

        n_unknowns = 3 * len(positions) if not is_planar(positions) else 2 * len(positions)
        with limit_threads(kernel_threads(n_unknowns)):
            return self._solve(positions, cell, fixed, flow=flow, gravity=gravity,
                               fixed_velocity=fixed_velocity, check=check)

    def _solve(self, positions, cell, fixed, *, flow, gravity, fixed_velocity, check):
        n_unknowns = len(_components(positions, self.settings.planar)) * len(positions)
        large = (self.matrix_free_above is not None and cell is not None
                 and n_unknowns >= self.matrix_free_above)
        if self.linear_solver == "matrix_free" or large:
            return self._solve_matrix_free(positions, cell, fixed, flow=flow, gravity=gravity,
                                           fixed_velocity=fixed_velocity, check=check)
        overlap_tol = None
        if check:
            positions = check_positions(positions)
            cell = check_cell(cell)
            if self.settings.lubrication:
                # checked on the lubrication pairs (they cover contact): one pair search
                overlap_tol = self.settings.max_input_overlap
            else:
                check_overlaps(positions, cell, self.settings.max_input_overlap)
        comps = _components(positions, self.settings.planar)
        key = (None if cell is None else tuple(cell), comps, positions.shape[0])
        if self._pending:
            self._apply_pending(positions, cell, comps, key)
        stale = (self._far_inverse is None or key != self._key or self.refresh == 0.0
                 or max_displacement(positions, self._ref) > self.refresh)
        if stale:
            try:
                self._far_inverse = far_field_resistance(positions, cell, self.settings, comps)
            except np.linalg.LinAlgError:
                if overlap_tol is not None:  # name the overlap if that is the cause
                    check_overlaps(positions, cell, overlap_tol)
                raise
            self._ref = positions.copy()
            self._key = key
            self.builds += 1
        self.solves += 1
        system = _linear_system(positions, cell, fixed, self.settings, flow, gravity,
                                fixed_velocity, self._far_inverse, overlap_tol,
                                self.lubrication_pairs)
        if self.linear_solver == "direct":
            return system.solution(cholesky_solve(self._factorize(system), system.rhs))
        mask_key = (key, np.packbits(system.fixed).tobytes())
        if self._factor_key != mask_key:  # another problem: nothing carries over
            self._factor_key = mask_key
            self._factor = self._last_x = None
            warm = self._pending.pop("warm_start", None)
            if warm is not None and warm.shape == system.rhs.shape:
                self._last_x = warm.astype(float)
        if self.linear_solver == "mixed":
            self._factorize(system, "single")
        elif self._factor is None:
            self._factorize(system, self.cg_preconditioner)
        self._x0 = None
        if self._factor.dtype == np.float64 and self._last_x is None:
            x = cholesky_solve(self._factor, system.rhs)  # a fresh double factor is exact
        else:
            self._x0 = self._last_x
            x, its, ok = preconditioned_cg(system.r_mm, system.rhs, self._factor,
                                           x0=self._last_x, rtol=self.solve_rtol,
                                           maxiter=self.cg_maxiter)
            self.cg_iterations += its
            if not ok:
                x = cholesky_solve(self._factorize(system), system.rhs)
            elif self.linear_solver == "cg" and its > self.cg_refactor:
                self._factor = None  # refactorize at the next call ("mixed" always does)
        self._last_x = x
        return system.solution(x)

    def _apply_pending(self, positions, cell, comps, key):
        # the far field and the pair list as they were built before the checkpoint
        far_ref = self._pending.pop("far_ref", None)
        if far_ref is not None and far_ref.shape == positions.shape:
            self._far_inverse = far_field_resistance(far_ref.astype(float), cell,
                                                     self.settings, comps)
            self._ref = far_ref.astype(float)
            self._key = key
            self.builds += 1
        pairs_ref = self._pending.pop("pairs_ref", None)
        if pairs_ref is not None and pairs_ref.shape == positions.shape:
            self.lubrication_pairs.rebuild_at(pairs_ref.astype(float), cell)

    def _solve_matrix_free(self, positions, cell, fixed, *, flow, gravity, fixed_velocity,
                           check):
        from .matrix_free import MatrixFreeSolver

        positions = check_positions(positions) if check else positions
        cell = check_cell(cell) if check else cell
        if cell is None:
            raise ValueError("linear_solver='matrix_free' needs a periodic cell (its far "
                             "field is a spectral Ewald sum)")
        n = positions.shape[0]
        fixed = np.zeros(n, bool) if fixed is None else np.asarray(fixed, bool).reshape(n)
        comps = _components(positions, self.settings.planar)
        key = (tuple(cell), comps, n, np.packbits(fixed).tobytes())
        st = self.settings
        if self._operator_key != key:  # another cell or problem: a new solver, no warm start
            self._operator_key = key
            self._operator = MatrixFreeSolver(
                cell, components=comps, ewald_tol=st.ewald_tol, n=n, lubrication=st.lubrication,
                lub_cutoff=st.lub_cutoff, min_gap=st.min_gap,
                solve_rtol=min(self.solve_rtol, MATRIX_FREE_GMRES_TOL),
                pair_skin=self.lubrication_pairs.skin)
            self._operator.lub_pairs = self.lubrication_pairs  # its state is checkpointed
            self._last_x = None
            warm = self._pending.pop("warm_start", None)
            if warm is not None and warm.size == len(comps) * n:
                self._last_x = warm.astype(float)
        pairs_ref = self._pending.pop("pairs_ref", None)
        if pairs_ref is not None and pairs_ref.shape == positions.shape:
            self.lubrication_pairs.rebuild_at(pairs_ref.astype(float), cell)
        near_ref = self._pending.pop("near_pairs_ref", None)
        if near_ref is not None and near_ref.shape == positions.shape:
            self._operator.near_field.pairs.rebuild_at(near_ref.astype(float), cell)
        self._x0 = self._last_x
        v, info = self._operator.solve(positions, fixed, flow=flow, gravity=gravity,
                                       fixed_velocity=fixed_velocity,
                                       max_input_overlap=st.max_input_overlap if check else None,
                                       x0=self._last_x)
        self._last_x = info["solution"]
        self.solves += 1
        self.cg_iterations += info["iterations"]
        return HydroSolution(v, comps, None, fixed, float(flow))

    def _factorize(self, system, precision="double"):
        self.factorizations += 1
        if precision == "single":
            try:
                self._factor = cholesky_factor(system.r_mm, "single")
                return self._factor
            except np.linalg.LinAlgError:
                pass  # too ill-conditioned for float32: factor in double
        self._factor = _factor_mm(system.r_mm)
        return self._factor


@accepts_aliases(_TOL_ALIAS, "terminal_velocities")
def terminal_velocities(positions, cell, fixed, *, flow=0.0, ewald_tol=1e-10, lubrication=True,
                        **knobs):
    """Terminal velocities ``V`` of eq. (2): ``V_M = u + R_MM^-1 (R_MF u + F_g)`` (eq. A8).

    Tight defaults (``ewald_tol=1e-10``), independent of the calculator's presets.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres [a].
    cell : array_like, shape (3,) or None
        Orthorhombic periodic lengths [a]; ``None`` for free space.
    fixed : array_like of bool, shape (N,)
        Fixed-sphere mask (the distributor).
    flow : float
        Fluid flow ``u^inf`` along +z [U0].
    ewald_tol : float
        Ewald accuracy [1/(6 pi mu a)].  ``tol``: accepted alias of ``ewald_tol``.
    lubrication : bool
        Include the lubrication correction.
    **knobs
        Further :class:`HydroSettings` fields (their old names are accepted aliases) or
        ``gravity`` / ``fixed_velocity``.

    Returns
    -------
    ndarray, shape (N, 3)
        ``V`` [U0]; zero rows for fixed spheres.
    """
    extra = {k: knobs.pop(k) for k in ("gravity", "fixed_velocity") if k in knobs}
    settings = HydroSettings(ewald_tol=ewald_tol, lubrication=lubrication, **knobs)
    return solve_terminal_velocities(positions, cell, fixed, settings, flow=flow,
                                     **extra).terminal_velocities
