"""Bad input gets a clear error at the entry point a user calls (never a silent NaN or garbage).

One block per item of the issue; each names where the check lives:

=====================================  ==========================================================
overlapping start                      hydro/validation.check_overlaps (calculator), scenes.relax_overlaps
periodic length < 2 a                  hydro/validation.check_cell (calculator), scenes.bed, collisions
non-periodic cell where Ewald needed   spheres.periodic_lengths, check_cell (pbc without a cell)
NaN / inf positions, velocities        hydro/validation.check_positions, calculator (velocities), collisions
St < 0, dt <= 0                        dynamics.EffectiveStokesDynamics, runner.simulate_point, collisions
unknown scene / knob                   scenes.get_scene, runner.simulate_point, calculator, cli
all spheres fixed                      hydro/resistance.solve_terminal_velocities
no fixed sphere under a bed            scenes.bed, runner.simulate_point
spheres leave the cell in one step     collisions (chords of ~100 cells), dynamics (|V| dt > Lz)
=====================================  ==========================================================

Every check in the table exists and is tested at each entry point named.
"""
import math
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from ase import Atoms

from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
from ase_fluidbed.cli import main as cli_main
from ase_fluidbed.collisions import advance_with_collisions, find_overlaps
from ase_fluidbed.runner import simulate_point
from ase_fluidbed.scenes import bed, get_scene, relax_overlaps
from ase_fluidbed.spheres import make_spheres

CELL = (12.0, 2.0, 20.0)
RUN = dict(total_time=0.2, dt=0.1, sample_interval=0.1, checkpoint_interval=0.1)


def scene(positions, fixed=None, cell=CELL, velocities=None):
    positions = np.asarray(positions, float)
    v = np.zeros_like(positions) if velocities is None else velocities
    return make_spheres(positions, cell=cell, fixed=fixed, velocities=v)


def good_scene(**kw):
    """A distributor sphere and two mobile spheres, well apart."""
    return scene([[6.0, 0, 1.0], [6.0, 0, 4.0], [9.0, 0, 7.0]], fixed=[True, False, False], **kw)


def forces(atoms, **calc):
    atoms.calc = StokesianCalculator(**calc)
    return atoms.get_forces()


def run_dyn(atoms, timestep=0.1, stokes=1.0, steps=1, **calc):
    atoms.calc = StokesianCalculator(**calc)
    EffectiveStokesDynamics(atoms, timestep=timestep, stokes=stokes).run(steps)
    return atoms


def run_point(atoms, tmp_path, flow=0.3, stokes=1.0, **kw):
    return simulate_point(flow, stokes, out_dir=tmp_path / "run", atoms=atoms, **dict(RUN, **kw))


def test_good_scene_runs(tmp_path):
    """The reference scene of this file is fine: every error below comes from the change."""
    res = run_point(good_scene(), tmp_path)
    assert res["steps"] == 2


# --------------------------------------------------------------------------------------
# overlapping spheres in the starting configuration
# --------------------------------------------------------------------------------------
def overlapping():
    # spheres 1 and 2 overlap by 0.1 a
    return scene([[6.0, 0, 1.0], [3.0, 0, 6.0], [4.9, 0, 6.0], [9.0, 0, 10.0]],
                 fixed=[True, False, False, False])


OVERLAP_MSG = r"spheres 1 and 2 .*overlap 0\.1 a.*relax_overlaps"


def test_overlap_named_by_calculator():
    with pytest.raises(ValueError, match=OVERLAP_MSG):
        forces(overlapping())


def test_overlap_named_by_dynamics():
    with pytest.raises(ValueError, match=OVERLAP_MSG):
        run_dyn(overlapping())


def test_overlap_named_by_runner(tmp_path):
    with pytest.raises(ValueError, match=OVERLAP_MSG):
        run_point(overlapping(), tmp_path)


def test_overlap_through_periodic_boundary_is_named():
    atoms = scene([[6.0, 0, 1.0], [11.5, 0, 10.0], [0.5, 0, 10.0]], fixed=[True, False, False])
    with pytest.raises(ValueError, match=r"spheres 1 and 2 .*overlap 1 a"):
        forces(atoms)


def test_documented_remedy_relax_overlaps_then_runs(tmp_path):
    atoms = overlapping()
    fixed = atoms.arrays["fixed"]
    pos = relax_overlaps(atoms.positions, CELL, fixed)
    assert np.array_equal(pos[fixed], atoms.positions[fixed])
    assert len(find_overlaps(pos, CELL, tol=1e-9)[0]) == 0
    res = run_point(scene(pos, fixed=fixed), tmp_path)
    assert res["steps"] == 2


def test_relax_overlaps_names_overlapping_fixed_pair():
    pos = np.array([[5.0, 0, 1.0], [6.5, 0, 1.0], [9.0, 0, 5.0]])
    with pytest.raises(ValueError, match=r"fixed.*0.*1"):
        relax_overlaps(pos, CELL, [True, True, False])


def test_relax_overlaps_refuses_pair_overlapping_through_two_images():
    # Lx = 3 < 4: sphere 1 overlaps sphere 0 both at +1.5 and -1.5 along x
    pos = np.array([[0.0, 0, 1.0], [1.5, 0, 1.0]])
    with pytest.raises(ValueError, match=r"two periodic images"):
        relax_overlaps(pos, (3.0, 2.0, 20.0), [False, False])



def test_rejected_start_leaves_nothing_to_resume(tmp_path):
    atoms = overlapping()
    with pytest.raises(ValueError, match="overlap"):
        run_point(atoms, tmp_path)
    fixed = atoms.arrays["fixed"]
    fixed_atoms = scene(relax_overlaps(atoms.positions, CELL, fixed), fixed=fixed)
    res = run_point(fixed_atoms, tmp_path)  # resume=True is the default
    assert res["resumed_from"] is None and res["steps"] == 2


# --------------------------------------------------------------------------------------
# a periodic length below one diameter
# --------------------------------------------------------------------------------------
SHORT = (1.5, 2.0, 20.0)
SHORT_MSG = r"at least one sphere diameter"


def short_cell():
    return scene([[0.7, 0, 1.0], [0.7, 0, 4.0]], fixed=[True, False], cell=SHORT)


def test_short_cell_calculator():
    with pytest.raises(ValueError, match=SHORT_MSG):
        forces(short_cell())


def test_short_cell_dynamics():
    with pytest.raises(ValueError, match=SHORT_MSG):
        run_dyn(short_cell())


def test_short_cell_runner(tmp_path):
    with pytest.raises(ValueError, match=SHORT_MSG):
        run_point(short_cell(), tmp_path)


def test_short_cell_scene_builder():
    with pytest.raises(ValueError, match=r">= 2 a"):
        bed(4, 1, SHORT, settled=False)


def test_short_cell_collision_kernel():
    x = np.array([[0.7, 0, 1.0], [0.7, 0, 4.0]])
    with pytest.raises(ValueError, match=r">= contact"):
        advance_with_collisions(x, np.zeros((2, 3)), np.zeros((2, 3)), [False, False], SHORT,
                                0.1, 1.0)


def test_cell_exactly_one_diameter_is_accepted():
    atoms = scene([[1.0, 0, 1.0], [1.0, 0, 3.5]], fixed=[True, False], cell=(2.0, 2.0, 20.0))
    f = forces(atoms)
    assert np.isfinite(f).all()


# --------------------------------------------------------------------------------------
# a non-periodic cell where the Ewald sum needs one
# --------------------------------------------------------------------------------------
def test_periodic_flag_without_cell_is_rejected(tmp_path):
    atoms = Atoms("ArHe", positions=[[0, 0, 1.0], [0, 0, 4.0]], pbc=True)  # no cell given
    atoms.set_velocities(np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"periodic lengths \[0\.0, 0\.0, 0\.0\]"):
        forces(atoms.copy())
    with pytest.raises(ValueError, match=r"periodic lengths"):
        run_point(atoms.copy(), tmp_path)


def test_mixed_periodicity_is_rejected_by_runner(tmp_path):
    atoms = good_scene()
    atoms.pbc = [True, True, False]
    with pytest.raises(ValueError, match="mixed periodicity"):
        run_point(atoms, tmp_path)


def test_skewed_cell_is_rejected():
    atoms = good_scene()
    atoms.cell[0, 2] = 1.0
    with pytest.raises(ValueError, match="orthorhombic"):
        forces(atoms)


@pytest.mark.parametrize("knob", [dict(far_field="ewald"), dict(far_field="table"), dict(xi=0.5)],
                         ids=["ewald", "table", "xi"])
def test_ewald_knob_without_periodic_cell(knob):
    atoms = good_scene(cell=None)
    with pytest.raises(ValueError, match=r"periodic|pbc"):
        forces(atoms, **knob)


def test_runner_rejects_free_space_bed(tmp_path):
    atoms = good_scene(cell=None)
    with pytest.raises(ValueError, match=r"periodic|pbc"):
        run_point(atoms, tmp_path)


# --------------------------------------------------------------------------------------
# NaN or infinite positions or velocities
# --------------------------------------------------------------------------------------
def with_bad(kind, value):
    atoms = good_scene()
    if kind == "position":
        p = atoms.positions.copy()
        p[2, 1] = value
        atoms.set_positions(p, apply_constraint=False)
    else:
        v = atoms.get_velocities()
        v[2, 0] = value
        atoms.set_velocities(v)
    return atoms


BAD = [("position", math.nan), ("position", math.inf), ("velocity", math.nan),
       ("velocity", -math.inf)]
BAD_IDS = [f"{k}-{v}" for k, v in BAD]


@pytest.mark.parametrize("kind, value", BAD, ids=BAD_IDS)
def test_non_finite_state_calculator(kind, value):
    with pytest.raises(ValueError, match=rf"non-finite {kind[:-1]}.*\[2\]"):
        forces(with_bad(kind, value))


@pytest.mark.parametrize("kind, value", BAD, ids=BAD_IDS)
def test_non_finite_state_dynamics(kind, value):
    with pytest.raises(ValueError, match=rf"non-finite {kind[:-1]}.*\[2\]"):
        run_dyn(with_bad(kind, value))


@pytest.mark.parametrize("kind, value", BAD, ids=BAD_IDS)
def test_non_finite_state_runner(tmp_path, kind, value):
    with pytest.raises(ValueError, match=rf"non-finite {kind[:-1]}.*\[2\]"):
        run_point(with_bad(kind, value), tmp_path)


@pytest.mark.parametrize("kind, value", BAD, ids=BAD_IDS)
def test_non_finite_state_runner_writes_no_trajectory_frame(tmp_path, kind, value):
    with pytest.raises(ValueError, match=rf"non-finite {kind[:-1]}"):
        run_point(with_bad(kind, value), tmp_path)
    for f in (tmp_path / "run").glob("trajectory.h5*"):
        from ase_fluidbed.io import read_h5md

        for frame in read_h5md(f, index=slice(None)):
            assert np.isfinite(frame.positions).all() and np.isfinite(frame.get_velocities()).all()


@pytest.mark.parametrize("which", ["positions", "U", "V"])
def test_non_finite_state_collision_kernel(which):
    arr = dict(positions=np.array([[0.0, 0, 0], [3.0, 0, 0]]), U=np.zeros((2, 3)),
               V=np.zeros((2, 3)))
    arr[which][1, 2] = math.nan
    with pytest.raises(ValueError, match=rf"{which} contains non-finite"):
        advance_with_collisions(arr["positions"], arr["U"], arr["V"], [False, False], None,
                                0.1, 1.0)


@pytest.mark.parametrize("flow", [math.nan, math.inf])
def test_non_finite_flow(flow):
    with pytest.raises(ValueError, match="flow must be finite"):
        forces(good_scene(), flow=flow)


# --------------------------------------------------------------------------------------
# negative or zero St or time step
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("stokes", [-1.0, -1e-12, math.nan])
def test_bad_stokes_dynamics(stokes):
    atoms = good_scene()
    atoms.calc = StokesianCalculator()
    with pytest.raises(ValueError, match=r"stokes \(St\)"):
        EffectiveStokesDynamics(atoms, timestep=0.1, stokes=stokes)


@pytest.mark.parametrize("dt", [0.0, -0.1, math.nan, math.inf])
def test_bad_timestep_dynamics(dt):
    atoms = good_scene()
    atoms.calc = StokesianCalculator()
    with pytest.raises(ValueError, match="timestep must be a positive"):
        EffectiveStokesDynamics(atoms, timestep=dt, stokes=1.0)


def test_bad_stokes_runner(tmp_path):
    with pytest.raises(ValueError, match=r"stokes \(St\) must be >= 0"):
        run_point(good_scene(), tmp_path, stokes=-1.0)


@pytest.mark.parametrize("dt", [0.0, -0.1])
def test_bad_timestep_runner_before_any_file(tmp_path, dt):
    with pytest.raises(ValueError, match="dt must be a positive time"):
        run_point(good_scene(), tmp_path, dt=dt)
    assert not list(tmp_path.glob("run/*"))


def test_bad_stokes_and_dt_collision_kernel():
    x = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    z = np.zeros((2, 3))
    with pytest.raises(ValueError, match=r"stokes \(St\) must be >= 0"):
        advance_with_collisions(x, z, z, [False, False], None, 0.1, -1.0)
    with pytest.raises(ValueError, match="dt must be a finite time > 0"):
        advance_with_collisions(x, z, z, [False, False], None, 0.0, 1.0)


def test_stokes_zero_is_the_documented_overdamped_limit():
    """St = 0 is accepted on purpose (dynamics docstring): U = V after a free step."""
    atoms = make_spheres([[0.0, 0, 0]], cell=None, velocities=[[0.0, 0, 0]])
    run_dyn(atoms, timestep=0.1, stokes=0.0)
    np.testing.assert_allclose(atoms.get_velocities(), [[0, 0, -1.0]], atol=1e-14)


def test_infinite_stokes_error_says_why():
    atoms = good_scene()
    atoms.calc = StokesianCalculator()
    with pytest.raises(ValueError, match="finite"):
        EffectiveStokesDynamics(atoms, timestep=0.1, stokes=math.inf)


# --------------------------------------------------------------------------------------
# unknown scene or knob names
# --------------------------------------------------------------------------------------
def test_unknown_scene():
    with pytest.raises(ValueError, match=r"unknown scene 'paper_bad'.*paper_bed"):
        get_scene("paper_bad")


def test_tall_paper_bed_is_the_paper_bed_with_room_above():
    from ase_fluidbed.scenes import PAPER_CELL, tall_paper_bed

    tall = get_scene("tall_paper_bed", settled=False)
    short = get_scene("paper_bed", settled=False)
    assert np.allclose(np.diag(tall.cell), [34.0, 2.0, 200.0]) and PAPER_CELL[2] == 100.0
    assert len(tall) == len(short) == 266
    fixed = tall.arrays["fixed"].astype(bool)
    assert fixed.sum() == 10
    # the same distributor, the same (unsettled) packing start: only the cell differs
    assert np.allclose(tall.positions[fixed], short.positions[fixed])
    assert tall_paper_bed.__doc__ and "(34, 2, 200)" in tall_paper_bed.__doc__


def test_wide_paper_bed_keeps_the_paper_density_and_distributor_spacing():
    from ase_fluidbed.scenes import wide_paper_bed

    short = get_scene("paper_bed", settled=False)
    wide = get_scene("wide_paper_bed_x2", settled=False)
    assert np.allclose(np.diag(wide.cell), [68.0, 2.0, 100.0])
    fixed = wide.arrays["fixed"].astype(bool)
    assert fixed.sum() == 20 and (~fixed).sum() == 512
    # distributor spacing 3.4 a, as in the paper's cell, and every sphere in the plane y = 0
    assert np.allclose(np.diff(np.sort(wide.positions[fixed, 0])), 3.4)
    assert np.all(wide.positions[:, 1] == 0.0)
    # twice the spheres over twice the width: the loose packing reaches the same height
    top = [a.positions[~a.arrays["fixed"].astype(bool), 2].max() for a in (short, wide)]
    assert abs(top[1] - top[0]) < 2.5
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="width"):
            wide_paper_bed(bad, settled=False)


def test_unknown_scene_runner(tmp_path):
    with pytest.raises(ValueError, match=r"unknown scene 'nope'"):
        simulate_point(0.3, 1.0, out_dir=tmp_path, scene="nope", **RUN)


def test_unknown_knob_runner_before_any_file(tmp_path):
    with pytest.raises(ValueError, match=r"unknown knob\(s\) \['lub_cutof'\].*lub_cutoff"):
        simulate_point(0.3, 1.0, out_dir=tmp_path / "run", atoms=good_scene(), lub_cutof=3.0,
                       **RUN)
    assert not (tmp_path / "run").exists()


def test_unknown_knob_calculator():
    with pytest.raises(TypeError, match=r"unknown StokesianCalculator parameter.*lub_cutof"):
        StokesianCalculator(lub_cutof=3.0)


def test_unknown_knob_scene_builder():
    with pytest.raises(TypeError, match=r"unknown StokesianCalculator parameter.*'foo'"):
        bed(4, 1, CELL, seed=12345, foo=1.0)


@pytest.mark.parametrize("argv, message", [
    (["--scene", "nope"], r"unknown scene 'nope'"),
    (["--stokes", "-1"], r"stokes \(St\) must be >= 0"),
    (["--dt", "0"], r"dt must be a positive time"),
    (["--time", "-1"], r"total_time must be a positive time"),
    (["--flow", "nan"], r"flow must be finite"),
], ids=["scene", "stokes", "dt", "time", "flow"])
def test_cli_reports_bad_input(tmp_path, capsys, argv, message):
    rc = cli_main(["run", "--out", str(tmp_path / "run"), *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert re.search(r"^error: " + message, err, re.M), err
    assert "Traceback" not in err


def test_cli_unknown_option(capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(["run", "--flw", "0.3"])
    assert exc.value.code == 2
    assert "unrecognized arguments: --flw" in capsys.readouterr().err


# --------------------------------------------------------------------------------------
# all spheres fixed
# --------------------------------------------------------------------------------------
def all_fixed():
    return scene([[6.0, 0, 1.0], [9.0, 0, 1.0]], fixed=[True, True])


ALL_FIXED_MSG = "all spheres are fixed"


def test_all_fixed_calculator():
    with pytest.raises(ValueError, match=ALL_FIXED_MSG):
        forces(all_fixed())


def test_all_fixed_dynamics():
    with pytest.raises(ValueError, match=ALL_FIXED_MSG):
        run_dyn(all_fixed())


def test_all_fixed_runner(tmp_path):
    with pytest.raises(ValueError, match=ALL_FIXED_MSG):
        run_point(all_fixed(), tmp_path)


# --------------------------------------------------------------------------------------
# no sphere fixed in a scene whose bed needs support
# --------------------------------------------------------------------------------------
def test_unsupported_bed_is_refused_by_scene_builder():
    with pytest.raises(ValueError, match="no support"):
        bed(4, 0, CELL)


def test_unsupported_bed_is_refused_by_runner(tmp_path):
    atoms = bed(4, 0, CELL, settled=False)
    with pytest.raises(ValueError, match=r"fixed|support"):
        run_point(atoms, tmp_path)


# --------------------------------------------------------------------------------------
# a flow so strong that spheres leave the cell's height in one step
# --------------------------------------------------------------------------------------
def blown():
    """Terminal velocity ~300 U0 upwards at u_inf = 300: 30 a per 0.1 step, Lz = 20 a."""
    return good_scene()


def test_flow_too_strong_for_the_cell_dynamics():
    atoms = blown()
    atoms.calc = StokesianCalculator(flow=300.0)
    v = atoms.calc.get_terminal_velocities(atoms)
    assert np.abs(v[:, 2]).max() * 0.1 > CELL[2]  # the premise: > Lz in one step
    dyn = EffectiveStokesDynamics(atoms, timestep=0.1, stokes=0.1)
    with pytest.raises((ValueError, FloatingPointError), match=r"cell|Lz|height"):
        dyn.run(1)


def test_flow_too_strong_for_the_cell_runner(tmp_path):
    with pytest.raises((ValueError, FloatingPointError), match=r"cell|Lz|height"):
        run_point(blown(), tmp_path, flow=300.0, stokes=0.1)


HANG = textwrap.dedent("""
    import numpy as np
    from ase_fluidbed.collisions import advance_with_collisions
    x = np.array([[5, 0, 1], [5, 0, 5], [8, 0, 9.0]])
    v = np.array([[0, 0, 0], [0, 0, 1e4], [0, 0, 1.3e4]])
    try:
        advance_with_collisions(x, np.zeros((3, 3)), v, np.array([True, False, False]),
                                (12.0, 2.0, 20.0), 0.1, 0.1)
    except ValueError as exc:
        print("refused:", exc)
""")


def test_collision_kernel_refuses_chords_longer_than_the_cell():
    """Chords ~100 cell lengths long: a clear refusal, not minutes per step or MemoryError.

    (Run in a subprocess with a timeout: earlier versions of collisions.py took 75 s at
    1e4 U0 and raised MemoryError at 2e4.)
    """
    out = subprocess.run([sys.executable, "-c", HANG], capture_output=True, text=True,
                         timeout=60)
    assert "refused:" in out.stdout, out.stdout + out.stderr[-2000:]
