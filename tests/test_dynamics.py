"""EffectiveStokesDynamics and StokesianCalculator (paper eq. 1, Appendix A)."""
import io

import numpy as np
import pytest
from ase.constraints import FixAtoms

from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
from ase_fluidbed.collisions import find_overlaps
from ase_fluidbed.scenes import bed
from ase_fluidbed.spheres import fixed_mask, make_spheres


def lone_sphere(flow=0.0):
    atoms = make_spheres([[0.0, 0.0, 0.0]], cell=None, velocities=[[0.0, 0.0, 0.0]])
    atoms.calc = StokesianCalculator(flow=flow)
    return atoms


@pytest.mark.parametrize("stokes, dt", [(0.5, 0.1), (10.0, 0.7), (0.01, 0.1), (100.0, 0.1)])
def test_lone_sphere_relaxes_to_terminal_velocity_exactly(stokes, dt):
    flow = 0.3
    atoms = lone_sphere(flow)
    dyn = EffectiveStokesDynamics(atoms, timestep=dt, stokes=stokes)
    dyn.run(10)
    t = 10 * dt
    v = flow - 1.0
    # St dU/dt = -U + V with U(0) = 0 and constant V (analytic):
    u = v * (1.0 - np.exp(-t / stokes))
    z = v * t - v * stokes * (1.0 - np.exp(-t / stokes))
    np.testing.assert_allclose(atoms.get_velocities()[0], [0, 0, u], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(atoms.positions[0], [0, 0, z], rtol=1e-12, atol=1e-13)


def test_overdamped_limit():
    atoms = lone_sphere(0.0)
    EffectiveStokesDynamics(atoms, timestep=0.25, stokes=0.0).run(4)
    np.testing.assert_allclose(atoms.positions[0], [0, 0, -1.0], atol=1e-14)
    np.testing.assert_allclose(atoms.get_velocities()[0], [0, 0, -1.0], atol=1e-14)


def test_forces_follow_velocities_not_only_positions():
    atoms = make_spheres([[0.0, 0, 0], [2.5, 0, 0.5]], cell=None, velocities=np.zeros((2, 3)))
    atoms.calc = StokesianCalculator()
    f0 = atoms.get_forces().copy()
    calls = atoms.calc.solution
    atoms.set_velocities([[0.1, 0.0, -0.2], [0.0, 0.0, 0.3]])
    f1 = atoms.get_forces()
    assert not np.allclose(f0, f1)
    # only the velocities changed: the hydrodynamic solve was reused
    assert atoms.calc.solution is calls
    # at the terminal velocities the net force vanishes
    atoms.set_velocities(atoms.calc.get_terminal_velocities(atoms))
    assert np.abs(atoms.get_forces()).max() < 1e-12
    # a lone sphere at rest in still fluid feels its weight (force unit 6 pi mu a U0)
    lone = lone_sphere()
    np.testing.assert_allclose(lone.get_forces(), [[0, 0, -1.0]], atol=1e-14)


def test_calculator_rejects_bad_setups():
    with pytest.raises(TypeError, match="unknown"):
        StokesianCalculator(flw=0.3)
    with pytest.raises(ValueError):
        StokesianCalculator(min_gap=-1)
    atoms = make_spheres([[0.0, 0, 0]], cell=(10.0, 10.0, 10.0))
    atoms.pbc = [True, False, True]
    atoms.calc = StokesianCalculator()
    with pytest.raises(ValueError, match="mixed periodicity"):
        atoms.get_forces()
    with pytest.raises(ValueError):
        EffectiveStokesDynamics(lone_sphere(), timestep=0.0, stokes=1.0)
    with pytest.raises(ValueError):
        EffectiveStokesDynamics(lone_sphere(), timestep=0.1, stokes=-1.0)


def test_fixed_spheres_from_constraint_and_calc_notices_changes():
    atoms = make_spheres([[0.0, 0, 0], [0.0, 0, 2.5]], cell=None, velocities=np.zeros((2, 3)))
    atoms.calc = StokesianCalculator()
    v_free = atoms.calc.get_terminal_velocities(atoms).copy()
    atoms.set_constraint(FixAtoms(indices=[0]))
    v_fixed = atoms.calc.get_terminal_velocities(atoms)
    assert np.allclose(v_fixed[0], 0.0)
    assert v_fixed[1, 2] > v_free[1, 2]  # the fixed sphere holds the other one back


def small_bed(seed=0):
    return bed(24, 4, (12.0, 2.0, 40.0), planar=True, seed=seed)


@pytest.mark.parametrize("stokes", [0.1, 10.0, 100.0])
def test_settled_bed_stays_at_rest_without_overlaps(stokes):
    atoms = small_bed()
    z0 = atoms.positions.copy()
    atoms.calc = StokesianCalculator(flow=0.0)
    dyn = EffectiveStokesDynamics(atoms, timestep=0.1, stokes=stokes)
    worst = 0.0
    for _ in dyn.irun(60):
        worst = max(worst, dyn.last_step["max_overlap"])
        assert not dyn.last_step["projected"]  # resting contacts are held, not pushed apart
    mobile = ~fixed_mask(atoms)
    assert worst <= dyn.overlap_tol
    assert len(find_overlaps(atoms.positions, np.diag(atoms.cell[:]), tol=1e-9)[0]) == 0
    # at rest: nothing moved by more than a tiny fraction of a radius
    assert np.abs(atoms.positions - z0)[mobile].max() < 1e-2
    assert np.all(atoms.positions[:, 1] == 0.0)  # planar stays exactly planar


def test_fluidized_small_bed_runs_and_stays_planar():
    atoms = small_bed()
    atoms.calc = StokesianCalculator(flow=0.6)
    log = io.StringIO()
    dyn = EffectiveStokesDynamics(atoms, timestep=0.1, stokes=1.0, logfile=log)
    worst = 0.0
    for _ in dyn.irun(40):
        worst = max(worst, dyn.last_step["max_overlap"])
        assert not dyn.last_step["projected"] and not dyn.last_step["capped"]
    assert worst <= dyn.overlap_tol
    assert np.all(atoms.positions[:, 1] == 0.0)
    assert np.all(np.isfinite(atoms.get_velocities()))
    lines = log.getvalue().splitlines()
    assert lines[0].split()[0] == "time[a/U0]" and len(lines) == 42
    assert abs(float(lines[-1].split()[0]) - 4.0) < 1e-9  # reduced time, not fs


def _trajectory_end(dt, integrator, t_end=2.0, stokes=1.0):
    atoms = make_spheres([[0.0, 0, 0], [1.6, 0, 3.0], [-2.2, 0, 4.5]], cell=None,
                         fixed=[True, False, False], velocities=np.zeros((3, 3)))
    atoms.calc = StokesianCalculator(flow=0.0, preset="reference")
    dyn = EffectiveStokesDynamics(atoms, timestep=dt, stokes=stokes, integrator=integrator)
    dyn.run(int(round(t_end / dt)))
    return atoms.positions[1:].copy()


def _orders(integrator, stokes=1.0):
    ref = _trajectory_end(1 / 320, integrator, stokes=stokes)
    errs = [np.abs(_trajectory_end(dt, integrator, stokes=stokes) - ref).max()
            for dt in (0.2, 0.1, 0.05)]
    return errs, np.log2(np.array(errs[:-1]) / np.array(errs[1:]))


def test_time_step_convergence_is_first_order_with_frozen_v():
    # V is frozen over a step: the scheme is first order in dt (exact for constant V).
    errs, orders = _orders("frozen")
    assert np.all(orders > 0.8) and np.all(orders < 1.3), (errs, orders)


@pytest.mark.parametrize("stokes", [1.0, 10.0])
def test_time_step_convergence_is_second_order_with_linear_v(stokes):
    # V linear over a step from the last two solves, integrated exactly: second order
    # (a first-order error, e.g. a wrong weight w or c, shows as orders near 1)
    errs, orders = _orders("linear", stokes)
    assert np.all(orders > 1.6) and np.all(orders < 2.4), (errs, orders)
    frozen, _ = _orders("frozen", stokes)
    assert errs[0] < 0.5 * frozen[0], (errs, frozen)


def test_linear_v_in_the_overdamped_limit_beats_frozen_v():
    # St = 0 (dx/dt = V(x), w = c = dt/2): the limiter clips the slope where V turns, so
    # the measured order is irregular (0.9, 2.3 here), but the error is several times the
    # frozen scheme's smaller at every dt
    errs, _ = _orders("linear", 0.0)
    frozen, _ = _orders("frozen", 0.0)
    assert np.all(np.array(errs) < 0.25 * np.array(frozen)), (errs, frozen)


def test_logger_file_closes_with_the_dynamics(tmp_path):
    atoms = lone_sphere()
    with EffectiveStokesDynamics(atoms, stokes=1.0, logfile=str(tmp_path / "log")) as dyn:
        dyn.run(3)
    assert dyn._fluidbed_logger.file.closed
    assert len((tmp_path / "log").read_text().splitlines()) == 5   # header + 4 lines


def test_constraints_other_than_fixatoms_are_refused():
    from ase.constraints import FixCartesian

    atoms = lone_sphere()
    atoms.set_constraint(FixCartesian(0, mask=[True, False, False]))
    with pytest.raises(ValueError, match="only FixAtoms"):
        EffectiveStokesDynamics(atoms, stokes=1.0)


def test_contact_force_of_a_sphere_resting_on_a_fixed_one():
    # without lubrication a sphere sitting on a fixed sphere is pushed down at V_z < 0
    # and held: eq. (1) says the contact pushes back with -V_z
    atoms = make_spheres([[0.0, 0, 0], [0.0, 0, 2.0]], cell=None, fixed=[True, False],
                         velocities=np.zeros((2, 3)))
    atoms.calc = StokesianCalculator(lubrication=False, preset="paper")
    v = atoms.calc.get_terminal_velocities(atoms)[1, 2]
    assert v < 0
    for st in (0.0, 1.0):
        dyn = EffectiveStokesDynamics(atoms, timestep=0.1, stokes=st)
        for _ in dyn.irun(3):
            assert not dyn.last_step["projected"]
        assert dyn.last_step["contact_force"][2] == pytest.approx(-v, rel=1e-6)


def test_contact_force_vanishes_without_fixed_spheres_in_the_overdamped_limit():
    # mobile-mobile contacts cancel exactly at St = 0 (no chord error there)
    rng = np.random.default_rng(3)
    pos = np.array([[2.05 * i, 0.0, 2.05 * j] for i in range(4) for j in range(4)])
    pos[:, [0, 2]] += rng.uniform(0, 0.02, (16, 2))
    atoms = make_spheres(pos, cell=(8.2, 2.0, 30.0), velocities=np.zeros((16, 3)))
    atoms.calc = StokesianCalculator(preset="paper", gravity=0.0)
    atoms.set_velocities(rng.normal(0, 0.5, (16, 3)) * [1, 0, 1])
    dyn = EffectiveStokesDynamics(atoms, timestep=0.5, stokes=0.0, load_direction=None)
    for _ in dyn.irun(4):
        assert np.abs(dyn.last_step["contact_force"]).max() < 1e-9


# ---------------------------------------------------------------- knob names (issue 16)
def test_max_step_overlap_alias_reaches_the_collision_step(monkeypatch):
    import ase_fluidbed.dynamics as dynamics_module

    seen = []
    real = dynamics_module.advance_with_collisions

    def spy(*args, **kwargs):
        seen.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(dynamics_module, "advance_with_collisions", spy)
    atoms = small_bed()
    atoms.calc = StokesianCalculator(flow=0.0, preset="paper")
    old = EffectiveStokesDynamics(atoms, timestep=0.05, stokes=1.0, overlap_tol=1e-7)
    assert old.max_step_overlap == old.overlap_tol == 1e-7
    old.run(1)
    assert seen[-1]["max_step_overlap"] == 1e-7 and "overlap_tol" not in seen[-1]
    d = old.todict()
    assert d["max_step_overlap"] == 1e-7 and "overlap_tol" not in d
    new = EffectiveStokesDynamics(atoms, timestep=0.05, stokes=1.0, max_step_overlap=1e-7)
    assert new.todict() == d
    assert EffectiveStokesDynamics(atoms, timestep=0.05, stokes=1.0).max_step_overlap == 1e-9
    with pytest.raises(TypeError, match="EffectiveStokesDynamics got both"):
        EffectiveStokesDynamics(atoms, timestep=0.05, stokes=1.0, overlap_tol=1e-7,
                                max_step_overlap=1e-7)
    with pytest.raises(AttributeError):
        new.overlap_tol = 1e-3


def test_capped_and_projected_steps_are_counted():
    """A healthy resting contact counts no capped or projected step; with no events
    allowed, a sphere falling onto a fixed one needs both at its impact (and only then)."""
    def falling(gap):
        atoms = make_spheres([[0.0, 0, 0], [0.0, 0, 2.0 + gap]], cell=None,
                             fixed=[True, False], velocities=[[0, 0, 0], [0, 0, -1.0]])
        atoms.calc = StokesianCalculator(lubrication=False, preset="paper")
        return atoms

    dyn = EffectiveStokesDynamics(falling(0.05), timestep=0.1, stokes=1.0)
    dyn.run(5)
    assert dyn.capped_steps == 0 and dyn.projected_steps == 0
    assert dyn.total_collisions >= 1
    dyn = EffectiveStokesDynamics(falling(0.05), timestep=0.1, stokes=1.0, max_events=0)
    dyn.run(5)
    assert 1 <= dyn.capped_steps <= 5 and 1 <= dyn.projected_steps <= dyn.capped_steps
