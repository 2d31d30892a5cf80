"""Segment-averaged zero-frequency diffusion (analysis.transport) against processes with a
known answer: Ornstein-Uhlenbeck velocities (D = sigma^2 tau, exponential ACF) for the
unbounded component and a harmonically bound coordinate for the bounded one."""
import numpy as np
import pytest

from ase_fluidbed.analysis.transport import (diffusion_by_component, segment_diffusion,
                                             segment_length_scan, velocity_correlation_time,
                                             zero_frequency_scan)


def ou_run(seed=0, n=64, frames=20001, dt=0.5, tau=2.0, sigma=0.5, k_z=0.05):
    """x: OU velocity integrated (unbounded); z: overdamped harmonic well (bounded)."""
    rng = np.random.default_rng(seed)
    a = np.exp(-dt / tau)
    u = np.zeros((frames, n, 3))
    x = np.zeros((frames, n, 3))
    u[0, :, 0] = rng.normal(0, sigma, n)
    z = rng.normal(0, 1, n)
    for k in range(1, frames):
        u[k, :, 0] = a * u[k - 1, :, 0] + rng.normal(0, sigma * np.sqrt(1 - a * a), n)
        x[k, :, 0] = x[k - 1, :, 0] + 0.5 * (u[k, :, 0] + u[k - 1, :, 0]) * dt
        dz = -k_z * z * dt + rng.normal(0, np.sqrt(2 * 0.2 * dt), n)
        z = z + dz
        x[k, :, 2] = z
        u[k, :, 2] = dz / dt
    return np.arange(frames) * dt, x, u


def test_unbounded_component_matches_green_kubo():
    t, x, u = ou_run()
    r = segment_diffusion(t, x, component=0, segment_length=500.0, tau=2.0)
    d_true = 0.5 ** 2 * 2.0                          # sigma^2 tau
    assert r.n_segments == 20
    # the exponential-ACF bias -tau/T_s (0.4 %) is below the error; the estimate is exact
    # for the process within a few sigma
    assert abs(r.D - d_true * (1 + r.bias)) < 3 * r.error
    assert r.error < 0.06 * d_true
    assert r.bias == pytest.approx(-2.0 / 500.0, rel=1e-3)


def test_bias_of_short_segments_follows_the_exponential_acf():
    t, x, u = ou_run(seed=1, tau=4.0)
    d_true = 0.5 ** 2 * 4.0
    r = segment_diffusion(t, x, component=0, segment_length=8.0, tau=4.0)
    # E[D_s] = D (1 - (tau/T)(1 - exp(-T/tau))) = D (1 - 0.432): a 43 % deficit
    assert r.D == pytest.approx(d_true * (1 + r.bias), rel=0.05)
    assert r.D < 0.7 * d_true


def test_correlation_time_of_ou_velocity():
    t, x, u = ou_run(seed=2, tau=3.0)
    c = velocity_correlation_time(t, u, component=0)
    assert c.c0 == pytest.approx(0.25, rel=0.05)
    # integral of exp(-t/tau) up to the first (noise) zero crossing, i.e. close to tau
    assert c.tau == pytest.approx(3.0, rel=0.15)
    assert c.green_kubo == pytest.approx(0.75, rel=0.2)
    rest = velocity_correlation_time(t, np.zeros_like(u), component=0)
    assert np.isnan(rest.tau) and rest.green_kubo == 0.0


def test_bounded_component_vanishes_with_the_segment_length():
    t, x, u = ou_run(seed=3)
    lengths, d, e = segment_length_scan(t, x, component=2, n_segments=(4, 16, 64))
    # <dz^2> -> 2 Var(z) = 2 * 0.2 / 0.05 = 8 a^2 for long segments: D_z = 8 / (2 T_s)
    np.testing.assert_allclose(d[:2], 8.0 / (2 * lengths[:2]), rtol=0.25)
    assert d[0] < d[1] < d[2]


def test_zero_frequency_scan_at_fixed_lengths():
    t, x, u = ou_run(seed=5)
    L, d, e = zero_frequency_scan(t, x, lengths=(1.0, 100.0, 400.0, 2000.0, 6000.0))
    # 1 a/U0 is two frames of 0.5: kept; 6000 a/U0 leaves one segment of the 10000: dropped
    np.testing.assert_array_equal(L, [1.0, 100.0, 400.0, 2000.0])
    assert d.shape == e.shape == (2, 4)
    # x: the OU process's D = sigma^2 tau = 0.5 once T_s >> tau (bias -tau/T_s); at
    # 2000 a/U0 five segments leave the error itself too uncertain for a 3-sigma test
    for j in (1, 2):
        want = 0.5 * (1 - (2.0 / L[j]) * (1 - np.exp(-L[j] / 2.0)))
        assert abs(d[0, j] - want) < 3 * e[0, j] + 0.01
    # z: bounded, 2 Var(z) / (2 T_s) = 8 / (2 T_s) once T_s >> 1/k_z = 20
    np.testing.assert_allclose(d[1, 2:], 8.0 / (2 * L[2:]), rtol=0.3)
    # and each entry is segment_diffusion at that length
    r = segment_diffusion(t, x, component=2, segment_length=100.0)
    assert d[1, 1] == r.D and e[1, 1] == r.error


def test_drift_is_removed_and_components_keyed():
    t, x, u = ou_run(seed=4, frames=4001)
    x2 = x.copy()
    x2[..., 0] += 0.3 * t[:, None]                   # whole bed drifting along x
    u2 = u.copy()
    u2[..., 0] += 0.3
    a = diffusion_by_component(t, x, u)
    b = diffusion_by_component(t, x2, u2)
    assert set(a) == {"x", "z"}
    assert b["x"].D == pytest.approx(a["x"].D, rel=1e-9)
    raw = diffusion_by_component(t, x2, u2, remove_drift=None)
    assert raw["x"].D > a["x"].D + 0.3 ** 2 * a["x"].segment_length / 2 * 0.9


def test_bad_input():
    t, x, u = ou_run(frames=101)
    with pytest.raises(ValueError, match="segments"):
        segment_diffusion(t, x, segment_length=40.0)
    with pytest.raises(ValueError, match="n_segments"):
        diffusion_by_component(t, x, u, n_segments=1)
    with pytest.raises(ValueError, match="remove_drift"):
        segment_diffusion(t, x, segment_length=5.0, remove_drift="mean")
