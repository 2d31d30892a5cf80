"""Resistance R = (M^inf)^-1 + R_lub and terminal velocities (paper eqs. 2, A6-A8)."""
import numpy as np
import pytest

from ase_fluidbed.hydro import (HydroSettings, mobility_matrix, resistance_matrix,
                                solve_terminal_velocities, terminal_velocities,
                                two_body_resistance)
from ase_fluidbed.hydro.planar_table import planar_periodic_mobility

PAPER_CELL = np.array([34.0, 2.0, 100.0])


def _planar_bed(rng, n, cell=PAPER_CELL, zmax=40.0, min_dist=2.02):
    pos = []
    while len(pos) < n:
        p = np.array([rng.uniform(0, cell[0]), 0.0, rng.uniform(1.0, zmax)])
        ok = True
        for q in pos:
            d = p - q
            d -= cell * np.rint(d / cell)
            if np.hypot(d[0], d[2]) < min_dist:
                ok = False
                break
        if ok:
            pos.append(p)
    return np.array(pos)


def _pair_block(x, y, d):
    return x * np.outer(d, d) + y * (np.eye(3) - np.outer(d, d))


@pytest.mark.parametrize("s", [2.0001, 2.01, 2.3, 3.0, 3.9])
def test_isolated_pair_is_exact_two_body_resistance(s):
    d = np.array([1.0, 2.0, -0.5])
    d /= np.linalg.norm(d)
    pos = np.array([[0.3, 0.1, -0.2], [0.3, 0.1, -0.2] + s * d])
    r = resistance_matrix(pos, None, lub_cutoff=4.0, min_gap=1e-12)
    x11, x12, y11, y12 = (float(v) for v in two_body_resistance(s))
    # the far-field inverse cancels exactly: R = R_2B (Jeffrey & Onishi 1984, eq. 1.6)
    np.testing.assert_allclose(r[:3, :3], _pair_block(x11, y11, d), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(r[:3, 3:], _pair_block(x12, y12, d), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(r[3:, 3:], r[:3, :3], atol=1e-12)


def test_pair_beyond_cutoff_is_inverse_rpy():
    pos = np.array([[0.0, 0, 0], [4.5, 0, 0]])
    r = resistance_matrix(pos, None, lub_cutoff=4.0)
    np.testing.assert_allclose(r, np.linalg.inv(mobility_matrix(pos)), atol=1e-13)


def test_min_gap_clamps_the_gap():
    pos_close = np.array([[0.0, 0, 0], [2.0 + 1e-9, 0, 0]])
    pos_gap = np.array([[0.0, 0, 0], [2.0 + 1e-4, 0, 0]])
    a = resistance_matrix(pos_close, None, min_gap=1e-4)
    b = resistance_matrix(pos_gap, None, min_gap=1e-4)
    # only the (tiny) far-field part differs between the two separations
    np.testing.assert_allclose(a, b, rtol=1e-3)
    assert a[0, 0] > 2000  # X11A ~ 1/(4 xi) = 2500 at xi = 1e-4 (J&O 1984 eq. 3.17)


def test_single_sphere_settles_at_unit_speed_against_the_flow():
    v = terminal_velocities(np.zeros((1, 3)), None, np.array([False]), flow=0.3)
    np.testing.assert_allclose(v, [[0.0, 0.0, 0.3 - 1.0]], atol=1e-14)


@pytest.mark.parametrize("cell", [None, (14.0, 14.0, 14.0), tuple(PAPER_CELL)])
def test_resistance_symmetric_positive_definite_dense(cell):
    rng = np.random.default_rng(2)
    if cell == tuple(PAPER_CELL):
        pos = _planar_bed(rng, 40, zmax=12.0)
        pos[:, 1] = rng.uniform(0, 2, len(pos)) * 0  # planar
    else:
        box = np.array(cell if cell else (14.0, 14.0, 14.0))
        pos = []
        while len(pos) < 60:
            p = rng.uniform(0, 1, 3) * box
            if all(np.linalg.norm((p - q) - (box * np.rint((p - q) / box) if cell else 0))
                   > 2.01 for q in pos):
                pos.append(p)
        pos = np.array(pos)
    r = resistance_matrix(pos, cell, tol=1e-8)
    np.testing.assert_allclose(r, r.T, atol=1e-10 * np.abs(r).max())
    assert np.linalg.eigvalsh(r).min() > 0


def test_planar_solve_equals_full_solve():
    rng = np.random.default_rng(4)
    pos = _planar_bed(rng, 40, zmax=14.0)
    fixed = np.zeros(len(pos), bool)
    fixed[np.argsort(pos[:, 2])[:4]] = True
    common = dict(tol=1e-10, far_field="ewald")
    full = solve_terminal_velocities(pos, PAPER_CELL, fixed, HydroSettings(planar=False, **common),
                                     flow=0.25).terminal_velocities
    planar = solve_terminal_velocities(pos, PAPER_CELL, fixed, HydroSettings(planar=True, **common),
                                       flow=0.25).terminal_velocities
    np.testing.assert_allclose(planar, full, atol=1e-10)
    assert np.abs(full[:, 1]).max() < 1e-12  # y decouples exactly
    # and the y rows of the full resistance do not couple to x or z
    r = resistance_matrix(pos, PAPER_CELL, tol=1e-10)
    ry = r[1::3]
    assert np.abs(ry[:, 0::3]).max() < 1e-10 and np.abs(ry[:, 2::3]).max() < 1e-10


def test_planar_table_matches_direct_ewald():
    rng = np.random.default_rng(8)
    pos = _planar_bed(rng, 60, zmax=30.0)
    direct = mobility_matrix(pos, PAPER_CELL, tol=1e-12)
    direct_xz = direct[np.ix_(np.r_[0:180].reshape(60, 3)[:, [0, 2]].ravel(),
                              np.r_[0:180].reshape(60, 3)[:, [0, 2]].ravel())]
    for spacing, bound in ((0.1, 2e-6), (0.05, 1.5e-7)):
        table = planar_periodic_mobility(pos, PAPER_CELL, tol=1e-12, spacing=spacing)
        # interpolation error O(h^4): ~5.6e-7 at h = 0.1 on the paper's bed
        assert np.abs(table - direct_xz).max() < bound


def test_galilean_invariance_fixed_spheres_moving_against_no_flow():
    # Paper Sec. III A: fixed spheres at rest under flow u  ==  fixed spheres moving at -u
    # in still fluid, seen from the frame of the fixed spheres.
    rng = np.random.default_rng(6)
    pos = _planar_bed(rng, 30, zmax=12.0)
    fixed = np.zeros(len(pos), bool)
    fixed[np.argsort(pos[:, 2])[:5]] = True
    st = HydroSettings(tol=1e-10)
    u = 0.37
    a = solve_terminal_velocities(pos, PAPER_CELL, fixed, st, flow=u).terminal_velocities
    b = solve_terminal_velocities(pos, PAPER_CELL, fixed, st, flow=0.0,
                                  fixed_velocity=(0.0, 0.0, -u)).terminal_velocities
    np.testing.assert_allclose(a[~fixed], b[~fixed] + [0.0, 0.0, u], atol=1e-10)


def test_forces_vanish_at_terminal_velocity_and_respond_to_velocity():
    rng = np.random.default_rng(1)
    pos = _planar_bed(rng, 12, zmax=10.0)
    fixed = np.zeros(12, bool)
    fixed[:2] = True
    sol = solve_terminal_velocities(pos, PAPER_CELL, fixed, HydroSettings(tol=1e-8), flow=0.2)
    f = sol.forces_at(sol.terminal_velocities)
    assert np.abs(f[~fixed]).max() < 1e-10
    f2 = sol.forces_at(np.zeros((12, 3)))
    # at rest the mobile spheres feel gravity plus drag of the flow: nonzero
    assert np.abs(f2[~fixed]).max() > 1e-2
    # a lone sphere at rest: F = R (V - 0) = V for R = I
    lone = solve_terminal_velocities(np.zeros((1, 3)), None, None, HydroSettings(), flow=0.0)
    np.testing.assert_allclose(lone.forces_at(np.zeros((1, 3))), [[0, 0, -1.0]], atol=1e-14)


def test_bad_input_messages():
    with pytest.raises(ValueError, match="spheres 0 and 1"):
        terminal_velocities(np.array([[0.0, 0, 0], [1.5, 0, 0]]), None, None)
    with pytest.raises(ValueError, match="all spheres are fixed"):
        terminal_velocities(np.array([[0.0, 0, 0]]), None, np.array([True]))
    with pytest.raises(ValueError, match="diameter"):
        terminal_velocities(np.zeros((1, 3)), (10.0, 1.0, 10.0), None)
    with pytest.raises(ValueError):
        HydroSettings(min_gap=0.0)
    with pytest.raises(ValueError):
        HydroSettings(far_field="fmm")
    with pytest.raises(TypeError):
        HydroSettings(unknown_knob=1)


def test_planar_table_upper_triangle_is_that_of_the_full_matrix():
    # the inversion path fills only the upper triangle (row-wise writes); it must be the
    # same numbers as the symmetric matrix, and the lower triangle must stay finite (zero)
    rng = np.random.default_rng(21)
    pos = _planar_bed(rng, 40, zmax=25.0)
    full = planar_periodic_mobility(pos, PAPER_CELL, tol=1e-8, spacing=0.1)
    upper = planar_periodic_mobility(pos, PAPER_CELL, tol=1e-8, spacing=0.1, upper_only=True)
    np.testing.assert_array_equal(full, full.T)
    np.testing.assert_array_equal(np.triu(upper), np.triu(full))
    assert not np.tril(upper, -1).any()


def test_lubrication_coefficients_equal_two_body_minus_rpy_inverse():
    # the pair kernel's clamp to min_gap and RPY subtraction against the same formula
    # composed from the public functions (the J&O values themselves are checked against
    # published tables in test_two_body.py): J&O at max(s, 2 + min_gap) minus the
    # two-sphere RPY inverse at s
    from ase_fluidbed.hydro.lubrication import lubrication_coefficients
    from ase_fluidbed.hydro.rpy import rpy_pair_coefficients

    s = np.concatenate([2.0 + np.logspace(-9, 0.6, 300), [1.9999995, 2.0, 5.9]])
    min_gap = 1e-6
    x11, x12, y11, y12 = two_body_resistance(np.maximum(s, 2.0 + min_gap))
    m_par, m_perp = rpy_pair_coefficients(s)
    d_par, d_perp = 1 / (1 - m_par ** 2), 1 / (1 - m_perp ** 2)
    expected = np.stack([x11 - d_par, x12 + m_par * d_par, y11 - d_perp, y12 + m_perp * d_perp])
    got = lubrication_coefficients(s, min_gap=min_gap)
    np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-15)
    assert lubrication_coefficients(2.5).shape == (4,)
    for bad, kw in ((np.nan, {}), (-1.0, {}), (2.5, dict(min_gap=0.0))):
        with pytest.raises(ValueError):
            lubrication_coefficients(bad, **kw)


# ---------------------------------------------------------------- knob names (issue 16)
def test_hydro_settings_take_the_old_names_as_aliases():
    import dataclasses

    s = HydroSettings(tol=1e-7)
    assert s.ewald_tol == 1e-7 and s.tol == 1e-7 and s == HydroSettings(ewald_tol=1e-7)
    o = HydroSettings(overlap_tol=1e-3)
    assert o.max_input_overlap == 1e-3 and o.overlap_tol == 1e-3
    assert HydroSettings(1e-7) == s  # positional construction is unchanged
    names = [f.name for f in dataclasses.fields(HydroSettings)]
    assert "ewald_tol" in names and "max_input_overlap" in names
    assert "tol" not in names and "overlap_tol" not in names
    base = HydroSettings(ewald_tol=1e-8, lub_cutoff=3.0, far_field="ewald")
    r = dataclasses.replace(base, ewald_tol=1e-6)
    assert r.ewald_tol == 1e-6 and r.lub_cutoff == 3.0 and r.far_field == "ewald"
    assert dataclasses.replace(base, max_input_overlap=0.01).max_input_overlap == 0.01
    with pytest.raises(TypeError, match="replace takes only 'ewald_tol'"):
        dataclasses.replace(base, tol=1e-6)
    assert dataclasses.replace(base, ewald_tol=1e-5).ewald_tol == 1e-5
    assert dataclasses.replace(base, lub_cutoff=5.0).ewald_tol == 1e-8
    with pytest.raises(TypeError, match="'ewald_tol' and 'tol'"):
        HydroSettings(tol=1e-7, ewald_tol=1e-7)
    with pytest.raises(TypeError, match="'max_input_overlap' and 'overlap_tol'"):
        HydroSettings(overlap_tol=1e-3, max_input_overlap=1e-3)
    with pytest.raises(TypeError, match="'ewald_tol' and 'tol'"):
        dataclasses.replace(base, tol=1e-6, ewald_tol=1e-5)
    with pytest.raises(AttributeError):
        s.tol = 1e-3  # read-only, as the frozen fields
    with pytest.raises(ValueError, match="ewald_tol"):
        HydroSettings(tol=-1.0)  # the alias is validated as the field


def test_functional_api_old_names_give_identical_results():
    rng = np.random.default_rng(3)
    pos = _planar_bed(rng, 10, zmax=10.0)
    fixed = np.zeros(10, bool)
    fixed[:2] = True
    common = dict(far_field="ewald", planar=False)
    new = terminal_velocities(pos, PAPER_CELL, fixed, flow=0.2, ewald_tol=1e-4, **common)
    old = terminal_velocities(pos, PAPER_CELL, fixed, flow=0.2, tol=1e-4, **common)
    tight = terminal_velocities(pos, PAPER_CELL, fixed, flow=0.2, **common)
    assert np.array_equal(new, old)
    assert not np.array_equal(old, tight)  # the alias took effect (default 1e-10)
    assert np.array_equal(resistance_matrix(pos, PAPER_CELL, tol=1e-4, **common),
                          resistance_matrix(pos, PAPER_CELL, ewald_tol=1e-4, **common))
    m_old = mobility_matrix(pos, PAPER_CELL, tol=1e-4)
    assert np.array_equal(m_old, mobility_matrix(pos, PAPER_CELL, ewald_tol=1e-4))
    assert not np.array_equal(m_old, mobility_matrix(pos, PAPER_CELL))
    for f in (terminal_velocities, resistance_matrix):
        with pytest.raises(TypeError, match="got both"):
            f(pos, PAPER_CELL, *([fixed] if f is terminal_velocities else []),
              tol=1e-4, ewald_tol=1e-4)
    with pytest.raises(TypeError, match="mobility_matrix got both"):
        mobility_matrix(pos, PAPER_CELL, tol=1e-4, ewald_tol=1e-4)
    # the input-overlap bound, old and new name, through **knobs
    touching = np.array([[0.0, 0, 0], [2.0 - 1e-4, 0, 0]])
    with pytest.raises(ValueError, match="overlap"):
        resistance_matrix(touching, None)  # 1e-4 a > the default 1e-6 a
    assert np.array_equal(resistance_matrix(touching, None, overlap_tol=1e-3),
                          resistance_matrix(touching, None, max_input_overlap=1e-3))
