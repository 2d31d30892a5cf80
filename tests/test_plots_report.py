"""Figures and report of a (synthetic) sweep: files exist, fits.json is honest."""
import json

import numpy as np
import pytest

from ase_fluidbed import plots, report_figures
from ase_fluidbed.analysis.fits import FIT_KEYS
from ase_fluidbed.analysis.summary import read_table
from ase_fluidbed.report import write_report
from ase_fluidbed.sweep import run_sweep
from synthetic_bed import synthetic_simulate_point


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_quick")
    run_sweep([0.05, 0.15, 0.3, 0.6], [0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 100.0], out_dir=out,
              simulate=synthetic_simulate_point, scheduler="sync", progress=False,
              total_time=40.0, dt=0.05, sample_interval=0.5,
              knobs={"n_mobile": 16}, summarize_kwargs={"msd": False})
    return out


def test_report_fits_and_figures(sweep_dir):
    # the synthetic spheres move independently: their voids are noise, so the phases are
    # learned from V_H alone here (the distributor gap is what real beds add)
    table = read_table(sweep_dir)
    table.pop("void_gap_height")
    path = write_report(sweep_dir, table=table)
    text = path.read_text()
    assert path == sweep_dir / "report.md"
    assert "SYNTHETIC DATA" in text
    assert "| quantity | paper | this run ± error | settings |" in text
    for s in ("0.113 ± 0.017", "0.175 ± 0.045", "3.087 ± 0.055", "16.51 ± 0.14",
              "not stated numerically"):
        assert s in text
    fits = json.loads((sweep_dir / "fits.json").read_text())
    assert set(FIT_KEYS) <= set(fits)
    for k in FIT_KEYS:
        e = fits[k]
        assert "value" in e and "error" in e
        assert e["value"] is not None or e["reason"]
    # the synthetic bed has u_c = 0.1, A_E = 1
    assert abs(fits["u_c"]["value"] - 0.1) < 4 * fits["u_c"]["error"] + 0.01
    figs = sorted(p.name for p in (sweep_dir / "figures").iterdir())
    # 40 a/U0 runs: no bubble track and no window long enough for the epsilon scan
    missing = {"bubble_distributions", "epsilon_window"}
    assert len(figs) == len(plots.FIGURES) + len(report_figures.CAPTIONS) - len(missing)
    for name in (*plots.FIGURES, *report_figures.CAPTIONS):
        if name not in missing:
            assert f"figures/{name}.png" in text
    # the synthetic spheres move independently: no bubble is ever tracked, and the
    # report says why the figure is missing instead of drawing an empty one
    assert "no series.npz with bubble tracks" in text
    # the synthetic bed's phases are known by construction: at rest below u_c = 0.1,
    # V_H = 0.02 a^2 up to St* = 3 and growing as St beyond; the grid's fixed cut and the
    # per-line hinge fits must find exactly that
    t = read_table(sweep_dir)
    fl, st, ph = t["flow"] > 0.1, t["stokes"], t["phase"]
    assert set(ph[~fl]) == {"fixed"}
    assert set(ph[fl & (st <= 1.0)]) == {"channeling"}
    assert set(ph[fl & (st >= 10.0)]) == {"bubbling"}
    assert set(ph[fl & ((st == 2.0) | (st == 5.0))]) <= {"channeling", "transition",
                                                         "bubbling"}
    assert fits["st_transition"]["value"] == pytest.approx(3.0, rel=0.1)
    phases = json.loads((sweep_dir / "phases.json").read_text())
    assert len(phases["points"]) == 28
    assert [ln["supported"] for ln in phases["lines"]] == [True, True, True]
    verdicts = {c["claim"]: c["verdict"] for c in fits["claims"]}
    # u_c = 0.1 at every St by construction; C_H of a bed whose H-bar does not grow
    # with ln St cannot match the paper's 3.087
    assert verdicts["u_c independent of St"] == "reproduced"
    assert verdicts["C_H"] == "differs"


def test_individual_plots_return_figures(sweep_dir):
    t = read_table(sweep_dir)
    traj = sweep_dir / t["trajectory"][int(np.argmax(t["flow"]))]
    for fig in (plots.plot_phase_diagram(t), plots.plot_energy_flow(t),
                plots.plot_vh_stokes(t), plots.plot_mu_stokes(t),
                plots.plot_snapshots(traj, n=2, images=2), plots.plot_convection(traj),
                plots.plot_energy_time(traj), plots.plot_velocity_distribution(traj),
                plots.plot_ch_flow({})):
        assert fig.axes


def test_fits_json_null_when_impossible(tmp_path):
    run_sweep([0.3], [10.0], out_dir=tmp_path, simulate=synthetic_simulate_point,
              scheduler="sync", progress=False, total_time=30.0, sample_interval=0.5,
              knobs={"n_mobile": 8}, summarize_kwargs={"msd": False})
    write_report(tmp_path, figures=False)
    fits = json.loads((tmp_path / "fits.json").read_text())
    for k in FIT_KEYS:
        assert fits[k]["value"] is None and fits[k]["error"] is None
        assert fits[k]["reason"]


def test_snapshot_panels_share_their_axes(tmp_path):
    # a bed whose panels differ in height: every panel still spans the same z range
    import numpy as np

    from ase_fluidbed.analysis.timeseries import Trajectory
    from ase_fluidbed.plots import plot_snapshots

    rng = np.random.default_rng(0)
    t = np.arange(4.0) * 20
    pos = np.zeros((4, 30, 3))
    pos[..., 0] = rng.uniform(0, 34, (4, 30))
    for k in range(4):
        pos[k, :, 2] = rng.uniform(1, 10 + 10 * k, 30)
    tr = Trajectory(t, pos, np.zeros_like(pos), np.ones(30, bool), np.ones(30),
                    np.array([34.0, 2.0, 100.0]), None, None)
    fig = plot_snapshots(tr, times=t)
    lims = {ax.get_ylim() for ax in fig.axes}
    assert len(lims) == 1 and lims.pop()[1] >= pos[..., 2].max()
    assert {ax.get_aspect() for ax in fig.axes} == {1.0}


def test_epsilon_window_scan_recovers_a_known_epsilon(tmp_path):
    from ase_fluidbed.report_sections import epsilon_window_scan, epsilon_window_section

    # D_x = u exp(-eps/u) / A gives mu_e = A exp(eps/u) with eps = 0.1; D_z = 0 at the
    # longest window and D_z = u at the shortest, which changes the vector estimator only
    flows, lengths = [0.15, 0.2, 0.3, 0.4, 0.6], np.array([25.0, 400.0])
    for u in flows:
        for seed in (0, 1):
            d = tmp_path / f"u{u:g}_St10_seed{seed}"
            d.mkdir()
            dx = np.full(2, u * np.exp(-0.1 / u) / 2.0) * (1 + 0.01 * (seed - 0.5))
            np.savez(d / "series.npz", D_window_length=lengths, D_window_x=dx,
                     D_window_x_err=0.01 * dx, D_window_z=np.array([u, 0.0]),
                     D_window_z_err=np.array([0.01 * u, 0.0]))
    agg = {"flow": np.array(flows + [0.05]), "stokes": np.full(6, 10.0),
           "phase": np.array(["bubbling"] * 5 + ["fixed"], dtype=object)}
    scan = epsilon_window_scan(tmp_path, agg)
    assert scan["lengths"] == [25.0, 400.0] and scan["flows"] == flows
    assert scan["x"]["eps"] == pytest.approx([0.1, 0.1], abs=1e-6)
    assert scan["x+z"]["eps"][1] == pytest.approx(0.1, abs=1e-6)
    assert scan["x+z"]["eps"][0] < 0.05        # D_z = u flattens mu_e
    text = "\n".join(epsilon_window_section(scan, (0.1, 0.01)))
    assert "by the vector estimator at T_s = 400 a/U0, and by D_x at T_s = 25, 400" in text
    assert epsilon_window_scan(tmp_path / "none", agg) is None


def test_collision_health_section_names_the_runs_with_capped_steps():
    from ase_fluidbed.report_sections import collision_health_section

    t = {"flow": np.array([0.3, 0.6, 0.8]), "stokes": np.array([10.0, 5.0, 1.0]),
         "seed": np.array([0, 0, 1]),
         "settings.result.capped_steps": np.array([0, 12, np.nan], object),
         "settings.result.projected_steps": np.array([0, 9, np.nan], object)}
    (text,) = collision_health_section(t)
    assert "2 of 3 runs" in text
    assert "u∞ 0.6 St 5 seed 0 (12 capped, 9 projected)" in text
    assert "0.3" not in text.split("had some:")[1]
    t["settings.result.capped_steps"][1] = 0
    t["settings.result.projected_steps"][1] = 0
    assert "none had any" in collision_health_section(t)[0]
    assert collision_health_section({"flow": np.array([0.3])}) == []


def test_run_settings_list_old_and_new_knob_names_once():
    """Records from before the knob renaming (``tol``, ``cg_tol``) and after
    (``ewald_tol``, ``solve_rtol``) are one setting in the report, under the new name."""
    from ase_fluidbed.report import _run_settings

    t = {"settings.run.knobs.tol": np.array([1e-5, None, None], object),
         "settings.run.knobs.ewald_tol": np.array([None, 1e-5, 1e-6], object),
         "settings.run.knobs.cg_tol": np.array([1e-6, None, None], object),
         "settings.run.knobs.solve_rtol": np.array([None, 1e-6, 1e-6], object),
         "settings.run.dt": np.array([0.5, 0.5, 0.5])}
    assert _run_settings(t) == {"dt": [0.5], "knobs.ewald_tol": [1e-5, 1e-6],
                                "knobs.solve_rtol": [1e-6]}


def test_numerics_section_reads_the_corners_and_marks_beds_at_rest(tmp_path):
    import json as _json

    from ase_fluidbed.report_sections import numerics_section

    def row(st, obs, value, base, rest=False):
        return dict(flow=0.05, stokes=st, observable=obs, value=dict(value=value, error=0.1),
                    base=dict(value=base, error=0.1), relative=None if rest else
                    (value - base) / base, z=(value - base) / 0.1414, rest=rest)

    fast = dict(rows=[row(0.1, "Ē", 5e-9, 1e-9, rest=True), row(0.1, "H̄", 16.5, 15.0),
                      row(0.1, "D_x", 0.3, 0.01)],
                chi2=1.0, n=1, p_value=0.3, max_abs_z=1.0)
    bench = dict(lubrication={}, corners={"fast": fast, "fast:timestep=0.35": fast,
                                          "fast:timestep=0.5": dict(rows=[])})
    path = tmp_path / "bench_throughput.json"
    path.write_text(_json.dumps(bench))
    text = "\n".join(numerics_section(path))
    assert "at rest in both" in text and "+10.0 %" in text
    # D_x's base 0.01 +- 0.1 is zero within its error: no relative difference of +2900 %
    assert "+2900.0 %" not in text and "base not resolved from 0 at 2σ" in text
    # the report shows the grid's step and the preset's rule, not every step tried
    assert "| fast | 0.05 | 0.1 |" in text and "fast:timestep=0.35 |" not in text
    assert "Lubrication range" in text and "not run" in text


def test_cell_height_section_refits_eq6_with_the_taller_cells_points():
    from ase_fluidbed.report_sections import cell_height_section

    # a grid on the exact line E = 1.0 (u - 0.1) at St = 10, except u = 0.8, packed under
    # the distributor's image in the short cell (E far below the line, H far above)
    flows = np.array([0.2, 0.3, 0.4, 0.6, 0.8])
    e = 1.0 * (flows - 0.1)
    e[-1] = 0.2
    agg = dict(flow=flows, stokes=np.full(5, 10.0), E_mean=e, E_err=np.full(5, 0.01),
               H_mean=np.array([20, 22, 25, 35, 68.0]), H_err=np.full(5, 0.5),
               phase=np.array(["bubbling"] * 5, object), n_seeds=np.full(5, 3))
    tall = dict(flow=[0.8, 0.8, 1.5], stokes=[10.0, 10.0, 10.0], seed=[0, 1, 0],
                status=np.array(["ok"] * 3, object), E_mean=[0.69, 0.71, 1.4],
                E_err=[0.01, 0.01, 0.01], H_mean=[46.0, 47.0, 80.0], H_err=[0.5, 0.5, 0.5],
                phase=np.array(["bubbling"] * 3, object))  # text columns as read_table gives
    text = "\n".join(cell_height_section(agg, tall))
    # only the shared point is compared; its two tall seeds are averaged
    assert "| 0.8 | 10 | 3, 2 | 0.2 ± 0.01 | 0.7 ± 0.01 | +35.4 |" in text
    assert "| 1.5 |" not in text
    grid_line, tall_line = [x for x in text.splitlines() if x.startswith("- Eq. (6)")]
    assert "χ²/dof = 0" not in grid_line
    # with the tall cell's point the line is exact: A_E = 1, u_c = 0.1, chi2 = 0
    assert "A_E = 1 ± " in tall_line and "u_c = 0.1 ± " in tall_line
    assert cell_height_section(agg, dict(tall, flow=[0.9, 0.9, 1.5])) == []


def test_report_takes_a_tall_cell_only_of_the_same_preset_and_run_length(tmp_path):
    from ase_fluidbed.analysis.summary import write_table
    from ase_fluidbed.cli import _same_run_settings

    def sweep(name, preset, total):
        d = tmp_path / name
        d.mkdir()
        write_table([{"flow": 0.3, "stokes": 10.0, "seed": 0, "status": "ok",
                      "settings.run.knobs.preset": preset, "settings.run.total_time": total}],
                    d / "summary.csv")
        return d

    full, tall = sweep("paper_full", "fast", 4000.0), sweep("tall_cell", "fast", 4000.0)
    quick, strict = sweep("paper_quick", "fast", 2000.0), sweep("strict", "paper", 4000.0)
    assert _same_run_settings(full, tall)
    assert not _same_run_settings(quick, tall) and not _same_run_settings(strict, tall)
    assert not _same_run_settings(full, tmp_path / "absent")


def test_phase_diagram_draws_each_grid_phase_with_its_own_symbol():
    # the grid's 'fluidized' (no resolved channel-bubble break on its line) was drawn as
    # 'unknown'; every phase of analysis.classify must have its legend entry
    t = {"flow": np.array([0.05, 0.3, 0.3, 0.3, 0.8]),
         "stokes": np.array([1.0, 0.5, 2.0, 10.0, 1.0]),
         "phase": np.array(["fixed", "channeling", "transition", "bubbling", "fluidized"],
                           dtype=object)}
    fig = plots.plot_phase_diagram(t)
    labels = fig.axes[0].get_legend().get_texts()
    assert {x.get_text() for x in labels} >= {"fixed", "channeling", "transition", "bubbling",
                                              "fluidized, C/B not resolved"}
    assert "unknown" not in {x.get_text() for x in labels}


def test_lubrication_claims_compare_the_height_shift_with_the_dh_difference():
    from ase_fluidbed.report_sections import lubrication_claims_lines

    def row(key, obs, value, base, err=0.01, rest=False):
        return dict(key=key, observable=obs, value=dict(value=value, error=err),
                    base=dict(value=base, error=err), rest=rest,
                    relative=None if rest else (value - base) / base,
                    z=(value - base) / (1.414 * err))

    block = {"lub5": {"rows": [row("E_mean", "Ē", 0.15, 0.2), row("H_mean", "H̄", 25.8, 25.5),
                               # a bed at rest and a base unresolved from 0: left out
                               row("D_x", "D_x", 1e-9, 1e-12, rest=True),
                               row("c4c2", "C4/C2²", 9.0, 0.1, err=0.1)]},
             "lub6": {"rows": [row("E_mean", "Ē", 0.14, 0.2), row("H_mean", "H̄", 26.0, 25.5)]}}
    text = "\n".join(lubrication_claims_lines(block, {"D_H": {"value": 20.1}}))
    # the largest change of each observable is quoted, against D_H - 16.51 = +3.59 a
    assert "-30 % (lub6" in text and "+0.50 a (lub6" in text and "+3.59 a" in text
    assert "D_x" not in text and "C4/C2²" not in text
    assert lubrication_claims_lines({}, {}) == []


def test_mixed_settings_lines_name_the_points_whose_seeds_differ():
    from ase_fluidbed.report_sections import mixed_settings_lines

    t = {"flow": np.array([0.3, 0.3, 0.3, 0.4]), "stokes": np.array([1.0, 1.0, 10.0, 1.0]),
         "settings.run.dt": np.array([0.35, 0.5, 0.5, 0.5], dtype=object),
         "status": np.array(["ok"] * 4, dtype=object)}
    text = "\n".join(mixed_settings_lines(t))
    assert "0.35: 1, 0.5: 3" in text
    assert "1 point(s)" in text and "(u∞ 0.3, St 1: 0.35/0.5)" in text
    assert "St 10" not in text and "0.4" not in text
    t["settings.run.dt"][0] = 0.5
    assert "point(s)" not in "\n".join(mixed_settings_lines(t))
