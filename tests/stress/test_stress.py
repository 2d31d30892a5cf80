"""Stress suite: hard numerical cases, NaN stops, CLI crashes and kernel fuzzing.

The default run takes the quick subset (``Case.fast``, few hypothesis examples, one
signal); ``python -m pytest -m slow tests/stress`` runs everything.  Every case prints
its record (worst overlap, condition number of R) and attaches it as a junit property.
``benchmarks/stress_report.py`` runs the same cases and writes the summary table.
"""
import itertools
import json
import math
import re
import signal

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st

from ase_fluidbed.collisions import advance_with_collisions, find_overlaps, free_flight

from .cases import (DOC_OVERLAP_TOL, KAPPA_LIMIT, all_cases, cli_crash_and_resume,
                    inject_nan_in_step, nan_stop_record, run_case, small_bed)


# --------------------------------------------------------------------------------------
# hard numerical cases
# --------------------------------------------------------------------------------------
def _params(fast):
    out = []
    for c in all_cases():
        if c.fast != fast:
            continue
        marks = [] if fast else [pytest.mark.slow]
        if c.known_bug:
            marks.append(pytest.mark.xfail(strict=True, reason=c.known_bug))
        out.append(pytest.param(c, id=c.name, marks=marks))
    return out


def _check_case(case, record_property):
    rec = run_case(case)
    print(json.dumps(rec, default=float))
    for k in ("worst_overlap", "kappa", "kappa_mm", "steps", "collisions", "capped_steps"):
        record_property(k, rec[k])
    assert rec["error"] is None, rec["error"]
    assert rec["steps"] == case.steps
    assert rec["worst_overlap"] <= DOC_OVERLAP_TOL * (1 + 1e-6), rec
    assert math.isfinite(rec["kappa"]) and 1.0 <= rec["kappa"] <= KAPPA_LIMIT, rec
    assert rec["failure"] is None, rec["failure"]
    assert rec["passed"]


@pytest.mark.parametrize("case", _params(True))
def test_stress_case(case, record_property):
    _check_case(case, record_property)


@pytest.mark.parametrize("case", _params(False))
def test_stress_case_slow(case, record_property):
    _check_case(case, record_property)


def test_case_harness_detects_overlap_and_nan(monkeypatch):
    """The harness itself can fail: an overlap left by the step and a NaN are caught."""
    import ase_fluidbed.dynamics as dynamics

    case = next(c for c in all_cases() if c.name == "St1")
    real = dynamics.advance_with_collisions

    def overlapping(positions, U, V, fixed, cell, dt, stokes, **kw):
        res = real(positions, U, V, fixed, cell, dt, stokes, **kw)
        pos = res.positions.copy()
        i = int(np.flatnonzero(~np.asarray(fixed))[0])
        pos[i + 1] = pos[i] + [1.99, 0.0, 0.0]  # overlap 0.01 a, below the calculator's check?
        return res._replace(positions=pos)

    monkeypatch.setattr(dynamics, "advance_with_collisions", overlapping)
    rec = run_case(case, steps=2)
    assert not rec["passed"]
    monkeypatch.undo()
    with inject_nan_in_step(2, 5):
        rec = run_case(case, steps=4)
    assert not rec["passed"] and "FloatingPointError" in rec["error"]


# --------------------------------------------------------------------------------------
# a NaN stops the run: step, spheres, checkpoint; never written to the trajectory
# --------------------------------------------------------------------------------------
def test_nan_in_step_stops_run_with_step_spheres_and_checkpoint(tmp_path):
    rec = nan_stop_record(tmp_path, at_call=3, sphere=7)
    print(rec)
    assert rec["error"] is None, rec["error"]
    assert rec["names_sphere"], rec["message"]
    assert rec["names_step"], rec["message"]
    assert "nan_checkpoint.npz" in rec["message"]
    assert rec["nan_checkpoint_finite"]
    assert rec["nan_checkpoint_step"] == 2  # the last finite state, before the bad step
    assert rec["frames_finite"]
    assert rec["frames"] == 3  # frames of t = 0, 0.1, 0.2; the bad step never written
    assert rec["ok"]


def test_nan_from_hydrodynamics_names_step_and_spheres(tmp_path, monkeypatch):
    import ase_fluidbed.hydro.resistance as resistance
    from ase_fluidbed.io import read_checkpoint, read_h5md
    from ase_fluidbed.runner import simulate_point

    real = resistance.cholesky_solve
    calls = [0]

    def bad_solve(*args, **kwargs):
        x = real(*args, **kwargs)
        calls[0] += 1
        if calls[0] == 4:
            x = np.array(x, copy=True)
            x[2 * 5] = np.nan  # mobile unknowns of sphere 4 + 5 = 9 (4 fixed come first)
        return x

    monkeypatch.setattr(resistance, "cholesky_solve", bad_solve)
    with pytest.raises(FloatingPointError) as err:
        # the direct solver: the poisoned cholesky_solve gives the velocities themselves
        simulate_point(0.6, 1.0, total_time=1.0, dt=0.1, sample_interval=0.1,
                       checkpoint_interval=0.5, out_dir=tmp_path, atoms=small_bed(),
                       preset="paper")
    msg = str(err.value)
    ck = read_checkpoint(tmp_path / "nan_checkpoint.npz")
    assert np.isfinite(ck["positions"]).all()
    traj = next(tmp_path.glob("trajectory.h5*"))
    for f in read_h5md(traj, index=slice(None)):
        assert np.isfinite(f.positions).all() and np.isfinite(f.get_velocities()).all()
    head = msg.split("; last finite state")[0]  # drop the checkpoint path (digits)
    assert re.search(r"\bstep \d+", head), msg
    assert re.search(r"\b9\b", head), msg


# --------------------------------------------------------------------------------------
# SIGTERM / SIGINT / SIGKILL of ``ase-fluidbed run``, then --resume
# --------------------------------------------------------------------------------------
def _check_crash(rec):
    print(json.dumps(rec, default=str))
    if rec.get("finished_early"):
        pytest.skip("the run finished before the signal arrived")
    assert rec["error"] is None, rec
    assert rec["ok"], rec


def test_cli_sigterm_exits_cleanly_and_resume_finishes(tmp_path):
    rec = cli_crash_and_resume(signal.SIGTERM, tmp_path / "run", total_time=4.0)
    _check_crash(rec)
    assert rec["rc_signal"] == 128 + signal.SIGTERM


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_cli_signal_then_resume(tmp_path, sig):
    _check_crash(cli_crash_and_resume(sig, tmp_path / "run", total_time=4.0))


# --------------------------------------------------------------------------------------
# kernel bugs found by the fuzzing below, as deterministic reproducers (the unmarked ones
# were found in earlier versions of collisions.py and are fixed: regression tests)
# --------------------------------------------------------------------------------------
def test_overdamped_contact_moves_pair_together():
    """St = 0: sphere 0 (V = 1) runs into sphere 1 (V = 0) at t = 0.001 of dt = 0.01.

    Equal spheres with equal and opposite contact forces then move together at the mean
    velocity 0.5: the end positions are 0.001 + 0.5 * 0.009 = 0.0055 and 2.0055, and
    U = V + F_c gives sum U = sum V = 1 (the docstring: "U ... V if St = 0").
    """
    X = np.array([[0.0, 0, 0], [2.001, 0, 0]])
    V = np.array([[1.0, 0, 0], [0.0, 0, 0]])
    res = advance_with_collisions(X, V, V, np.zeros(2, bool), None, 0.01, 0.0)
    np.testing.assert_allclose(res.velocities.sum(axis=0), V.sum(axis=0), atol=1e-12)
    np.testing.assert_allclose(res.positions[:, 0], [0.0055, 2.0055], atol=1e-9)


def test_held_contact_keeps_centre_of_mass_motion():
    """St = 1e-4 << dt: the pair ends in contact, its centre moves at the mean velocity."""
    X = np.array([[0.0, 0, 0], [2.001, 0, 0]])
    V = np.array([[1.0, 0, 0], [0.0, 0, 0]])
    res = advance_with_collisions(X, V, V, np.zeros(2, bool), None, 0.01, 1e-4)
    np.testing.assert_allclose(res.velocities.sum(axis=0), V.sum(axis=0), atol=1e-12)
    centre = res.positions[:, 0].mean()
    free = (X[:, 0] + free_flight(V, V, 0.01, 1e-4)[0][:, 0]).mean()
    assert abs(centre - free) < 1e-6, (centre, free)


def test_contact_network_does_not_depend_on_unwrapped_image():
    X = np.array([[1.97109612, 0.25180801, 0.31020011], [0.49173874, -0.88522387, 1.03315326],
                  [1.68886443, 2.11759399, -0.35552426], [0.87739546, 0.34396073, 2.5642885],
                  [2.47137711, 1.53587008, 1.76102901]])
    U = np.array([[-0.63052612, -0.72645355, 0.28400536], [0.50937065, -0.19988799, 0.46168483],
                  [-1.12805689, -1.66458539, 0.19984372], [-0.54899212, 0.92637719, -0.0624872],
                  [-1.34738105, -0.09045589, -0.81951098]])
    V = np.array([[0.33091973, -0.5735018, 0.01196084], [1.12078894, -0.7015516, -1.31952906],
                  [-2.19328607, 0.48750877, 1.57697743], [1.38643387, -0.90575726, 1.56475327],
                  [-1.63075151, 0.98015467, 1.46234497]])
    cell = np.array([3.0, 4.0, 4.0])
    shift = np.zeros((5, 3))
    shift[4, 2] = 4.0
    a = advance_with_collisions(X, U, V, np.zeros(5, bool), cell, 0.3, 0.0)
    b = advance_with_collisions(X + shift, U, V, np.zeros(5, bool), cell, 0.3, 0.0)
    assert not a.capped and not b.capped
    np.testing.assert_allclose(b.positions - shift, a.positions, atol=1e-9)


SYMMETRY_BUG = ("known limitation: in jammed or deep contact networks at small St the "
                "Gauss-Seidel projection of collisions._gauss_seidel can stop at its budget "
                "(or, on fixed spheres, at its loose tolerance) and the shock-propagation "
                "finisher completes it in an order that follows the sphere labels (stored "
                "reproducer: 4 free spheres in a 2.3 a wide cell, St = 0, dt = 0.3, chords "
                "~2 a long, all in speculative contact: the projection stops at its budget of "
                "4352 and relabelling changes x by 1.6e-3 a)")


def _repro(name):
    from pathlib import Path

    return np.load(Path(__file__).parents[2] / "benchmarks" / "results" / name)


def test_step_is_translation_invariant_stored_reproducer():
    z = _repro("stress_repro_image_dependence.npz")
    X, U, V, f, cell, shift = z["positions"], z["U"], z["V"], z["fixed"], z["cell"], z["shift"]
    dt, stokes = float(z["dt"]), float(z["stokes"])
    a = advance_with_collisions(X, U, V, f, cell, dt, stokes, overlap_tol=TOL)
    b = advance_with_collisions(X + shift, U, V, f, cell, dt, stokes, overlap_tol=TOL)
    assert not a.capped and not b.capped
    np.testing.assert_allclose(b.positions - shift, a.positions, rtol=0, atol=1e-5)
    np.testing.assert_allclose(b.velocities, a.velocities, rtol=0, atol=1e-5)


def test_step_is_permutation_equivariant_stored_reproducer():
    """Touching chains at St = 0.01: simultaneous contacts are ordered by geometry."""
    z = _repro("stress_repro_permutation.npz")
    X, U, V, f = z["positions"], z["U"], z["V"], z["fixed"]
    dt, stokes = float(z["dt"]), float(z["stokes"])
    perm = np.random.default_rng(int(z["seed"])).permutation(len(X))
    a = advance_with_collisions(X, U, V, f, None, dt, stokes, overlap_tol=TOL)
    b = advance_with_collisions(X[perm], U[perm], V[perm], f[perm], None, dt, stokes,
                                overlap_tol=TOL)
    np.testing.assert_allclose(b.positions, a.positions[perm], rtol=0, atol=1e-8)
    np.testing.assert_allclose(b.velocities, a.velocities[perm], rtol=0, atol=1e-8)


@pytest.mark.xfail(strict=True, reason=SYMMETRY_BUG)
def test_step_is_permutation_equivariant_jammed_reproducer():
    z = _repro("stress_repro_permutation_budget.npz")
    X, U, V, f, cell = z["positions"], z["U"], z["V"], z["fixed"], z["cell"]
    dt, stokes, perm = float(z["dt"]), float(z["stokes"]), z["perm"]
    a = advance_with_collisions(X, U, V, f, cell, dt, stokes, overlap_tol=TOL)
    b = advance_with_collisions(X[perm], U[perm], V[perm], f[perm], cell, dt, stokes,
                                overlap_tol=TOL)
    np.testing.assert_allclose(b.positions, a.positions[perm], rtol=0, atol=1e-8)


def test_constraint_does_not_depend_on_unwrapped_image():
    X = np.array([[1.02364325, 1.90092739, 0.57663845], [1.11874738, 1.20071667, -1.29543557]])
    V = np.array([[-0.18890132, -0.01747721, -0.04221904], [0.0213643, 0.02173219, 0.21178388]])
    cell = np.array([2.0, 2.0, 4.0])
    a = advance_with_collisions(X, V, V, np.zeros(2, bool), cell, 0.01, 0.0)
    shift = np.array([[0.0, 0, 0], [0, 0, 4.0]])
    b = advance_with_collisions(X + shift, V, V, np.zeros(2, bool), cell, 0.01, 0.0)
    np.testing.assert_allclose(b.positions - shift, a.positions, atol=1e-9)


def test_overdamped_network_conserves_momentum():
    X = np.array([[1.04644854, 1.19396457, 3.25690296], [0.75160429, 0.22058651, 1.09987747],
                  [2.62973206, 2.24906265, 0.60024905], [2.5327376, 3.86974381, 2.73225929],
                  [0.17860594, 2.49162509, 1.97086592]])
    U = np.array([[2.86121019, -1.36626307, 1.94838382], [-6.84440933, 0.3195981, -2.27945485],
                  [-3.85681543, -4.74841339, 1.57542479], [0.26790112, 0.47917099, 2.52712817],
                  [-2.53825131, -3.70675336, -5.32909615]])
    V = np.array([[-1.00558972, 2.28046863, -0.44827058], [1.92338457, -3.54316114, -1.407364],
                  [-2.29781004, -3.74513343, 5.57842061], [2.55642232, -2.28540166, -2.29805162],
                  [-0.17159056, -4.32616171, 1.3074815]])
    res = advance_with_collisions(X, U, V, np.zeros(5, bool), np.array([4.0, 4.0, 4.0]), 0.3,
                                  0.0)
    assert not res.capped
    np.testing.assert_allclose(res.velocities.sum(axis=0), V.sum(axis=0), rtol=0, atol=1e-10)


def test_touching_chain_is_resolved_without_event_cap():
    X = np.array([[0.7629281048179062, 4.892839677496591, 2.424603050183211],
                  [0.3365994493243398, 5.221306253916655, 4.350830966521238],
                  [-0.162105040483075, 6.525123918916638, 5.783085737251616],
                  [-0.8404352204879979, 6.530833259475079, 3.402290610093027]])
    U = np.array([[-0.1089280498397183, 0.34970186925786345, 0.10751644584878038],
                  [-0.03291489460259258, -0.10732418841482619, 0.15810095135194507],
                  [-0.01060982498585194, -0.18383963868876854, -0.11061777231293941],
                  [-0.01398827876248829, -0.1406318535216028, 0.06091498086076939]])
    d = X[2] - X[1]
    assert abs(np.linalg.norm(d) - 2.0 - 1e-7) < 1e-12 and d @ (U[2] - U[1]) < 0  # premise
    res = advance_with_collisions(X, U, U, np.zeros(4, bool), None, 0.01, math.inf)
    assert not res.capped
    assert res.n_collisions >= 1
    for i, j in itertools.combinations(range(4), 2):  # no touching pair still approaches
        d = res.positions[j] - res.positions[i]
        if np.linalg.norm(d) < 2.0 + 1e-6:
            assert d @ (res.velocities[j] - res.velocities[i]) >= -1e-12, (i, j)


def test_cascade_conserves_momentum_paper_bed_step():
    from pathlib import Path

    path = Path(__file__).parents[2] / "benchmarks/results/stress_repro_momentum_step.npz"
    z = np.load(path)
    X, U, V, f = z["X"], z["U"], z["V"], z["fixed"]
    dt, stokes = float(z["dt"]), float(z["st"])
    res = advance_with_collisions(X, U, V, f, z["cell"], dt, stokes, record=True)
    log = res.event_log
    assert not (f[log["i"]] | f[log["j"]]).any()  # the premise: mobile-mobile events only
    m = ~f
    expect = free_flight(U[m], V[m], dt, stokes)[1].sum(axis=0)
    np.testing.assert_allclose(res.velocities[m].sum(axis=0), expect, rtol=0, atol=1e-10)


# --------------------------------------------------------------------------------------
# fuzzing of the collision and geometry kernels
# --------------------------------------------------------------------------------------
FAST = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                phases=(Phase.explicit, Phase.generate),  # no shrinking in the quick run
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
SLOW = settings(max_examples=400, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

TOL = DOC_OVERLAP_TOL


def _min_image(d, cell):
    return d if cell is None else d - cell * np.rint(d / cell)


def _place(rng, n, cell, touch_gap, p_touch):
    """Random non-overlapping spheres; a fraction touches a previous one at ``touch_gap``."""
    box = np.array(cell) if cell is not None else np.full(3, 2.6 * max(n, 2) ** (1 / 3) + 2)
    pos = []
    for _ in range(50 * n):
        if len(pos) == n:
            break
        if pos and touch_gap is not None and rng.random() < p_touch:
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            x = pos[rng.integers(len(pos))] + (2.0 + touch_gap) * u
        else:
            x = rng.uniform(0, box)
        if pos:
            d = _min_image(np.array(pos) - x, None if cell is None else np.array(cell))
            if (np.linalg.norm(d, axis=1) < 2.0).any():
                continue
        pos.append(x)
    pos = np.array(pos)
    if len(pos) == n and cell is not None and n > 1 and len(find_overlaps(pos, cell, tol=0.0)[0]):
        return None  # a second image closer than the minimum image (cells below 4 a)
    return pos if len(pos) == n else None


ALL_STOKES = (0.0, 0.01, 1.0, 100.0, math.inf)
ALL_GAPS = (None, 1e-3, 1e-7, 1e-10, 0.0)


@st.composite
def configurations(draw, fixed=True, stokes=ALL_STOKES, max_n=7, gaps=ALL_GAPS):
    """Random spheres (a share touching at tiny gaps), velocities, cells, dt and St."""
    n = draw(st.integers(2, max_n))
    periodic = draw(st.booleans())
    cell = tuple(draw(st.floats(2.0, 9.0)) for _ in range(3)) if periodic else None
    touch_gap = draw(st.sampled_from(gaps))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    pos = _place(rng, n, cell, touch_gap, 0.6)
    assume(pos is not None)
    scale = draw(st.sampled_from([0.1, 1.0, 3.0]))
    dt = draw(st.sampled_from([0.01, 0.1, 0.3]))
    U = rng.normal(scale=scale, size=(n, 3))
    V = rng.normal(scale=scale, size=(n, 3))
    fx = (rng.random(n) < 0.3) if fixed and draw(st.booleans()) else np.zeros(n, bool)
    if fx.all():
        fx[0] = False
    U[fx] = 0.0
    V[fx] = 0.0
    St = draw(st.sampled_from(stokes)) if isinstance(stokes, tuple) else stokes
    return dict(positions=pos, U=U, V=V, fixed=fx, cell=None if cell is None else np.array(cell),
                dt=dt, stokes=St)


def _step(c, **kw):
    return advance_with_collisions(c["positions"], c["U"], c["V"], c["fixed"], c["cell"],
                                   c["dt"], c["stokes"], overlap_tol=TOL, **kw)


def check_no_overlap_left(c):
    res = _step(c)
    assert np.isfinite(res.positions).all() and np.isfinite(res.velocities).all()
    assert res.max_overlap <= TOL * (1 + 1e-9), res.max_overlap
    pairs, ov = find_overlaps(res.positions, c["cell"], tol=TOL * (1 + 1e-6))
    assert len(pairs) == 0, (pairs, ov)
    f = c["fixed"]
    assert np.array_equal(res.positions[f], c["positions"][f])
    assert not res.velocities[f].any()


def check_no_event_cap(c):
    """A handful of spheres never needs 64 N + 1000 events in one step (no livelock)."""
    res = _step(c)
    assert not res.capped, (res.n_events, res.n_resolves, res.n_collisions)


def check_ballistic_conservation(c):
    """St = inf: straight paths, elastic exchanges: momentum (no fixed) and energy exact."""
    c = dict(c, stokes=math.inf)
    res = _step(c)
    u0, u1, f = c["U"], res.velocities, c["fixed"]
    scale = np.abs(u0).sum() + 1e-300
    assert abs((u1 ** 2).sum() - (u0 ** 2).sum()) <= 1e-12 * (u0 ** 2).sum() + 1e-300, res
    if not f.any():
        np.testing.assert_allclose(u1.sum(axis=0), u0.sum(axis=0), rtol=0, atol=1e-12 * scale)


def check_momentum_bookkeeping(c):
    """No fixed spheres: sum U_end equals the free-flight prediction (exchanges are pairwise)."""
    c = dict(c, fixed=np.zeros(len(c["U"]), bool))
    res = _step(c)
    if c["stokes"] == 0.0:
        expect = c["V"].sum(axis=0)
    elif math.isinf(c["stokes"]):
        expect = c["U"].sum(axis=0)
    else:
        expect = free_flight(c["U"], c["V"], c["dt"], c["stokes"])[1].sum(axis=0)
    scale = np.abs(c["U"]).sum() + np.abs(c["V"]).sum()
    np.testing.assert_allclose(res.velocities.sum(axis=0), expect, rtol=0, atol=1e-12 * scale)


def _order_tol(c):
    """Agreement expected between two orderings of the same step [a, U0].

    Without fixed spheres a contact network is solved to a tight tolerance ("equal and
    opposite impulses"); networks supported by fixed spheres stop at a loose tolerance
    (collisions._gauss_seidel), so only 1e-5 is asked there.  Returns ``(tol_x, tol_u)``:
    at ``St = 0`` the velocity returned is the chord's, displacement over ``dt``, so it
    carries the position tolerance divided by ``dt``.
    """
    tol = 1e-5 if c["fixed"].any() else 1e-8
    return tol, (tol / c["dt"] if c["stokes"] == 0 else tol)


def check_periodic_images_consistent(c, data_shift):
    """Moving spheres by lattice vectors (or the whole system) moves the result alike."""
    assume(c["cell"] is not None)
    L = c["cell"]
    n = len(c["U"])
    shifts = data_shift["k"][:n] * L
    moved = dict(c, positions=c["positions"] + shifts + data_shift["t"] * L)
    a, b = _step(c), _step(moved)
    tol_x, tol_u = _order_tol(c)
    np.testing.assert_allclose(b.positions - shifts - data_shift["t"] * L, a.positions,
                               rtol=0, atol=tol_x)
    np.testing.assert_allclose(b.velocities, a.velocities, rtol=0, atol=tol_u)
    assert a.n_collisions == b.n_collisions


def check_permutation_equivariant(c, seed):
    n = len(c["U"])
    perm = np.random.default_rng(seed).permutation(n)
    pc = dict(c, positions=c["positions"][perm], U=c["U"][perm], V=c["V"][perm],
              fixed=c["fixed"][perm])
    a, b = _step(c), _step(pc)
    tol_x, tol_u = _order_tol(c)
    np.testing.assert_allclose(b.positions, a.positions[perm], rtol=0, atol=tol_x)
    np.testing.assert_allclose(b.velocities, a.velocities[perm], rtol=0, atol=tol_u)


def brute_force_overlaps(pos, cell, contact=2.0, tol=0.0):
    out = []
    n = len(pos)
    for i, j in itertools.combinations(range(n), 2):
        if cell is None:
            shifts = [np.zeros(3)]
        else:
            m = [int(math.ceil(contact / L)) + 1 for L in cell]
            shifts = [np.array(k) * cell for k in itertools.product(*[range(-q, q + 1) for q in m])]
        for s in shifts:
            r = np.linalg.norm(pos[j] - pos[i] + s)
            if contact - r > tol:
                out.append((i, j, contact - r))
    return sorted(out)


@st.composite
def loose_configurations(draw):
    n = draw(st.integers(1, 7))
    periodic = draw(st.booleans())
    cell = np.array([draw(st.floats(2.0, 9.0)) for _ in range(3)]) if periodic else None
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    box = cell if cell is not None else np.full(3, 8.0)
    pos = rng.uniform(-0.5, 1.5, size=(n, 3)) * box  # unwrapped, overlaps allowed
    return pos, cell


def check_find_overlaps(pos, cell, k):
    pairs, ov = find_overlaps(pos, cell, tol=0.0)
    got = sorted((int(i), int(j), float(o)) for (i, j), o in zip(pairs, ov))
    want = brute_force_overlaps(pos, cell)
    assert [g[:2] for g in got] == [w[:2] for w in want]
    np.testing.assert_allclose([g[2] for g in got], [w[2] for w in want], atol=1e-12)
    if cell is not None:  # lattice shifts of single spheres change nothing
        moved = pos + k[:len(pos)] * cell
        p2, o2 = find_overlaps(moved, cell, tol=0.0)
        got2 = sorted((int(i), int(j), float(o)) for (i, j), o in zip(p2, o2))
        assert [g[:2] for g in got2] == [g[:2] for g in got]
        np.testing.assert_allclose([g[2] for g in got2], [g[2] for g in got], atol=1e-9)


def check_relax_overlaps(pos, cell):
    """The documented remedy separates every pair it may move (cells >= 4 a, dilute)."""
    from ase_fluidbed.scenes import relax_overlaps

    n = len(pos)
    fixed = np.zeros(n, bool)
    fixed[: n // 3] = True
    assume(cell is None or (cell >= 4.0).all())  # thinner cells: see the report
    assume(cell is None or n * 4.19 / np.prod(cell) <= 0.2)
    assume(len(find_overlaps(pos[fixed], cell, tol=0.0)[0]) == 0)  # fixed spheres may not
    out = relax_overlaps(pos, cell, fixed)
    assert np.array_equal(out[fixed], pos[fixed])
    pairs, ov = find_overlaps(out, cell, tol=1e-9)
    assert len(pairs) == 0, (pairs, ov)


shift_data = st.fixed_dictionaries({
    "k": st.lists(st.lists(st.integers(-3, 3), min_size=3, max_size=3), min_size=12,
                  max_size=12).map(np.array),
    "t": st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).map(np.array)})
lattice_k = st.lists(st.lists(st.integers(-2, 2), min_size=3, max_size=3), min_size=12,
                     max_size=12).map(np.array)


@FAST
@given(configurations())
def test_fuzz_no_overlap_left(c):
    check_no_overlap_left(c)


@FAST
@given(configurations())
def test_fuzz_no_event_cap(c):
    check_no_event_cap(c)


@FAST
@given(configurations(stokes=math.inf))
def test_fuzz_ballistic_energy_and_momentum(c):
    check_ballistic_conservation(c)


@FAST
@given(configurations(fixed=False))
def test_fuzz_momentum_bookkeeping(c):
    check_momentum_bookkeeping(c)


# The quick subset of the permutation property keeps to St >= 1 without touching starts:
# at small St with touching spheres the kernel's network solve can stop unconverged (see
# SYMMETRY_BUG), which the stored reproducer pins (a strict xfail).  Periodic images
# and translations are checked over every St and gap.
QUICK_SYMMETRY = dict(stokes=(1.0, 100.0, math.inf), gaps=(None, 1e-3))


@FAST
@given(configurations(), shift_data)
def test_fuzz_periodic_images_consistent(c, s):
    check_periodic_images_consistent(c, s)


@FAST
@given(configurations(**QUICK_SYMMETRY), st.integers(0, 1000))
def test_fuzz_permutation_equivariant(c, seed):
    check_permutation_equivariant(c, seed)


@FAST
@given(loose_configurations(), lattice_k)
def test_fuzz_find_overlaps_matches_brute_force(pc, k):
    check_find_overlaps(*pc, k)


@FAST
@given(loose_configurations())
def test_fuzz_relax_overlaps_separates(pc):
    check_relax_overlaps(*pc)


@pytest.mark.slow
@SLOW
@given(configurations(max_n=12))
def test_fuzz_no_overlap_left_slow(c):
    check_no_overlap_left(c)


@pytest.mark.slow
@SLOW
@given(configurations(max_n=12))
def test_fuzz_no_event_cap_slow(c):
    check_no_event_cap(c)


@pytest.mark.slow
@SLOW
@given(configurations(stokes=math.inf, max_n=12))
def test_fuzz_ballistic_energy_and_momentum_slow(c):
    check_ballistic_conservation(c)


@pytest.mark.slow
@SLOW
@given(configurations(fixed=False, max_n=12))
def test_fuzz_momentum_bookkeeping_slow(c):
    check_momentum_bookkeeping(c)


@pytest.mark.slow
@SLOW
@given(configurations(max_n=12), shift_data)
def test_fuzz_periodic_images_consistent_slow(c, s):
    check_periodic_images_consistent(c, s)


@pytest.mark.slow
@SLOW
@given(configurations(max_n=12, **QUICK_SYMMETRY), st.integers(0, 1000))
def test_fuzz_permutation_equivariant_slow(c, seed):
    """The quick property's domain with more and larger examples, strict.

    Not over every St and gap: there a network projection can stop unconverged and
    relabelling then moves spheres by up to ~1e-3 a (SYMMETRY_BUG).  That limitation is
    pinned by the strict xfail of its stored reproducer; this test used to cover it with
    a non-strict xfail, which passed whatever the kernel did.
    """
    check_permutation_equivariant(c, seed)


@pytest.mark.slow
@SLOW
@given(loose_configurations(), lattice_k)
def test_fuzz_find_overlaps_matches_brute_force_slow(pc, k):
    check_find_overlaps(*pc, k)


@pytest.mark.slow
@SLOW
@given(loose_configurations())
def test_fuzz_relax_overlaps_separates_slow(pc):
    check_relax_overlaps(*pc)


def test_dense_bed_with_load_along_gravity_is_not_capped():
    """A dense paper bed at St = 0.1 whose mean V points up (+0.034 U0), away from the
    distributor: ordered by the mean V the network projection fought itself and hit the
    event cap (18024 events); ordered along gravity the step needs no event at all."""
    z = _repro("stress_repro_dense_bed_load.npz")
    X, U, V, f, cell = z["positions"], z["U"], z["V"], z["fixed"], z["cell"]
    assert V[~f].mean(axis=0)[2] > 0
    r = advance_with_collisions(X, U, V, f, cell, float(z["dt"]), float(z["stokes"]),
                                overlap_tol=TOL, load_direction=(0.0, 0.0, -1.0))
    assert not r.capped and not r.projected
    assert r.n_events < 100
    assert r.max_overlap <= TOL


def test_load_direction_is_validated_and_taken_from_gravity():
    from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
    from ase_fluidbed.scenes import paper_bed

    X = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    for bad in ((0, 0, 0), (0, np.nan, 1), (1, 2)):
        with pytest.raises(ValueError, match="load_direction"):
            advance_with_collisions(X, np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2, bool),
                                    None, 0.1, 1.0, load_direction=bad)
    atoms = paper_bed()
    atoms.calc = StokesianCalculator(flow=0.3, tol=1e-4)
    assert EffectiveStokesDynamics(atoms, 0.05, 1.0).load_direction.tolist() == [0, 0, -1]
    assert EffectiveStokesDynamics(atoms, 0.05, 1.0, load_direction=None).load_direction is None
    atoms.calc = StokesianCalculator(flow=0.3, tol=1e-4, gravity=2.0)
    assert EffectiveStokesDynamics(atoms, 0.05, 1.0).load_direction.tolist() == [0, 0, 1]
    with pytest.raises(ValueError, match="load_direction"):
        EffectiveStokesDynamics(atoms, 0.05, 1.0, load_direction="down")
