"""summarize_run on arrays and on an H5MD file; table write/read; seed aggregation."""
import json

import numpy as np
import pytest

from ase_fluidbed.analysis.summary import (SUMMARY_COLUMNS, aggregate_points, read_table,
                                           rows_to_table, summarize_run, write_table)

REQUIRED = ("flow", "stokes", "E_mean", "E_err", "H_mean", "H_err", "V_H", "V_H_err", "D_p",
            "D_p_err", "mu_e", "mu_e_err", "c4c2", "c4c2_err", "phase", "time_window",
            "t_start", "steps", "seconds")


def bed_arrays(seed=0, n=48, n_fixed=3, frames=801, dt=0.5, tau=1.0, sigma=0.4, amp=0.6):
    rng = np.random.default_rng(seed)
    a = np.exp(-dt / tau)
    u = np.zeros((frames, n + n_fixed, 3))
    u[0, :n, 0::2] = rng.normal(0, sigma, (n, 2))
    for k in range(1, frames):
        u[k, :n, 0::2] = a * u[k - 1, :n, 0::2] + rng.normal(0, sigma * np.sqrt(1 - a * a),
                                                             (n, 2))
    t = np.arange(frames) * dt
    x = np.zeros_like(u)
    x[1:] = np.cumsum(0.5 * (u[1:] + u[:-1]) * dt, axis=0)
    x[:, :n, 2] -= x[:, :n, 2].mean(axis=1, keepdims=True)
    x[:, :n, 2] += 10 + amp * np.sin(2 * np.pi * t / 25)[:, None]
    mobile = np.r_[np.ones(n, bool), np.zeros(n_fixed, bool)]
    return t, x, u, mobile


def test_summarize_arrays_columns_and_values():
    t, x, u, mob = bed_arrays()
    s = summarize_run((t, x, u, mob), 0.3, 10.0, seed=1, seconds=12.5, msd=True,
                      settings={"total_time": 400.0})
    for k in REQUIRED + SUMMARY_COLUMNS:
        assert k in s, k
    assert s["phase"] == "bubbling"                          # V_H = 0.18 > 0.05
    assert s["V_H"] == pytest.approx(0.6 ** 2 / 2, rel=0.05)
    assert s["E_mean"] == pytest.approx(2 * 0.4 ** 2, rel=0.05)
    assert abs(s["D_p"] - 0.16) < 3 * s["D_p_err"]           # sigma^2 tau
    assert s["D_msd"] == pytest.approx(s["D_p"], abs=3 * np.sqrt(2) * s["D_p_err"])
    assert s["mu_e"] == pytest.approx(0.3 / s["D_p"])
    assert abs(s["c4c2"]) < 3 * s["c4c2_err"]               # Gaussian velocities
    assert s["time_window"] == pytest.approx(s["t_end"] - s["t_start"])
    assert s["n_mobile"] == 48 and s["components"] == "xz" and s["seconds"] == 12.5
    assert s["settings"]["total_time"] == 400.0
    assert s["settings"]["analysis"]["phase"]["vh_threshold"] == 0.05
    json.dumps(s)                                            # JSON-serializable
    c = summarize_run((t, x, u * 0, mob), 0.3, 1.0, msd=False, window=(100, 400))
    assert c["phase"] == "fixed" and c["t_start"] == 100 and c["window_method"] == "given"


def test_summarize_h5md_file(tmp_path):
    from synthetic_bed import synthetic_simulate_point

    r = synthetic_simulate_point(0.3, 1.0, seed=0, total_time=60.0, sample_interval=0.5,
                                 out_dir=tmp_path, n_mobile=24)
    s = summarize_run(r["trajectory"], 0.3, 1.0, msd=False)
    assert s["phase"] == "channeling"
    assert s["steps"] == r["steps"] and s["n_frames"] == 121
    with pytest.raises(ValueError, match="frames"):
        summarize_run((np.arange(3.0), np.zeros((3, 2, 3)), np.zeros((3, 2, 3))), 0.3, 1)


def test_table_roundtrip_and_aggregation(tmp_path):
    t, x, u, mob = bed_arrays(frames=201)
    rows = []
    for seed in (0, 1, 2):
        s = summarize_run((t, x, u * (1 + 0.1 * seed), mob), 0.3, 10.0, seed=seed, msd=False)
        rows.append(s)
    rows.append({"flow": 0.4, "stokes": 10.0, "seed": 0, "status": "failed",
                 "error": "ValueError: boom"})
    write_table(rows, tmp_path / "summary.csv")
    tab = read_table(tmp_path)
    assert list(tab)[:5] == list(SUMMARY_COLUMNS[:5])
    assert tab["E_mean"].dtype == float and np.isnan(tab["E_mean"][-1])
    assert list(tab["status"]) == ["ok"] * 3 + ["failed"]
    assert tab["settings.analysis.phase.vh_threshold"][0] == 0.05
    same = rows_to_table(rows)
    assert np.allclose(same["E_mean"][:3], tab["E_mean"][:3])
    agg = aggregate_points(tab)
    assert len(agg["flow"]) == 1 and agg["n_seeds"][0] == 3
    E = tab["E_mean"][:3]
    assert agg["E_mean"][0] == pytest.approx(E.mean())
    assert agg["E_err"][0] >= E.std(ddof=1) / np.sqrt(3) - 1e-15
    assert agg["phase"][0] == rows[0]["phase"]


def test_aggregated_flow_is_the_point_not_a_mean_of_floats():
    # three seeds of 0.1 average to 0.10000000000000002: the report's phase diagram
    # drew every three-seed line twice until the key itself was kept
    tab = {"flow": [0.1, 0.1, 0.1, 0.8, 0.3], "stokes": [0.1, 0.1, 0.1, 0.1, 0.7],
           "E_mean": [1.0, 2.0, 3.0, 4.0, 5.0], "status": np.array(["ok"] * 5, dtype=object)}
    agg = aggregate_points(tab)
    assert list(agg["flow"]) == [0.1, 0.8, 0.3]
    assert list(agg["stokes"]) == [0.1, 0.1, 0.7]
    assert len({float(u) for u in agg["flow"]}) == 3
    assert agg["E_mean"][0] == pytest.approx(2.0)


def test_summary_components_voids_and_series(tmp_path):
    t, x, u, mob = bed_arrays(frames=1601)
    s = summarize_run((t, x, u, mob), 0.3, 10.0, msd=True)
    # x and z are independent OU processes with D = sigma^2 tau = 0.16 (only the mean
    # height is pinned); D_p is the horizontal one
    assert abs(s["D_x"] - 0.16) < 3 * s["D_x_err"]
    assert abs(s["D_z"] - 0.16) < 3 * s["D_z_err"]
    assert s["D_p"] == s["D_x"] and s["mu_e"] == pytest.approx(0.3 / s["D_x"])
    assert s["D_n_segments"] == 8 and s["D_segment"] == pytest.approx(s["time_window"] / 8)
    assert abs(s["D_msd_sigma"]) < 4 and s["D_msd_ratio"] == pytest.approx(
        s["D_x"] / s["D_msd"])
    assert s["void_bubble_rate"] is None          # arrays without a box: no void analysis

    from synthetic_bed import synthetic_simulate_point

    r = synthetic_simulate_point(0.3, 10.0, seed=0, total_time=120.0, sample_interval=0.5,
                                 out_dir=tmp_path, n_mobile=48)
    s = summarize_run(r["trajectory"], 0.3, 10.0, msd=False,
                      series_path=tmp_path / "series.npz")
    assert 0 < s["void_bed_fraction"] < 0.91 and s["void_threshold"] == pytest.approx(
        s["void_bed_fraction"] / 2)
    with np.load(tmp_path / "series.npz") as z:
        assert len(z["t"]) == s["n_frames"] and len(z["E"]) == s["n_frames"]
        assert z["D_x_segments"].mean() == pytest.approx(s["D_x"], rel=1e-6)
        # void frames every void_interval = 1 a/U0 over the window, sampled at 0.5
        assert len(z["void_frame_times"]) == pytest.approx(s["time_window"] + 1, abs=1)
        assert z["void_phi_hist"].sum() > 0


def test_seed_scatter_check_recovers_the_error_shortfall():
    from ase_fluidbed.analysis.summary import seed_scatter_check

    rng = np.random.default_rng(0)
    pts, seeds = 400, 3
    flow = np.repeat(np.linspace(0.1, 0.8, pts), seeds)
    sigma = 0.01 * (1 + np.repeat(rng.random(pts), seeds))
    tab = {"flow": flow, "stokes": np.full(pts * seeds, 10.0),
           "status": np.array(["ok"] * (pts * seeds), dtype=object),
           "phase": np.array(["bubbling"] * (pts * seeds), dtype=object),
           # seeds scatter 2x more than their in-run errors say; H-bar's errors are right
           "E_mean": 0.2 + 2.0 * sigma * rng.standard_normal(pts * seeds), "E_err": sigma,
           "H_mean": 25 + sigma * rng.standard_normal(pts * seeds), "H_err": sigma}
    res = seed_scatter_check(tab, columns=("E_mean", "H_mean"))
    assert res["E_mean"]["points"] == pts
    assert res["E_mean"]["expected_median"] == pytest.approx(np.sqrt(np.log(4) / 2), rel=1e-9)
    assert abs(res["E_mean"]["factor"] - 2.0) < 3 * res["E_mean"]["factor_err"]
    assert abs(res["H_mean"]["factor"] - 1.0) < 3 * res["H_mean"]["factor_err"]
    assert res["E_mean"]["factor_err"] < 0.15
    # fixed beds (round-off values) stay out
    tab["phase"][:] = "fixed"
    assert seed_scatter_check(tab, columns=("E_mean",)) == {}
