"""ASE Calculator for the Stokesian resistance model (thin layer over :mod:`ase_fluidbed.hydro`).

Units are reduced (:mod:`ase_fluidbed.units`): ``atoms.positions`` in ``a``, velocities
(``momenta``, masses are 1) in ``U0``, forces in ``6 pi mu a U0``.
"""
from __future__ import annotations

import numpy as np
from ase.calculators.calculator import Calculator, all_changes

from .hydro.resistance import HydroSettings, TerminalVelocitySolver
from .spheres import fixed_mask, periodic_lengths

_GEOMETRY_CHANGES = {"positions", "numbers", "cell", "pbc", "fixed"}


def _differ(a, b, tol):
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return True
    if a.dtype == bool or b.dtype == bool:
        return not np.array_equal(a, b)
    return bool(a.size) and not np.abs(a - b).max() <= tol


def _compare_atoms(old, new, tol, excluded):
    """What :func:`ase.calculators.calculator.compare_atoms` reports, without its overhead.

    The calculator is asked twice per time step; ASE's generic comparison costs ~0.12 ms a
    call, which is 2–3 % of a step of the paper's bed.
    """
    if old is None:
        return list(all_changes)
    check = set(all_changes) - excluded
    changes = [p for p in ("cell", "pbc") if p in check and _differ(
        getattr(old, p)[:] if p == "cell" else old.pbc,
        getattr(new, p)[:] if p == "cell" else new.pbc, tol)]
    check -= {"cell", "pbc"}
    a1, a2 = old.arrays, new.arrays
    changes += sorted(check & (set(a1) ^ set(a2)))
    changes += [p for p in sorted(check & set(a1) & set(a2)) if _differ(a1[p], a2[p], tol)]
    return changes


class StokesianCalculator(Calculator):
    """Hydrodynamic forces and terminal velocities of a sphere suspension (paper eqs. 2, A8).

    Parameters
    ----------
    flow : float
        Fluid flow rate ``u^inf`` along +z [U0] (superficial velocity).
    gravity : float
        Gravity force along z on each mobile sphere [6 pi mu a U0]; ``-1`` in the paper.
    tol : float
        Ewald accuracy of the periodic far field [1/(6 pi mu a)].
    xi : float or None
        Ewald splitting parameter override [1/a].
    lubrication : bool
        Pairwise lubrication ``R_lub`` (Jeffrey & Onishi 1984) on top of ``(M^inf)^-1``.
    lub_cutoff : float
        Centre distance [a] below which pairs get lubrication.
    min_gap : float
        Smallest gap [a] used in the two-body functions (paper appendix B cut-off).
    overlap_tol : float
        Largest overlap [a] accepted before raising.
    planar : "auto" | bool
        Solve only the ``(x, z)`` problem for spheres sharing one ``y``.
    far_field : "auto" | "ewald" | "table"
        Builder of the periodic far field of planar scenes (see ``HydroSettings``).
    far_field_refresh : float
        Rebuild ``M^inf`` only after some sphere moved this far [a] (0: every solve,
        the paper's model); lubrication is always assembled anew.
    far_field_precision : "double" | "single"
        Arithmetic of the far-field inversion ``(M^inf)^-1`` (see ``HydroSettings``).
    linear_solver : "direct" | "mixed" | "cg" | "matrix_free"
        ``"direct"``: a Cholesky factorization of ``R_MM`` at every solve.  ``"mixed"``:
        a single-precision factorization at every solve, refined by conjugate gradients
        in double precision to ``cg_tol``.  ``"cg"``: conjugate gradients preconditioned
        with an earlier factorization, warm-started from the last solution (pays off
        for large 3D problems; on the paper's bed the lubrication changes too much per
        step, see ``benchmarks/bench_performance.py``).
        ``"matrix_free"``: spectral Ewald products and sparse lubrication in GMRES, no
        dense matrix (large 3D beds; terminal velocities only, no ``forces``).
    cg_tol : float
        Relative residual at which the conjugate gradients ("mixed", "cg") or GMRES
        ("matrix_free") stop.

    Notes
    -----
    Fixed spheres come from an :class:`ase.constraints.FixAtoms` constraint (or the
    ``fixed`` array).  ``pbc`` all True uses the Ewald far field of the orthorhombic
    cell, all False free-space RPY; mixed ``pbc`` raises.

    Properties: ``forces`` — ``R_MM (V - U)`` on mobile spheres at their current
    velocities (hydrodynamic force plus gravity; zero at the terminal velocity), the
    hydrodynamic force on fixed spheres (ASE's ``get_forces()`` zeroes those through the
    ``FixAtoms`` constraint; ``get_forces(apply_constraint=False)`` shows them);
    ``terminal_velocities`` — ``V`` of eq. (2), shape ``(N, 3)``.

    The forces depend on the velocities, which ASE's default state check ignores; this
    calculator also compares momenta (and the fixed mask), re-solving the hydrodynamics
    only when the geometry changed and re-using ``R`` when only the velocities did.
    """

    implemented_properties = ["forces", "terminal_velocities"]
    default_parameters = dict(flow=0.0, gravity=-1.0, tol=1e-6, xi=None, lubrication=True,
                              lub_cutoff=4.0, min_gap=1e-6, overlap_tol=1e-6, planar="auto",
                              far_field="auto", table_spacing=None, far_field_refresh=0.0,
                              linear_solver="direct", cg_tol=1e-8,
                              far_field_precision="double")
    _HYDRO_KEYS = ("tol", "xi", "lubrication", "lub_cutoff", "min_gap", "overlap_tol", "planar",
                   "far_field", "table_spacing", "far_field_precision")

    def __init__(self, **kwargs):
        unknown = set(kwargs) - set(self.default_parameters) - {
            "restart", "ignore_bad_restart_file", "label", "atoms", "directory"}
        if unknown:
            raise TypeError(f"unknown StokesianCalculator parameter(s) {sorted(unknown)}; "
                            f"known: {sorted(self.default_parameters)}")
        self._solution = None
        self._fixed = None
        Calculator.__init__(self, **kwargs)
        self._settings = self._make_settings()

    def _make_settings(self):
        self._solver = None
        p = self.parameters
        for key in ("flow", "gravity"):
            if not np.isfinite(float(p[key])):
                raise ValueError(f"{key} must be finite, got {p[key]!r}")
        settings = HydroSettings(**{k: p[k] for k in self._HYDRO_KEYS})
        # the matrix-free solve forms no resistance matrix: velocities only (ASE then
        # raises PropertyNotImplementedError for forces)
        self.implemented_properties = (["terminal_velocities"]
                                       if p["linear_solver"] == "matrix_free"
                                       else list(type(self).implemented_properties))
        self._solver = TerminalVelocitySolver(settings, refresh=float(p["far_field_refresh"]),
                                              linear_solver=p["linear_solver"],
                                              cg_tol=float(p["cg_tol"]))
        return settings

    @property
    def settings(self):
        """The validated :class:`~ase_fluidbed.hydro.HydroSettings` in use."""
        return self._settings

    def set(self, **kwargs):
        changed = Calculator.set(self, **kwargs)
        if changed:
            self._settings = self._make_settings()
            self._solution = None
        return changed

    def check_state(self, atoms, tol=1e-15):
        changes = _compare_atoms(self.atoms, atoms, tol, set(self.ignored_changes))
        if self.atoms is not None:
            if not np.array_equal(self._fixed, fixed_mask(atoms)):
                changes.append("fixed")
            old = self.atoms.get_momenta() if self.atoms.has("momenta") else None
            new = atoms.get_momenta() if atoms.has("momenta") else None
            if (old is None) != (new is None) or (
                    old is not None and not np.array_equal(old, new)):
                changes.append("momenta")
        return changes

    def calculate(self, atoms=None, properties=("forces",), system_changes=all_changes):
        Calculator.calculate(self, atoms, properties, system_changes)
        atoms = self.atoms
        fixed = fixed_mask(atoms)
        if self._solution is None or _GEOMETRY_CHANGES & set(system_changes):
            # positions, cell and overlaps are checked by the solver (overlaps on the
            # lubrication pairs, so without a pair search of their own)
            self._solution = self._solver.solve(
                atoms.positions, periodic_lengths(atoms), fixed,
                flow=float(self.parameters.flow), gravity=float(self.parameters.gravity))
            self._fixed = fixed
        vel = atoms.get_velocities() if atoms.has("momenta") else np.zeros((len(atoms), 3))
        if not np.isfinite(vel).all():
            bad = np.flatnonzero(~np.isfinite(vel).all(axis=1))
            raise ValueError(f"non-finite velocities for spheres {bad[:10].tolist()}")
        self.results["terminal_velocities"] = self._solution.terminal_velocities.copy()
        if "forces" in properties:  # a dense product: only when asked for
            self.results["forces"] = self._solution.forces_at(vel)

    def get_terminal_velocities(self, atoms=None):
        """``V`` of eq. (2) [U0], shape ``(N, 3)``."""
        return self.get_property("terminal_velocities", atoms)

    @property
    def solver(self):
        """The :class:`~ase_fluidbed.hydro.TerminalVelocitySolver` (build/solve counters)."""
        return self._solver

    @property
    def solution(self):
        """The last :class:`~ase_fluidbed.hydro.resistance.HydroSolution` (or None)."""
        return self._solution
