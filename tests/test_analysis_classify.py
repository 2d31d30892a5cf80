"""Grid-level phase classification (analysis.classify): Otsu cuts on known samples and
a synthetic grid whose phases are known by construction."""
import numpy as np
import pytest

from ase_fluidbed.analysis.classify import ETA_MIN, classify_grid, otsu_threshold
from ase_fluidbed.analysis.transition import hinge_fit


def test_otsu_splits_two_groups_in_the_gap():
    rng = np.random.default_rng(0)
    v = np.r_[rng.normal(-3.0, 0.2, 40), rng.normal(0.0, 0.2, 60)]
    thr, eta = otsu_threshold(v)
    # every value of the low group is below the cut and every high one above it
    assert v[:40].max() < thr < v[40:].min()
    assert eta > 0.95


def test_otsu_on_one_group_has_low_separability():
    rng = np.random.default_rng(1)
    thr, eta = otsu_threshold(rng.normal(0, 1, 2000))
    assert eta == pytest.approx(2 / np.pi, abs=0.03)   # the best cut of a Gaussian
    assert eta < ETA_MIN
    assert np.isnan(otsu_threshold([1.0, 1.0, 1.0])[0])


def test_otsu_matches_brute_force_between_class_variance():
    rng = np.random.default_rng(2)
    v = np.r_[rng.normal(0, 1, 30), rng.normal(4, 0.5, 20)]
    thr, eta = otsu_threshold(v, bins=400)

    def between(c):
        a, b = v[v < c], v[v >= c]
        return len(a) * len(b) * (a.mean() - b.mean()) ** 2 / len(v) ** 2

    cands = np.linspace(v.min() + 1e-6, v.max(), 2000)
    best = cands[np.argmax([between(c) if (v < c).any() and (v >= c).any() else 0
                            for c in cands])]
    assert between(thr) == pytest.approx(between(best), rel=1e-3)


STOKES = (0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)
ST_STAR = 3.0


def hinge_vh(u, st, rng, rel=0.05):
    """V_H of a line with a plateau ~u^3 below St* = 3 and V_H ∝ St above, 5 % noise."""
    return 3.0 * u ** 3 * (max(st, ST_STAR) / ST_STAR) * np.exp(rng.normal(0.0, rel))


def synthetic_grid(seed=0):
    """u in {0.05, 0.2, 0.3, 0.6}, St of the paper's grid: fixed at 0.05; on every other
    line V_H(St) has a plateau below St* = 3 and rises as St above it; the plateau scales
    as u^3, so the bubbling V_H of one line is the channeling V_H of the next."""
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in ("flow", "stokes", "E_mean", "V_H", "V_H_err",
                            "void_bubble_rate", "void_rise_distance",
                            "void_channel_fraction", "void_gap_height")}
    for u in (0.05, 0.2, 0.3, 0.6):
        for st in STOKES:
            fixed = u == 0.05
            rows["flow"].append(u)
            rows["stokes"].append(st)
            rows["E_mean"].append(1e-7 if fixed else 0.5 * u * u * (1 + 0.1 * np.log10(st)))
            vh = 1e-6 if fixed else hinge_vh(u, st, rng)
            rows["V_H"].append(vh)
            rows["V_H_err"].append(0.05 * vh)
            rows["void_bubble_rate"].append(0.0 if fixed else 0.08)
            rows["void_rise_distance"].append(np.nan if fixed else 5.0)
            rows["void_channel_fraction"].append(0.0)
            rows["void_gap_height"].append(1.0 if fixed else 9.0 - np.log(st))
    return {k: np.array(v, float) for k, v in rows.items()}


def test_hinge_fit_recovers_the_break_and_its_error():
    rng = np.random.default_rng(4)
    zs = []
    for _ in range(40):
        vh = [hinge_vh(0.3, s, rng) for s in STOKES]
        h = hinge_fit(STOKES, vh, 0.05 * np.asarray(vh))
        assert h.supported
        assert h.slope == pytest.approx(1.0, abs=0.15)
        assert h.plateau == pytest.approx(3.0 * 0.3 ** 3, rel=0.1)
        zs.append(np.log(h.st_transition / ST_STAR) / h.sigma_ln)
    # the error covers the truth: |z| < 2 in nearly all draws, and it is not inflated
    # beyond use (the bracketing grid interval 2..5 alone gives sigma_ln = 0.26)
    assert np.mean(np.abs(zs) < 2.0) >= 0.9
    assert np.median(np.abs(zs)) > 0.05
    exact = hinge_fit(STOKES, [max(s, ST_STAR) for s in STOKES], 0.05)
    assert exact.st_transition == pytest.approx(ST_STAR, rel=0.02)
    assert exact.first_rising == 5.0


def test_one_power_law_or_a_flat_line_has_no_break():
    rng = np.random.default_rng(5)
    st = np.asarray(STOKES)
    power = 0.1 * st ** 0.8 * np.exp(rng.normal(0, 0.05, st.size))
    h = hinge_fit(st, power, 0.05 * power)
    assert not h.supported and "power law" in h.reason
    flat = 0.2 * np.exp(rng.normal(0, 0.05, st.size))
    g = hinge_fit(st, flat, 0.05 * flat)
    assert not g.supported
    few = hinge_fit(st[:4], power[:4], 0.05 * power[:4])
    assert not few.supported and "needs" in few.reason


def test_classify_synthetic_grid_line_by_line():
    t = synthetic_grid()
    g = classify_grid(t)
    fixed = t["flow"] == 0.05
    assert list(g.phase[fixed]) == ["fixed"] * fixed.sum()
    fl = ~fixed
    assert set(g.phase[fl & (t["stokes"] <= 1.0)]) == {"channeling"}
    assert set(g.phase[fl & (t["stokes"] >= 10.0)]) == {"bubbling"}
    assert set(g.phase[fl & (t["stokes"] == 2.0)]) <= {"channeling", "transition"}
    assert set(g.phase[fl & (t["stokes"] == 5.0)]) <= {"transition", "bubbling"}
    for u in (0.2, 0.3, 0.6):
        h = g.lines[u]
        assert h.supported and abs(np.log(h.st_transition / ST_STAR)) < 2 * h.sigma_ln
    assert g.cuts["log_e"].eta > 0.9


def test_a_grid_wide_vh_threshold_would_mislabel_what_the_lines_get_right():
    t = synthetic_grid()
    g = classify_grid(t)
    fl = t["flow"] > 0.05
    thr = g.cuts["log_vh"].threshold
    by_cut = np.where(np.log10(t["V_H"]) > thr, "bubbling", "channeling")
    clear = fl & ((t["stokes"] <= 1.0) | (t["stokes"] >= 10.0))
    # one V_H threshold over the grid gets some clear points wrong (the plateau of
    # u = 0.6 sits above the bubbling V_H of u = 0.2); the per-line fits get all right
    assert np.any(by_cut[clear] != g.phase[clear])
    assert np.all(np.isin(g.phase[clear], ["channeling", "bubbling"]))


def test_a_line_without_a_break_stays_fluidized():
    t = synthetic_grid()
    on = t["flow"] == 0.6
    t["V_H"][on] = 0.5 * t["stokes"][on] ** 0.7
    t["V_H_err"][on] = 0.05 * t["V_H"][on]
    g = classify_grid(t)
    assert set(g.phase[on]) == {"fluidized"}
    assert "power law" in g.reason[np.flatnonzero(on)[0]]
    assert "bubbling" in set(g.phase[t["flow"] == 0.3])


def test_no_fixed_points_when_energy_is_one_group():
    t = synthetic_grid()
    keep = t["flow"] > 0.05
    t = {k: v[keep] for k, v in t.items()}
    rng = np.random.default_rng(3)
    t["E_mean"] = t["flow"] ** 2 * np.exp(rng.normal(0, 0.2, keep.sum()))
    g = classify_grid(t)
    assert "fixed" not in set(g.phase)
    assert {"bubbling", "channeling"} <= set(g.phase)


def test_too_few_points_do_not_make_a_cut():
    t = synthetic_grid()
    keep = (t["stokes"] == 10.0) | ((t["flow"] == 0.05) & (t["stokes"] <= 1.0))
    t = {k: v[keep] for k, v in t.items()}          # 3 fixed + 3 fluidized points
    g = classify_grid(t)
    # six points: no cut on log_e (fewer than MIN_VALUES), so nothing is called fixed,
    # and one St per line cannot locate a break
    assert "fixed" not in set(g.phase)
    assert set(g.phase) == {"fluidized"}


def test_first_above_plateau_reads_the_grid_as_the_paper_reads_fig6():
    from ase_fluidbed.analysis.transition import first_above_plateau

    st = np.array([0.1, 0.5, 1, 2, 5, 10, 20, 50, 100])
    # a plateau of 0.2 a^2 to St = 2, then a jump: 2 is not on the rise, 5 is
    vh = np.array([0.21, 0.19, 0.20, 0.21, 0.60, 1.3, 2.6, 6.0, 8.0])
    r = first_above_plateau(st, vh, 0.1 * vh, st_break=1.7)
    assert (r.previous, r.first) == (2.0, 5.0) and r.reason is None
    assert r.plateau == pytest.approx(np.exp(np.mean(np.log(vh[:3]))), rel=1e-12)
    # 5 is ln(3) / (0.1 * sqrt(1 + 1/3)) = 9.5 combined errors above the plateau
    assert r.z_first == pytest.approx(np.log(0.6 / r.plateau) / (0.1 * np.sqrt(4 / 3)),
                                      rel=1e-9)
    # a first rising point 2 sigma up is not read as the transition: the next one is
    vh2 = vh.copy()
    vh2[4] = r.plateau * np.exp(2 * 0.1 * np.sqrt(4 / 3))
    assert first_above_plateau(st, vh2, 0.1 * vh2, st_break=1.7).first == 10.0
    # a plateau scattered far beyond its 2 % errors widens the test (Birge): without the
    # factor St = 5 would be 53 sigma up, with it 2.4 sigma, and the reading moves to 10
    noisy = vh.copy()
    noisy[:4] = [0.12, 0.33, 0.15, 0.30]
    assert first_above_plateau(st, noisy, 0.02 * noisy, st_break=2.5).first == 10.0
    assert first_above_plateau(st, vh, 0.1 * vh, st_break=0.3).reason is not None
    # a break on a grid point puts that point on the plateau, as eq. (H) does, also when
    # the hinge hands it back as exp(ln 5) = 4.999999999999999
    at = first_above_plateau(st, vh, 0.1 * vh, st_break=float(np.exp(np.log(5.0))))
    assert at.previous == 5.0 and at.plateau == pytest.approx(
        np.exp(np.mean(np.log(vh[:5]))), rel=1e-12)
    flat = first_above_plateau(st, np.full(9, 0.2), np.full(9, 0.02), st_break=1.7)
    assert np.isnan(flat.first) and "no point" in flat.reason


def test_break_p_value_is_a_bootstrap_under_the_line():
    from ase_fluidbed.analysis import transition as T

    x = np.log([0.1, 0.5, 1, 2, 5, 10, 20, 50, 100])
    w = np.full(9, 1 / 0.1 ** 2)
    grid = np.linspace(x[1], x[-2], 40)

    def p_of(y, seed):
        chi = T._hinge_chi2(x, w, grid, (y * np.sqrt(w))[None, :])[0].min()
        line = T._wls(np.column_stack([np.ones(9), x]), y, w)[2]
        F = max(line - chi, 0.0) / (chi / 6)
        return T._p_break_bootstrap(x, y, w, grid, F, n_boot=200,
                                    rng=np.random.default_rng(seed))

    rng = np.random.default_rng(3)
    # the vectorized scan is the weighted least squares of every trial break
    y = 0.1 * rng.standard_normal(9)
    direct = [T._wls(np.column_stack([np.ones(9), np.clip(x - xb, 0, None)]), y, w)[2]
              for xb in grid]
    assert np.allclose(T._hinge_chi2(x, w, grid, (y * np.sqrt(w))[None, :])[0], direct,
                       rtol=1e-9, atol=1e-9)
    # a clear break: no draw of the line reaches its F
    hinge = np.log(0.2) + 1.2 * np.clip(x - np.log(3.0), 0, None)
    assert p_of(hinge + 0.1 * rng.standard_normal(9), 0) == pytest.approx(1 / 201)
    # a flat line (the null the hinge nests): p spreads over (0, 1)
    ps = np.array([p_of(0.1 * rng.standard_normal(9), s) for s in range(80)])
    assert 0.05 < np.mean(ps < 0.2) < 0.4 and 0.3 < np.median(ps) < 0.75


def test_hinge_fit_decides_the_break_by_the_bootstrap_not_by_f():
    # a mild break whose F(1, 6) p is 0.012 and whose bootstrap p is 0.0065 (fixed
    # generator): F, conservative here, would call the line unbroken
    st = np.array([0.1, 0.5, 1, 2, 5, 10, 20, 50, 100])
    vh = np.array([0.1662, 0.2092, 0.2052, 0.2, 0.1894, 0.3401, 0.3946, 0.4808, 0.6229])
    h = hinge_fit(st, vh, 0.1 * vh, n_grid=100)
    assert h.p_break_f > 0.01 > h.p_break and h.supported
