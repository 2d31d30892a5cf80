"""Hard numerical cases, the soak harness and the crash harness of the stress suite.

Shared by ``tests/stress/test_stress.py``, ``tests/test_soak.py`` and
``benchmarks/stress_report.py`` (which writes ``benchmarks/results/stress_report.{json,md}``).
Nothing here asserts: every harness returns a JSON-able record and the callers decide.

Units are reduced (:mod:`ase_fluidbed.units`): lengths in ``a`` (contact distance 2),
velocities in ``U0``, times in ``a/U0``.

Pass criteria of a stress case (:func:`run_case`)
-------------------------------------------------
* no exception, and positions, velocities and terminal velocities finite after every step;
* after every step no pair (over all periodic images, checked independently with
  :func:`ase_fluidbed.collisions.find_overlaps`) overlaps by more than the documented
  tolerance of :class:`~ase_fluidbed.EffectiveStokesDynamics` (``overlap_tol = 1e-9 a``);
* the condition number ``kappa`` of the resistance matrix ``R`` (the one the step really
  used, ``calc.solution.resistance``; largest over the sampled steps) is reported, and the
  round-off of the solve stays below the Ewald accuracy: ``kappa * eps <= tol``;
* the case's own geometric check (no tunnelling through a fixed sphere, the wedged
  sphere stays wedged, ...);
* the physics of every collision step (:func:`collision_physics`, from the steps the
  dynamics really took): contacts are resolved inside the step — neither the event cap
  nor the end-of-step overlap projection acts (that projection is what guarantees the
  overlap above, so the overlap alone proves nothing); momentum is conserved where no
  fixed sphere can act; an isolated elastic exchange conserves the kinetic energy (and,
  between mobile spheres, the momentum) at its time of contact;
* the case's own physics (``Case.physics``: the wedged sphere and the pressed bed end at
  rest, a lone pair collides exactly once, ...).
"""
from __future__ import annotations

import contextlib
import glob
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

DOC_OVERLAP_TOL = 1e-9
"""Documented post-step overlap guarantee [a] (``EffectiveStokesDynamics(overlap_tol=1e-9)``)."""

EPS = float(np.finfo(float).eps)
DEFAULT_EWALD_TOL = 1e-6  # StokesianCalculator default ``tol``
KAPPA_LIMIT = DEFAULT_EWALD_TOL / EPS
"""Largest acceptable condition number: solve round-off ``kappa eps`` below the Ewald ``tol``."""


# --------------------------------------------------------------------------------------
# scenes of the stress cases
# --------------------------------------------------------------------------------------
def _spheres(positions, cell, fixed=None, velocities=None):
    from ase_fluidbed.spheres import make_spheres

    positions = np.asarray(positions, float)
    v = np.zeros_like(positions) if velocities is None else np.asarray(velocities, float)
    return make_spheres(positions, cell=cell, fixed=fixed, velocities=v)


def approach_fixed(gap):
    """A mobile sphere falling at ``U = -1`` onto a fixed one, gap ``gap`` [a]."""
    return _spheres([[6.0, 0, 1.0], [6.0, 0, 3.0 + gap]], (12.0, 2.0, 20.0),
                    fixed=[True, False], velocities=[[0, 0, 0], [0, 0, -1.0]])


def approach_pair(gap):
    """Two mobile spheres approaching head on at relative speed 2 (free space), gap ``gap``."""
    return _spheres([[0.0, 0, 0], [2.0 + gap, 0, 0]], None,
                    velocities=[[1.0, 0, 0], [-1.0, 0, 0]])


def approach_oblique(gap):
    """Oblique approach in a 3D periodic cell (not planar), gap ``gap`` along (1, 1, 1)."""
    n = np.ones(3) / math.sqrt(3.0)
    x0 = np.array([4.0, 4.0, 4.0])
    return _spheres([x0, x0 + (2.0 + gap) * n], (10.0, 10.0, 10.0),
                    velocities=[0.5 * n + [0.1, 0, 0], -0.5 * n])


def wedged_planar(gap=1e-10):
    """A mobile sphere resting in the dip of two fixed spheres 2.4 a apart (gaps ``gap``)."""
    h = math.sqrt(4.0 - 1.2 ** 2)
    return _spheres([[4.8, 0, 1.0], [7.2, 0, 1.0], [6.0, 0, 1.0 + h + gap]], (12.0, 2.0, 20.0),
                    fixed=[True, True, False])


def wedged_between(gap=1e-10):
    """A mobile sphere jammed on the line between two fixed spheres (gaps ``gap`` each)."""
    return _spheres([[6.0 - 2.0 - gap, 0, 5.0], [6.0 + 2.0 + gap, 0, 5.0], [6.0, 0, 5.0]],
                    (12.0, 2.0, 20.0), fixed=[True, True, False],
                    velocities=[[0, 0, 0], [0, 0, 0], [0.7, 0, 0]])


def wedged_tripod(gap=1e-10):
    """A mobile sphere resting on three fixed spheres (3D, equilateral side 2.4 a)."""
    side = 2.4
    rc = side / math.sqrt(3.0)
    ang = np.array([0.0, 2.0, 4.0]) * math.pi / 3.0
    c = np.array([6.0, 6.0, 1.0])
    base = c + np.stack([rc * np.cos(ang), rc * np.sin(ang), np.zeros(3)], axis=1)
    top = c + [0.0, 0.0, math.sqrt(4.0 - rc ** 2) + gap]
    return _spheres(np.vstack([base, top]), (12.0, 12.0, 20.0), fixed=[True, True, True, False])


def close_packed(rows=4, per_row=6, gap=1e-9):
    """Hexagonally close-packed planar bed on a closed distributor (all gaps ``gap``)."""
    s = 2.0 * (1.0 + gap)
    lx = per_row * s
    fixed_x = (np.arange(per_row) + 0.5) * s
    pos = [[x, 0.0, 1.0] for x in fixed_x]
    dz = s * math.sqrt(3.0) / 2.0
    for r in range(rows):
        off = 0.0 if r % 2 else 0.5 * s
        for k in range(per_row):
            pos.append([(fixed_x[k] + off) % lx, 0.0, 1.0 + (r + 1) * dz])
    n_f = per_row
    return _spheres(pos, (lx, 2.0, 40.0), fixed=np.arange(len(pos)) < n_f)


def close_packed_3d(layers=2, per_side=4, gap=1e-9):
    """Simple-cubic touching layers on a touching square distributor (3D, all gaps ``gap``)."""
    s = 2.0 * (1.0 + gap)
    g = (np.arange(per_side) + 0.5) * s
    gx, gy = np.meshgrid(g, g, indexing="ij")
    layer = np.stack([gx.ravel(), gy.ravel(), np.zeros(per_side ** 2)], axis=1)
    pos = np.vstack([layer + [0.0, 0.0, 1.0 + k * s] for k in range(layers + 1)])
    return _spheres(pos, (per_side * s, per_side * s, 30.0), fixed=np.arange(len(pos)) < per_side ** 2)


def column(n_mobile=5, width=2.0, gap=1e-10):
    """A vertical column in a cell exactly ``width`` wide: every sphere touches its images."""
    pos = [[1.0, 0.0, 1.0]] + [[1.0, 0.0, 1.0 + (k + 1) * (2.0 + gap)] for k in range(n_mobile)]
    return _spheres(pos, (width, 2.0, 30.0), fixed=np.arange(n_mobile + 1) < 1)


def column_3d(n_mobile=4):
    """A tilted 3D chain in a cell exactly 2 a wide in x (not planar: the full 3N solve)."""
    pos = [[1.0, 1.0, 1.0]]
    for k in range(n_mobile):
        pos.append([1.0, 1.0 + 1.2 * (k + 1), 1.0 + 1.6 * (k + 1) + 1e-9 * (k + 1)])
    return _spheres(pos, (2.0, 8.0, 30.0), fixed=np.arange(n_mobile + 1) < 1)


def small_bed():
    """The 24 + 4 sphere planar bed of ``tests/test_restart.py`` (settled, cached)."""
    from ase_fluidbed.scenes import bed

    return bed(24, 4, (12.0, 2.0, 40.0), planar=True, seed=0)


def paper_bed():
    """The paper's bed: 256 + 10 spheres, cell (34, 2, 100); Ly = 2, every sphere touches
    its own image in y."""
    from ase_fluidbed.scenes import paper_bed as pb

    return pb()


# --------------------------------------------------------------------------------------
# geometric checks (return None when fine, else a description of the failure)
# --------------------------------------------------------------------------------------
def _no_tunnelling(i, j):
    """Sphere ``j`` stays on the same side of ``i`` along their initial line of centres."""
    def check(a0, a):
        d0 = a0.positions[j] - a0.positions[i]
        d = a.positions[j] - a.positions[i]
        if float(d0 @ d) <= 0:
            return f"sphere {j} passed through sphere {i}: separation {d0} -> {d}"
        return None
    return check


def _stays_above(mobile, support_z, floor):
    def check(a0, a):
        z = a.positions[mobile, 2]
        if z < support_z + floor:
            return f"sphere {mobile} fell through its support: z = {z!r} < {support_z + floor!r}"
        return None
    return check


def _fixed_unmoved(a0, a):
    from ase_fluidbed.spheres import fixed_mask

    f = fixed_mask(a0)
    if not np.array_equal(a0.positions[f], a.positions[f]):
        return "a fixed sphere moved"
    return None


def _all(*checks):
    def check(a0, a):
        for c in checks:
            msg = c(a0, a)
            if msg:
                return msg
        return None
    return check


# --------------------------------------------------------------------------------------
# physics of the collision steps (from the steps recorded by run_case)
# --------------------------------------------------------------------------------------
def _free_flight_u(U, V, t, stokes):
    """``U(t)`` of eq. (1) without contacts (numpy oracle, not the package's kernel)."""
    if stokes == 0.0:
        return V.copy()
    if math.isinf(stokes):
        return U.copy()
    return V + (U - V) * math.exp(-t / stokes)


# round-off of the momentum sum of a step, relative to sum |U| + |V| + 1 (soak: ~1e-16)
MOMENTUM_RTOL = 1e-12
# the energy check inverts the relaxation after the contact, which multiplies round-off
# by e^{(dt - t_c)/St}: only done where that factor is below e^5
ENERGY_RTOL = 1e-9
_MAX_INVERSION = 5.0


def collision_physics(steps):
    """First violation of the physics every collision step must obey, else ``None``.

    ``steps``: the records of :func:`recording_collision_steps`.  Checked per step:

    * contacts are resolved inside the step: not ``capped`` (event cap) and not
      ``projected`` (the end-of-step overlap projection, which would otherwise hide an
      unresolved contact behind ``max_overlap <= overlap_tol``);
    * momentum: where no fixed sphere took part (no logged event with one, no projection
      of velocities or chords at all), ``sum U_end`` of the mobile spheres is the
      free-flight prediction — exchanges are pairwise and the relaxation is linear in U;
    * an isolated elastic exchange (one exchange in the step, nothing projected): at its
      time of contact ``t_c`` (from the event log) the kinetic energy of the pair is
      conserved (a mobile sphere off a fixed one keeps its speed), and a mobile pair's
      momentum too; ``U`` just before and after follow from eq. (1) without contacts.
    """
    for k, r in enumerate(steps):
        res, f = r["res"], r["fixed"]
        mob = ~f
        if res.capped:
            return f"step {k + 1}: the event cap was hit ({res.n_events} events)"
        if res.projected:
            return (f"step {k + 1}: the end-of-step overlap projection moved spheres: a "
                    f"contact was not resolved inside the step")
        log = res.event_log
        touches_fixed = bool((f[log["i"]] | f[log["j"]]).any()) if len(log) else False
        scale = float(np.abs(r["U"][mob]).sum() + np.abs(r["V"][mob]).sum() + 1.0)
        if not touches_fixed and res.n_held == 0 and res.n_constraints == 0:
            expect = _free_flight_u(r["U"][mob], r["V"][mob], r["dt"], r["stokes"]).sum(0)
            resid = float(np.abs(res.velocities[mob].sum(0) - expect).max())
            if resid > MOMENTUM_RTOL * scale:
                return f"step {k + 1}: momentum not conserved, residual {resid:.3g}"
        msg = _isolated_exchange_energy(r, k)
        if msg:
            return msg
    return None


def _isolated_exchange_energy(r, k):
    from ase_fluidbed.collisions import EVENT_CASCADE, EVENT_EXCHANGE

    res, f, st, dt = r["res"], r["fixed"], r["stokes"], r["dt"]
    log = res.event_log
    if res.n_collisions != 1 or res.n_held or res.n_constraints or st == 0.0:
        return None
    ex = np.flatnonzero(np.isin(log["kind"], (EVENT_EXCHANGE, EVENT_CASCADE)))
    if len(ex) != 1:
        return None
    e = log[ex[0]]
    tc, i, j = float(e["time"]), int(e["i"]), int(e["j"])
    if not math.isinf(st) and (dt - tc) / st > _MAX_INVERSION:
        return None
    ij = [x for x in (i, j) if not f[x]]
    U, V = r["U"][ij], r["V"][ij]
    before = _free_flight_u(U, V, tc, st)
    after = (res.velocities[ij] if math.isinf(st)
             else V + (res.velocities[ij] - V) * math.exp((dt - tc) / st))
    e0, e1 = float((before ** 2).sum()), float((after ** 2).sum())
    if abs(e1 - e0) > ENERGY_RTOL * max(e0, 1e-300):
        return (f"step {k + 1}: the exchange of {i} and {j} at t = {tc:.6g} changed the "
                f"kinetic energy {0.5 * e0:.12g} -> {0.5 * e1:.12g} (elastic: equal)")
    if len(ij) == 2:
        p0, p1 = before.sum(0), after.sum(0)
        if np.abs(p1 - p0).max() > ENERGY_RTOL * (np.abs(before).sum() + 1e-300):
            return f"step {k + 1}: the exchange of {i} and {j} changed their momentum"
    return None


def _at_rest(max_dx, max_u_over_v):
    """The mobile spheres barely move (``max_dx`` [a]) and end with ``|U|`` below
    ``max_u_over_v`` times the largest ``|V|`` pressing them (chattering limit)."""
    def physics(steps, a0, a):
        from ase_fluidbed.spheres import fixed_mask

        mob = ~fixed_mask(a0)
        dx = float(np.abs(a.positions[mob] - a0.positions[mob]).max())
        u = float(np.abs(steps[-1]["res"].velocities[mob]).max())
        v = float(np.abs(steps[-1]["V"][mob]).max())
        if dx > max_dx:
            return f"a resting sphere moved by {dx:.3g} a (> {max_dx:g})"
        if u > max_u_over_v * v:
            return f"resting spheres end with |U| = {u:.3g} against |V| = {v:.3g}"
        return None
    return physics


def _collides_once(steps, a0, a):
    """A lone pair brought into contact collides exactly once, elastically."""
    n = sum(r["res"].n_collisions for r in steps)
    held = sum(r["res"].n_held for r in steps)
    if n != 1 or held:
        return f"{n} elastic collisions and {held} holds, expected one collision"
    return None


# --------------------------------------------------------------------------------------
# the cases
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One stress case: a scene, the point ``(flow, St, dt)`` and a step count."""

    name: str
    group: str
    build: object
    flow: float
    stokes: float
    dt: float
    steps: int
    check: object = None
    knobs: dict = field(default_factory=dict)
    fast: bool = True
    """Part of the default (quick) test run; the others are ``slow``."""
    known_bug: str | None = None
    """Why the case fails today (a bug reported to the lead); the tests mark it xfail."""
    physics: object = None
    """``physics(steps, atoms0, atoms)``: the case's own physics (see :func:`run_case`)."""


def all_cases():
    """Every stress case of the issue (gaps, wedges, packing, St, dt/St, images)."""
    cases = []
    for g in (1e-4, 1e-6, 1e-8, 1e-10):
        cases.append(Case(f"gap{g:.0e}_onto_fixed", "gaps", lambda g=g: approach_fixed(g),
                          flow=0.0, stokes=1.0, dt=0.05, steps=30,
                          check=_all(_no_tunnelling(0, 1), _fixed_unmoved),
                          physics=_collides_once))
        cases.append(Case(f"gap{g:.0e}_head_on", "gaps", lambda g=g: approach_pair(g),
                          flow=0.0, stokes=10.0, dt=0.05, steps=30, check=_no_tunnelling(0, 1),
                          physics=_collides_once))
        cases.append(Case(f"gap{g:.0e}_oblique_3d", "gaps", lambda g=g: approach_oblique(g),
                          flow=0.0, stokes=1.0, dt=0.05, steps=20, check=_no_tunnelling(0, 1),
                          physics=_collides_once, fast=g in (1e-10,)))
    h = math.sqrt(4.0 - 1.2 ** 2)
    # a sphere wedged at gaps 1e-10 closes them and stays (chattering limit: U ~ 0, not
    # the V pressing it); measured 1.1e-10 a and |U| ~ 1e-12 U0
    wedged_rest = _at_rest(max_dx=1e-9, max_u_over_v=1e-3)
    cases += [
        Case("wedged_planar_rest", "wedged", wedged_planar, flow=0.0, stokes=0.1, dt=0.05,
             steps=60, check=_all(_stays_above(2, 1.0, h - 1e-6), _fixed_unmoved),
             physics=wedged_rest),
        Case("wedged_planar_St100", "wedged", wedged_planar, flow=0.0, stokes=100.0, dt=0.5,
             steps=40, check=_all(_stays_above(2, 1.0, h - 1e-6), _fixed_unmoved),
             physics=wedged_rest),
        Case("wedged_between_jammed", "wedged", wedged_between, flow=0.3, stokes=1.0, dt=0.05,
             steps=60, check=_all(_no_tunnelling(0, 2), _no_tunnelling(2, 1), _fixed_unmoved)),
        Case("wedged_tripod_3d", "wedged", wedged_tripod, flow=0.0, stokes=0.1, dt=0.05,
             steps=40, check=_all(_stays_above(3, 1.0, math.sqrt(4.0 - 2.4 ** 2 / 3.0) - 1e-6),
                                  _fixed_unmoved), physics=wedged_rest),
    ]
    # a bed pressed by the flow onto a closed distributor: its gaps (1e-9 per row) close
    # and it stays (measured: 9e-9 a; |U| / |V| = 1.5e-3 planar, 2e-13 in 3D)
    pressed_rest = _at_rest(max_dx=1e-7, max_u_over_v=1e-2)
    capped = ("known bug: the close-packed bed pressed by the flow at St <= dt hits the "
              "event cap (64 N + 1000 events) in {} of 40 steps, so the end-of-step overlap "
              "projection, not the contact solve, keeps it overlap-free (network events "
              "1e-7 dt apart along its force chains)")
    for flow in (-3.0, 1.0, 3.0, 10.0):
        cases.append(Case(f"close_packed_flow{flow:g}", "packed", close_packed, flow=flow,
                          stokes=1.0, dt=0.02, steps=40, check=_fixed_unmoved,
                          physics=pressed_rest if flow < 0 else None,
                          fast=flow in (-3.0, 3.0)))
    cases.append(Case("close_packed_St0_flow-3", "packed", close_packed, flow=-3.0, stokes=0.0,
                      dt=0.05, steps=40, check=_fixed_unmoved, physics=pressed_rest,
                      known_bug=capped.format(6)))
    cases.append(Case("close_packed_St0.1_flow-3", "packed", close_packed, flow=-3.0,
                      stokes=0.1, dt=0.05, steps=40, check=_fixed_unmoved, physics=pressed_rest,
                      fast=False, known_bug=capped.format(40)))
    cases.append(Case("close_packed_St0.01_flow-1", "packed", close_packed, flow=-1.0,
                      stokes=0.01, dt=0.05, steps=40, check=_fixed_unmoved, physics=pressed_rest,
                      fast=False, known_bug=capped.format(40)))
    for flow in (-3.0, 3.0):
        cases.append(Case(f"close_packed_3d_flow{flow:g}", "packed", close_packed_3d, flow=flow,
                          stokes=1.0, dt=0.02, steps=20, check=_fixed_unmoved,
                          physics=pressed_rest if flow < 0 else None, fast=flow > 0))
    for st in (0.0, 0.01, 0.1, 1.0, 10.0, 100.0, 1000.0):
        cases.append(Case(f"St{st:g}", "stokes", small_bed, flow=0.6, stokes=st, dt=0.05,
                          steps=40, check=_fixed_unmoved, fast=st in (0.01, 1000.0)))
    for ratio in (0.01, 0.1, 1.0, 10.0, 100.0):
        cases.append(Case(f"dt_over_St{ratio:g}", "dt/St", small_bed, flow=0.6,
                          stokes=0.1 / ratio, dt=0.1, steps=30, check=_fixed_unmoved,
                          fast=ratio in (0.01, 100.0)))
    cases += [
        Case("paper_cell_u0.3_St10", "images", paper_bed, flow=0.3, stokes=10.0, dt=0.05,
             steps=20, check=_fixed_unmoved),
        Case("paper_cell_u0.8_St1", "images", paper_bed, flow=0.8, stokes=1.0, dt=0.05,
             steps=20, check=_fixed_unmoved, fast=False),
        Case("cell_2a_column_u0.5", "images", column, flow=0.5, stokes=1.0, dt=0.05, steps=40,
             check=_all(_no_tunnelling(0, 1), _fixed_unmoved)),
        Case("cell_2a_column_u1.5", "images", column, flow=1.5, stokes=1.0, dt=0.05, steps=40,
             check=_fixed_unmoved),
        Case("cell_2a_chain_3d", "images", column_3d, flow=0.2, stokes=1.0, dt=0.05, steps=30,
             check=_fixed_unmoved),
    ]
    return cases


def get_case(name):
    for c in all_cases():
        if c.name == name:
            return c
    raise KeyError(name)


def _max_overlap(positions, cell):
    from ase_fluidbed.collisions import find_overlaps

    _, ov = find_overlaps(positions, cell, tol=0.0)
    return float(ov.max()) if len(ov) else 0.0


def _condition(calc):
    sol = calc.solution
    r = sol.resistance
    kappa = float(np.linalg.cond(r))
    kappa_mm = float(np.linalg.cond(sol.r_mm)) if getattr(sol, "r_mm", None) is not None else kappa
    return kappa, kappa_mm


@contextlib.contextmanager
def recording_collision_steps(sink):
    """Record every collision step of :class:`EffectiveStokesDynamics` into ``sink``.

    Per step: its inputs ``U, V, fixed, dt, stokes`` and the full result (with the event
    log: ``record=True`` changes nothing else), copied before the dynamics touches them.
    """
    import ase_fluidbed.dynamics as dynamics

    real = dynamics.advance_with_collisions

    def recorder(positions, U, V, fixed, cell, dt, stokes, **kwargs):
        kwargs["record"] = True
        res = real(positions, U, V, fixed, cell, dt, stokes, **kwargs)
        sink.append(dict(U=np.array(U, float), V=np.array(V, float),
                         fixed=np.array(fixed, bool), dt=float(dt), stokes=float(stokes),
                         res=res._replace(positions=res.positions.copy(),
                                          velocities=res.velocities.copy())))
        return res

    dynamics.advance_with_collisions = recorder
    try:
        yield sink
    finally:
        dynamics.advance_with_collisions = real


def run_case(case, *, steps=None, cond_every=10):
    """Run one stress case through the public ASE layer; return its record (never raises).

    Record fields: ``name, group, flow, stokes, dt, dt_over_St, n_spheres, steps`` (done),
    ``passed, failure`` (why not), ``error`` (exception text), ``worst_overlap`` [a],
    ``kappa`` / ``kappa_mm`` (largest condition numbers of ``R`` and ``R_MM`` over the
    sampled steps), ``collisions, capped_steps, projected_steps, seconds``.  The failure
    is the first of: overlap, condition number, the case's geometric check,
    :func:`collision_physics`, the case's own physics.
    """
    from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
    from ase_fluidbed.spheres import periodic_lengths

    n_steps = case.steps if steps is None else int(steps)
    rec = dict(name=case.name, group=case.group, flow=case.flow, stokes=case.stokes, dt=case.dt,
               dt_over_St=(case.dt / case.stokes if case.stokes else math.inf),
               n_spheres=None, steps=0, passed=False, failure=None, error=None,
               worst_overlap=0.0, kappa=math.nan, kappa_mm=math.nan, collisions=0,
               capped_steps=0, projected_steps=0, seconds=0.0)
    t0 = time.perf_counter()
    failure = None
    try:
        atoms = case.build()
        atoms0 = atoms.copy()
        rec["n_spheres"] = len(atoms)
        cell = periodic_lengths(atoms)
        # the cases were written for the package defaults before presets: the paper preset
        atoms.calc = StokesianCalculator(flow=case.flow, **{"preset": "paper", **case.knobs})
        dyn = EffectiveStokesDynamics(atoms, timestep=case.dt, stokes=case.stokes,
                                      overlap_tol=DOC_OVERLAP_TOL)
        atoms.get_forces()
        kappas = [_condition(atoms.calc)]
        collision_steps = []
        for k in range(n_steps):
            with recording_collision_steps(collision_steps):
                dyn.run(1)
            rec["steps"] += 1
            st = dyn.last_step
            rec["collisions"] += int(st["collisions"])
            rec["capped_steps"] += int(bool(st["capped"]))
            rec["projected_steps"] += int(bool(collision_steps[-1]["res"].projected))
            v = atoms.calc.solution.terminal_velocities
            if not (np.isfinite(atoms.positions).all() and np.isfinite(atoms.get_velocities()).all()
                    and np.isfinite(v).all()):
                failure = f"non-finite state after step {k + 1}"
                break
            ov = _max_overlap(atoms.positions, cell)
            rec["worst_overlap"] = max(rec["worst_overlap"], ov)
            if ov > DOC_OVERLAP_TOL * (1 + 1e-6):
                failure = failure or f"overlap {ov:.3g} a > {DOC_OVERLAP_TOL:g} a after step {k + 1}"
            if (k + 1) % cond_every == 0 or k + 1 == n_steps:
                kappas.append(_condition(atoms.calc))
        rec["kappa"] = max(k[0] for k in kappas)
        rec["kappa_mm"] = max(k[1] for k in kappas)
        if failure is None and not (rec["kappa"] <= KAPPA_LIMIT):
            failure = f"condition number {rec['kappa']:.3g} > {KAPPA_LIMIT:.3g}"
        if failure is None and case.check is not None:
            failure = case.check(atoms0, atoms)
        if failure is None:
            failure = collision_physics(collision_steps)
        if failure is None and case.physics is not None:
            failure = case.physics(collision_steps, atoms0, atoms)
    except Exception as exc:  # a stress case reports, never raises
        rec["error"] = f"{type(exc).__name__}: {exc}"
    rec["failure"] = failure
    rec["passed"] = rec["error"] is None and failure is None and rec["steps"] == n_steps
    rec["seconds"] = time.perf_counter() - t0
    return rec


# --------------------------------------------------------------------------------------
# NaN injection: a non-finite state must stop the run, never reach the trajectory
# --------------------------------------------------------------------------------------
@contextlib.contextmanager
def inject_nan_in_step(at_call, sphere):
    """Make the collision step return NaN for ``sphere`` at its ``at_call``-th call (1-based).

    Patches the name :mod:`ase_fluidbed.dynamics` uses (the public kernel is untouched).
    """
    import ase_fluidbed.dynamics as dynamics

    real = dynamics.advance_with_collisions
    calls = [0]

    def fake(*args, **kwargs):
        res = real(*args, **kwargs)
        calls[0] += 1
        if calls[0] == at_call:
            pos = res.positions.copy()
            pos[sphere, 2] = np.nan
            res = res._replace(positions=pos)
        return res

    dynamics.advance_with_collisions = fake
    try:
        yield calls
    finally:
        dynamics.advance_with_collisions = real


def nan_stop_record(out_dir, at_call=3, sphere=7):
    """Run ``simulate_point`` with a NaN injected; return what the user is left with."""
    from ase_fluidbed.io import read_checkpoint, read_h5md
    from ase_fluidbed.runner import simulate_point

    out = Path(out_dir)
    rec = dict(kind="nan", ok=False, error=None, message=None)
    t0 = time.perf_counter()
    try:
        with inject_nan_in_step(at_call, sphere):
            simulate_point(0.6, 1.0, total_time=1.0, dt=0.1, sample_interval=0.1,
                           checkpoint_interval=0.5, out_dir=out, atoms=small_bed())
        rec["error"] = "the run did not stop"
    except FloatingPointError as exc:
        msg = str(exc)
        rec["message"] = msg
        ck = read_checkpoint(out / "nan_checkpoint.npz")
        frames = read_h5md(_trajectory(out), index=slice(None))
        finite = all(np.isfinite(f.positions).all() and np.isfinite(f.get_velocities()).all()
                     for f in frames)
        rec.update(nan_checkpoint_step=int(ck["nsteps"]),
                   nan_checkpoint_finite=bool(np.isfinite(ck["positions"]).all()
                                              and np.isfinite(ck["velocities"]).all()),
                   frames=len(frames), frames_finite=finite,
                   names_sphere=f"[{sphere}]" in msg, names_step=f"step {at_call}" in msg)
        rec["ok"] = bool(rec["nan_checkpoint_finite"] and finite and rec["names_sphere"]
                         and rec["names_step"] and len(frames) == at_call)
    except Exception as exc:
        rec["error"] = f"{type(exc).__name__}: {exc}"
    rec["seconds"] = time.perf_counter() - t0
    return rec


# --------------------------------------------------------------------------------------
# crashes of the command line: SIGTERM / SIGINT / SIGKILL, then --resume
# --------------------------------------------------------------------------------------
def _trajectory(out):
    found = sorted(glob.glob(str(Path(out) / "trajectory.h5*")))
    if not found:
        raise FileNotFoundError(f"no trajectory.h5* in {out}")
    return found[0]


def cli_command(out, total_time, *extra):
    """``ase-fluidbed run`` on the paper bed with frequent frames and checkpoints."""
    return [sys.executable, "-m", "ase_fluidbed.cli", "run", "--time", f"{total_time:g}",
            "--dt", "0.05", "--write-every", "0.25", "--checkpoint-every", "0.5",
            "--out", str(out), *extra]


def cli_crash_and_resume(sig, out_dir, *, total_time=6.0, timeout=300.0):
    """Start the CLI, send ``sig`` once the run is stepping, check the files, ``--resume``.

    Returns a record: ``rc_signal`` (exit status after the signal), ``checkpoint_time``,
    ``frames_after_signal`` (the trajectory opens), ``rc_resume``, ``resumed_from``,
    ``frames_final`` / ``frames_expected``, ``times_ok``, ``ok`` and ``error``.
    """
    from ase_fluidbed.io import read_checkpoint, read_h5md

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rec = dict(kind=signal.Signals(sig).name, ok=False, error=None, finished_early=False)
    t0 = time.perf_counter()
    log = open(out.parent / f"{out.name}_signal.log", "w")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cli_command(out, total_time), stdout=log, stderr=subprocess.STDOUT,
                            env=env)
    try:
        deadline = time.time() + timeout
        ck_path = out / "checkpoint.npz"
        while time.time() < deadline and proc.poll() is None:
            try:
                if ck_path.exists() and read_checkpoint(ck_path)["time"] > 0:
                    break
            except ValueError:
                pass
            time.sleep(0.02)
        if proc.poll() is not None:
            rec["finished_early"] = True
            rec["error"] = f"the run ended (rc {proc.returncode}) before the signal"
            return rec
        proc.send_signal(sig)
        rc = proc.wait(timeout=timeout)
        log.close()
        rec["rc_signal"] = rc
        rec["signal_log_tail"] = (out.parent / f"{out.name}_signal.log").read_text()[-400:]
        ck = read_checkpoint(ck_path)
        rec["checkpoint_time"] = float(ck["time"])
        frames = read_h5md(_trajectory(out), index=slice(None))
        rec["frames_after_signal"] = len(frames)
        res = subprocess.run(cli_command(out, total_time, "--resume"), capture_output=True,
                             text=True, timeout=timeout, env=env)
        rec["rc_resume"] = res.returncode
        rec["resume_tail"] = (res.stdout + res.stderr)[-400:]
        run = json.loads((out / "run.json").read_text())
        rec["resumed_from"] = run.get("resumed_from")
        final = read_h5md(run["trajectory"], index=slice(None))
        times = np.array([f.info.get("time", np.nan) for f in final], float)
        rec["frames_final"] = len(final)
        rec["frames_expected"] = int(round(total_time / 0.25)) + 1
        rec["times_ok"] = bool(np.allclose(times, 0.25 * np.arange(len(final)), atol=1e-9))
        graceful = sig != signal.SIGKILL
        rc_ok = rc == 128 + int(sig) if graceful else rc == -signal.SIGKILL
        rec["ok"] = bool(rc_ok and res.returncode == 0 and rec["frames_final"] == rec["frames_expected"]
                         and rec["times_ok"] and rec["resumed_from"] is not None
                         and abs(rec["resumed_from"] - rec["checkpoint_time"]) < 1e-9
                         and rec["checkpoint_time"] < total_time
                         and (not graceful or "interrupted" in rec["signal_log_tail"]))
    except Exception as exc:
        rec["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if not log.closed:
            log.close()
        rec["seconds"] = time.perf_counter() - t0
    return rec


# --------------------------------------------------------------------------------------
# soak: a long run with momentum bookkeeping, overlap and cost tracking
# --------------------------------------------------------------------------------------
@contextlib.contextmanager
def recording_steps(sink):
    """Record every collision step of :class:`EffectiveStokesDynamics` into ``sink`` (list).

    Per step: the momentum residual ``sum U_end - sum free_flight(U, V)`` of the mobile
    spheres (zero to round-off unless a mobile sphere exchanged momentum with a fixed
    one: mobile-mobile exchanges conserve momentum and the relaxation term is linear in
    ``U``), whether a fixed sphere took part in an exchange, and the kernel's statistics.
    """
    import ase_fluidbed.dynamics as dynamics
    from ase_fluidbed.collisions import EVENT_CASCADE, EVENT_EXCHANGE, free_flight

    real = dynamics.advance_with_collisions

    def recorder(positions, U, V, fixed, cell, dt, stokes, **kwargs):
        kwargs["record"] = True
        res = real(positions, U, V, fixed, cell, dt, stokes, **kwargs)
        fixed_b = np.asarray(fixed, bool)
        mob = ~fixed_b
        _, u_ff = free_flight(np.asarray(U)[mob], np.asarray(V)[mob], dt, stokes)
        resid = res.velocities[mob].sum(axis=0) - u_ff.sum(axis=0)
        log = res.event_log
        fx = False
        if log is not None and len(log):
            ex = np.isin(log["kind"], (EVENT_EXCHANGE, EVENT_CASCADE))
            fx = bool((ex & (fixed_b[log["i"]] | fixed_b[log["j"]])).any())
        sink.append(dict(residual=resid, fixed_exchange=fx, p=res.velocities[mob].sum(axis=0),
                         scale=float(np.abs(U[mob]).sum() + np.abs(V[mob]).sum() + 1.0),
                         projected=bool(res.projected), capped=bool(res.capped),
                         collisions=int(res.n_collisions)))
        return res

    dynamics.advance_with_collisions = recorder
    try:
        yield sink
    finally:
        dynamics.advance_with_collisions = real


def soak(steps, *, atoms=None, flow=0.3, stokes=10.0, dt=0.05, progress=False, warmup=5,
         knobs=None):
    """Run ``steps`` steps (default scene: the paper's bed) and measure drift and growth.

    Returns a record with ``steps``, ``error``, ``seconds_per_step`` (median per decile
    after ``warmup`` steps), ``cost_ratio`` (last / first decile), ``worst_overlap`` [a]
    per quarter, ``projected_steps`` per quarter, ``momentum`` (the largest per-step
    residual of the steps without a mobile-fixed exchange relative to the momentum scale,
    the accumulated residual of those steps, how many steps were checked),
    ``Px_mean`` per quarter, ``E``/``H`` per quarter and ``collisions``.
    """
    from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
    from ase_fluidbed.analysis.observables import kinetic_energy, mean_height
    from ase_fluidbed.spheres import fixed_mask, periodic_lengths

    atoms = paper_bed() if atoms is None else atoms
    cell = periodic_lengths(atoms)
    mobile = ~fixed_mask(atoms)
    atoms.calc = StokesianCalculator(flow=flow, **{"preset": "paper", **(knobs or {})})
    dyn = EffectiveStokesDynamics(atoms, timestep=dt, stokes=stokes, overlap_tol=DOC_OVERLAP_TOL)
    rows = []
    wall = np.full(steps, np.nan)
    overlap = np.full(steps, np.nan)
    e = np.full(steps, np.nan)
    hh = np.full(steps, np.nan)
    rec = dict(steps=0, error=None, flow=flow, stokes=stokes, dt=dt, n_spheres=len(atoms),
               knobs=dict(knobs or {}))
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=steps, unit="step", desc="soak")
    t_all = time.perf_counter()
    try:
        with recording_steps(rows):
            for k in range(steps):
                t = time.perf_counter()
                dyn.run(1)
                wall[k] = time.perf_counter() - t
                pos = atoms.positions
                vel = atoms.get_velocities()
                if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
                    raise FloatingPointError(f"non-finite state after step {k + 1}")
                overlap[k] = _max_overlap(pos, cell)
                e[k] = kinetic_energy(vel, mobile)
                hh[k] = mean_height(pos, mobile)
                rec["steps"] = k + 1
                if bar is not None:
                    bar.update(1)
    except Exception as exc:
        rec["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        if bar is not None:
            bar.close()
    n = rec["steps"]
    rec["seconds"] = time.perf_counter() - t_all
    rows = rows[:n]
    quarters = [slice(q * n // 4, (q + 1) * n // 4) for q in range(4)] if n >= 4 else [slice(0, n)]
    w = wall[warmup:n] if n > warmup + 10 else wall[:n]
    deciles = np.array_split(w, 10) if len(w) >= 10 else [w]
    rec["seconds_per_step"] = [float(np.median(d)) for d in deciles if len(d)]
    rec["cost_ratio"] = (rec["seconds_per_step"][-1] / rec["seconds_per_step"][0]
                         if rec["seconds_per_step"] else math.nan)
    rec["worst_overlap"] = float(np.nanmax(overlap[:n])) if n else math.nan
    rec["worst_overlap_quarters"] = [float(np.nanmax(overlap[q])) if overlap[q].size else math.nan
                                     for q in quarters]
    proj = np.array([r["projected"] for r in rows], bool)
    rec["projected_steps_quarters"] = [int(proj[q].sum()) for q in quarters]
    rec["capped_steps"] = int(sum(r["capped"] for r in rows))
    rec["collisions"] = int(sum(r["collisions"] for r in rows))
    clean = [r for r in rows if not r["fixed_exchange"]]
    rel = [float(np.abs(r["residual"]).max() / r["scale"]) for r in clean]
    acc = np.sum([r["residual"] for r in clean], axis=0) if clean else np.zeros(3)
    dist = np.sum([r["residual"] for r in rows if r["fixed_exchange"]], axis=0) \
        if len(clean) < len(rows) else np.zeros(3)
    rec["momentum"] = dict(
        steps_checked=len(clean), steps_with_fixed_exchange=len(rows) - len(clean),
        max_relative_residual=max(rel) if rel else 0.0,
        accumulated_residual=[float(x) for x in acc],
        distributor_impulse=[float(x) for x in dist])
    p = np.array([r["p"] for r in rows]) if rows else np.zeros((0, 3))
    rec["Px_mean_quarters"] = [float(p[q, 0].mean()) if p[q].size else math.nan for q in quarters]
    rec["E_quarters"] = [float(np.nanmean(e[q])) if e[q].size else math.nan for q in quarters]
    rec["H_quarters"] = [float(np.nanmean(hh[q])) if hh[q].size else math.nan for q in quarters]
    return rec
