"""The fits recover known parameters from noisy synthetic data; impossible fits say why."""
import numpy as np
import pytest

from ase_fluidbed.analysis.fits import (FIT_KEYS, fit_all, fit_arrhenius, fit_energy_flow,
                                        fit_linear, fit_log_height, transition_stokes)


def within(res, name, true, k=3.0, rel=0.25):
    """The fit recovers ``true`` within ``k`` sigma *and* sigma is a useful error bar
    (at most ``rel`` of the true value): a huge sigma must not make any answer pass."""
    v, e = res.params[name], res.errors[name]
    assert e is not None and e > 0
    assert e <= rel * abs(true), f"{name}: sigma {e} too large to test against {true}"
    assert abs(v - true) < k * e, f"{name}: {v} ± {e}, true {true}"


def test_energy_flow_fluidized_and_piecewise():
    rng = np.random.default_rng(0)
    u = np.array([0.05, 0.08, 0.12, 0.2, 0.3, 0.4, 0.6, 0.8])
    A, uc = 1.7, 0.1
    err = 0.01 + 0.02 * u
    E = A * np.clip(u - uc, 0, None) + rng.normal(0, err)
    E[u < uc] = np.abs(rng.normal(0, 1e-5, (u < uc).sum()))
    phase = np.where(u < uc, "fixed", "bubbling")
    r = fit_energy_flow(u, E, err, phase)
    assert r.n_points == 6 and r.reason is None
    within(r, "A_E", A)
    within(r, "u_c", uc)
    p = fit_energy_flow(u, E, np.where(u < uc, 1e-5, err), method="piecewise")
    assert p.n_points == 8
    within(p, "A_E", A)
    within(p, "u_c", uc)
    e = r.entry("u_c")
    assert set(e) >= {"value", "error", "reason"} and e["params"]["A_E"]["value"] > 0


def test_arrhenius_recovers_epsilon_for_mu_and_for_signed_c4c2():
    rng = np.random.default_rng(1)
    u = np.array([0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8])
    A, eps = 2.0, 0.113
    y = A * np.exp(eps / u)
    err = 0.03 * y
    r = fit_arrhenius(u, y * (1 + rng.normal(0, 0.03, u.size)), err, param="epsilon")
    within(r, "epsilon", eps)
    within(r, "A", A)
    # C4/C2^2 near zero can come out negative: the fit is done on y, not ln y
    A2, eps2 = 0.05, 0.175
    y2 = A2 * np.exp(eps2 / u)
    e2 = np.full(u.size, 0.02)
    y2n = y2 + rng.normal(0, 0.02, u.size)
    y2n[-1] = -0.01
    r2 = fit_arrhenius(u, y2n, e2, param="epsilon_prime")
    assert r2.ok
    within(r2, "epsilon_prime", eps2, k=4, rel=0.5)   # noisy near-zero data: a looser bar


def test_log_height_natural_log_recovers_paper_values():
    rng = np.random.default_rng(2)
    st = np.array([5.0, 10.0, 20.0, 50.0, 100.0])
    C, D = 3.087, 16.51
    err = np.full(st.size, 0.15)
    H = C * np.log(st) + D + rng.normal(0, 0.15, st.size)
    r = fit_log_height(st, H, err)
    within(r, "C_H", C)
    within(r, "D_H", D)


def test_linear_and_through_origin():
    x = np.array([0.2, 0.3, 0.4, 0.6])
    y = 10 * x + np.array([0.01, -0.02, 0.015, -0.005])
    r = fit_linear(x, y, 0.02)
    within(r, "slope", 10)
    o = fit_linear(x, y, 0.02, through_origin=True)
    within(o, "slope", 10)
    assert "intercept" not in o.params


def vh_curve(st, st0=5.0, vc=0.003, vb=0.3, width=0.3):
    s = 1 / (1 + np.exp(-(np.log(st) - np.log(st0)) / width))
    return np.exp(np.log(vc) + (np.log(vb) - np.log(vc)) * s)


def test_transition_stokes_geometric_mean_and_steepest():
    st = np.array([0.1, 0.3, 1.0, 2.0, 4.0, 6.0, 10.0, 30.0, 100.0])
    vh = vh_curve(st)
    phase = np.where(vh > 0.03, "bubbling", "channeling")
    r = transition_stokes(st, vh, 0.05 * vh, phase, method="geometric-mean")
    assert r.params["st_transition"] == pytest.approx(5.0, rel=0.15)
    assert abs(r.params["st_transition"] - 5.0) < 2 * r.errors["st_transition"]
    assert r.condition["bracket"] == [4.0, 6.0]
    assert r.condition["threshold"] == pytest.approx(np.sqrt(0.003 * 0.3), rel=0.2)
    s = transition_stokes(st, vh, method="steepest")
    assert s.params["st_transition"] == pytest.approx(np.sqrt(4 * 6))
    # without phases: lowest and highest thirds are the plateaus
    n = transition_stokes(st, vh, method="geometric-mean")
    assert n.params["st_transition"] == pytest.approx(5.0, rel=0.15)


def test_transition_stokes_hinge_is_the_default():
    st = np.array([0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0])
    vh = 0.01 * np.maximum(st, 4.0) ** 1.2
    r = transition_stokes(st, vh, 0.05 * vh)
    assert r.params["st_transition"] == pytest.approx(4.0, rel=0.05)
    assert r.condition["slope"] == pytest.approx(1.2, rel=0.02)
    # the error includes the grid's resolution between St = 2 and 5
    assert r.errors["st_transition"] >= 4.0 * np.log(5 / 2) / np.sqrt(12) * 0.99
    # one power law over the whole line: no break, a reason instead of a number
    noisy = 0.05 * st ** 0.8 * np.exp(np.random.default_rng(7).normal(0, 0.05, st.size))
    none = transition_stokes(st, noisy, 0.05 * noisy)
    assert none.params == {} and "power law" in none.reason


def test_impossible_fits_give_reasons_not_numbers():
    r = fit_energy_flow([0.3], [0.1], [0.01], ["bubbling"])
    assert r.params == {} and "point" in r.reason
    e = r.entry("u_c")
    assert e["value"] is None and e["error"] is None and e["reason"]
    two = fit_log_height([10.0, 100.0], [20.0, 23.0], [0.1, 0.1])
    assert two.errors["C_H"] is None and "exactly determined" in two.reason
    flat = transition_stokes([1.0, 10.0], [0.1, 0.1], phase=["channeling", "channeling"])
    assert flat.params == {} and flat.reason


def synthetic_table(rng):
    rows = {k: [] for k in ("flow", "stokes", "seed", "status", "phase", "E_mean", "E_err",
                            "H_mean", "H_err", "V_H", "V_H_err", "mu_e", "mu_e_err",
                            "c4c2", "c4c2_err")}
    for u in (0.05, 0.15, 0.2, 0.3, 0.4, 0.6):
        for st in (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0):
            for seed in (0, 1):
                fixed = u < 0.1
                E = 0.0 if fixed else 1.5 * (u - 0.1) * (1 + rng.normal(0, 0.02))
                vh = 0.003 * (max(st, 5.0) / 5.0) ** 1.5 * (1 + rng.normal(0, 0.05))
                bub = (not fixed) and st > 5.0
                H = (3.0 * u / 0.3) * np.log(st) + 16.5 if bub else 17.0
                mu = 2.0 * np.exp(0.113 / u) * (1 + rng.normal(0, 0.02))
                c = 0.05 * np.exp(0.175 / u) + rng.normal(0, 0.01)
                rows["flow"].append(u)
                rows["stokes"].append(st)
                rows["seed"].append(seed)
                rows["status"].append("ok")
                rows["phase"].append("fixed" if fixed else ("bubbling" if bub else "channeling"))
                rows["E_mean"].append(E)
                rows["E_err"].append(1e-6 if fixed else 0.02 * E)
                rows["H_mean"].append(H + rng.normal(0, 0.1))
                rows["H_err"].append(0.1)
                rows["V_H"].append(vh)
                rows["V_H_err"].append(0.05 * vh)
                rows["mu_e"].append(np.inf if fixed else mu)
                rows["mu_e_err"].append(0.02 * mu)
                rows["c4c2"].append(c)
                rows["c4c2_err"].append(0.01)
    # a failed point must be ignored
    for k in rows:
        rows[k].append("failed" if k == "status" else (None if k == "phase" else np.nan))
    return {k: np.array(v, dtype=object if k in ("status", "phase") else float)
            for k, v in rows.items()}


def test_fit_all_on_synthetic_table():
    fits, results = fit_all(synthetic_table(np.random.default_rng(3)))
    assert tuple(fits) == FIT_KEYS
    for k in FIT_KEYS:
        assert fits[k]["value"] is not None, (k, fits[k]["reason"])
        assert fits[k]["error"] is not None and fits[k]["error"] > 0
    assert abs(fits["u_c"]["value"] - 0.1) < 3 * fits["u_c"]["error"]
    assert abs(fits["A_E"]["value"] - 1.5) < 3 * fits["A_E"]["error"]
    assert abs(fits["epsilon"]["value"] - 0.113) < 3 * fits["epsilon"]["error"]
    assert abs(fits["epsilon_prime"]["value"] - 0.175) < 4 * fits["epsilon_prime"]["error"]
    assert abs(fits["C_H"]["value"] - 3.0) < 3 * fits["C_H"]["error"]
    assert abs(fits["D_H"]["value"] - 16.5) < 3 * fits["D_H"]["error"]
    assert fits["st_transition"]["value"] == pytest.approx(5.0, rel=0.3)
    assert fits["u_c"]["condition"]["stokes"] == 10.0
    assert fits["C_H"]["condition"]["flow"] == 0.3
    vs = fits["C_H"]["vs_flow"]
    assert vs["slope"]["value"] == pytest.approx(10.0, rel=0.1)     # C_H = 10 u
    assert len(fits["u_c"]["by_stokes"]) == 8
    assert fits["epsilon"]["paper"]["value"] == 0.113
    assert results["energy_flow"].n_points == 5                      # seeds averaged


def test_fit_all_nothing_to_fit():
    t = {"flow": np.array([0.3]), "stokes": np.array([10.0]), "phase": np.array(["bubbling"],
                                                                                 object),
         "E_mean": np.array([0.1]), "E_err": np.array([0.01])}
    fits, _ = fit_all(t)
    for k in FIT_KEYS:
        assert fits[k]["value"] is None and fits[k]["error"] is None
        assert isinstance(fits[k]["reason"], str) and fits[k]["reason"]
