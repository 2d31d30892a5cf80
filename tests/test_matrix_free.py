"""Matrix-free terminal velocities (spectral Ewald far field + sparse lubrication, GMRES)
against the dense solve of the same model, and the pieces they share."""
import numpy as np
import pytest

from ase_fluidbed.hydro import HydroSettings, solve_terminal_velocities
from ase_fluidbed.hydro.lubrication import lubrication_matrix, lubrication_sparse
from ase_fluidbed.hydro.matrix_free import matrix_free_terminal_velocities
from ase_fluidbed.hydro.spectral_ewald import far_field_terminal_velocities

CELL = np.array([11.0, 10.0, 12.0])


def _suspension(rng, n, cell=CELL, min_dist=2.05, close_pairs=4, gap=1e-4):
    """Random 3D spheres, ``close_pairs`` of them at surface gap ``gap`` from another."""
    pos = []

    def fits(p, skip=()):
        for k, q in enumerate(pos):
            if k in skip:
                continue
            d = p - q
            d -= cell * np.rint(d / cell)
            if np.linalg.norm(d) < min_dist:
                return False
        return True

    while len(pos) < n - close_pairs:
        p = rng.uniform(0, cell)
        if fits(p):
            pos.append(p)
    placed = 0
    for _ in range(10000):
        if placed == close_pairs:
            break
        k = int(rng.integers(len(pos)))
        u = rng.normal(size=3)
        p = pos[k] + (2.0 + gap) * u / np.linalg.norm(u)
        if fits(p, skip=(k,)):
            pos.append(p)
            placed += 1
    assert placed == close_pairs, "could not place the close pairs"
    return np.array(pos)


def test_sparse_lubrication_blocks_are_the_pair_tensors():
    # independent of the assembly kernels: two spheres alone in a wide cell give the
    # blocks X11 dd + Y11 (I - dd) (own) and X12 dd + Y12 (I - dd) (coupling), with the
    # scalar functions of lubrication_coefficients
    from ase_fluidbed.hydro.lubrication import lubrication_coefficients

    rng = np.random.default_rng(1)
    cell = np.array([40.0, 40.0, 40.0])
    for s in (2.0 + 1e-5, 2.3, 3.7):
        u = rng.normal(size=3)
        d = u / np.linalg.norm(u)
        pos = np.array([[20.0, 20.0, 20.0], [20.0, 20.0, 20.0] + s * d])
        r = pos[0] - pos[1]  # the separation as rounded in the positions (gap 1e-5 +- 4e-16)
        d = r / np.linalg.norm(r)
        x11, x12, y11, y12 = lubrication_coefficients(np.linalg.norm(r), min_gap=1e-6)
        dd = np.outer(d, d)
        own = x11 * dd + y11 * (np.eye(3) - dd)
        coupling = x12 * dd + y12 * (np.eye(3) - dd)
        expected = np.block([[own, coupling], [coupling, own]])
        sparse = lubrication_sparse(pos, cell, cutoff=4.0, min_gap=1e-6).toarray()
        np.testing.assert_allclose(sparse, expected, rtol=1e-13, atol=1e-15)
    # and in a crowded periodic cell (images, thin planar components) the sparse matrix
    # is the dense one
    pos = _suspension(rng, 30)
    for comps in ((0, 1, 2), (0, 2)):
        dense = lubrication_matrix(pos, CELL, cutoff=4.0, min_gap=1e-6, components=comps)
        sparse = lubrication_sparse(pos, CELL, cutoff=4.0, min_gap=1e-6, components=comps)
        np.testing.assert_allclose(sparse.toarray(), dense, rtol=0, atol=1e-12 * abs(dense).max())


@pytest.mark.parametrize("n_fixed", [0, 6])
def test_matrix_free_equals_the_dense_solve(n_fixed):
    # the same model (R = (M^inf)^-1 + R_lub, fixed spheres held) by two independent
    # routes: dense Ewald + inverse + Cholesky, and spectral Ewald products + sparse
    # lubrication + GMRES on the mobility form
    rng = np.random.default_rng(2)
    pos = _suspension(rng, 36)
    fixed = np.zeros(len(pos), bool)
    fixed[len(pos) - n_fixed:] = True
    settings = HydroSettings(tol=1e-10, lub_cutoff=4.0, min_gap=1e-6, planar=False,
                             far_field="ewald")
    dense = solve_terminal_velocities(pos, CELL, fixed, settings, flow=0.3)
    v, info = matrix_free_terminal_velocities(pos, CELL, fixed, flow=0.3, tol=1e-9,
                                              lub_cutoff=4.0, min_gap=1e-6, gmres_tol=1e-11)
    ref = dense.terminal_velocities
    mob = ~fixed
    assert np.abs(v[mob] - ref[mob]).max() < 1e-6 * np.abs(ref[mob]).max()
    assert info["residual"] < 1e-10
    if n_fixed:
        # the force the fixed spheres exert on the fluid is minus the hydrodynamic force
        # on them, which their supports hold
        held = dense.forces_at(ref)[fixed]
        np.testing.assert_allclose(info["fixed_forces"], -held, rtol=0,
                                   atol=1e-6 * np.abs(held).max())


def test_without_lubrication_pairs_it_is_the_far_field_solve():
    rng = np.random.default_rng(3)
    pos = _suspension(rng, 24, min_dist=2.3, close_pairs=0)
    fixed = np.zeros(len(pos), bool)
    fixed[:4] = True
    v, info = matrix_free_terminal_velocities(pos, CELL, fixed, flow=0.2, tol=1e-8,
                                              lub_cutoff=2.2, gmres_tol=1e-11)
    far, _ = far_field_terminal_velocities(pos, CELL, fixed, flow=0.2, tol=1e-8, cg_tol=1e-12)
    assert info["lubrication_nonzeros"] == 0
    np.testing.assert_allclose(v, far, rtol=0, atol=1e-8)


def test_iterations_do_not_grow_with_the_lubrication_stiffness():
    # the preconditioner solves the lubrication exactly at M ~ I: closing a gap from
    # 1e-2 to 1e-6 (R_lub ~ 1/gap grows 1e4-fold) must not cost iterations
    its = {}
    for gap in (1e-2, 1e-6):
        pos = _suspension(rng=np.random.default_rng(4), n=36, gap=gap)
        _, info = matrix_free_terminal_velocities(pos, CELL, None, tol=1e-8, min_gap=1e-7,
                                                  gmres_tol=1e-9)
        its[gap] = info["iterations"]
    assert its[1e-6] <= its[1e-2] + 3, its


def test_matrix_free_rejects_bad_input():
    pos = np.array([[1.0, 1.0, 1.0], [5.0, 5.0, 5.0]])
    with pytest.raises(ValueError, match="periodic cell"):
        matrix_free_terminal_velocities(pos, None, None)
    with pytest.raises(ValueError, match="all spheres are fixed"):
        matrix_free_terminal_velocities(pos, CELL, [True, True])
    with pytest.raises(ValueError, match="gmres_tol"):
        matrix_free_terminal_velocities(pos, CELL, None, gmres_tol=2.0)
    with pytest.raises(ValueError, match="overlapping"):
        matrix_free_terminal_velocities(np.array([[1.0, 1.0, 1.0], [2.5, 1.0, 1.0]]), CELL,
                                        None)


def test_solver_matrix_free_mode_follows_the_direct_one_along_a_walk():
    from ase_fluidbed.hydro import TerminalVelocitySolver

    rng = np.random.default_rng(5)
    pos = _suspension(rng, 30, close_pairs=2, gap=1e-3)
    fixed = np.zeros(len(pos), bool)
    fixed[:3] = True
    st = HydroSettings(tol=1e-9, lub_cutoff=4.0, min_gap=1e-6, planar=False)
    mf = TerminalVelocitySolver(st, linear_solver="matrix_free", cg_tol=1e-11)
    direct = TerminalVelocitySolver(HydroSettings(tol=1e-9, lub_cutoff=4.0, min_gap=1e-6,
                                                  planar=False, far_field="ewald"))
    its = []
    for _ in range(3):
        v = mf.solve(pos, CELL, fixed, flow=0.2)
        ref = direct.solve(pos, CELL, fixed, flow=0.2)
        mob = ~fixed
        assert np.abs(v.terminal_velocities - ref.terminal_velocities)[mob].max() \
            < 1e-7 * np.abs(ref.terminal_velocities[mob]).max()
        its.append(mf.cg_iterations - sum(its))
        pos = pos.copy()
        # a short step (gaps of 1e-3 change by ~1 %): the last solution is a good start
        pos[mob] += 1e-5 * ref.terminal_velocities[mob]
    assert its[1] < its[0] and its[2] < its[0], its
    mf.solve(pos, CELL, fixed, flow=0.2)
    before = mf.cg_iterations
    mf.solve(pos, CELL, fixed, flow=0.2)
    assert mf.cg_iterations == before  # the same positions again: the start is the answer
    with pytest.raises(NotImplementedError, match="matrix-free"):
        v.forces_at(v.terminal_velocities)
    with pytest.raises(ValueError, match="periodic cell"):
        mf.solve(pos, None, fixed)


def test_matrix_free_dynamics_through_ase():
    # the ASE layer end to end: StokesianCalculator(linear_solver="matrix_free") drives
    # EffectiveStokesDynamics like the dense solver does
    from ase import Atoms
    from ase.constraints import FixAtoms

    from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator

    pos = _suspension(np.random.default_rng(6), 24, close_pairs=0)
    runs = {}
    for solver in ("direct", "matrix_free"):
        atoms = Atoms(f"Ar{len(pos)}", positions=pos, cell=CELL, pbc=True)
        atoms.set_constraint(FixAtoms(indices=[0, 1]))
        atoms.calc = StokesianCalculator(flow=0.1, tol=1e-9, linear_solver=solver, cg_tol=1e-11,
                                         far_field="ewald" if solver == "direct" else "auto")
        EffectiveStokesDynamics(atoms, timestep=0.05, stokes=1.0).run(4)
        runs[solver] = atoms
    np.testing.assert_allclose(runs["matrix_free"].positions, runs["direct"].positions,
                               rtol=0, atol=1e-7)
    from ase.calculators.calculator import PropertyNotImplementedError

    with pytest.raises(PropertyNotImplementedError):
        runs["matrix_free"].get_forces()
    with pytest.raises(ValueError, match="cannot apply"):
        StokesianCalculator(linear_solver="matrix_free", far_field_refresh=0.1)


def _planar_spheres(rng, n, cell, close_pairs=4, gap=1e-4):
    """Random spheres at one y (close_pairs of them at gap ``gap`` from another)."""
    pos = []
    while len(pos) < n - close_pairs:
        p = np.array([rng.uniform(0, cell[0]), 1.0, rng.uniform(0, cell[2])])
        d = np.asarray(pos) - p if pos else np.zeros((0, 3))
        d -= cell * np.rint(d / cell)
        if not len(pos) or np.einsum("ij,ij->i", d, d).min() > 2.05 ** 2:
            pos.append(p)
    while len(pos) < n:
        k = int(rng.integers(len(pos)))
        a = rng.uniform(0, 2 * np.pi)
        p = pos[k] + (2.0 + gap) * np.array([np.cos(a), 0.0, np.sin(a)])
        d = np.asarray(pos) - p
        d -= cell * np.rint(d / cell)
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        dist[k] = 9.0
        if dist.min() > 2.05:
            pos.append(p)
    return np.array(pos)


@pytest.mark.parametrize("planar", [False, True])
def test_a_few_hundred_spheres_within_1e4_of_the_dense_solve(planar):
    # the accuracy requirement: the same Ewald tolerance on both paths, lubrication
    # on, nearly touching pairs, a fixed layer; 1e-4 of max |V| (measured: ~1e-6)
    rng = np.random.default_rng(8)
    if planar:
        cell = np.array([61.3, 2.0, 29.7])
        pos = _planar_spheres(rng, 200, cell)
    else:
        cell = np.array([15.1, 14.3, 16.2])
        pos = _suspension(rng, 200, cell=cell, close_pairs=6)
    fixed = np.zeros(len(pos), bool)
    fixed[np.argsort(pos[:, 2])[:8]] = True
    knobs = dict(lub_cutoff=4.0, min_gap=1e-5)
    dense = solve_terminal_velocities(pos, cell, fixed, HydroSettings(
        tol=1e-6, planar=planar, far_field="ewald", **knobs), flow=0.3).terminal_velocities
    v, info = matrix_free_terminal_velocities(pos, cell, fixed, flow=0.3, tol=1e-6,
                                              gmres_tol=1e-8, planar=planar, **knobs)
    mob = ~fixed
    assert np.abs(v[mob] - dense[mob]).max() < 1e-4 * np.abs(dense[mob]).max()
    if planar:
        assert np.all(v[:, 1] == 0.0)
    assert info["iterations"] < 60


def test_planar_matrix_free_equals_the_dense_planar_solve_tightly():
    rng = np.random.default_rng(9)
    cell = np.array([23.1, 2.0, 17.9])
    pos = _planar_spheres(rng, 40, cell, close_pairs=3, gap=1e-5)
    fixed = np.zeros(len(pos), bool)
    fixed[np.argsort(pos[:, 2])[:4]] = True
    st = HydroSettings(tol=1e-10, lub_cutoff=4.0, min_gap=1e-6, far_field="ewald")
    dense = solve_terminal_velocities(pos, cell, fixed, st, flow=0.2)
    v, info = matrix_free_terminal_velocities(pos, cell, fixed, flow=0.2, tol=1e-9,
                                              min_gap=1e-6, gmres_tol=1e-11, planar=True)
    ref = dense.terminal_velocities
    mob = ~fixed
    assert np.abs(v[mob] - ref[mob]).max() < 1e-6 * np.abs(ref[mob]).max()
    held = dense.forces_at(ref)[fixed][:, [0, 2]]
    np.testing.assert_allclose(info["fixed_forces"], -held, rtol=0,
                               atol=1e-6 * np.abs(held).max())


def test_preconditioner_factor_methods_agree_and_reuse_the_ordering():
    from ase_fluidbed.hydro.matrix_free import MatrixFreeSolver
    from ase_fluidbed.hydro.near_field import cholmod_available

    rng = np.random.default_rng(10)
    pos = _suspension(rng, 36, close_pairs=4, gap=1e-4)
    fixed = np.zeros(len(pos), bool)
    fixed[:3] = True
    out = {}
    for method in (["cholmod"] if cholmod_available() else []) + ["splu"]:
        s = MatrixFreeSolver(CELL, tol=1e-8, n=len(pos), gmres_tol=1e-10, factor_method=method)
        v1, i1 = s.solve(pos, fixed, flow=0.1)
        # a shift and a jiggle far below the gaps (1e-4): the pair lists stay valid
        moved = pos + 0.013 + 1e-6 * np.random.default_rng(1).standard_normal(pos.shape)
        v2, _ = s.solve(moved, fixed, flow=0.1)
        out[method] = v1, i1["iterations"]
        assert s.near_field.factorizations == 2
        if method == "cholmod":  # one ordering and symbolic factor for both solves
            assert s.near_field.analyses == 1
    if len(out) == 2:
        np.testing.assert_allclose(out["cholmod"][0], out["splu"][0], rtol=0, atol=1e-8)
        assert abs(out["cholmod"][1] - out["splu"][1]) <= 1


@pytest.mark.parametrize("planar", [False, True])
def test_long_wave_basis_is_the_small_k_reciprocal_sum(planar):
    # brute force over all +-k (and k_y for the planar multiplier): a lost factor 2 of the
    # half space, a dropped polarization or k_y term would show
    from ase_fluidbed.hydro.ewald import reciprocal_weight
    from ase_fluidbed.hydro.matrix_free import long_wave_basis

    rng = np.random.default_rng(17)
    cell = np.array([23.1, 2.0, 17.9]) if planar else CELL
    pos = rng.uniform(0, 1, (5, 3)) * cell
    comps = [0, 2] if planar else [0, 1, 2]
    if planar:
        pos[:, 1] = 1.0
    xi, k_max = 0.7, 1.3
    u, c = long_wave_basis(pos, cell, xi, k_max, tuple(comps))
    got = u @ c @ u.T
    b = 2 * np.pi / cell
    nmax = np.floor(np.array([k_max, 40.0 if planar else k_max, k_max]) / b).astype(int)
    ref = np.zeros_like(got)
    nc = len(comps)
    for n0 in range(-nmax[0], nmax[0] + 1):
        for n1 in range(-nmax[1], nmax[1] + 1):
            for n2 in range(-nmax[2], nmax[2] + 1):
                k = np.array([n0, n1, n2]) * b
                k2 = k @ k
                in_plane = k[[0, 2]] @ k[[0, 2]]
                # planar: the in-plane k = 0 (k_y != 0 only) term is uniform and left out
                outside = (in_plane if planar else k2) >= k_max ** 2
                if k2 == 0 or (planar and in_plane == 0) or outside:
                    continue
                t = reciprocal_weight(k2, xi, float(np.prod(cell))) * (
                    np.eye(3) - np.outer(k, k) / k2)[np.ix_(comps, comps)]
                ph = np.cos((pos[:, None, :] - pos[None, :, :]) @ k)
                ref += np.einsum("ij,ab->iajb", ph, t).reshape(ref.shape)
    assert u.shape[1] > 0 and np.abs(ref).max() > 1e-3
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max() + 1e-15)
    assert nc * len(pos) == u.shape[0]


def _long_wave_case(planar, seed, spacing):
    """30 spheres, the last 4 fixed, and a solver whose long-wave term has many modes
    (``long_wave`` 2/a) with the fixed spheres in it.  Planar: rows of spheres ``spacing``
    apart along x (2.05: gaps inside the preconditioner's 2.1 a near field)."""
    from ase_fluidbed.hydro.matrix_free import MatrixFreeSolver, _rows

    rng = np.random.default_rng(seed)
    cell = np.array([23.1, 2.0, 17.9]) if planar else CELL
    comps = (0, 2) if planar else (0, 1, 2)
    jitter = 0.1 if spacing > 2.2 else 0.01
    pos = _suspension(rng, 30, cell=cell) if not planar else np.column_stack(
        [np.arange(30) % 10 * spacing + jitter * rng.random(30), np.ones(30),
         np.arange(30) // 10 * 5.0 + rng.random(30)])
    fixed = np.zeros(len(pos), bool)
    fixed[-4:] = True
    solver = MatrixFreeSolver(cell, components=comps, ewald_tol=1e-6, n=len(pos),
                              long_wave=2.0, fixed_block="self")
    nc = len(comps)
    lub = lubrication_sparse(pos, cell, components=comps).tocsr()
    return pos, cell, comps, fixed, solver, lub, _rows(~fixed, nc), _rows(fixed, nc)


@pytest.mark.parametrize("planar", [False, True])
def test_long_wave_woodbury_system_is_the_dense_one(planar):
    # the solver never forms U: R_MM U comes per component from the cos/sin table and
    # U_F^T U_F from a Kronecker product.  Against the dense U of long_wave_basis: a
    # mixed-up column order or component stride changes I + C G and B^-1 U_M
    from scipy.linalg import lu_solve

    from ase_fluidbed.hydro.matrix_free import long_wave_basis

    pos, cell, comps, fixed, solver, lub, rm, rf = _long_wave_case(planar, 23, 2.3)
    nc = len(comps)
    lub_mm = lub[rm][:, rm]
    b_dense = np.eye(rm.size) + solver.m0 * lub_mm.toarray() + 0.3 * np.eye(rm.size)
    bsolve = lambda r: np.linalg.solve(b_dense, r)  # noqa: E731
    lw = solver._long_wave(pos, fixed, lub_mm, bsolve, lambda r: r / solver.m0)
    p = solver.operator.params
    u, c = long_wave_basis(pos, p.cell, p.xi, 2.0, comps)
    um, uf = u[rm], u[rf]
    assert u.shape[1] > 2 * nc
    g = um.T @ lub_mm.toarray() @ np.linalg.solve(b_dense, um) + uf.T @ uf / solver.m0
    a = np.eye(g.shape[0]) + c @ g
    np.testing.assert_allclose(lw.bu, np.linalg.solve(b_dense, um), rtol=0, atol=1e-12)
    # G is formed in single precision (a fixed preconditioner either way): its relative
    # error, ~1e-7, times I + C G's condition; a wrong column or component is O(1)
    np.testing.assert_allclose(lu_solve(lw.lu, a), np.eye(g.shape[0]), rtol=0, atol=1e-4)


@pytest.mark.parametrize("planar", [False, True])
def test_preconditioner_solves_its_equations_densely(planar):
    # the map GMRES applies, against a dense solve of the equations it stands for
    # (MatrixFreeSolver._long_wave): (I + m0 R~) W + U_M t = r_M, m0 g + U_F t = r_F,
    # t = C (U_M^T R W + U_F^T g), returning (W, R_FM W - g).  A dropped 1/m0, a wrong
    # U^T z or a misplaced fixed-sphere term changes the output at O(1)
    from ase_fluidbed.hydro.matrix_free import long_wave_basis

    pos, cell, comps, fixed, solver, lub, rm, rf = _long_wave_case(planar, 29, 2.05)
    nc, m0 = len(comps), solver.m0
    solver.operator.ensure_bound(pos)
    precondition = solver._preconditioner(pos, fixed, lub, rm, rf)
    b = m0 * solver.near_field._matrix(pos, cell, ~fixed).toarray()  # I + m0 R~
    p = solver.operator.params
    u, c = long_wave_basis(pos, p.cell, p.xi, 2.0, comps)
    um, uf = u[rm], u[rf]
    r_mm, r_fm = lub[rm][:, rm].toarray(), lub[rf][:, rm].toarray()
    nm, nf, k = rm.size, rf.size, u.shape[1]
    a = np.zeros((nm + nf + k, nm + nf + k))
    a[:nm, :nm], a[:nm, nm + nf:] = b, um
    a[nm:nm + nf, nm:nm + nf], a[nm:nm + nf, nm + nf:] = m0 * np.eye(nf), uf
    a[nm + nf:, :nm], a[nm + nf:, nm:nm + nf] = -c @ um.T @ r_mm, -c @ uf.T
    a[nm + nf:, nm + nf:] = np.eye(k)
    assert k > 2 * nc and np.abs(b - np.eye(nm)).max() > 1.0  # long waves, near contacts
    for seed in range(2):
        r = np.random.default_rng(seed).standard_normal(nm + nf)
        x = np.linalg.solve(a, np.concatenate([r, np.zeros(k)]))
        want = np.concatenate([x[:nm], r_fm @ x[:nm] - x[nm:nm + nf]])
        got = precondition(r.copy())
        # single-precision G: ~1e-6 of the output's scale
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-4 * np.abs(want).max())
        assert np.abs(got - want).max() < 1e-3 * np.abs(want - r).max()


def test_long_wave_correction_cuts_iterations_and_keeps_the_answer():
    rng = np.random.default_rng(2)
    pos = _suspension(rng, 36)
    fixed = np.zeros(len(pos), bool)
    fixed[30:] = True
    out = {}
    for lw in (0.0, 1.5):
        out[lw] = matrix_free_terminal_velocities(pos, CELL, fixed, flow=0.3, tol=1e-8,
                                                  min_gap=1e-6, gmres_tol=1e-10, long_wave=lw)
    np.testing.assert_allclose(out[1.5][0], out[0.0][0], rtol=0, atol=1e-8)
    # measured 22 -> 19 with the default near field (2.1 a, skin 0.1 a); 26 -> 17 with
    # prune 2.5 a and skin 0.5 a, whose wider factor leaves the long waves more to do
    assert out[1.5][1]["iterations"] <= out[0.0][1]["iterations"] - 2, out


def test_solver_switches_to_matrix_free_above_the_crossover_and_refuses_huge_dense(
        monkeypatch):
    from ase_fluidbed.hydro import TerminalVelocitySolver, dense_limits

    rng = np.random.default_rng(15)
    pos = _suspension(rng, 30, close_pairs=1)
    fixed = np.zeros(len(pos), bool)
    fixed[:2] = True
    st = HydroSettings(tol=1e-8, planar=False)
    auto = TerminalVelocitySolver(st, linear_solver="direct", cg_tol=1e-10,
                                  matrix_free_above=90)
    dense = TerminalVelocitySolver(st, linear_solver="direct")
    a = auto.solve(pos, CELL, fixed, flow=0.2)
    d = dense.solve(pos, CELL, fixed, flow=0.2)
    assert a.resistance is None and d.resistance is not None  # 90 unknowns: matrix-free
    mob = ~fixed
    np.testing.assert_allclose(a.terminal_velocities, d.terminal_velocities, rtol=0,
                               atol=1e-6 * np.abs(d.terminal_velocities[mob]).max())
    monkeypatch.setattr(dense_limits, "available_memory", lambda: 10 ** 5)
    with pytest.raises(MemoryError, match="linear_solver='matrix_free'"):
        dense.solve(pos, CELL, fixed, flow=0.2)
    auto.solve(pos, CELL, fixed, flow=0.2)  # the matrix-free path needs no dense matrix


def test_planar_bed_through_the_calculator_matches_the_dense_one():
    from ase import Atoms
    from ase.constraints import FixAtoms

    from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator

    rng = np.random.default_rng(16)
    cell = np.array([21.0, 2.0, 24.0])
    pos = _planar_spheres(rng, 30, cell, close_pairs=2, gap=1e-3)
    bottom = np.argsort(pos[:, 2])[:3]
    runs = {}
    for solver in ("direct", "matrix_free"):
        atoms = Atoms(f"Ar{len(pos)}", positions=pos, cell=cell, pbc=True)
        atoms.set_constraint(FixAtoms(indices=bottom))
        atoms.calc = StokesianCalculator(flow=0.2, tol=1e-9, linear_solver=solver,
                                         cg_tol=1e-11, far_field_refresh=0.0,
                                         far_field_precision="double",
                                         far_field="ewald" if solver == "direct" else "auto")
        EffectiveStokesDynamics(atoms, timestep=0.05, stokes=1.0).run(3)
        runs[solver] = atoms
        assert np.all(atoms.positions[:, 1] == 1.0)  # stays planar
    assert runs["matrix_free"].calc.solution.components == (0, 2)
    np.testing.assert_allclose(runs["matrix_free"].positions, runs["direct"].positions,
                               rtol=0, atol=1e-7)


# ---------------------------------------------------------------- knob names (issue 16)
def test_matrix_free_takes_the_new_names_and_the_old_ones_as_aliases():
    from ase_fluidbed.hydro import MatrixFreeSolver

    old = MatrixFreeSolver(CELL, tol=1e-7, gmres_tol=1e-9, n=20)
    new = MatrixFreeSolver(CELL, ewald_tol=1e-7, solve_rtol=1e-9, n=20)
    assert old.ewald_tol == old.tol == 1e-7 and old.solve_rtol == old.gmres_tol == 1e-9
    assert old.operator.params == new.operator.params  # the Ewald accuracy took effect
    assert old.operator.params != MatrixFreeSolver(CELL, n=20).operator.params
    with pytest.raises(TypeError, match="MatrixFreeSolver got both"):
        MatrixFreeSolver(CELL, tol=1e-7, ewald_tol=1e-7)
    pos = _suspension(np.random.default_rng(2), n=12, close_pairs=2, gap=1e-3)
    v_old, i_old = matrix_free_terminal_velocities(pos, CELL, None, tol=1e-6, gmres_tol=1e-8,
                                                   overlap_tol=1e-5)
    v_new, i_new = matrix_free_terminal_velocities(pos, CELL, None, ewald_tol=1e-6,
                                                   solve_rtol=1e-8, max_input_overlap=1e-5)
    assert np.array_equal(v_old, v_new) and i_old["iterations"] == i_new["iterations"]
    with pytest.raises(TypeError, match="matrix_free_terminal_velocities got both"):
        matrix_free_terminal_velocities(pos, CELL, None, gmres_tol=1e-8, solve_rtol=1e-8)
    # the input-overlap bound by its old name takes effect
    touching = np.array([[1.0, 1.0, 1.0], [3.0 - 1e-4, 1.0, 1.0]])
    with pytest.raises(ValueError, match="overlap"):
        matrix_free_terminal_velocities(touching, CELL, None)
    v, _ = matrix_free_terminal_velocities(touching, CELL, None, overlap_tol=1e-3)
    assert np.isfinite(v).all()
