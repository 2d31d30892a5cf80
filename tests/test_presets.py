"""The preset registry (ase_fluidbed.presets) and every entry point that reads it."""
import json
from pathlib import Path

import numpy as np
import pytest

from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
from ase_fluidbed.presets import (CALCULATOR_KNOBS, DEFAULT_PRESET, MODEL_KNOBS, PRESETS,
                                  resolve_preset)
from ase_fluidbed.scenes import bed

DATA = Path(__file__).parent / "data"


def small_bed():
    return bed(24, 4, (12.0, 2.0, 40.0), planar=True, seed=0)


def test_registry_sets_every_knob_and_keeps_the_model():
    assert DEFAULT_PRESET == "fast" and set(PRESETS) == {"fast", "paper", "reference"}
    for p in PRESETS.values():
        assert set(p.knobs) == set(CALCULATOR_KNOBS)
        # presets approximate numerics only: the lubrication range and min_gap are the paper's
        for k in MODEL_KNOBS:
            assert p.knobs[k] == PRESETS["paper"].knobs[k]
    paper = PRESETS["paper"]
    assert paper.knobs["lub_cutoff"] == 4.0 and paper.knobs["far_field_refresh"] == 0.0
    assert paper.knobs["tol"] == 1e-6 and paper.knobs["linear_solver"] == "direct"
    assert paper.timestep == 0.05 and paper.integrator == "frozen"


def test_resolve_overrides_and_refuses_bad_input():
    p = resolve_preset("paper", tol=1e-7, timestep=0.1)
    assert p.name == "paper" and p.knobs["tol"] == 1e-7 and p.timestep == 0.1
    assert p.overrides == ("ewald_tol", "timestep")  # records hold the new names
    assert resolve_preset("paper", tol=None).overrides == ()
    with pytest.raises(ValueError, match="unknown preset 'quick'"):
        resolve_preset("quick")
    with pytest.raises(ValueError, match="unknown preset knob"):
        resolve_preset("fast", lub_cut=3)
    with pytest.raises(ValueError, match="dt must be a positive time"):
        resolve_preset("fast", timestep=0.0)
    with pytest.raises(ValueError, match="integrator"):
        resolve_preset("fast", integrator="rk4")
    # the matrix-free solver forms no far-field matrix: the preset's far-field knobs yield
    mf = resolve_preset("fast", linear_solver="matrix_free")
    assert mf.knobs["far_field_precision"] == "double" and mf.knobs["far_field_refresh"] == 0


def test_calculator_defaults_to_fast_and_records_every_resolved_knob():
    calc = StokesianCalculator(flow=0.3)
    d = calc.todict()
    assert d["preset"] == "fast"
    for k in CALCULATOR_KNOBS:
        assert d[k] == PRESETS["fast"].knobs[k]
    assert d["timestep"] == PRESETS["fast"].timestep
    assert d["integrator"] == PRESETS["fast"].integrator
    json.dumps(d)  # a record must be JSON-able
    calc = StokesianCalculator(preset="paper", cg_tol=1e-9)
    assert calc.preset.overrides == ("solve_rtol",) and calc.parameters.linear_solver == "direct"
    calc.set(preset="fast")  # a new preset brings its knobs (and drops the old overrides)
    assert calc.parameters.linear_solver == "mixed" and calc.preset.overrides == ()
    calc.set(tol=1e-7)
    assert calc.settings.tol == 1e-7 and calc.preset.overrides == ("ewald_tol",)


def test_dynamics_takes_time_step_and_integrator_from_the_preset():
    atoms = small_bed()
    atoms.calc = StokesianCalculator(preset="paper")
    dyn = EffectiveStokesDynamics(atoms, stokes=1.0)
    assert dyn.dt == 0.05 and dyn.integrator == "frozen"
    atoms.calc = StokesianCalculator()
    dyn = EffectiveStokesDynamics(atoms, stokes=10.0)
    assert dyn.dt == PRESETS["fast"].timestep == 0.5 and dyn.integrator == "linear"
    # below St = 10 the fast preset takes the steps its accuracy runs passed at St = 1, 0.1
    assert EffectiveStokesDynamics(atoms, stokes=1.0).dt == 0.35
    assert EffectiveStokesDynamics(atoms, stokes=0.0).dt == 0.25
    dyn = EffectiveStokesDynamics(atoms, timestep=0.1, stokes=1.0, integrator="frozen")
    assert dyn.dt == 0.1 and dyn.integrator == "frozen"
    assert dyn.todict()["integrator"] == "frozen"
    with pytest.raises(TypeError, match="stokes"):
        EffectiveStokesDynamics(atoms, 0.1)


def test_paper_preset_is_bitwise_the_old_default():
    # tests/data/paper_default_small_bed_60_steps.npz was written by the package before
    # presets existed (StokesianCalculator(flow=0.6) with EffectiveStokesDynamics(dt=0.05,
    # St=1), 60 steps from this bed): the paper preset must reproduce it bit for bit
    ref = np.load(DATA / "paper_default_small_bed_60_steps.npz")
    atoms = small_bed()
    atoms.calc = StokesianCalculator(flow=0.6, preset="paper")
    EffectiveStokesDynamics(atoms, stokes=1.0).run(60)
    assert np.array_equal(atoms.positions, ref["positions"])
    assert np.array_equal(atoms.get_velocities(), ref["velocities"])


@pytest.mark.parametrize("preset", ["fast", "paper"])
def test_runner_records_the_preset_and_resumes_bitwise(tmp_path, preset):
    from ase_fluidbed.io import read_checkpoint
    from ase_fluidbed.runner import simulate_point

    kw = dict(total_time=6.0, sample_interval=0.5, checkpoint_interval=1.0, preset=preset,
              atoms=small_bed())
    full = simulate_point(0.6, 1.0, out_dir=tmp_path / "full", **kw)
    kw["atoms"] = small_bed()
    simulate_point(0.6, 1.0, out_dir=tmp_path / "part", **dict(kw, total_time=3.0))
    kw["atoms"] = small_bed()
    simulate_point(0.6, 1.0, out_dir=tmp_path / "part", resume=True, **kw)
    a = read_checkpoint(tmp_path / "full" / "checkpoint.npz")
    b = read_checkpoint(tmp_path / "part" / "checkpoint.npz")
    assert np.array_equal(a["positions"], b["positions"])
    assert np.array_equal(a["velocities"], b["velocities"])
    s = full["settings"]
    assert s["preset"] == preset and s["dt"] == PRESETS[preset].timestep_at(1.0)
    assert s["knobs"] == {k: PRESETS[preset].knobs[k] for k in sorted(PRESETS[preset].knobs)}
    assert s.get("integrator", "frozen") == PRESETS[preset].integrator
    run = json.loads((tmp_path / "full" / "run.json").read_text())
    assert run["settings"] == s


def test_reset_drops_the_solver_caches():
    atoms = small_bed()
    atoms.calc = StokesianCalculator(flow=0.6, far_field_refresh=0.5)
    atoms.calc.get_terminal_velocities(atoms)
    solver = atoms.calc.solver
    assert solver.state()  # a far field and a pair list exist
    atoms.calc.reset()
    assert solver.state() == {} and atoms.calc.solution is None
    builds = solver.builds
    atoms.calc.get_terminal_velocities(atoms)
    assert solver.builds == builds + 1


def test_mixed_solver_with_a_reused_far_field_resumes_bitwise(tmp_path):
    # far_field_refresh > 0 and the warm-started mixed solver: the checkpoint carries
    # where the far field and the pair list were built and the warm start
    from ase_fluidbed.io import read_checkpoint
    from ase_fluidbed.runner import simulate_point

    kw = dict(sample_interval=0.5, checkpoint_interval=1.5, far_field_refresh=0.5,
              linear_solver="mixed", preset="fast")
    simulate_point(0.6, 1.0, out_dir=tmp_path / "full", total_time=6.0, atoms=small_bed(), **kw)
    simulate_point(0.6, 1.0, out_dir=tmp_path / "part", total_time=3.0, atoms=small_bed(), **kw)
    simulate_point(0.6, 1.0, out_dir=tmp_path / "part", total_time=6.0, atoms=small_bed(),
                   resume=True, **kw)
    a = read_checkpoint(tmp_path / "full" / "checkpoint.npz")
    b = read_checkpoint(tmp_path / "part" / "checkpoint.npz")
    assert "solver_far_ref" in b["extra"] and "solver_warm_start" in b["extra"]
    assert np.array_equal(a["positions"], b["positions"])
    assert np.array_equal(a["velocities"], b["velocities"])


def test_resolved_presets_and_matrix_free_through_set():
    p = resolve_preset("fast", tol=1e-7, timestep=0.1)
    again = resolve_preset(p, cg_tol=1e-9)
    assert again.knobs["tol"] == 1e-7 and again.timestep == 0.1 and again.knobs["cg_tol"] == 1e-9
    calc = StokesianCalculator()
    calc.set(linear_solver="matrix_free")      # the fast preset's single precision yields
    assert calc.parameters.far_field_precision == "double"
    assert calc.implemented_properties == ["terminal_velocities"]


# ---------------------------------------------------------------- knob names (issue 16)
OLD_NAMES = ("tol", "cg_tol", "overlap_tol")


def test_presets_record_the_new_knob_names_and_take_the_old_ones():
    assert "ewald_tol" in CALCULATOR_KNOBS and "solve_rtol" in CALCULATOR_KNOBS
    assert not set(OLD_NAMES) & set(CALCULATOR_KNOBS)
    for p in PRESETS.values():
        d = p.todict()
        assert not set(OLD_NAMES) & set(d) and not set(OLD_NAMES) & set(p.knobs)
        assert d["ewald_tol"] == p.knobs["tol"] and d["solve_rtol"] == p.knobs["cg_tol"]
        assert not set(OLD_NAMES) & set(p.simulate_knobs())
    old = resolve_preset("fast", tol=1e-7, cg_tol=1e-9)
    new = resolve_preset("fast", ewald_tol=1e-7, solve_rtol=1e-9)
    assert old == new and old.knobs["ewald_tol"] == 1e-7 and old.knobs["solve_rtol"] == 1e-9
    assert old.overrides == ("ewald_tol", "solve_rtol") and old.todict() == new.todict()
    with pytest.raises(TypeError, match="resolve_preset got both 'ewald_tol' and 'tol'"):
        resolve_preset("fast", tol=1e-7, ewald_tol=1e-7)


def test_calculator_takes_old_names_and_records_only_new_ones():
    old = StokesianCalculator(preset="paper", tol=1e-7, cg_tol=1e-9, overlap_tol=1e-3)
    new = StokesianCalculator(preset="paper", ewald_tol=1e-7, solve_rtol=1e-9,
                              max_input_overlap=1e-3)
    # each value took effect where it acts
    assert old.settings.ewald_tol == 1e-7 and old.settings.max_input_overlap == 1e-3
    assert old.solver.solve_rtol == 1e-9
    assert old.todict() == new.todict() and old.settings == new.settings
    d = old.todict()
    assert not set(OLD_NAMES) & set(d) and not set(OLD_NAMES) & set(old.parameters)
    assert d["ewald_tol"] == 1e-7 and d["solve_rtol"] == 1e-9 and d["max_input_overlap"] == 1e-3
    json.dumps(d)
    calc = StokesianCalculator(preset="paper")
    calc.set(tol=1e-8, overlap_tol=1e-2)
    assert calc.settings.ewald_tol == 1e-8 and calc.settings.max_input_overlap == 1e-2
    assert calc.parameters["ewald_tol"] == 1e-8 and "tol" not in calc.parameters
    for kwargs in (dict(tol=1e-7, ewald_tol=1e-7), dict(cg_tol=1e-9, solve_rtol=1e-9),
                   dict(overlap_tol=1e-3, max_input_overlap=1e-3)):
        with pytest.raises(TypeError, match="StokesianCalculator got both"):
            StokesianCalculator(**kwargs)
        with pytest.raises(TypeError, match="StokesianCalculator.set got both"):
            calc.set(**kwargs)


def test_calculator_old_names_give_identical_velocities():
    atoms = small_bed()

    def velocities(**kw):
        a = atoms.copy()
        a.calc = StokesianCalculator(flow=0.6, preset="fast", **kw)
        return a.calc.get_terminal_velocities(a)

    # the fast preset's mixed solver: one CG iteration meets its 1e-6, 1e-12 needs more
    old = velocities(tol=1e-3, cg_tol=1e-12)
    assert np.array_equal(old, velocities(ewald_tol=1e-3, solve_rtol=1e-12))
    assert not np.array_equal(old, velocities(ewald_tol=1e-3))  # cg_tol took effect
    assert not np.array_equal(old, velocities(solve_rtol=1e-12))  # tol took effect


def test_fast_time_step_is_a_rule_of_st_that_an_explicit_step_replaces():
    fast, paper = PRESETS["fast"], PRESETS["paper"]
    # St >= 10: 0.5 a/U0; 1 <= St < 10: 0.35; below: 0.25 (the biases of the longer steps
    # at St = 1 and 0.1 are measured, module docstring)
    assert [fast.timestep_at(st) for st in (100, 10, 9.99, 5, 1, 0.99, 0.1, 0)] == \
        [0.5, 0.5, 0.35, 0.35, 0.35, 0.25, 0.25, 0.25]
    assert {paper.timestep_at(st) for st in (0, 1, 100)} == {0.05}
    with pytest.raises(ValueError, match="St"):
        fast.timestep_at(-1.0)
    # a step given explicitly holds at every St, even the preset's own top step
    fixed = resolve_preset("fast", timestep=0.5)
    assert fixed.stokes_timesteps == () and fixed.timestep_at(1.0) == 0.5
    assert fixed.overrides == ("timestep",)
    assert resolve_preset("paper", timestep=0.05).overrides == ()
    # re-resolving a resolved preset keeps what it was: its rule, or its fixed step
    assert resolve_preset(resolve_preset("fast", tol=1e-6)).stokes_timesteps == \
        fast.stokes_timesteps
    assert resolve_preset(fixed).stokes_timesteps == ()
    rec = fast.todict()
    assert rec["stokes_timesteps"] == [[10.0, 0.5], [1.0, 0.35], [0.0, 0.25]]
    assert rec["timestep"] == 0.5


def test_calculator_carries_the_rule_until_a_step_is_given():
    atoms = small_bed()
    calc = StokesianCalculator(flow=0.3)
    assert calc.parameters["stokes_timesteps"] == [[10.0, 0.5], [1.0, 0.35], [0.0, 0.25]]
    calc.set(ewald_tol=1e-6)  # another knob keeps the rule
    assert calc.preset.stokes_timesteps == PRESETS["fast"].stokes_timesteps
    atoms.calc = calc
    assert EffectiveStokesDynamics(atoms, stokes=2.0).dt == 0.35
    # a calculator rebuilt from its record is the same preset with the same rule
    again = StokesianCalculator(**calc.todict())
    assert again.preset == calc.preset
    calc.set(timestep=0.2)  # an explicit step: at every St
    assert calc.parameters["stokes_timesteps"] == [] and "timestep" in calc.preset.overrides
    assert EffectiveStokesDynamics(atoms, stokes=2.0).dt == 0.2
    assert EffectiveStokesDynamics(atoms, stokes=20.0).dt == 0.2
    assert StokesianCalculator(**calc.todict()).preset == calc.preset
    calc.set(preset="fast")  # the preset again: its rule again
    assert EffectiveStokesDynamics(atoms, stokes=2.0).dt == 0.35
    with pytest.raises(ValueError, match="not the rule of preset"):
        StokesianCalculator(stokes_timesteps=[[0.0, 0.1]])
    with pytest.raises(ValueError, match="not the rule of preset"):
        StokesianCalculator(preset="paper", stokes_timesteps=[[10.0, 0.5], [0.0, 0.25]])
