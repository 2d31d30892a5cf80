"""Neighbour search (cell list against all pairs), the warm-started CG solve and the
fast state check of the calculator."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
from ase_fluidbed.hydro import HydroSettings
from ase_fluidbed.hydro.iterative import cholesky_factor, cholesky_solve, preconditioned_cg
from ase_fluidbed.hydro.pairs import VerletPairs, _pairs_within, cell_list_bins, pairs_within
from ase_fluidbed.hydro.resistance import TerminalVelocitySolver, solve_terminal_velocities
from ase_fluidbed.scenes import paper_bed
from ase_fluidbed.spheres import fixed_mask


def _pair_set(ii, jj, rv):
    return sorted((int(i), int(j), *np.round(r, 9)) for i, j, r in zip(ii, jj, rv))


@settings(max_examples=40, deadline=None)
@given(n=st.integers(64, 140), lx=st.floats(2.0, 40.0), ly=st.floats(2.0, 40.0),
       lz=st.floats(2.0, 40.0), cutoff=st.floats(1.0, 9.0), seed=st.integers(0, 2**31 - 1),
       self_images=st.booleans(), shift=st.floats(-50.0, 50.0))
def test_cell_list_finds_exactly_the_all_pairs_set(n, lx, ly, lz, cutoff, seed, self_images,
                                                   shift):
    # random (also unwrapped) positions in any orthorhombic cell: same pairs, same images
    rng = np.random.default_rng(seed)
    cell = np.array([lx, ly, lz])
    pos = rng.uniform(0, 1, (n, 3)) * cell + shift
    ref = _pairs_within(np.ascontiguousarray(pos), cell, True, cutoff, self_images)
    got = pairs_within(pos, cell, cutoff, self_images=self_images)
    assert _pair_set(*got) == _pair_set(*ref)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), skin=st.floats(0.05, 1.0),
       ly=st.sampled_from([2.0, 2.5, 12.0]))
def test_verlet_pairs_equal_a_fresh_search_along_a_random_walk(seed, skin, ly):
    # in a thin periodic cell (several images) and a wide one, including unwrapped moves
    rng = np.random.default_rng(seed)
    cell = np.array([14.0, ly, 16.0])
    pos = rng.uniform(0, 1, (70, 3)) * cell
    vp = VerletPairs(4.0, skin)
    for _ in range(12):
        got = vp(pos, cell)
        assert _pair_set(*got) == _pair_set(*pairs_within(pos, cell, 4.0))
        pos = pos + rng.normal(scale=0.15 * skin, size=pos.shape)
    assert 1 <= vp.builds <= 12


def test_verlet_pairs_validate_and_rebuild_on_a_new_cell():
    with pytest.raises(ValueError, match="skin"):
        VerletPairs(4.0, 0.0)
    pos = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    vp = VerletPairs(4.0, 0.5)
    vp(pos, np.array([10.0, 10.0, 10.0]))
    ii, jj, rv = vp(pos, np.array([5.0, 10.0, 10.0]))  # the other image is now in range too
    assert vp.builds == 2 and len(ii) == 2


def test_cell_list_bins_only_long_axes():
    # the paper's cell at the lubrication cutoff: x and z binned, the short y side not
    assert cell_list_bins([34.0, 2.0, 100.0], 4.0).tolist() == [8, 1, 25]
    assert cell_list_bins([11.0, 11.0, 11.0], 4.0).tolist() == [1, 1, 1]


def _spd(n, rng, cond=1e4):
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (q * np.geomspace(1.0, cond, n)) @ q.T


def test_preconditioned_cg_exact_preconditioner_converges_at_once():
    rng = np.random.default_rng(1)
    a = _spd(60, rng)
    b = rng.standard_normal(60)
    x, its, ok = preconditioned_cg(a, b, cholesky_factor(a), rtol=1e-12)
    assert ok and its <= 2
    np.testing.assert_allclose(a @ x, b, atol=1e-9 * np.linalg.norm(b))


def test_preconditioned_cg_with_stale_factor_meets_the_residual():
    rng = np.random.default_rng(2)
    a = _spd(80, rng)
    v = rng.standard_normal((80, 3))
    a_new = a + v @ v.T * 50.0  # a low-rank stiff change, as a closing lubrication gap
    b = rng.standard_normal(80)
    x, its, ok = preconditioned_cg(a_new, b, cholesky_factor(a), rtol=1e-10, maxiter=80)
    assert ok and its <= 10  # rank-3 perturbation: a handful of iterations
    assert np.linalg.norm(b - a_new @ x) <= 1e-10 * np.linalg.norm(b)
    # the zero right-hand side and a converged start need no iteration
    assert preconditioned_cg(a_new, np.zeros(80), cholesky_factor(a))[1] == 0
    assert preconditioned_cg(a_new, b, cholesky_factor(a), x0=x, rtol=1e-6)[1] == 0


@pytest.mark.parametrize("linear_solver,cg_tol,rtol", [("cg", 1e-10, 1e-7), ("mixed", 1e-10, 1e-7),
                                                       ("mixed", 1e-4, 2e-4)])
def test_iterative_solvers_along_a_trajectory_match_direct_solves(linear_solver, cg_tol, rtol):
    atoms = paper_bed()
    atoms.calc = StokesianCalculator(flow=0.3, tol=1e-6, linear_solver=linear_solver,
                                     cg_tol=cg_tol)
    dyn = EffectiveStokesDynamics(atoms, timestep=0.05, stokes=10.0)
    cell = np.diag(atoms.cell[:]).copy()
    settings_ = atoms.calc.settings
    for _ in range(4):
        dyn.run(5)
        v = atoms.calc.get_terminal_velocities()
        ref = solve_terminal_velocities(atoms.positions, cell, fixed_mask(atoms), settings_,
                                        flow=0.3).terminal_velocities
        assert np.abs(v - ref).max() <= rtol * np.abs(ref).max()
    solver = atoms.calc.solver
    assert solver.cg_iterations > 0
    if linear_solver == "cg":
        assert solver.factorizations < solver.solves
    else:  # one single-precision factor per solve, refined by a few iterations
        assert solver.factorizations == solver.solves
        assert solver._factor.dtype == np.float32
        assert solver.cg_iterations <= 4 * solver.solves


def test_single_precision_factor_preconditions_and_solves():
    rng = np.random.default_rng(3)
    a = _spd(90, rng, cond=1e5)
    b = rng.standard_normal(90)
    u32 = cholesky_factor(a, "single")
    assert u32.dtype == np.float32
    x0 = cholesky_solve(u32, b)
    assert x0.dtype == np.float64
    # a float32 solve alone is good to ~cond * 6e-8; refined by CG to the tolerance
    assert np.linalg.norm(b - a @ x0) > 1e-10 * np.linalg.norm(b)
    x, its, ok = preconditioned_cg(a, b, u32, x0=x0, rtol=1e-12)
    assert ok and its <= 6
    # (the true residual, not the recursively updated one CG stops on)
    assert np.linalg.norm(b - a @ x) <= 1e-10 * np.linalg.norm(b)
    with pytest.raises(ValueError, match="precision"):
        cholesky_factor(a, "half")


def test_mixed_solver_falls_back_to_double_when_single_fails():
    # cond ~ 1e9: float32 Cholesky breaks down; the answer must still be the direct one
    rng = np.random.default_rng(4)
    a = _spd(40, rng, cond=1e9)

    class _System:
        r_mm = a

    solver = TerminalVelocitySolver(HydroSettings(tol=1e-6), linear_solver="mixed")
    try:
        cholesky_factor(a, "single")
        single_ok = True
    except np.linalg.LinAlgError:
        single_ok = False
    u = solver._factorize(_System(), "single")
    assert u.dtype == (np.float32 if single_ok else np.float64)
    if not single_ok:
        u = np.triu(u)  # potrf leaves the strict lower triangle as it was
        np.testing.assert_allclose(u.T @ u, a, rtol=0, atol=1e-6 * np.abs(a).max())


def test_single_precision_far_field_error_is_small():
    atoms = paper_bed()
    cell = np.diag(atoms.cell[:]).copy()
    fixed = fixed_mask(atoms)
    v = {}
    for prec in ("double", "single"):
        s = HydroSettings(tol=1e-8, far_field_precision=prec)
        v[prec] = solve_terminal_velocities(atoms.positions, cell, fixed, s,
                                            flow=0.3).terminal_velocities
    err = np.abs(v["single"] - v["double"]).max() / np.abs(v["double"]).max()
    # float32 round-off (6e-8) amplified by the conditioning of M-infinity in the paper's
    # bed (measured 2.1e-6 here): a solve left in single precision, or a double solve
    # reported as single (err = 0), fails
    assert 1e-7 < err < 1e-5
    with pytest.raises(ValueError, match="far_field_precision"):
        HydroSettings(far_field_precision="half")


def test_overlaps_are_found_on_the_lubrication_pairs():
    # the solver checks overlaps on the lubrication pairs, not with a search of its own:
    # same error as check_overlaps, with or without lubrication
    pos = np.array([[0.0, 0.0, 0.0], [1.9, 0.0, 0.0], [6.0, 0.0, 0.0]])
    for lub in (True, False):
        solver = TerminalVelocitySolver(HydroSettings(tol=1e-6, lubrication=lub))
        with pytest.raises(ValueError, match="spheres 0 and 1 at centre distance 1.9"):
            solver.solve(pos, None, np.array([False, False, True]))


def test_forces_computed_only_when_asked():
    atoms = paper_bed()
    atoms.calc = StokesianCalculator(flow=0.3, tol=1e-6)
    v = atoms.calc.get_terminal_velocities(atoms)
    assert "forces" not in atoms.calc.results
    f = atoms.get_forces(apply_constraint=False)
    assert atoms.calc.solver.solves == 1  # no second solve for the forces
    mob = ~fixed_mask(atoms)
    # at U = 0 the force on a mobile sphere is R_MM V (hydrodynamic drag plus gravity)
    assert np.isfinite(f).all() and np.abs(f[mob]).max() > 0
    assert np.isfinite(v).all()


def test_solver_knobs_are_validated():
    s = HydroSettings(tol=1e-6)
    with pytest.raises(ValueError, match="linear_solver"):
        TerminalVelocitySolver(s, linear_solver="lu")
    with pytest.raises(ValueError, match="cg_tol"):
        TerminalVelocitySolver(s, linear_solver="cg", cg_tol=0.0)
    with pytest.raises(ValueError, match="cg_refactor"):
        TerminalVelocitySolver(s, cg_refactor=10, cg_maxiter=5)
    with pytest.raises(ValueError, match="cg_preconditioner"):
        TerminalVelocitySolver(s, cg_preconditioner="half")


def test_state_check_reports_what_ase_reports():
    from ase.calculators.calculator import Calculator

    atoms = paper_bed()
    atoms.calc = StokesianCalculator(flow=0.3, tol=1e-6)
    atoms.get_forces()
    calc = atoms.calc
    assert calc.check_state(atoms) == []
    edits = [lambda a: a.positions.__setitem__((3, 0), a.positions[3, 0] + 1e-9),
             lambda a: a.set_pbc([True, False, True]),
             lambda a: a.set_initial_charges(np.ones(len(a))),
             lambda a: a.set_cell(a.cell[:] * 1.01),
             lambda a: a.set_atomic_numbers(np.full(len(a), 2))]
    for edit in edits:
        other = atoms.copy()
        edit(other)
        ours = set(calc.check_state(other)) - {"momenta", "fixed"}
        assert ours == set(Calculator.check_state(calc, other))
    other = atoms.copy()
    other.set_velocities(np.ones((len(other), 3)))
    assert "momenta" in calc.check_state(other)


def test_far_field_refresh_counts_the_euclidean_displacement():
    # a sphere moved 0.8 refresh along x and along z has moved 1.13 refresh: rebuild
    cell = np.array([34.0, 2.0, 40.0])
    pos = np.array([[5.0, 0.0, 1.0], [5.0, 0.0, 10.0], [15.0, 0.0, 10.0]])
    fixed = np.array([True, False, False])
    solver = TerminalVelocitySolver(HydroSettings(tol=1e-6), refresh=0.1)
    solver.solve(pos, cell, fixed, flow=0.3)
    pos[1, [0, 2]] += 0.06
    solver.solve(pos, cell, fixed, flow=0.3)
    assert solver.builds == 1  # 0.085 < 0.1
    pos[1, [0, 2]] += 0.02
    solver.solve(pos, cell, fixed, flow=0.3)
    assert solver.builds == 2  # 0.113 > 0.1 (its largest coordinate moved only 0.08)


@pytest.mark.parametrize("precision, rtol", [("double", 1e-12), ("single", 1e-4)])
def test_cholesky_factor_is_the_upper_factor_of_the_upper_triangle(precision, rtol):
    # the factorization runs as a lower one on the column-major transpose; what it returns
    # must still be U with a = U^T U, read from a's upper triangle only
    rng = np.random.default_rng(11)
    a = _spd(70, rng, cond=1e3)
    garbage = a + np.tril(rng.standard_normal((70, 70)), -1)  # lower triangle not read
    u = cholesky_factor(garbage, precision)
    up = np.triu(u).astype(float)
    np.testing.assert_allclose(up.T @ up, a, rtol=0, atol=rtol * np.abs(a).max())
    np.testing.assert_allclose(np.diag(u), np.diag(np.linalg.cholesky(a).T), rtol=rtol)
    b = rng.standard_normal(70)
    np.testing.assert_allclose(cholesky_solve(u, b), np.linalg.solve(a, b),
                               rtol=0, atol=1e3 * rtol * np.abs(np.linalg.solve(a, b)).max())


@pytest.mark.parametrize("dtype, rtol", [(np.float64, 1e-11), (np.float32, 1e-4)])
def test_spd_inverse_reads_the_upper_triangle_only(dtype, rtol):
    from ase_fluidbed.hydro.resistance import _spd_inverse

    rng = np.random.default_rng(12)
    a = _spd(60, rng, cond=1e2)
    garbage = a + np.tril(rng.standard_normal((60, 60)), -1)
    inv = _spd_inverse(garbage, "a test matrix", dtype)
    assert inv.dtype == np.float64
    np.testing.assert_array_equal(inv, inv.T)
    np.testing.assert_allclose(inv @ a, np.eye(60), rtol=0, atol=rtol * 1e2)
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        _spd_inverse(-a, "a test matrix")


def test_solver_takes_solve_rtol_and_its_alias_cg_tol():
    s = HydroSettings(ewald_tol=1e-6)
    old = TerminalVelocitySolver(s, linear_solver="mixed", cg_tol=1e-9)
    new = TerminalVelocitySolver(s, linear_solver="mixed", solve_rtol=1e-9)
    assert old.solve_rtol == new.solve_rtol == old.cg_tol == 1e-9
    assert TerminalVelocitySolver(s).solve_rtol == 1e-8  # the default, not the alias's
    with pytest.raises(TypeError, match="TerminalVelocitySolver got both"):
        TerminalVelocitySolver(s, cg_tol=1e-9, solve_rtol=1e-9)
    with pytest.raises(ValueError, match="solve_rtol"):
        TerminalVelocitySolver(s, solve_rtol=2.0)
