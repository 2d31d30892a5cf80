"""Tests of :mod:`ase_fluidbed.collisions` (hard-sphere contacts of eq. (1), Appendix A).

Layers: analytic free flight -> two-body collisions against closed-form contact times ->
fixed spheres, periodic images, Newton's cradle -> hypothesis properties against a
brute-force two-body reference (momentum, energy, no overlap, lattice translations) ->
a dense settled bed over many steps.  Non-trivial numbers (St = 0.731, speeds 1.3 and
-0.4, ...) keep a missing factor from hiding behind 1.
"""
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ase_fluidbed.collisions import (EVENT_EXCHANGE, advance_with_collisions, find_overlaps,
                                     free_flight)

PAPER_CELL = np.array([34.0, 2.0, 100.0])
TOL = 1e-9  # the documented default overlap tolerance [a]
# round-off of a few operations on O(1)..O(100) coordinates and speeds
EXACT = 1e-13

PROPS = settings(max_examples=60, derandomize=True, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow])


def step(X, U, V=None, fixed=None, cell=None, dt=1.0, stokes=math.inf, **kw):
    X = np.asarray(X, float)
    U = np.asarray(U, float)
    V = U.copy() if V is None else np.asarray(V, float)
    fixed = np.zeros(len(X), bool) if fixed is None else np.asarray(fixed, bool)
    return advance_with_collisions(X, U, V, fixed, cell, dt, stokes, **kw)


def kinetic(U):
    return 0.5 * np.sum(U * U)


# --------------------------------------------------------------------------------------
# free flight (eq. (1) with F_c = 0)
# --------------------------------------------------------------------------------------
def test_free_flight_relaxes_to_terminal_velocity():
    U0 = np.array([[0.3, -1.2, 2.5]])
    V = np.array([[-0.4, 0.1, -1.1]])
    St = 0.731
    for t in (0.0, 0.05, St, 3.0, 40.0):
        d, u = free_flight(U0, V, t, St)
        np.testing.assert_allclose(u, V + (U0 - V) * math.exp(-t / St), rtol=0, atol=EXACT)
        np.testing.assert_allclose(d, V * t + St * (U0 - V) * (1 - math.exp(-t / St)),
                                   rtol=0, atol=EXACT)
    # e-folding time St
    _, u = free_flight(U0, V, St, St)
    np.testing.assert_allclose(u - V, (U0 - V) / math.e, rtol=1e-14)


def test_free_flight_limits():
    U0 = np.array([[0.3, -1.2, 2.5], [1.0, 2.0, 3.0]])
    V = np.array([[-0.4, 0.1, -1.1], [0.0, 0.0, -1.0]])
    d, u = free_flight(U0, V, 0.7, 0.0)  # overdamped: U = V at once
    np.testing.assert_array_equal(u, V)
    np.testing.assert_array_equal(d, V * 0.7)
    d, u = free_flight(U0, V, 0.7, math.inf)  # ballistic
    np.testing.assert_array_equal(u, U0)
    np.testing.assert_array_equal(d, U0 * 0.7)
    # t / St from 1e-3 to 1e3 and far beyond: finite, and no cancellation for t << St
    for r in np.logspace(-3, 3, 13).tolist() + [1e300]:
        d, u = free_flight(U0, V, 1.0, 1.0 / r)
        assert np.isfinite(d).all() and np.isfinite(u).all()
    t, St = 1e-9, 1.0
    d, _ = free_flight(U0, V, t, St)
    np.testing.assert_allclose(d, U0 * t - (U0 - V) * t * t / (2 * St), rtol=1e-15)
    d, u = free_flight(U0, V, 1.0, 1e-300)  # t/St overflows to inf: d = V t + St (U0 - V)
    np.testing.assert_allclose(d, V, rtol=1e-15, atol=1e-299)
    np.testing.assert_array_equal(u, V)


def test_lone_sphere_step_is_exactly_free_flight():
    X = np.array([[1.0, 2.0, 3.0]])
    U0 = np.array([[0.3, -1.2, 2.5]])
    V = np.array([[-0.4, 0.1, -1.1]])
    for St in (0.0, 0.731, math.inf):
        res = advance_with_collisions(X, U0, V, [False], None, 0.37, St)
        d, u = free_flight(U0, V, 0.37, St)
        np.testing.assert_array_equal(res.positions, X + d)
        np.testing.assert_array_equal(res.velocities, u)
        assert res.n_collisions == 0 and res.n_events == 0 and res.max_overlap == 0.0


def test_lone_sphere_touching_its_own_image_in_the_thin_cell():
    """Ly = 2 = contact: every sphere touches its own image, which must be ignored."""
    X = np.array([[5.0, 1.0, 7.0]])
    U0 = np.array([[0.3, 0.0, -0.8]])
    V = np.array([[0.0, 0.0, -1.0]])
    res = advance_with_collisions(X, U0, V, [False], PAPER_CELL, 0.2, 0.731)
    d, u = free_flight(U0, V, 0.2, 0.731)
    np.testing.assert_array_equal(res.positions, X + d)
    np.testing.assert_array_equal(res.velocities, u)
    assert res.n_events == 0 and res.max_overlap == 0.0
    pairs, _ = find_overlaps(X, PAPER_CELL, tol=-0.0)
    assert len(pairs) == 0


@pytest.mark.parametrize("bad, match", [
    (dict(X=np.zeros((2, 2))), "positions must have shape"),
    (dict(U=np.zeros((3, 3))), "U must have shape"),
    (dict(fixed=[False]), "fixed must have shape"),
    (dict(U=np.array([[0.0, 0, np.inf], [0, 0, 0]])), "U contains non-finite"),
    (dict(dt=0.0), "dt must be"),
    (dict(dt=np.nan), "dt must be"),
    (dict(stokes=-1e-12), r"stokes \(St\) must be >= 0"),
    (dict(stokes=np.nan), r"stokes \(St\) must be >= 0"),
    (dict(cell=(34.0, 1.9, 100.0)), ">= contact"),
    (dict(cell=(34.0, 2.0)), "cell must be None or"),
    (dict(overlap_tol=0.0), "overlap_tol"),
    (dict(max_events=-1), "max_events"),
])
def test_bad_input_is_refused(bad, match):
    args = dict(X=np.array([[0.0, 1.0, 0], [3.0, 1.0, 0]]), U=np.zeros((2, 3)),
                V=np.zeros((2, 3)), fixed=[False, False], cell=None, dt=0.1, stokes=1.0)
    kw = {}
    for k, v in bad.items():
        if k in args:
            args[k] = v
        else:
            kw[k] = v
    with pytest.raises(ValueError, match=match):
        advance_with_collisions(args["X"], args["U"], args["V"], args["fixed"], args["cell"],
                                args["dt"], args["stokes"], **kw)


def test_chords_spanning_many_images_are_refused():
    x = np.array([[5, 1.0, 1], [5, 1.0, 5], [8, 1.0, 9.0]])
    v = np.array([[0, 0, 0], [0, 0, 1e4], [0, 0, 1.3e4]])
    with pytest.raises(ValueError, match="reduce dt"):
        advance_with_collisions(x, np.zeros((3, 3)), v, [True, False, False],
                                (12.0, 2.0, 20.0), 0.1, 0.1)


# --------------------------------------------------------------------------------------
# two-body collisions (Appendix A: elastic momentum exchange at contact)
# --------------------------------------------------------------------------------------
def test_head_on_collision_time_and_exchange():
    X = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    U = np.array([[1.3, 0, 0], [-0.4, 0, 0]])
    res = step(X, U, dt=1.0, record=True)
    tc = (3.0 - 2.0) / 1.7  # straight lines: gap 1 closed at the relative speed 1.7
    log = res.event_log
    assert len(log) == 1 and log["kind"][0] == EVENT_EXCHANGE
    assert abs(log["time"][0] - tc) < EXACT
    np.testing.assert_allclose(res.velocities, U[::-1], rtol=0, atol=EXACT)  # exchanged
    expect = np.array([[1.3 * tc - 0.4 * (1 - tc), 0, 0], [3.0 - 0.4 * tc + 1.3 * (1 - tc), 0, 0]])
    np.testing.assert_allclose(res.positions, expect, rtol=0, atol=EXACT)
    np.testing.assert_allclose(res.velocities.sum(0), U.sum(0), rtol=0, atol=EXACT)
    assert abs(kinetic(res.velocities) - kinetic(U)) < EXACT
    assert not res.projected  # resolved at its time of impact, not by the overlap push


def test_oblique_collision_exchanges_normal_keeps_tangential():
    b = 1.234  # impact parameter
    X = np.array([[0.0, 0, 0], [5.0, b, 0.0]])
    U = np.array([[1.1, 0, 0], [0.0, 0, 0]])
    res = step(X, U, dt=5.0, record=True)
    # contact when |(5 - 1.1 t, b)| = 2
    tc = (5.0 - math.sqrt(4.0 - b * b)) / 1.1
    assert abs(res.event_log["time"][0] - tc) < EXACT
    n = np.array([math.sqrt(4 - b * b), b, 0]) / 2.0
    g = n @ (U[0] - U[1])
    np.testing.assert_allclose(res.velocities[0], U[0] - g * n, atol=EXACT)
    np.testing.assert_allclose(res.velocities[1], U[1] + g * n, atol=EXACT)
    for k in range(2):  # tangential components untouched
        t = res.velocities[k] - (res.velocities[k] @ n) * n
        t0 = U[k] - (U[k] @ n) * n
        np.testing.assert_allclose(t, t0, atol=EXACT)
    np.testing.assert_allclose(res.velocities.sum(0), U.sum(0), atol=EXACT)
    assert abs(kinetic(res.velocities) - kinetic(U)) < EXACT
    xc = X + U * tc
    np.testing.assert_allclose(res.positions, xc + res.velocities * (5.0 - tc), atol=1e-12)
    assert not res.projected


def test_collision_with_relaxation_conserves_pair_momentum():
    """Finite St: the exchange conserves momentum; between contacts U relaxes to V."""
    X = np.array([[0.0, 0, 0], [2.5, 0.3, 0]])
    U = np.array([[1.3, 0, 0], [-0.4, 0, 0]])
    V = np.array([[0.2, 0, 0], [-0.2, 0, 0]])
    St, dt = 0.731, 0.9
    res = step(X, U, V, dt=dt, stokes=St)
    assert res.n_collisions == 1
    # momentum relaxes like free flight (the exchange adds nothing)
    expect = (V + (U - V) * math.exp(-dt / St)).sum(0)
    np.testing.assert_allclose(res.velocities.sum(0), expect, rtol=0, atol=EXACT)
    assert res.max_overlap <= TOL and not res.projected


def test_mobile_sphere_reflects_off_fixed_sphere():
    X = np.array([[0.0, 0, 0], [4.0, 0.9, 0.4]])
    U = np.array([[0.0, 0, 0], [-1.7, 0.1, 0.0]])
    res = step(X, U, fixed=[True, False], dt=2.0, record=True)
    np.testing.assert_array_equal(res.positions[0], X[0])
    np.testing.assert_array_equal(res.velocities[0], 0.0)
    tc = res.event_log["time"][0]
    xc = X[1] + U[1] * tc
    assert abs(np.linalg.norm(xc - X[0]) - 2.0) < 1e-12
    n = (X[0] - xc) / 2.0  # from the mobile sphere to the fixed one
    np.testing.assert_allclose(res.velocities[1], U[1] - 2 * (n @ U[1]) * n, atol=EXACT)
    assert abs(kinetic(res.velocities) - kinetic(U)) < EXACT
    assert not res.projected


def test_fixed_sphere_ignores_its_U_and_V():
    X = np.array([[0.0, 0, 0], [10.0, 0, 0]])
    U = np.array([[5.0, 5, 5], [0, 0, 0]])
    res = step(X, U, fixed=[True, False], dt=0.5)
    np.testing.assert_array_equal(res.positions[0], X[0])
    np.testing.assert_array_equal(res.velocities[0], 0.0)


# --------------------------------------------------------------------------------------
# periodic images
# --------------------------------------------------------------------------------------
def test_collision_across_the_periodic_boundary_keeps_unwrapped_positions():
    cell = np.array([10.0, 10.0, 10.0])
    X = np.array([[0.5, 5.0, 5.0], [7.9, 5.0, 5.0]])  # image of 1 at -2.1: gap 0.6 across x = 0
    U = np.array([[-0.5, 0, 0], [0.5, 0, 0]])
    res = step(X, U, cell=cell, dt=1.0, record=True)
    assert abs(res.event_log["time"][0] - 0.6 / 1.0) < EXACT
    np.testing.assert_allclose(res.velocities, U[::-1], atol=EXACT)
    # unwrapped: sphere 0 went left to 0.2 then back; nothing folded into [0, L)
    np.testing.assert_allclose(res.positions[:, 0], [0.5 - 0.3 + 0.2, 7.9 + 0.3 - 0.2],
                               atol=EXACT)
    # the same with sphere 1 named by another image
    X2 = X.copy()
    X2[1, 0] -= 3 * cell[0]
    res2 = step(X2, U, cell=cell, dt=1.0)
    np.testing.assert_allclose(res2.positions - (X2 - X), res.positions, atol=1e-12)
    assert not res.projected and not res2.projected


def test_thin_cell_contact_with_a_neighbours_image():
    """(34, 2, 100): sphere 1 is reached through its image in y, not directly."""
    X = np.array([[10.0, 0.2, 50.0], [12.5, 1.7, 50.0]])  # dy = 1.5, image at dy = -0.5
    U = np.array([[1.0, 0, 0], [0.0, 0, 0]])
    res = step(X, U, cell=PAPER_CELL, dt=2.0, record=True)
    tc = 2.5 - math.sqrt(4.0 - 0.25)
    assert abs(res.event_log["time"][0] - tc) < EXACT
    n = np.array([math.sqrt(4.0 - 0.25), -0.5, 0]) / 2.0
    g = n @ U[0]
    np.testing.assert_allclose(res.velocities[0], U[0] - g * n, atol=EXACT)
    np.testing.assert_allclose(res.velocities[1], g * n, atol=EXACT)
    assert not res.projected


def test_thin_cell_two_images_in_reach_at_once():
    """dy = 1: both y-images of sphere 1 are hit at the same time."""
    X = np.array([[10.0, 0.5, 50.0], [13.0, 1.5, 50.0]])
    U = np.array([[1.0, 0, 0], [0.0, 0, 0]])
    res = step(X, U, cell=PAPER_CELL, dt=2.0)
    assert res.n_collisions >= 1 and not res.projected
    np.testing.assert_allclose(res.velocities.sum(0), U.sum(0), atol=EXACT)
    assert abs(kinetic(res.velocities) - kinetic(U)) < EXACT
    pairs, ov = find_overlaps(res.positions, PAPER_CELL, tol=TOL)
    assert len(pairs) == 0
    # ... and nothing approaches either image any more
    for dy in (1.0, -1.0):
        d = res.positions[1] + [0, dy - 1.0, 0] - res.positions[0]
        d[1] = dy
        assert d @ (res.velocities[1] - res.velocities[0]) >= -EXACT


def test_planar_configuration_stays_planar_in_thin_cell():
    rng = np.random.default_rng(7)
    X = np.array([[x, 1.0, z] for x in np.arange(1.0, 33.0, 2.6) for z in (5.0, 8.0)])
    X[:, 0] += rng.uniform(-0.2, 0.2, len(X))
    U = rng.normal(size=X.shape)
    U[:, 1] = 0.0
    res = step(X, U, U * 0.5, cell=PAPER_CELL, dt=1.5, stokes=0.731)
    assert res.n_collisions > 0 and not res.projected
    np.testing.assert_array_equal(res.positions[:, 1], X[:, 1])
    np.testing.assert_array_equal(res.velocities[:, 1], 0.0)


# --------------------------------------------------------------------------------------
# simultaneous contacts
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("gap", [1.0, 0.0])
def test_newtons_cradle(gap):
    """A line of 5 touching spheres is hit at one end: only the far end sphere leaves."""
    X = np.array([[-2.0 - gap, 0, 0]] + [[2.0 * k, 0, 0] for k in range(5)])
    U = np.zeros_like(X)
    U[0, 0] = 1.0
    dt = 3.0
    res = step(X, U, dt=dt)
    expect_u = np.zeros_like(U)
    expect_u[-1, 0] = 1.0
    np.testing.assert_allclose(res.velocities, expect_u, atol=EXACT)
    moved = np.zeros((5, 3))
    moved[0, 0] = gap  # the hitter stops where it meets the line
    np.testing.assert_allclose(res.positions[:-1], X[:-1] + moved, atol=EXACT)
    np.testing.assert_allclose(res.positions[-1], [8.0 + dt - gap, 0, 0], atol=EXACT)
    assert res.max_overlap <= TOL and not res.projected


def test_resting_sphere_in_a_pocket_does_not_stall():
    """V presses a sphere at rest into two fixed ones: held there, not an endless loop."""
    X = np.array([[0.0, 0, 0], [3.4, 0, 0], [1.7, 0, math.sqrt(4 - 1.7**2)]])
    V = np.array([[0, 0, 0], [0, 0, 0], [0.0, 0, -1.0]])
    U = np.zeros((3, 3))
    for St in (0.0, 0.05, 0.731):
        x, u = X, U
        for _ in range(20):
            res = step(x, u, V, fixed=[True, True, False], dt=0.1, stokes=St)
            assert not res.capped and res.n_events < 50
            assert res.max_overlap <= TOL and not res.projected
            x, u = res.positions, res.velocities
        np.testing.assert_allclose(x, X, atol=1e-9)
        # held: no velocity into the supports left (chattering limit), nothing else
        np.testing.assert_allclose(u[2], 0.0, atol=1e-8)


MIRROR_Z = np.array([1.0, 1.0, -1.0])


def _column(n, side):
    """A fixed sphere with ``n`` mobile ones stacked in contact on ``side`` (+1 above,
    -1 below), driven against it along z (0.7) and a little sideways (not a 1D problem)."""
    X = np.array([[0.0, 0.0, 2.0 * side * k] for k in range(n + 1)])
    fixed = np.zeros(n + 1, bool)
    fixed[0] = True
    V = np.zeros_like(X)
    V[1:, 2] = -0.7 * side
    V[1:, 0] = 0.01 * np.arange(1, n + 1)
    return X, V, fixed


def test_column_hanging_from_a_fixed_sphere_resolves_as_its_mirror_image():
    """Spheres pressed *up* against a fixed one (carried by the flow to the top of a
    periodic cell, under the distributor's image) are the mirror image of a pile
    resting on it: the constraint weights are ordered away from the support on either
    side, so the same events, positions and held velocities come out mirrored (the
    weights along gravity alone ordered the hanging column upside down: thousands of
    events, the drive unresolved, |U_z| = 0.7 left)."""
    runs = {}
    for side in (1, -1):
        X, V, fixed = _column(6, side)
        x, u, events = X, np.zeros_like(X), 0
        for _ in range(20):
            res = step(x, u, V, fixed=fixed, dt=0.1, stokes=0.05, load_direction=(0, 0, -1.0))
            assert not res.capped and not res.projected and res.max_overlap <= TOL
            x, u, events = res.positions, res.velocities, events + res.n_events
        runs[side] = x, u, events
    (xr, ur, er), (xh, uh, eh) = runs[1], runs[-1]
    assert eh == er
    np.testing.assert_allclose(xh * MIRROR_Z, xr, atol=1e-12)
    np.testing.assert_allclose(uh * MIRROR_Z, ur, atol=1e-12)
    # held against the support: the column neither sinks into it nor leaves it
    gaps = np.linalg.norm(np.diff(xh, axis=0), axis=1) - 2.0
    assert gaps.min() >= -TOL and gaps.max() < 1e-5
    assert np.all(np.diff(xh[:, 2]) < -1.9)
    assert np.abs(uh[1:, 2]).max() < 1e-3


def test_dense_bed_mirrored_onto_the_underside_of_its_support():
    """The stored dense bed (St = 0.1, 266 spheres on the distributor) mirrored in z, with
    the load still along gravity: the bed now hangs from the distributor and each step
    must be the mirror image of the resting bed's (it capped at 18k events before)."""
    z = np.load(Path(__file__).resolve().parents[1]
                / "benchmarks/results/collision_inputs_dense_St0.1_t810.npz")
    f = np.asarray(z["f"], bool)
    for k in range(2):
        X, U, V = z["X"][k], z["U"][k], z["V"][k]
        kw = dict(fixed=f, cell=z["L"], dt=float(z["dt"]), stokes=float(z["st"]),
                  load_direction=(0, 0, -1.0))
        a = step(X, U, V, **kw)
        b = step(X * MIRROR_Z, U * MIRROR_Z, V * MIRROR_Z, **kw)
        assert not b.capped and not b.projected and b.n_events == a.n_events
        np.testing.assert_allclose(b.positions * MIRROR_Z, a.positions, atol=1e-9)
        np.testing.assert_allclose(b.velocities * MIRROR_Z, a.velocities, atol=1e-8)


def test_spheres_at_the_top_of_the_cell_press_up_against_the_distributor():
    """The stored step of the sweep point u = 0.6, St = 0.1 at t = 1099 a/U0: 34 spheres
    carried up to the top of the z-periodic cell touch the distributor's image from below.
    The step resolves in a few events (it hit the 18k-event cap, minutes per step), and
    no sphere is left approaching a fixed one it touches."""
    z = np.load(Path(__file__).resolve().parents[1] / "benchmarks/results/"
                "collision_inputs_under_distributor_u0.6_St0.1.npz")
    f = np.asarray(z["fixed"], bool)
    res = step(z["X"], z["U"], z["V"], fixed=f, cell=z["cell"], dt=float(z["dt"]),
               stokes=float(z["stokes"]), overlap_tol=float(z["overlap_tol"]),
               load_direction=z["load"])
    assert not res.capped and not res.projected and res.n_events < 200
    assert res.max_overlap <= float(z["overlap_tol"])
    L = z["cell"]
    touching_fixed = 0
    for i in np.flatnonzero(f):  # every sphere shares y = 0: the minimum image is the one
        d = res.positions[~f] - res.positions[i]
        d -= L * np.rint(d / L)
        r = np.linalg.norm(d, axis=1)
        near = r < 2.0 + 1e-6
        touching_fixed += near.sum()
        approach = np.einsum("kc,kc->k", res.velocities[~f][near], d[near] / r[near, None])
        assert np.all(approach > -1e-6)
    assert touching_fixed > 0, "the case must keep spheres in contact with the distributor"


def test_event_cap_falls_back_to_the_overlap_projection():
    X = np.array([[0.0, 0, 0], [2.5, 0, 0]])
    U = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    res = step(X, U, dt=1.0, max_events=0)
    assert res.capped and res.projected and res.n_events == 0
    assert res.max_overlap <= TOL


def test_overdamped_pair_moves_together():
    """St = 0: equal and opposite contact forces, the pair keeps the mean velocity."""
    X = np.array([[0.0, 0, 0], [2.001, 0, 0]])
    V = np.array([[1.0, 0, 0], [0.0, 0, 0]])
    res = step(X, V, V, dt=0.01, stokes=0.0)
    np.testing.assert_allclose(res.velocities.sum(0), V.sum(0), atol=EXACT)
    np.testing.assert_allclose(res.positions[:, 0], [0.0055, 2.0055], atol=1e-9)
    assert not res.projected


# --------------------------------------------------------------------------------------
# properties against a brute-force two-body reference
# --------------------------------------------------------------------------------------
def reference_two_body(X, U, cell, dt):
    """Ballistic pair with every image, exchanges at each contact (slow and simple)."""
    X = np.array(X, float)
    U = np.array(U, float)
    t = 0.0
    shifts = [np.zeros(3)]
    if cell is not None:
        r = range(-3, 4)
        shifts = [np.array([a, b, c]) * cell for a in r for b in r for c in r]
    for _ in range(20):
        best, sbest = np.inf, None
        w = U[1] - U[0]
        for s in shifts:
            d = X[1] + s - X[0]
            b = d @ w
            if b >= 0:
                continue
            a = w @ w
            c = d @ d - 4.0
            disc = b * b - a * c
            if disc <= 0:
                continue
            tc = c / (-b + math.sqrt(disc))
            if tc < best and t + tc < dt:
                best, sbest = tc, s
        if sbest is None:
            break
        X = X + U * best
        t += best
        n = X[1] + sbest - X[0]
        n /= np.linalg.norm(n)
        g = n @ (U[0] - U[1])
        U = U - np.outer([1, -1], g * n)
    return X + U * (dt - t), U


@st.composite
def approaches(draw):
    periodic = draw(st.booleans())
    if periodic:
        cell = np.array([draw(st.floats(2.0, 9.0)) for _ in range(3)])
    else:
        cell = None
    d = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(3)])
    d = d / max(np.linalg.norm(d), 1e-3)
    gap = draw(st.floats(0.01, 1.5))
    X0 = np.array([draw(st.floats(-5, 5)) for _ in range(3)])
    X = np.array([X0, X0 + (2.0 + gap) * d])
    U = np.array([[draw(st.floats(-2, 2)) for _ in range(3)] for _ in range(2)])
    U[0] += 1.5 * d  # mostly approaching
    return X, U, cell


def _nearest_image_gap(X, cell):
    d = X[1] - X[0]
    if cell is not None:
        d = d - cell * np.round(d / cell)
    return np.linalg.norm(d) - 2.0


@PROPS
@given(approaches())
def test_property_two_body_matches_brute_force(case):
    X, U, cell = case
    if _nearest_image_gap(X, cell) < 1e-3:  # start well separated from every image
        return
    dt = 1.0
    res = step(X, U, cell=cell, dt=dt)
    Xr, Ur = reference_two_body(X, U, cell, dt)
    np.testing.assert_allclose(res.velocities.sum(0), U.sum(0), rtol=0, atol=1e-12)
    assert abs(kinetic(res.velocities) - kinetic(U)) <= 1e-12 * (1 + kinetic(U))
    assert res.max_overlap <= TOL and not res.capped and not res.projected
    np.testing.assert_allclose(res.positions, Xr, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.velocities, Ur, rtol=0, atol=1e-9)


@st.composite
def clouds(draw):
    """Loose random spheres, random velocities and terminal velocities, random cell."""
    n = draw(st.integers(3, 9))
    cell = np.array([draw(st.floats(4.0, 9.0)) for _ in range(3)])
    seed = draw(st.integers(0, 2**31))
    rng = np.random.default_rng(seed)
    X = []
    while len(X) < n:
        x = rng.uniform(0, 1, 3) * cell
        ok = all(_nearest_image_gap(np.array([x, y]), cell) > 0.05 for y in X)
        if ok:
            X.append(x)
        if len(X) < n and rng.random() < 0.02:
            break
    X = np.array(X)
    U = rng.normal(0, 1.0, X.shape)
    V = rng.normal(0, 0.5, X.shape)
    fixed = rng.random(len(X)) < 0.2
    stokes = draw(st.sampled_from([0.0, 0.05, 0.731, math.inf]))
    return X, U, V, fixed, cell, stokes


@PROPS
@given(clouds(), st.integers(-2, 2), st.integers(-2, 2), st.integers(-2, 2))
def test_property_no_overlap_and_lattice_translations(case, a, b, c):
    X, U, V, fixed, cell, stokes = case
    dt = 0.4
    res = advance_with_collisions(X, U, V, fixed, cell, dt, stokes)
    assert res.max_overlap <= TOL
    pairs, ov = find_overlaps(res.positions, cell, tol=TOL)
    assert len(pairs) == 0, ov
    assert np.isfinite(res.velocities).all()
    np.testing.assert_array_equal(res.positions[fixed], X[fixed])
    # the whole system translated by a lattice vector
    shift = np.array([a, b, c]) * cell
    res2 = advance_with_collisions(X + shift, U, V, fixed, cell, dt, stokes)
    np.testing.assert_allclose(res2.positions - shift, res.positions, rtol=0, atol=1e-8)
    np.testing.assert_allclose(res2.velocities, res.velocities, rtol=0, atol=1e-8)
    # one sphere named by another image
    X3 = X.copy()
    X3[0] += shift
    res3 = advance_with_collisions(X3, U, V, fixed, cell, dt, stokes)
    back = res3.positions.copy()
    back[0] -= shift
    np.testing.assert_allclose(back, res.positions, rtol=0, atol=1e-8)


@PROPS
@given(clouds())
def test_property_mobile_collisions_conserve_momentum(case):
    """Without fixed spheres sum U relaxes exactly like free flight (eq. (1) is linear)."""
    X, U, V, fixed, cell, stokes = case
    fixed = np.zeros(len(X), bool)
    dt = 0.4
    res = advance_with_collisions(X, U, V, fixed, cell, dt, stokes)
    _, u_free = free_flight(U, V, dt, stokes)
    if stokes > 0:
        np.testing.assert_allclose(res.velocities.sum(0), u_free.sum(0), rtol=0, atol=1e-10)
    if math.isinf(stokes):
        assert abs(kinetic(res.velocities) - kinetic(U)) <= 1e-10 * (1 + kinetic(U))


def test_find_overlaps_matches_brute_force_images():
    rng = np.random.default_rng(3)
    cell = np.array([4.5, 2.0, 5.5])
    X = rng.uniform(0, 1, (12, 3)) * cell + rng.integers(-2, 3, (12, 3)) * cell
    pairs, ov, sh = find_overlaps(X, cell, return_shifts=True)
    got = {(int(i), int(j), tuple(np.round(s / cell).astype(int))): o
           for (i, j), o, s in zip(pairs, ov, sh)}
    want = {}
    r = np.arange(-8, 9)  # coordinates up to 5 cells apart, and 2 a of reach
    m = np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)
    for i in range(len(X)):
        for j in range(i + 1, len(X)):
            o = 2.0 - np.linalg.norm(X[j] - X[i] + m * cell, axis=1)
            for k in np.flatnonzero(o > 0):
                want[(i, j, tuple(int(v) for v in m[k]))] = o[k]
    assert got.keys() == want.keys()
    for k in want:
        assert abs(got[k] - want[k]) < 1e-12


# --------------------------------------------------------------------------------------
# a dense settled-like bed
# --------------------------------------------------------------------------------------
def settled_bed(rng, rows=8, per_row=15, cell=PAPER_CELL):
    """Hexagonal rows in the plane y = 1 resting in the pockets of the row below.

    Row spacing leaves each sphere touching the two spheres beneath it (and not its
    row neighbours); the first row is fixed.  Random vacancies and small random lifts
    make it irregular: spheres settle into contact during the run.
    """
    Lx = cell[0]
    dx = Lx / per_row
    dz = math.sqrt(4.0 - (dx / 2) ** 2)
    X, fixed = [], []
    for r in range(rows):
        for k in range(per_row):
            if r > 0 and rng.random() < 0.1:
                continue
            lift = 0.0 if r == 0 else rng.uniform(0, 0.05)
            X.append([(k + 0.5 * (r % 2)) * dx, 1.0, 1.0 + r * dz + lift * r])
            fixed.append(r == 0)
    return np.array(X), np.array(fixed)


@pytest.mark.parametrize("stokes", [0.0, 0.2, 5.0])
def test_dense_bed_many_steps(stokes):
    rng = np.random.default_rng(11)
    X, fixed = settled_bed(rng)
    N = len(X)
    V = np.zeros((N, 3))
    V[~fixed, 0] = rng.normal(0, 0.1, (~fixed).sum())
    V[~fixed, 2] = -1.0 + rng.normal(0, 0.1, (~fixed).sum())
    U = V.copy()
    U[fixed] = 0.0
    y0 = X[:, 1].copy()
    worst, events = 0.0, []
    for _ in range(200):
        res = advance_with_collisions(X, U, V, fixed, PAPER_CELL, 0.05, stokes)
        X, U = res.positions, res.velocities
        assert not res.capped and not res.projected
        worst = max(worst, res.max_overlap)
        events.append(res.n_events)
    assert worst <= TOL
    pairs, _ = find_overlaps(X, PAPER_CELL, tol=TOL)
    assert len(pairs) == 0
    np.testing.assert_array_equal(X[:, 1], y0)  # bitwise planar
    np.testing.assert_array_equal(X[fixed], settled_bed(np.random.default_rng(11))[0][fixed])
    assert np.isfinite(U).all()
    # no sphere tunnelled below the fixed row; the overdamped beds come (nearly) to rest:
    # frictionless spheres pushed sideways by V_x may keep sliding, the bulk is held
    assert X[~fixed, 2].min() > 1.0
    if stokes < 1:
        assert np.median(np.linalg.norm(U[~fixed], axis=1)) < 0.05


def test_large_system_runs():
    """N = 4000 random spheres in a periodic box: one step, no overlap left."""
    rng = np.random.default_rng(5)
    L = np.array([60.0, 60.0, 60.0])
    g = np.stack(np.meshgrid(*[np.arange(0, 60, 3.75)] * 3, indexing="ij"), -1).reshape(-1, 3)
    X = g[:4000] + rng.uniform(-0.4, 0.4, (4000, 3))
    U = rng.normal(0, 1, X.shape)
    fixed = np.zeros(len(X), bool)
    fixed[:200] = True
    res = advance_with_collisions(X, U, 0.5 * U, fixed, L, 0.5, 0.731)
    assert res.n_collisions > 0 and not res.capped and not res.projected
    assert res.max_overlap <= TOL


# ---------------------------------------------------------------- knob names (issue 16)
def test_max_step_overlap_and_its_alias_overlap_tol():
    # an approaching pair with the event cap at 0: the chords end 0.1 a inside each other;
    # a bound above that leaves them there, a tighter one is met by the end projection,
    # the same by either name
    X = [[0.0, 0.0, 0.0], [2.5, 0.0, 0.0]]
    U = [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]
    kw = dict(dt=0.3, max_events=0)
    loose = step(X, U, max_step_overlap=0.5, **kw)
    tight_new = step(X, U, max_step_overlap=1e-4, **kw)
    tight_old = step(X, U, overlap_tol=1e-4, **kw)
    assert loose.capped and loose.max_overlap == pytest.approx(0.1) and not loose.projected
    assert tight_new.projected and tight_new.max_overlap <= 0.5e-4
    assert np.array_equal(tight_old.positions, tight_new.positions)
    assert np.array_equal(tight_old.velocities, tight_new.velocities)
    assert tight_old.max_overlap == tight_new.max_overlap and tight_old.projected
    with pytest.raises(TypeError, match="advance_with_collisions got both"):
        step(X, U, overlap_tol=1e-4, max_step_overlap=1e-4, **kw)
    with pytest.raises(ValueError, match="max_step_overlap"):
        step(X, U, max_step_overlap=-1.0, **kw)
