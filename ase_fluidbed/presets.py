"""Presets: named settings of the numerics, one source of truth for every entry point.

A preset fixes how the model is *solved* — the far-field refresh and precision, the
Ewald tolerance, the linear solver, the time step and the time integrator — never what
the model *is*: the lubrication range (``lub_cutoff`` 4 a) and the two-body cut-off
(``min_gap``) are the paper's in every preset.  The lubrication range is part of the
model rather than a numerical knob: the two-body remainder ``R_2B - (M^inf_2B)^-1``
decays only like ``r^-4``, so terminal velocities keep moving as the range grows (by
~10 % of max |V| from 4 a to 6 a in a developed bed); 4 a is the paper author's choice
(his libstokes default).  ``benchmarks/bench_throughput.py`` measures what the range
does to the observables.

``"paper"``
    The paper's model solved strictly: ``M^inf`` rebuilt at every solve, Ewald
    tolerance 1e-6, a double-precision Cholesky factorization at every solve, time step
    0.05 a/U0 with ``V`` frozen over the step (first order).  Bitwise the trajectories
    of the package's defaults before presets existed.
``"fast"`` (the default)
    Time step 0.5 a/U0 at St >= 10, 0.35 at 1 <= St < 10 and 0.25 below
    (:data:`FAST_STOKES_TIMESTEPS`, :meth:`Preset.timestep_at`), ``V`` linear over a step
    (second order), ``M^inf`` at every solve (``ewald_tol`` 1e-5, single-precision
    inversion), a single-precision factor refined by CG to 1e-6.  In the developed bed
    at St = 10, ~11x the paper preset's simulated time per second (4.3 Cholesky(798) per
    a/U0); the shorter steps cost 1.4x (0.35) and 2x (0.25) more.  Why the step depends
    on St: in the statistical test of ``benchmarks/bench_throughput.py`` (Ē, H̄, V_H,
    C4/C2², D_x against ``"paper"``) dt 0.5 agrees at (0.3, 10) and (0.15, 10) (Ē within
    2.3 % and 0.5 %, < 1 sigma; dt 0.75 too), but at (0.3, 1), 9 seeds x 3000 a/U0, it
    biases Ē by +2.6 % (5.0 sigma) and C4/C2² by +6.0 % (2.9 sigma); dt 0.35 agrees there
    (Ē +0.3 %, 0.6 sigma; chi^2 = 3.8 for 5 differences).  At (0.3, 0.1) (2 seeds x
    2000 a/U0) Ē is +8.8 % (5.9 sigma) at dt 0.5, +5.0 % (3.3 sigma) at 0.35 and +0.8 %
    (0.4 sigma) at 0.25.  The bias grows as St falls (at St = 10 the spheres'
    inertia averages the error of ``V`` over a step; at small St they follow it), so
    between measured St the step is the one that passed at the smaller St.  Known
    limit: in one settled bed at u_inf = 0.05, St = 0.1 (``paper_bed(1)``), which the
    paper preset keeps at rest (Ē 5e-7), the fast knobs leave a slow motion (Ē 1.3e-3,
    1.0e-3, 1.5e-4 at dt 0.5, 0.35, 0.25).
``"reference"``
    A tight setting for validation: Ewald tolerance 1e-8, ``M^inf`` every solve,
    time step 0.01 a/U0 with the second-order integrator.

Every entry point reads this registry: :class:`~ase_fluidbed.StokesianCalculator`
(``preset=``), :class:`~ase_fluidbed.EffectiveStokesDynamics` (its default time step and
integrator come from the calculator's preset), ``ase-fluidbed run/sweep --preset``,
the sweeps, the examples and the benchmarks.  The functional API
(:func:`ase_fluidbed.hydro.terminal_velocities`, ``HydroSettings``) keeps its own
tight defaults and knows nothing of presets.

Knob names say what they bound: ``ewald_tol`` (the Ewald accuracy of ``M^inf``
[1/(6 pi mu a)]) and ``solve_rtol`` (the relative residual at which the iterative
solves stop).  The old names ``tol`` and ``cg_tol`` are accepted aliases
(:mod:`ase_fluidbed.aliases`): in :func:`resolve_preset` and as keys of
:attr:`Preset.knobs` (``preset.knobs["tol"]`` reads ``ewald_tol``); records
(:meth:`Preset.todict`, ``overrides``) hold the new names.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType

from .aliases import KNOB_ALIASES, AliasedMapping, accepts_aliases

#: Calculator knobs a preset sets (all of the calculator's numerical knobs).
CALCULATOR_KNOBS = ("ewald_tol", "lub_cutoff", "min_gap", "far_field_refresh",
                    "far_field_precision", "linear_solver", "solve_rtol", "pair_skin")
#: Old names of preset knobs, accepted aliases (:mod:`ase_fluidbed.aliases`).
KNOB_NAME_ALIASES = MappingProxyType({k: v for k, v in KNOB_ALIASES.items()
                                      if v in CALCULATOR_KNOBS})
#: Knobs that define the model, not its numerics: equal in every preset.
MODEL_KNOBS = ("lub_cutoff", "min_gap")
#: Time integrators of :class:`~ase_fluidbed.EffectiveStokesDynamics`.
INTEGRATORS = ("frozen", "linear")
DEFAULT_PRESET = "fast"


@dataclass(frozen=True)
class Preset:
    """A resolved preset: calculator knobs, time step [a/U0] and integrator.

    Attributes
    ----------
    name : str
        Registry name (``"custom"`` never appears: overrides keep the base's name and
        are listed in ``overrides``).
    knobs : Mapping
        Every knob of :data:`CALCULATOR_KNOBS` (read-only; iterates the new names, a
        lookup by an old name — ``knobs["tol"]`` — reads its new one).
    timestep : float
        Time step [a/U0]: the only one, or the step of the largest St when
        ``stokes_timesteps`` is a rule (:meth:`timestep_at` gives a run's step).
    integrator : str
        ``"frozen"`` (V constant over a step, first order) or ``"linear"`` (V linear
        in time over a step, second order; :mod:`ase_fluidbed.dynamics`).
    overrides : tuple of str
        Names of the entries that differ from the registry's preset.
    stokes_timesteps : tuple of (float, float)
        The time step as a rule of the Stokes number: ``(St_min, dt)`` pairs, ``St_min``
        decreasing to 0; a run at ``St`` takes the ``dt`` of the first pair with
        ``St >= St_min`` (:meth:`timestep_at`).  Empty: ``timestep`` at every St (the
        rule is dropped when a time step is given explicitly).  ``timestep`` is then the
        step of the largest St.
    """

    name: str
    knobs: Mapping
    timestep: float
    integrator: str
    overrides: tuple = field(default=())
    stokes_timesteps: tuple = field(default=())

    def timestep_at(self, stokes):
        """The time step [a/U0] of a run at Stokes number ``stokes`` (>= 0)."""
        return timestep_at(self.stokes_timesteps, self.timestep, stokes)

    def calculator_knobs(self):
        """The calculator knobs as a plain dict (a copy)."""
        return dict(self.knobs)

    def simulate_knobs(self):
        """Keyword arguments of :func:`~ase_fluidbed.runner.simulate_point` (and sweeps)
        that reproduce this preset: its name, integrator and every calculator knob (the
        time step is the separate ``dt``)."""
        return dict(preset=self.name, integrator=self.integrator, **self.calculator_knobs())

    def todict(self):
        """JSON-able record: name, every resolved knob, time step, integrator, overrides."""
        return dict(preset=self.name, **self.calculator_knobs(), timestep=self.timestep,
                    stokes_timesteps=[list(p) for p in self.stokes_timesteps],
                    integrator=self.integrator, overrides=list(self.overrides))


def timestep_at(rule, timestep, stokes):
    """The time step [a/U0] at Stokes number ``stokes`` (>= 0) of a rule of St.

    ``rule``: ``(St_min, dt)`` pairs, ``St_min`` decreasing to 0 (a preset's
    ``stokes_timesteps``, or its record in a calculator's parameters); the first pair with
    ``stokes >= St_min`` gives the step.  An empty rule: ``timestep`` at every St.
    """
    stokes = float(stokes)
    if not stokes >= 0:
        raise ValueError(f"stokes (St) must be >= 0, got {stokes!r}")
    for st_min, dt in rule:
        if stokes >= st_min:
            return float(dt)
    return float(timestep)


def _preset(name, timestep, integrator, stokes_timesteps=(), **knobs):
    missing = set(CALCULATOR_KNOBS) - set(knobs)
    assert not missing, missing
    rule = tuple((float(st), float(dt)) for st, dt in stokes_timesteps)
    assert not rule or (rule[-1][0] == 0.0 and rule[0][1] == timestep
                        and all(a[0] > b[0] for a, b in zip(rule, rule[1:])))
    return Preset(name, _knobs(knobs), float(timestep), integrator, stokes_timesteps=rule)


def _knobs(knobs):
    return AliasedMapping(knobs, KNOB_NAME_ALIASES)


_PAPER_MODEL = dict(lub_cutoff=4.0, min_gap=1e-6)
#: The fast preset's time step against St (module docstring: the measurements behind it).
FAST_STOKES_TIMESTEPS = ((10.0, 0.5), (1.0, 0.35), (0.0, 0.25))

PRESETS = MappingProxyType({
    "paper": _preset("paper", 0.05, "frozen", ewald_tol=1e-6, far_field_refresh=0.0,
                     far_field_precision="double", linear_solver="direct", solve_rtol=1e-8,
                     pair_skin=0.5, **_PAPER_MODEL),
    "fast": _preset("fast", 0.5, "linear", stokes_timesteps=FAST_STOKES_TIMESTEPS,
                    ewald_tol=1e-5, far_field_refresh=0.0,
                    far_field_precision="single", linear_solver="mixed", solve_rtol=1e-6,
                    pair_skin=0.5, **_PAPER_MODEL),
    "reference": _preset("reference", 0.01, "linear", ewald_tol=1e-8, far_field_refresh=0.0,
                         far_field_precision="double", linear_solver="direct",
                         solve_rtol=1e-10, pair_skin=0.5, **_PAPER_MODEL),
})


@accepts_aliases(KNOB_NAME_ALIASES, "resolve_preset")
def resolve_preset(name=DEFAULT_PRESET, *, timestep=None, integrator=None, **overrides):
    """The registry's preset ``name`` with ``overrides`` applied.

    Parameters
    ----------
    name : str
        One of :data:`PRESETS`.
    timestep : float, optional
        Time step [a/U0] instead of the preset's, at every St (it replaces the preset's
        rule of St, ``stokes_timesteps``).
    integrator : str, optional
        One of :data:`INTEGRATORS` instead of the preset's.
    **overrides
        Calculator knobs of :data:`CALCULATOR_KNOBS`; ``None`` keeps the preset's value.
        ``tol``, ``cg_tol``: accepted aliases of ``ewald_tol``, ``solve_rtol``.

    Returns
    -------
    Preset

    Raises
    ------
    ValueError
        Unknown preset, knob or integrator, or a non-positive time step.
    TypeError
        An old knob name given with its new one.
    """
    if isinstance(name, Preset):  # a resolved preset: its values are the base
        # a preset with a rule has the registry's (rules are not overridable): keep it
        if timestep is None and not name.stokes_timesteps:
            timestep = name.timestep
        return resolve_preset(name.name, timestep=timestep,
                              integrator=name.integrator if integrator is None else integrator,
                              **{**dict(name.knobs), **overrides})
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; known: {sorted(PRESETS)}")
    else:
        base = PRESETS[name]
    unknown = set(overrides) - set(CALCULATOR_KNOBS)
    if unknown:
        raise ValueError(f"unknown preset knob(s) {sorted(unknown)}; known: {CALCULATOR_KNOBS}")
    knobs = dict(base.knobs)
    given = {k: v for k, v in overrides.items() if v is not None}
    if given.get("linear_solver") == "matrix_free":
        # no far-field matrix exists there: the preset's far-field knobs cannot apply
        knobs.update(far_field_refresh=0.0, far_field_precision="double")
    knobs.update(given)
    if timestep is not None:  # a step given explicitly holds at every St
        base = replace(base, stokes_timesteps=())
    ts = base.timestep if timestep is None else float(timestep)
    if not ts > 0 or ts != ts or ts == float("inf"):
        raise ValueError(f"dt must be a positive time [a/U0] (the time step), got {timestep!r}")
    rule = PRESETS[name].stokes_timesteps
    integ = base.integrator if integrator is None else str(integrator)
    if integ not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    diff = tuple(sorted(k for k in knobs if knobs[k] != base.knobs[k]))
    diff += (("timestep",) * (ts != base.timestep or base.stokes_timesteps != rule)
             + ("integrator",) * (integ != base.integrator))
    return replace(base, knobs=_knobs(knobs), timestep=ts, integrator=integ,
                   overrides=diff)
