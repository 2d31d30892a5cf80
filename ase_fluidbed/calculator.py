"""ASE Calculator for the Stokesian resistance model (thin layer over :mod:`ase_fluidbed.hydro`).

Units are reduced (:mod:`ase_fluidbed.units`): ``atoms.positions`` in ``a``, velocities
(``momenta``, masses are 1) in ``U0``, forces in ``6 pi mu a U0``.
"""
from __future__ import annotations

import numpy as np
from ase.calculators.calculator import Calculator, all_changes

from .aliases import KNOB_ALIASES, rename_aliases
from .hydro.dense_limits import MATRIX_FREE_CROSSOVER
from .hydro.resistance import TerminalVelocitySolver
from .hydro.settings import HydroSettings
from .presets import CALCULATOR_KNOBS, DEFAULT_PRESET, PRESETS, resolve_preset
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
    preset : "fast" | "paper" | "reference"
        Named numerics (:mod:`ase_fluidbed.presets`): the far-field refresh and
        precision, Ewald tolerance, linear solver, and the time step and integrator that
        :class:`~ase_fluidbed.EffectiveStokesDynamics` takes by default.  ``"fast"``
        (default): dt 0.5 with the second-order integrator, long-time averages measured
        against ``"paper"`` in ``benchmarks/bench_throughput.py``; ``"paper"``: the paper's model
        solved strictly (``M^inf`` every solve, the package's defaults before presets);
        ``"reference"``: tight, for validation.  Any knob given explicitly overrides the
        preset's value (:attr:`preset` lists the overrides).  The old knob names
        ``tol``, ``cg_tol`` and ``overlap_tol`` are accepted aliases (here and in
        :meth:`set`) of ``ewald_tol``, ``solve_rtol`` and ``max_input_overlap``; giving an
        old name with its new one raises ``TypeError``; :attr:`parameters` and
        :meth:`todict` hold the new names.
    timestep : float, optional
        Time step [a/U0] the dynamics takes when it is given none, at every St (default:
        the preset's, which may depend on St: ``stokes_timesteps``).
    integrator : "frozen" | "linear", optional
        Time integrator the dynamics takes when it is given none (default: the preset's).
    flow : float
        Fluid flow rate ``u^inf`` along +z [U0] (superficial velocity).
    gravity : float
        Gravity force along z on each mobile sphere [6 pi mu a U0]; ``-1`` in the paper.
    ewald_tol : float
        Ewald accuracy of the periodic far field [1/(6 pi mu a)] (preset).  ``tol``:
        accepted alias of ``ewald_tol``.
    xi : float or None
        Ewald splitting parameter override [1/a].
    lubrication : bool
        Pairwise lubrication ``R_lub`` (Jeffrey & Onishi 1984) on top of ``(M^inf)^-1``.
    lub_cutoff : float
        Centre distance [a] below which pairs get lubrication: part of the model (4 a,
        the paper's, in every preset; :mod:`ase_fluidbed.presets` says why).
    min_gap : float
        Smallest gap [a] used in the two-body functions (paper appendix B cut-off;
        1e-6 in every preset).
    max_input_overlap : float
        Largest overlap [a] of the positions given to a solve accepted before raising
        ``ValueError`` (not the collision step's bound, which is
        ``EffectiveStokesDynamics(max_step_overlap=)``).  ``overlap_tol``: accepted alias
        of ``max_input_overlap``.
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
        in double precision to ``solve_rtol``.  ``"cg"``: conjugate gradients preconditioned
        with an earlier factorization, warm-started from the last solution (pays off
        for large 3D problems; on the paper's bed the lubrication changes too much per
        step, see ``benchmarks/bench_performance.py``).
        ``"matrix_free"``: spectral Ewald products and sparse lubrication in GMRES, no
        dense matrix (large beds, 3D or planar; terminal velocities only, no ``forces``).
    matrix_free_above : int or None
        Solved unknowns (``3N``, ``2N`` planar) from which the ``"matrix_free"`` path is
        taken whatever ``linear_solver`` says (then no ``forces``); default
        :data:`~ase_fluidbed.hydro.dense_limits.MATRIX_FREE_CROSSOVER`, None: never.  A
        dense solve too large for the available memory raises ``MemoryError``.
    solve_rtol : float
        Relative residual ``||b - R x|| / ||b||`` (dimensionless) at which the conjugate
        gradients ("mixed", "cg") or GMRES ("matrix_free") stop (preset).  ``cg_tol``:
        accepted alias of ``solve_rtol``.
    pair_skin : float
        Skin [a] of the Verlet list of the lubrication pairs: a pair search only after a
        sphere moved ``pair_skin / 2``.  The pairs are the same for any skin (only their
        round-off differs); a time step that moves spheres farther wants a larger one.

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
    default_parameters = dict(flow=0.0, gravity=-1.0, xi=None, lubrication=True,
                              max_input_overlap=1e-6, planar="auto", far_field="auto",
                              table_spacing=None, preset=DEFAULT_PRESET,
                              matrix_free_above=MATRIX_FREE_CROSSOVER,
                              timestep=PRESETS[DEFAULT_PRESET].timestep,
                              stokes_timesteps=[list(r) for r in
                                                PRESETS[DEFAULT_PRESET].stokes_timesteps],
                              integrator=PRESETS[DEFAULT_PRESET].integrator,
                              **PRESETS[DEFAULT_PRESET].calculator_knobs())
    _HYDRO_KEYS = ("ewald_tol", "xi", "lubrication", "lub_cutoff", "min_gap",
                   "max_input_overlap", "planar", "far_field", "table_spacing",
                   "far_field_precision")

    def __init__(self, **kwargs):
        kwargs = rename_aliases(kwargs, KNOB_ALIASES, "StokesianCalculator")
        unknown = set(kwargs) - set(self.default_parameters) - {
            "restart", "ignore_bad_restart_file", "label", "atoms", "directory"}
        if unknown:
            raise TypeError(f"unknown StokesianCalculator parameter(s) {sorted(unknown)}; "
                            f"known: {sorted(self.default_parameters)}")
        self._solution = None
        self._fixed = None
        self._solver = None
        kwargs = self._resolve(kwargs, kwargs.get("preset", DEFAULT_PRESET))
        Calculator.__init__(self, **kwargs)
        self._settings = self._make_settings()

    @staticmethod
    def _resolve(kwargs, preset):
        """``kwargs`` with every preset-controlled knob filled in from ``preset``."""
        kwargs = dict(kwargs)
        # stokes_timesteps is read back from records (todict): a non-empty rule means no
        # step was given, and it must be the preset's (it is not a knob of its own)
        rule = kwargs.pop("stokes_timesteps", None)
        given = {k: kwargs.pop(k) for k in (*CALCULATOR_KNOBS, "timestep", "integrator")
                 if k in kwargs}
        step = given.pop("timestep", None) if rule else None
        p = resolve_preset(preset, **given)
        if rule and ([list(map(float, r)) for r in rule] != [list(r) for r in p.stokes_timesteps]
                     or (step is not None and float(step) != p.timestep)):
            raise ValueError(f"stokes_timesteps {rule!r} (with timestep {step!r}) is not the "
                             f"rule of preset {p.name!r}, {p.stokes_timesteps!r}; give "
                             "timestep= for a fixed step")
        kwargs.update(p.calculator_knobs(), preset=p.name, timestep=p.timestep,
                      stokes_timesteps=[list(r) for r in p.stokes_timesteps],
                      integrator=p.integrator)
        return kwargs

    @property
    def preset(self):
        """The resolved :class:`~ase_fluidbed.presets.Preset` (name, knobs, overrides)."""
        p = self.parameters
        return resolve_preset(p["preset"], timestep=self._explicit_timestep(),
                              integrator=p["integrator"],
                              **{k: p[k] for k in CALCULATOR_KNOBS})

    def _explicit_timestep(self):
        # None while the preset's St rule of the time step applies (no step was given)
        p = self.parameters
        return None if p.get("stokes_timesteps") else p["timestep"]

    def todict(self, skip_default=False):
        """Every parameter, the preset's name and each resolved knob included.

        ``skip_default=True`` (ASE's default elsewhere) is ignored: a record that leaves
        out the knobs equal to today's defaults could not be re-run once they change.
        """
        return {k: (v.todict() if hasattr(v, "todict") else v)
                for k, v in self.parameters.items()}

    def reset(self):
        """Forget results *and* the solver's caches (far field, factor, warm start, pairs).

        After a reset the next solve depends on the positions only, as a fresh
        calculator's does.  (Checkpoints keep the caches instead: :meth:`solver_state`.)
        """
        Calculator.reset(self)
        self._solution = None
        if self._solver is not None:
            self._solver.reset()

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
                                              solve_rtol=float(p["solve_rtol"]),
                                              pair_skin=float(p["pair_skin"]),
                                              matrix_free_above=p["matrix_free_above"])
        return settings

    @property
    def settings(self):
        """The validated :class:`~ase_fluidbed.hydro.HydroSettings` in use."""
        return self._settings

    def set(self, **kwargs):
        """ASE's ``set``; the old knob names are accepted aliases (see the class)."""
        kwargs = rename_aliases(kwargs, KNOB_ALIASES, "StokesianCalculator.set")
        if "preset" in kwargs:  # a new preset: its knobs, except those given with it
            kwargs = self._resolve(kwargs, kwargs["preset"])
        elif set(kwargs) & {"timestep", "integrator", "stokes_timesteps", *CALCULATOR_KNOBS}:
            p = self.parameters
            current = {k: p[k] for k in (*CALCULATOR_KNOBS, "integrator")}
            current["timestep"] = self._explicit_timestep()
            if current["timestep"] is None:
                del current["timestep"]
            if kwargs.get("linear_solver") == "matrix_free":
                # no far-field matrix there: the far-field knobs yield unless given now
                current.update(far_field_refresh=0.0, far_field_precision="double")
            kwargs = self._resolve({**current, **kwargs}, p["preset"])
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

    def mean_self_resistance(self, atoms=None):
        """Mean self-resistance ``<R_c>`` of the mobile spheres [6 pi mu a] (paper eq.
        ``st-mean``: ``St = St_0 / <R_c>``): the diagonal of ``R = (M^inf)^-1 + R_lub``
        averaged over the mobile spheres and the solved components; 1 for a lone sphere.

        Raises
        ------
        NotImplementedError
            With ``linear_solver="matrix_free"``, which forms no resistance matrix.
        """
        self.get_property("terminal_velocities", atoms)
        sol = self._solution
        if sol.resistance is None:
            raise NotImplementedError("the matrix-free solve forms no resistance matrix")
        nc = len(sol.components)
        diag = np.diag(sol.resistance).reshape(-1, nc)[~np.asarray(sol.fixed, bool)]
        return float(diag.mean())

    def solver_state(self):
        """The solver's history as arrays, for a checkpoint (see :meth:`restore_solver_state`).

        Returns
        -------
        dict of ndarray
            ``far_ref`` (N, 3): positions [a] the reused far field was built at;
            ``pairs_ref`` (N, 3): positions the lubrication pair list was built at;
            ``warm_start``: the starting vector of the last iterative solve.  Only what
            exists.
        """
        return self._solver.state() if self._solver is not None else {}

    def restore_solver_state(self, state):
        """Continue from :meth:`solver_state`: the next solve at the checkpoint's positions
        is bitwise the one the interrupted run made (``linear_solver="cg"``, whose factor
        comes from an earlier configuration, refactorizes instead)."""
        Calculator.reset(self)
        self._solution = None
        self._solver.restore(state)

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
