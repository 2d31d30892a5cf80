"""Grid-level phase classification (analysis.classify): Otsu cuts on known samples and
a synthetic grid whose phases are known by construction."""
import numpy as np
import pytest

from ase_fluidbed.analysis.classify import ETA_MIN, classify_grid, otsu_threshold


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


def synthetic_grid():
    """u in {0.05, 0.3, 0.6}, St in {0.1, 1, 10, 100}: fixed at 0.05; channeling for
    St <= 1 (small V_H, a tall gap at the distributor); bubbling for St >= 10."""
    rows = {k: [] for k in ("flow", "stokes", "E_mean", "V_H", "V_H_err",
                            "void_bubble_rate", "void_rise_distance",
                            "void_channel_fraction", "void_gap_height")}
    for u in (0.05, 0.3, 0.6):
        for st in (0.1, 1.0, 10.0, 100.0):
            fixed = u == 0.05
            bub = st >= 10 and not fixed
            rows["flow"].append(u)
            rows["stokes"].append(st)
            rows["E_mean"].append(1e-7 if fixed else 0.5 * u * u * (1 + 0.1 * np.log10(st)))
            rows["V_H"].append(1e-6 if fixed else (2.0 * st ** 0.1 if bub else 0.1))
            rows["V_H_err"].append(1e-7 if fixed else (0.3 if bub else 0.02))
            rows["void_bubble_rate"].append(0.0 if fixed else (0.08 if bub else 0.01))
            rows["void_rise_distance"].append(np.nan if fixed else (15.0 if bub else 1.0))
            rows["void_channel_fraction"].append(0.0)
            rows["void_gap_height"].append(1.0 if fixed else (5.0 if bub else 9.0))
    return {k: np.array(v, float) for k, v in rows.items()}


def test_classify_synthetic_grid():
    t = synthetic_grid()
    g = classify_grid(t)
    want = np.where(t["flow"] == 0.05, "fixed",
                    np.where(t["stokes"] >= 10, "bubbling", "channeling"))
    assert list(g.phase) == list(want)
    assert g.cuts["log_e"].eta > 0.9 and g.cuts["log_vh"].eta > 0.9
    assert 5.0 < g.cuts["gap"].threshold < 9.0


def test_a_point_near_the_cut_or_with_disagreeing_features_is_transition():
    t = synthetic_grid()
    i = int(np.flatnonzero((t["flow"] == 0.3) & (t["stokes"] == 1.0))[0])
    t["V_H_err"][i] = 5.0            # V_H no longer resolved from the cut
    j = int(np.flatnonzero((t["flow"] == 0.6) & (t["stokes"] == 1.0))[0])
    t["void_gap_height"][j] = 5.0    # the gap detaches as in a bubbling bed, V_H small
    g = classify_grid(t)
    assert g.phase[i] == "transition" and "error" in g.reason[i]
    assert g.phase[j] == "transition" and "disagree" in g.reason[j]


def test_no_fixed_points_when_energy_is_one_group():
    t = synthetic_grid()
    keep = t["flow"] > 0.05
    t = {k: v[keep] for k, v in t.items()}
    rng = np.random.default_rng(3)
    t["E_mean"] = t["flow"] ** 2 * np.exp(rng.normal(0, 0.2, keep.sum()))
    g = classify_grid(t)
    assert "fixed" not in set(g.phase)
    assert set(g.phase) == {"bubbling", "channeling"}


def test_too_few_points_do_not_make_a_cut():
    t = synthetic_grid()
    keep = (t["stokes"] == 10.0) | (t["flow"] == 0.05)
    t = {k: v[keep] for k, v in t.items()}          # 3 fixed + 2 fluidized points
    g = classify_grid(t)
    # five points: no cut on log_e (fewer than MIN_VALUES), so nothing is called fixed
    assert "fixed" not in set(g.phase)
    assert set(g.phase) == {"fluidized"}
