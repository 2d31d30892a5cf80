"""Effective-Stokes dynamics of the paper, eq. (1), as an ASE ``MolecularDynamics``.

``St dU/dt = -U + V + F_c``: each mobile sphere's velocity relaxes to its terminal
velocity ``V`` (eq. 2, from the :class:`~ase_fluidbed.StokesianCalculator`) in the time
``St``; ``F_c`` are elastic hard-sphere collisions done as momentum exchange at contact
(Appendix A).  Units are reduced (:mod:`ase_fluidbed.units`): the time step and
``get_time()`` are in ``a/U0``, not in ASE's fs.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from ase.md.md import MolecularDynamics

from .aliases import STEP_ALIASES, accepts_aliases
from .observables import kinetic_energy, mean_height
from .collisions import advance_with_collisions, as_load_direction
from .integrators import limited_slope, linear_drive_weights
from .presets import INTEGRATORS, timestep_at
from .spheres import fixed_mask, periodic_lengths


class EffectiveStokesDynamics(MolecularDynamics):
    """Integrate eq. (1) of Ichiki & Hayakawa with elastic hard-sphere collisions.

    With ``integrator="frozen"`` ``V`` is frozen over each step at its value at the start
    of the step and ``St dU/dt = -U + V`` is integrated exactly:
    ``U(t) = V + (U0 - V) e^{-t/St}``, ``x(t) = x0 + V t + St (U0 - V)(1 - e^{-t/St})``
    — stable for any ``dt/St``; ``St = 0`` is the overdamped limit ``dx/dt = V``.
    The only time-discretisation error is the freezing of ``V`` (first order in
    ``dt``).  ``integrator="linear"`` extrapolates ``V`` linearly over the step from the
    last two solves and integrates that exactly (second order; the same solves, no extra
    one; :mod:`ase_fluidbed.integrators`); ``tests/test_dynamics.py`` measures both orders.  Contacts inside the step are
    found by time of impact and resolved as elastic momentum exchange
    (:func:`ase_fluidbed.collisions.advance_with_collisions`).

    Parameters
    ----------
    atoms : ase.Atoms
        Spheres (see :mod:`ase_fluidbed.spheres`) with a calculator providing
        ``terminal_velocities`` (normally :class:`~ase_fluidbed.StokesianCalculator`).
    timestep : float, optional
        Time step [a/U0] (reduced units, *not* ASE fs).  Default: the time step of the
        calculator's preset at this ``stokes`` (:meth:`ase_fluidbed.presets.Preset.timestep_at`;
        the fast preset takes a shorter step below St = 10).
    stokes : float
        Effective Stokes number ``St`` [a/U0], the velocity relaxation time; ``>= 0``.
    integrator : "frozen" | "linear", optional
        ``"frozen"``: ``V`` constant over a step (first order).  ``"linear"``: ``V``
        linear over a step with the slope of the last two solves, integrated exactly
        (second order, no extra solve; :mod:`ase_fluidbed.integrators`).  Default: the
        calculator's preset's.
    trajectory, loginterval, append_trajectory
        As for :class:`ase.md.md.MolecularDynamics`.
    logfile : str or file, optional
        If given, a :class:`FluidBedLogger` (reduced units) is attached; ``"-"`` is stdout.
    max_step_overlap : float
        Largest overlap ``2 - distance`` [a] any pair may keep after a step (the bound of
        the collision step's end-of-step projection, ``advance_with_collisions``); not
        the calculator's check of its input positions (``max_input_overlap``).
        ``overlap_tol``: accepted alias of ``max_step_overlap`` (also a read-only
        attribute).
    max_events : int, optional
        Cap of collision events per step (see :mod:`ase_fluidbed.collisions`).
    load_direction : array_like, shape (3,) or "gravity" or None
        Direction that presses resting contact networks onto the fixed spheres (orders
        their projection from the support up; ``advance_with_collisions``).
        ``"gravity"`` (default): ``(0, 0, sign(g))`` from the calculator's ``gravity``
        parameter (``-1``: down), else the mean terminal velocity.  The mean ``V`` of a
        fluidized bed can point up, away from the distributor; ordering by it made a
        dense bed at St = 0.1 hit the event cap in 9 steps of 10 (334 ms a step against
        1.2 ms with gravity, ``benchmarks/bench_collisions.py``).

    Attributes
    ----------
    total_collisions, capped_steps, projected_steps : int
        Since construction: elastic collisions, steps whose collision kernel hit its event
        cap, steps whose end-of-step overlap projection moved spheres (a contact it did not
        resolve; both should stay 0 in a healthy run).
    last_step : dict
        Statistics of the last step: ``collisions``, ``max_overlap``, ``capped``,
        ``projected`` (the collision kernel's end-of-step overlap projection moved
        spheres: a contact it did not resolve), ``contact_force`` (3,) — eq. (1)'s contact force summed over the mobile spheres and
        averaged over the step, ``(St dU + dx - V dt) / dt`` (unit-resistance units of
        eq. (1)).  Contacts between mobile spheres cancel in it exactly only at St = 0:
        the collision kernel follows straight chords between contacts, which leaves an
        ``O(dt^2 |U - V| / St)`` error per collision; it estimates the push of the fixed
        spheres, not more — and ``seconds_hydro``, ``seconds_collisions``,
        ``seconds_total``.
    """

    @accepts_aliases(STEP_ALIASES, "EffectiveStokesDynamics")
    def __init__(self, atoms, timestep=None, stokes=None, *, trajectory=None, logfile=None,
                 loginterval=1, max_step_overlap=1e-9, max_events=None, load_direction="gravity",
                 integrator=None, **kwargs):
        if stokes is None:
            raise TypeError("EffectiveStokesDynamics needs stokes= (St, the velocity "
                            "relaxation time of eq. (1) [a/U0])")
        if atoms.calc is None:
            raise ValueError("atoms has no calculator: attach a StokesianCalculator first")
        self._check_constraints(atoms)
        stokes = float(stokes)
        timestep, integrator = self._preset_defaults(atoms.calc, timestep, integrator, stokes)
        timestep = float(timestep)
        if not (np.isfinite(timestep) and timestep > 0):
            raise ValueError(f"timestep must be a positive number [a/U0], got {timestep!r}")
        if stokes == np.inf:
            raise ValueError("stokes (St) must be finite: St = inf is ballistic motion that "
                             "never relaxes to the terminal velocity, outside the model of "
                             "paper eq. (1); use a large finite St (e.g. 1e6)")
        if not (np.isfinite(stokes) and stokes >= 0):
            raise ValueError(f"stokes (St) must be >= 0 and finite [a/U0], got {stokes!r}")
        # Attributes before super().__init__(), which may already call into them.
        self.stokes = stokes
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        self.integrator = integrator
        self._history = None  # the last step's V, dt, end positions, fixed mask, slope
        self._pending_slope = None  # this step's unlimited slope, kept once it is taken
        self.max_step_overlap = float(max_step_overlap)
        self.max_events = max_events
        self.load_direction = self._load(atoms, load_direction)
        self.last_step = dict(collisions=0, max_overlap=0.0, capped=False, projected=False,
                              contact_force=np.zeros(3), seconds_hydro=0.0,
                              seconds_collisions=0.0, seconds_total=0.0)
        self.total_collisions = 0
        self.capped_steps = 0
        self.projected_steps = 0
        super().__init__(atoms, timestep, trajectory=trajectory, logfile=None,
                         loginterval=loginterval, **kwargs)
        periodic_lengths(atoms)  # validates pbc / cell now rather than mid-run
        self._stamp_time()
        if logfile is not None:
            logger = FluidBedLogger(self, logfile)
            self.attach(logger, loginterval)
            self._fluidbed_logger = logger
            self.closelater(logger)  # closed with the dynamics (close() / context manager)

    @property
    def overlap_tol(self):
        """Accepted alias of ``max_step_overlap`` (read-only)."""
        return self.max_step_overlap

    @staticmethod
    def _check_constraints(atoms):
        # the dynamics moves spheres itself (positions set without apply_constraint):
        # FixAtoms is what it understands (the fixed spheres); anything else would be
        # silently ignored
        from ase.constraints import FixAtoms

        other = [type(c).__name__ for c in atoms.constraints if not isinstance(c, FixAtoms)]
        if other:
            raise ValueError(f"EffectiveStokesDynamics honours only FixAtoms (the fixed "
                             f"spheres); remove the constraint(s) {other}")

    @staticmethod
    def _preset_defaults(calc, timestep, integrator, stokes):
        # the calculator's preset (ase_fluidbed.presets) carries the time step (perhaps as
        # a rule of St) and the integrator; a foreign calculator has none: give them
        params = getattr(calc, "parameters", None) or {}
        if timestep is None:
            timestep = params.get("timestep")
            if timestep is None:
                raise TypeError("timestep= is needed: the calculator has no preset time step")
            if np.isfinite(stokes) and stokes >= 0:  # else refused by the caller
                timestep = timestep_at(params.get("stokes_timesteps") or (), timestep, stokes)
        if integrator is None:
            integrator = params.get("integrator", "frozen")
        return timestep, integrator

    @staticmethod
    def _load(atoms, load_direction):
        if load_direction is None:
            return None
        if isinstance(load_direction, str):
            if load_direction != "gravity":
                raise ValueError(f"load_direction must be 'gravity', None or a 3-vector, got "
                                 f"{load_direction!r}")
            g = getattr(atoms.calc, "parameters", {}).get("gravity")
            if g is None or not np.isfinite(float(g)) or float(g) == 0.0:
                return None
            return np.array([0.0, 0.0, float(np.sign(float(g)))])
        return as_load_direction(load_direction)

    def todict(self):
        d = super().todict()
        d.update(stokes=self.stokes, max_step_overlap=self.max_step_overlap,
                 integrator=self.integrator, max_events=self.max_events,
                 load_direction=None if self.load_direction is None
                 else [float(x) for x in self.load_direction], time_unit="a/U0")
        return d

    def step(self):
        t0 = time.perf_counter()
        atoms = self.atoms
        v = self._hydrodynamics(lambda: atoms.calc.get_property("terminal_velocities", atoms))
        t1 = time.perf_counter()
        fixed = fixed_mask(atoms)
        u = atoms.get_velocities()
        drive, correction = self._drive(v, fixed)
        self._check_step_length(u, drive, fixed)
        res = advance_with_collisions(atoms.positions, u, drive, fixed, periodic_lengths(atoms),
                                      self.dt, self.stokes,
                                      max_step_overlap=self.max_step_overlap,
                                      max_events=self.max_events,
                                      load_direction=self.load_direction)
        mob = ~fixed
        # eq. (1) integrated over the step, int F_c dt = St dU + dx - V dt, summed over
        # the mobile spheres: the fixed spheres' push, up to the chords' error (docstring)
        contact = (self.stokes * (res.velocities[mob] - u[mob]) + res.positions[mob]
                   - atoms.positions[mob] - drive[mob] * self.dt).sum(axis=0) / self.dt
        if correction is not None:
            res.velocities[mob] += correction[mob]
        t2 = time.perf_counter()
        if not (np.isfinite(res.positions).all() and np.isfinite(res.velocities).all()):
            bad = np.flatnonzero(~(np.isfinite(res.positions).all(1)
                                   & np.isfinite(res.velocities).all(1)))
            raise FloatingPointError(
                f"non-finite state after step {self.nsteps + 1} (t = {self.get_time():g}) "
                f"for spheres {bad[:10].tolist()}")
        atoms.set_positions(res.positions, apply_constraint=False)
        atoms.set_velocities(res.velocities)
        atoms.arrays["terminal_velocity"] = np.array(v)
        self._remember(v, fixed)
        self.total_collisions += int(res.n_collisions)
        self.capped_steps += bool(res.capped)
        self.projected_steps += bool(res.projected)
        t3 = time.perf_counter()
        self.last_step = dict(collisions=int(res.n_collisions), max_overlap=float(res.max_overlap),
                              capped=bool(res.capped), projected=bool(res.projected),
                              contact_force=contact,
                              seconds_hydro=t1 - t0,
                              seconds_collisions=t2 - t1, seconds_total=t3 - t0)

    def _drive(self, v, fixed):
        """The constant drive for the collision kernel and the velocity correction.

        ``"frozen"``: ``V_n`` and none.  ``"linear"``: ``V_n + w A`` and ``c A`` with the
        limited slope ``A`` of the last solves (:func:`~ase_fluidbed.integrators.limited_slope`,
        :mod:`ase_fluidbed.integrators`).  The first step, and a step after the positions,
        the fixed mask or the number of spheres were changed from outside, has no slope and
        is frozen.
        """
        if self.integrator == "frozen":
            return v, None
        h = self._history
        if h is not None and (h["v"].shape != v.shape or not np.array_equal(h["fixed"], fixed)
                              or not np.array_equal(h["x"], self.atoms.positions)):
            h = self._history = None
        if h is None:
            self._pending_slope = None
            return v, None
        raw = (v - h["v"]) / h["dt"]
        self._pending_slope = raw  # the history's next slope, once the step is taken
        slope = limited_slope(raw, h.get("slope"))
        w, c = linear_drive_weights(self.dt, self.stokes)
        return v + w * slope, c * slope

    def _remember(self, v, fixed):
        if self.integrator == "frozen":
            return
        slope = self._pending_slope
        self._history = dict(v=np.array(v), dt=self.dt, x=self.atoms.positions.copy(),
                             fixed=fixed.copy())
        if slope is not None:
            self._history["slope"] = slope
        self._pending_slope = None

    def integrator_state(self):
        """Arrays the ``"linear"`` integrator carries between steps (for checkpoints).

        Returns
        -------
        dict
            ``{}`` for ``"frozen"`` or before the first step, else ``v`` (N, 3) [U0] (the
            last terminal velocities), ``dt`` [a/U0] (the last step), ``x`` (N, 3) [a]
            (the positions after it), ``fixed`` (N,) and, after the second step, ``slope``
            (N, 3) [U0^2/a] (the unlimited slope of the last step).
        """
        if self._history is None:
            return {}
        return {k: (np.float64(v) if k == "dt" else v) for k, v in self._history.items()}

    def set_integrator_state(self, state):
        """Restore what :meth:`integrator_state` returned (a resumed run continues exactly)."""
        if not state or self.integrator == "frozen":
            self._history = None
            return
        self._history = {k: (float(v) if k == "dt" else np.array(v)) for k, v in state.items()}
        self._history["fixed"] = self._history["fixed"].astype(bool)

    def _hydrodynamics(self, call):
        # A non-finite solve is reported with where it happened (the calculator only knows
        # the spheres); the atoms still hold the last finite state for a checkpoint.
        try:
            return call()
        except FloatingPointError as exc:
            raise FloatingPointError(
                f"hydrodynamic solve at step {self.nsteps} (t = {self.get_time():g} a/U0): "
                f"{exc}") from exc

    def _check_step_length(self, u, v, fixed):
        # A sphere that crosses half a periodic length in one step makes every minimum-image
        # distance ambiguous (it passes through images and the distributor unseen).
        lengths = periodic_lengths(self.atoms)
        if lengths is None or fixed.all():
            return
        mob = ~fixed
        reach = np.maximum(np.abs(u[mob]), np.abs(v[mob])) * self.dt  # bounds the free flight
        ratio = reach / (0.5 * lengths)
        k = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        if ratio[k] > 1.0:
            axis = "xyz"[k[1]]
            sphere = int(np.flatnonzero(mob)[k[0]])
            raise ValueError(
                f"in one step of {self.dt:g} a/U0 sphere {sphere} would move up to "
                f"{reach[k]:.3g} a along {axis}, more than half the cell length "
                f"L{axis} = {lengths[k[1]]:g} a (cell height Lz = {lengths[2]:g} a): the flow "
                "is too strong for this time step; reduce the time step")

    def _stamp_time(self):
        # Writers attached with dyn.attach(writer.write) see only the atoms: give them the
        # reduced time and step there.
        self.atoms.info["time"] = self.get_time()
        self.atoms.info["step"] = self.nsteps

    def _refresh_properties(self):
        # ASE refreshes the calculator after every step (for its forces); here that is the
        # hydrodynamic solve at the new positions, which the next step's terminal
        # velocities reuse — so it is timed here and booked to the step just finished.
        # Only the terminal velocities are asked for: forces (a dense product) are
        # computed from the same solve when an observer or writer asks for them.
        self._stamp_time()
        t0 = time.perf_counter()
        atoms = self.atoms
        self._hydrodynamics(lambda: atoms.calc.get_property("terminal_velocities", atoms))
        dt = time.perf_counter() - t0
        self.last_step["seconds_hydro"] += dt
        self.last_step["seconds_total"] += dt


class FluidBedLogger:
    """Log line per call in reduced units: time, E, H, collisions, overlap, seconds/step.

    ``E`` and ``H`` are the paper's kinetic energy per sphere and mean height of the
    mobile spheres (:mod:`ase_fluidbed.observables`).  ASE's ``MDLogger``
    prints ps and K, which mean nothing here.
    """

    header = f"{'time[a/U0]':>12} {'step':>8} {'E[U0^2]':>12} {'H[a]':>10} {'coll':>6} " \
             f"{'overlap[a]':>11} {'s/step':>9}\n"

    def __init__(self, dyn, logfile="-"):
        self.dyn = dyn
        if logfile == "-":
            self.file, self._own = sys.stdout, False
        elif isinstance(logfile, str):
            self.file, self._own = open(logfile, "a"), True
        else:
            self.file, self._own = logfile, False
        self.file.write(self.header)
        self.file.flush()

    def __call__(self):
        atoms = self.dyn.atoms
        mobile = ~fixed_mask(atoms)
        st = self.dyn.last_step
        self.file.write(
            f"{self.dyn.get_time():12.4f} {self.dyn.nsteps:8d} "
            f"{kinetic_energy(atoms.get_velocities(), mobile):12.6e} "
            f"{mean_height(atoms.positions, mobile):10.4f} {st['collisions']:6d} "
            f"{st['max_overlap']:11.3e} {st['seconds_total']:9.4f}\n")
        self.file.flush()

    def close(self):
        if self._own and not self.file.closed:
            self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
