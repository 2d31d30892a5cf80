"""The linear-drive exponential integrator of eq. (1) (ase_fluidbed.integrators)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
from ase_fluidbed.analysis.observables import kinetic_energy
from ase_fluidbed.integrators import (limited_slope, linear_drive_free_flight,
                                      linear_drive_weights)
from ase_fluidbed.scenes import paper_bed
from ase_fluidbed.spheres import fixed_mask, make_spheres


def _rk4(u0, v0, a, t, stokes, n=4000):
    """Independent check: RK4 of d(x, u)/dt = (u, (-u + v0 + a t) / St)."""
    h = t / n
    x, u = np.zeros_like(u0), u0.copy()

    def f(tt, u):
        return (-u + v0 + a * tt) / stokes

    for k in range(n):
        tt = k * h
        k1u = f(tt, u)
        k2u = f(tt + h / 2, u + h / 2 * k1u)
        k3u = f(tt + h / 2, u + h / 2 * k2u)
        k4u = f(tt + h, u + h * k3u)
        x = x + h / 6 * (u + 2 * (u + h / 2 * k1u) + 2 * (u + h / 2 * k2u) + (u + h * k3u))
        u = u + h / 6 * (k1u + 2 * k2u + 2 * k3u + k4u)
    return x, u


@pytest.mark.parametrize("stokes", [0.05, 1.0, 30.0])
def test_free_flight_solves_eq1_with_a_linear_drive(stokes):
    u0, v0, a = np.array([0.3, -0.1, 0.2]), np.array([-0.2, 0.0, 0.5]), np.array([0.4, 0.1, -0.7])
    x, u = linear_drive_free_flight(np.zeros(3), u0, v0, a, 0.8, stokes)
    xr, ur = _rk4(u0, v0, a, 0.8, stokes)
    np.testing.assert_allclose(x, xr, atol=1e-10)
    np.testing.assert_allclose(u, ur, atol=1e-10)


@settings(max_examples=200, deadline=None)
@given(dt=st.floats(1e-3, 5.0), log_st=st.floats(-6, 6))
def test_weights_map_the_linear_drive_onto_a_constant_one(dt, log_st):
    # end position of the linear drive == that of the constant drive V + w A, and the end
    # velocity exceeds the constant drive's by c A (module docstring)
    stokes = 10.0 ** log_st
    w, c = linear_drive_weights(dt, stokes)
    h = dt / stokes
    om = -math.expm1(-h)
    # closed forms, written independently of the series the module uses for small h
    x_lin = dt * dt / 2 - stokes * dt + stokes * stokes * om   # A-part of x(dt)
    d = dt - stokes * om                                       # V-part of x(dt) (less U0)
    if h > 0.05:  # the closed forms lose digits to cancellation below
        assert w == pytest.approx(x_lin / d, rel=1e-8)
        u_lin = dt - stokes * om                               # A-part of U(dt)
        assert c == pytest.approx(u_lin - w * om, rel=1e-7, abs=1e-12 * dt)
    assert dt / 3 * (1 - 1e-9) <= w <= dt / 2 * (1 + 1e-12)   # between its two limits
    assert 0 <= c <= dt / 2 * (1 + 1e-12)


def test_weight_limits():
    assert linear_drive_weights(0.3, 0.0) == (0.15, 0.15)           # overdamped: trapezoid
    w, c = linear_drive_weights(0.3, 1e9)
    assert w == pytest.approx(0.1, rel=1e-6) and c == pytest.approx(0.0, abs=1e-9)
    w1, _ = linear_drive_weights(0.3, 0.3 / (0.2 * (1 - 1e-12)))   # both sides of the series
    w2, _ = linear_drive_weights(0.3, 0.3 / (0.2 * (1 + 1e-12)))
    assert w1 == pytest.approx(w2, rel=1e-12)
    with pytest.raises(ValueError):
        linear_drive_weights(0.0, 1.0)
    with pytest.raises(ValueError):
        linear_drive_weights(0.1, -1.0)


def test_minmod_limiter():
    s = np.array([[1.0, -2.0, 3.0]])
    assert np.array_equal(limited_slope(s, None), s)
    assert np.array_equal(limited_slope(s, np.array([[2.0, -1.0, -3.0]])), [[1.0, -1.0, 0.0]])


def test_lone_sphere_stays_exact_with_the_linear_integrator():
    # a lone sphere's V is constant: no slope, the step is the exact one of eq. (1)
    atoms = make_spheres([[0.0, 0.0, 0.0]], cell=None, velocities=[[0.0, 0.0, 0.0]])
    atoms.calc = StokesianCalculator(flow=0.3)
    EffectiveStokesDynamics(atoms, timestep=0.5, stokes=2.0, integrator="linear").run(8)
    t, v = 4.0, 0.3 - 1.0
    np.testing.assert_allclose(atoms.positions[0, 2],
                               v * t - v * 2.0 * (1.0 - math.exp(-t / 2.0)), rtol=1e-12)


@pytest.mark.parametrize("stokes", [0.01, 0.1])
def test_resting_bed_at_small_stokes_stays_at_rest_with_large_steps(stokes):
    # the paper's bed in its fixed phase: stiff resting contacts under the weight of the
    # bed, where the unlimited extrapolation (Adams-Bashforth 2) is unstable for
    # dt |lambda| > 1 and keeps E ~ 1e-3; with the minmod limiter the bed settles after a
    # slow rearrangement (E ~ 4e-6 around t = 30, as with the frozen scheme) to E ~ 3e-8
    atoms = paper_bed()
    atoms.calc = StokesianCalculator(flow=0.05)
    dyn = EffectiveStokesDynamics(atoms, timestep=0.5, stokes=stokes, integrator="linear")
    mobile = ~fixed_mask(atoms)
    energies = [kinetic_energy(atoms.get_velocities(), mobile) for _ in dyn.irun(160)]
    assert max(energies[120:]) < 1e-6, max(energies[120:])
