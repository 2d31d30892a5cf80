"""Neighbour search (cell list against all pairs), the warm-started CG solve and the
fast state check of the calculator."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
from ase_fluidbed.hydro import HydroSettings
from ase_fluidbed.hydro.iterative import cholesky_factor, preconditioned_cg
from ase_fluidbed.hydro.pairs import _pairs_within, cell_list_bins, pairs_within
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


def test_cg_solver_along_a_trajectory_matches_direct_solves():
    atoms = paper_bed()
    atoms.calc = StokesianCalculator(flow=0.3, tol=1e-6, linear_solver="cg", cg_tol=1e-10)
    dyn = EffectiveStokesDynamics(atoms, timestep=0.05, stokes=10.0)
    cell = np.diag(atoms.cell[:]).copy()
    settings_ = atoms.calc.settings
    for _ in range(4):
        dyn.run(5)
        v = atoms.calc.get_terminal_velocities()
        ref = solve_terminal_velocities(atoms.positions, cell, fixed_mask(atoms), settings_,
                                        flow=0.3).terminal_velocities
        assert np.abs(v - ref).max() <= 1e-7 * np.abs(ref).max()
    solver = atoms.calc.solver
    assert solver.cg_iterations > 0 and solver.factorizations < solver.solves


def test_solver_knobs_are_validated():
    s = HydroSettings(tol=1e-6)
    with pytest.raises(ValueError, match="linear_solver"):
        TerminalVelocitySolver(s, linear_solver="lu")
    with pytest.raises(ValueError, match="cg_tol"):
        TerminalVelocitySolver(s, linear_solver="cg", cg_tol=0.0)
    with pytest.raises(ValueError, match="cg_refactor"):
        TerminalVelocitySolver(s, cg_refactor=10, cg_maxiter=5)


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
