"""Verdicts on the paper's claims (analysis.verdicts) for inputs with a known answer."""
import numpy as np
import pytest

from ase_fluidbed.analysis import verdicts as V
from ase_fluidbed.analysis.fits import fit_energy_flow


def test_compare_value_sigma_and_verdicts():
    # epsilon: paper 0.113 +- 0.017
    ok = V.compare_value("epsilon", {"value": 0.12, "error": 0.02})
    assert ok["sigma"] == pytest.approx((0.12 - 0.113) / np.hypot(0.02, 0.017))
    assert ok["verdict"] == "reproduced"
    far = V.compare_value("epsilon", {"value": 0.25, "error": 0.02})
    assert far["verdict"] == "differs" and far["sigma"] > 3
    mid = V.compare_value("epsilon", {"value": 0.113 + 2.5 * np.hypot(0.02, 0.017),
                                      "error": 0.02})
    assert mid["verdict"] == "marginal"
    # an error larger than the value itself cannot test it, whatever the sigma
    wide = V.compare_value("epsilon", {"value": -0.012, "error": 0.13})
    assert wide["verdict"] == "not resolved" and "exceeds" in wide["reason"]
    none = V.compare_value("C_H", {"value": None, "error": None, "reason": "no points"})
    assert none["verdict"] == "not resolved" and none["reason"] == "no points"


def test_uc_independence_chi2():
    same = [{"stokes": s, "u_c": 0.1 + d, "u_c_err": 0.01}
            for s, d in zip((0.1, 1, 10, 100), (0.004, -0.006, 0.002, 0.0))]
    r = V.uc_independent_of_stokes(same)
    assert r["verdict"] == "reproduced" and r["ours"] == pytest.approx(0.1, abs=0.005)
    rising = [{"stokes": s, "u_c": u, "u_c_err": 0.005}
              for s, u in zip((0.1, 1, 10, 100), (0.05, 0.1, 0.15, 0.2))]
    assert V.uc_independent_of_stokes(rising)["verdict"] == "differs"
    assert V.uc_independent_of_stokes(same[:1])["verdict"] == "not resolved"


def test_energy_linearity_from_the_fit():
    u = np.array([0.15, 0.2, 0.3, 0.4, 0.6])
    lin = fit_energy_flow(u, 0.8 * (u - 0.09), 0.002 * np.ones(5), method="fluidized",
                          condition={"stokes": 10})
    assert V.energy_linear_above_uc(lin)["verdict"] == "reproduced"
    bent = fit_energy_flow(u, 0.8 * (u - 0.09) - 1.5 * (u - 0.3) ** 2, 0.002 * np.ones(5),
                           method="fluidized", condition={"stokes": 10})
    assert V.energy_linear_above_uc(bent)["verdict"] == "differs"
    # a middle point pulled 10 sigma down is named first among the residuals
    kink = 0.8 * (u - 0.09)
    kink[2] -= 0.02
    r = V.energy_linear_above_uc(fit_energy_flow(u, kink, 0.002 * np.ones(5),
                                                 method="fluidized", condition={"stokes": 10}))
    assert f"largest residuals u = {u[2]:g}: -" in r["reason"]
    # a point without an error gets the fit's replacement sigma, and is still named
    err = 0.002 * np.ones(5)
    err[2] = 0.0
    r = V.energy_linear_above_uc(fit_energy_flow(u, kink, err, method="fluidized",
                                                 condition={"stokes": 10}))
    assert f"largest residuals u = {u[2]:g}: -" in r["reason"] and "inf" not in r["reason"]


def test_energy_peak_against_transition():
    st = np.array([0.1, 0.5, 1, 2, 5, 10, 20, 50, 100])
    e = np.array([0.1, 0.12, 0.15, 0.2, 0.3, 0.22, 0.18, 0.15, 0.12])
    err = 0.005 * np.ones(9)
    assert V.energy_peak_near_transition(st, e, err, 5.5, 1.0)["verdict"] == "reproduced"
    assert V.energy_peak_near_transition(st, e, err, 40.0, 5.0)["verdict"] == "differs"
    flat = 0.2 + 0.001 * np.sin(st)
    assert V.energy_peak_near_transition(st, flat, err, 5.0, 1.0)["verdict"] == \
        "not resolved"


def test_transition_and_height_and_ch_claims():
    t = V.transition_near({"value": 5.0 * np.exp(0.1), "error": 5.0 * np.exp(0.1) * 0.3})
    # the paper reads 5 off a grid ... 2, 5, 10 ...: it is known to ln(10/2) / 2 / sqrt(12)
    paper_ln = np.log(10 / 2) / 2 / np.sqrt(12)
    assert t["sigma"] == pytest.approx(0.1 / np.hypot(0.3, paper_ln)) and \
        t["verdict"] == "reproduced"
    from ase_fluidbed.analysis.paper import grid_sigma_ln

    assert grid_sigma_ln(0.1) == pytest.approx(np.log(0.5 / 0.1) / 2 / np.sqrt(12))
    assert grid_sigma_ln(3.0) is None
    onset = V.transition_near({"value": 1.5, "error": 0.3, "condition": {"first_rising": 2.0}})
    assert onset["verdict"] == "differs" and "first simulated St above it is 2" in \
        onset["reason"]
    from ase_fluidbed.analysis.transition import RiseReading

    read = V.transition_read_near(RiseReading(5.0, 2.0, 0.2, 6.0, None))
    assert read["verdict"] == "reproduced" and "(2, 5]" in read["reason"]
    # a bracket a whole grid step above the paper's 5 differs, one that starts at 5 is marginal
    assert V.transition_read_near(RiseReading(20.0, 10.0, 0.2, 6.0, None))["verdict"] == \
        "differs"
    assert V.transition_read_near(RiseReading(10.0, 5.0, 0.2, 6.0, None))["verdict"] == \
        "marginal"
    none = V.transition_read_near(RiseReading(np.nan, np.nan, 0.2, np.nan, "no point"))
    assert none["verdict"] == "not resolved"
    st = np.array([0.1, 0.5, 1, 2, 5, 10])
    ph = np.array(["channeling"] * 4 + ["bubbling"] * 2, object)
    flat = V.height_flat_in_channeling(st, [21.0, 21.1, 20.9, 21.0, 24, 26], [0.1] * 6, ph)
    assert flat["verdict"] == "reproduced" and flat["ours"] == pytest.approx(0, abs=0.1)
    grow = V.height_flat_in_channeling(st, 21 + 3 * np.log(st), [0.1] * 6, ph)
    assert grow["verdict"] == "differs"
    c = V.ch_proportional_to_flow({"intercept": {"value": 0.5, "error": 0.1}, "flows": [0.2]})
    assert c["verdict"] == "differs"


def test_height_fit_jointly_uses_the_covariance():
    # a fit 2 sigma off in both parameters, along their correlation (rho = -0.9): each is
    # "marginal" alone, together they are one correlated 2-sigma shift only if the signs
    # follow the correlation
    sc, sd = 0.1, 0.3
    cov = [[sc ** 2, -0.9 * sc * sd], [-0.9 * sc * sd, sd ** 2]]
    along = {"params": {"C_H": {"value": 3.087 + 2 * sc}, "D_H": {"value": 16.51 - 2 * sd}},
             "cov": cov}
    across = {"params": {"C_H": {"value": 3.087 + 2 * sc}, "D_H": {"value": 16.51 + 2 * sd}},
              "cov": cov}
    c_tot = np.array(cov) + np.diag([0.055 ** 2, 0.14 ** 2])
    for e, sign in ((along, -1), (across, 1)):
        d = np.array([2 * sc, sign * 2 * sd])
        r = V.height_fit_jointly(e)
        assert f"chi^2 = {d @ np.linalg.solve(c_tot, d):.3g}" in r["reason"]
    assert V.height_fit_jointly(along)["verdict"] == "reproduced"
    assert V.height_fit_jointly(across)["verdict"] == "differs"
    assert V.height_fit_jointly({"params": {}})["verdict"] == "not resolved"
    flat = dict(along, cov=[[0.0, 0.0], [0.0, sd ** 2]])
    assert V.height_fit_jointly(flat)["verdict"] == "not resolved"
