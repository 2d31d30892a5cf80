"""The ``ase-fluidbed`` subcommands chain: sweep -> analyse -> report (tiny runs)."""
import json

import pytest

from ase_fluidbed.cli import build_parser, main


def test_every_subcommand_has_help(capsys):
    for cmd in ("run", "sweep", "analyse", "report", "velocities"):
        with pytest.raises(SystemExit) as e:
            main([cmd, "--help"])
        assert e.value.code == 0
        text = capsys.readouterr().out
        assert "usage: ase-fluidbed " + cmd in text
    sweep_help = build_parser()._subparsers._group_actions[0].choices["sweep"].format_help()
    for word in ("--far-field-refresh", "--scheduler", "--grid", "Ewald", "lubrication"):
        assert word in sweep_help


def test_sweep_analyse_report_chain(tmp_path, capsys):
    out = tmp_path / "sw"
    from ase_fluidbed.presets import PRESETS

    rc = main(["sweep", "--flows", "0.3", "--stokes-values", "10", "--total-time", "5",
               "--sample-interval", "0.5", "--scheduler", "sync", "--no-msd",
               "--out", str(out)])
    assert rc == 0
    point = out / "points" / "u0.3_St10_seed0"
    run = json.loads((point / "run.json").read_text())
    # the sweep runs the fast preset, every resolved knob recorded
    assert run["settings"]["preset"] == "fast"
    assert run["settings"]["knobs"] == {k: PRESETS["fast"].knobs[k]
                                        for k in sorted(run["settings"]["knobs"])}
    assert run["settings"]["dt"] == PRESETS["fast"].timestep
    assert run["settings"]["integrator"] == PRESETS["fast"].integrator
    assert "1 computed" in capsys.readouterr().out
    # a rerun skips the finished point
    assert main(["sweep", "--flows", "0.3", "--stokes-values", "10", "--total-time", "5",
                 "--sample-interval", "0.5", "--scheduler", "sync", "--no-msd",
                 "--out", str(out)]) == 0
    assert "1 skipped" in capsys.readouterr().out
    assert main(["analyse", str(point / "trajectory.h5md"), "--flow", "0.3", "--stokes", "10",
                 "--no-msd", "--out", str(tmp_path / "a.json")]) == 0
    text = capsys.readouterr().out
    assert "E_mean" in text and "phase" in text
    s = json.loads((tmp_path / "a.json").read_text())
    assert s["E_mean"] > 0 and s["E_err"] >= 0
    assert main(["report", str(out), "--no-figures"]) == 0
    assert (out / "report.md").exists() and (out / "fits.json").exists()


def test_analyse_missing_file_is_a_clear_error(tmp_path, capsys):
    assert main(["analyse", str(tmp_path / "nope.h5md"), "--flow", "0.3", "--stokes", "1"]) == 2
    assert "no such H5MD file" in capsys.readouterr().err


def test_velocities_refuses_flags_it_cannot_use(capsys):
    # St and the integrator do not enter eq. (2): a silently ignored flag would mislead
    for extra in (["--stokes", "3"], ["--integrator", "frozen"]):
        assert main(["velocities", "--flow", "0.3", *extra]) == 2
        assert "does not enter the terminal velocities" in capsys.readouterr().err


# ---------------------------------------------------------------- knob names (issue 16)
@pytest.mark.parametrize("cmd", ["run", "sweep"])
def test_old_and_new_knob_flags_give_the_same_knobs(cmd):
    from ase_fluidbed.cli import _knobs, _resolved

    def resolved(*flags):
        args = build_parser().parse_args([cmd, *flags])
        return _knobs(args), _resolved(args)[0]

    old = resolved("--tol", "1e-7", "--cg-tol", "1e-9")
    new = resolved("--ewald-tol", "1e-7", "--solve-rtol", "1e-9")
    assert old == new
    knobs, preset = new
    assert knobs == {"ewald_tol": 1e-7, "solve_rtol": 1e-9}
    assert preset.knobs["ewald_tol"] == 1e-7 and preset.knobs["solve_rtol"] == 1e-9
    assert preset.overrides == ("ewald_tol", "solve_rtol")
    assert not {"tol", "cg_tol"} & set(preset.simulate_knobs())
    assert resolved()[1].overrides == ()  # no flag: the preset's own values
    text = build_parser()._subparsers._group_actions[0].choices[cmd].format_help()
    for flag in ("--ewald-tol", "--tol", "--solve-rtol", "--cg-tol"):
        assert flag in text
