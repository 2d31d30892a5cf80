"""E(t)/H(t), the window Delta T, V_H and D_p (OU process vs analytic and EinsteinMSD)."""
import numpy as np
import pytest

from ase_fluidbed.analysis.timeseries import (as_trajectory, effective_viscosity,
                                              energy_series, given_window, height_series,
                                              height_variance, inplane_components,
                                              load_trajectory, msd_diffusion, regular_window,
                                              window_average, zero_frequency_diffusion)


def ou_run(n_frames, n, dt, tau, sigma, seed, planar=True):
    """Exact-discretized Ornstein-Uhlenbeck velocities (variance sigma^2, correlation time
    tau) and their trapezoid-integrated unwrapped positions.  D = sigma^2 tau per
    component."""
    rng = np.random.default_rng(seed)
    a = np.exp(-dt / tau)
    u = np.empty((n_frames, n, 3))
    u[0] = rng.normal(0, sigma, (n, 3))
    xi = rng.normal(0, sigma * np.sqrt(1 - a * a), (n_frames, n, 3))
    for k in range(1, n_frames):
        u[k] = a * u[k - 1] + xi[k]
    if planar:
        u[:, :, 1] = 0.0
    x = np.zeros_like(u)
    x[1:] = np.cumsum(0.5 * (u[1:] + u[:-1]) * dt, axis=0)
    x[:, :, 2] += 20.0
    return np.arange(n_frames) * dt, x, u


@pytest.fixture(scope="module")
def ou():
    # tau = 1, sigma = 0.5 -> D = 0.25 per component; T = 400 tau; N = 256 as in the paper
    return ou_run(4001, 256, 0.1, 1.0, 0.5, seed=11)


def test_dp_matches_ou_analytic_and_einstein_msd(ou):
    t, x, u = ou
    D_true = 0.5 ** 2 * 1.0
    r = zero_frequency_diffusion(t, u, positions=x, remove_drift=None)
    assert r.components == (0, 2) and r.method == "displacement"
    assert abs(r.D_p - D_true) < 3 * r.error
    # per sphere D^alpha ~ D chi^2_2 / 2 (relative scatter 1): error D / sqrt(N_M)
    assert r.sphere_error == pytest.approx(D_true / np.sqrt(256), rel=0.2)
    assert r.sphere_error <= r.error < 2 * r.sphere_error
    assert r.D_paper == pytest.approx(2 * r.D_p)                    # paper's sum over x, z
    assert set(r.per_component) == {"x", "z"}
    # the literal FFT of the sampled velocities agrees when dt << tau
    f = zero_frequency_diffusion(t, u, positions=x, remove_drift=None, method="fft")
    assert f.D_p == pytest.approx(r.D_p, rel=0.01)
    # long-time slope of MDAnalysis' EinsteinMSD (MSD = 4 D t for "xz")
    d_msd, _ = msd_diffusion(t, x, max_frames=500)
    assert abs(d_msd - D_true) < 3 * r.error
    assert abs(d_msd - r.D_p) < 3 * np.sqrt(2) * r.error


def test_dp_drift_removal(ou):
    t, x, u = ou
    v = 0.4                                           # the whole bed drifts along x
    u2 = u.copy()
    u2[..., 0] += v
    x2 = x.copy()
    x2[..., 0] += v * t[:, None]
    raw = zero_frequency_diffusion(t, u2, positions=x2, remove_drift=None)
    com = zero_frequency_diffusion(t, u2, positions=x2)
    ref = zero_frequency_diffusion(t, u, positions=x, remove_drift=None)
    T = t[-1] - t[0]
    assert raw.D_p > ref.D_p + 0.5 * v ** 2 * T / 4    # grows like v^2 T / (2 d)
    # centre of mass removed: the drift is gone, up to the 1 - 1/N of independent spheres
    assert com.D_p == pytest.approx(ref.D_p * (1 - 1 / 256), rel=0.05)
    assert com.drift == "com"


def test_dp_3d_components_and_mu_e():
    # 3D OU velocities, tau = 0.5, sigma = 1: D = sigma^2 tau = 0.5 per component; the
    # effective viscosity of eq. (11) at u = 0.3 is then 0.6 / a (a known answer, not the
    # formula restated)
    from ase_fluidbed.analysis.transport import diffusion_by_component

    t, x, u = ou_run(4001, 256, 0.1, 0.5, 1.0, seed=3, planar=False)
    r = zero_frequency_diffusion(t, u, positions=x)
    assert r.components == (0, 1, 2)
    assert inplane_components(x) == (0, 1, 2)
    # one window: the periodogram's scatter is beaten down by the 256 spheres only
    assert abs(r.D_p - 0.5) < 3 * r.error and r.error < 0.1
    # eight segments (analysis.transport): every component, with a small error
    seg = diffusion_by_component(t, x, u, components=(0, 1, 2))
    for c in "xyz":
        assert abs(seg[c].D - 0.5 * (1 + seg[c].bias)) < 3 * seg[c].error
        assert seg[c].error < 0.04
    mu, mu_err = effective_viscosity(0.3, seg["x"].D, seg["x"].error)
    assert abs(mu - 0.6) < 3 * mu_err and mu_err < 0.05
    assert np.isnan(effective_viscosity(0.3, 0.0)[0])


def synthetic_energy(t, rng, noise):
    """Rise, start-up peak at t=60, undershoot minimum near t=130, bubbling wiggles."""
    base = 1.0 * (1 - np.exp(-t / 10))
    e = base + 3 * np.exp(-((t - 60) / 15) ** 2) - 0.6 * np.exp(-((t - 130) / 20) ** 2) \
        + 0.2 * np.sin(2 * np.pi * t / 30)
    spikes = (rng.random(t.size) < 0.01) * rng.exponential(3, t.size)
    return e + noise * rng.normal(size=t.size) + spikes


@pytest.mark.parametrize("noise", [0.0, 0.3, 0.6])
def test_regular_window_peak_then_minimum(noise):
    t = np.arange(0, 1000, 0.5)
    rng = np.random.default_rng(7)
    w = regular_window(t, synthetic_energy(t, rng, noise))
    assert w.method == "peak-min"
    assert abs(w.t_peak - 60) < 12
    assert abs(w.t_start - 130) < 15
    assert w.t_end == t[-1] and w.i_end == len(t)
    assert w.length == pytest.approx(t[-1] - w.t_start)


def test_regular_window_fallbacks():
    t = np.arange(0, 1000, 0.5)
    rng = np.random.default_rng(8)
    # stationary noise: no peak -> the first 20 % are discarded
    w = regular_window(t, 1 + 0.3 * rng.normal(size=t.size))
    assert w.method == "no-peak" and w.t_start == pytest.approx(200, abs=1)
    # monotonic rise, no peak
    w = regular_window(t, 1 - np.exp(-t / 50) + 0.02 * rng.normal(size=t.size))
    assert w.method == "no-peak"
    # a late peak: the window is clamped to the minimum length (25 % of the run)
    w = regular_window(t, 0.5 + 3 * np.exp(-((t - 850) / 15) ** 2))
    assert w.method.endswith("+clamped")
    assert w.length == pytest.approx(0.25 * t[-1], abs=1)
    w = given_window(t, 100, 300)
    assert (w.t_start, w.t_end, w.method) == (100, 300, "given")


def test_window_average_and_height_variance():
    t = np.arange(0, 2000, 0.5)
    A, P = 0.8, 40.0
    h = 15 + A * np.sin(2 * np.pi * t / P)
    w = given_window(t, 400, t[-1])
    v = height_variance(h, w)
    assert v.mean == pytest.approx(A ** 2 / 2, rel=1e-2)      # variance of a sinusoid
    hb = window_average(h, w)
    assert hb.mean == pytest.approx(15, abs=0.01)
    assert hb.std == pytest.approx(A / np.sqrt(2), rel=1e-2)


def test_energy_and_height_series_mobile_only():
    rng = np.random.default_rng(9)
    v = rng.normal(size=(5, 4, 3))
    p = rng.normal(size=(5, 4, 3))
    mob = np.array([True, True, False, True])
    assert np.allclose(energy_series(v, mob), np.mean(np.sum(v[:, mob] ** 2, -1), -1))
    assert np.allclose(height_series(p, mob), p[:, mob, 2].mean(-1))


def test_load_trajectory_from_h5md(tmp_path):
    from ase_fluidbed.io import H5MDWriter
    from ase_fluidbed.spheres import make_spheres

    rng = np.random.default_rng(10)
    n = 6
    fixed = np.array([0, 0, 0, 0, 1, 1], bool)
    pos = rng.random((n, 3)) * 10
    pos[:, 1] = 0.0
    atoms = make_spheres(pos, cell=(34.0, 2.0, 100.0), fixed=fixed,
                         velocities=rng.normal(size=(n, 3)))
    frames = []
    with H5MDWriter(tmp_path / "run.h5md", atoms, flush_every=4) as w:
        for k in range(9):
            atoms.positions[~fixed] += 0.3        # unwrapped: leaves the cell
            w.write(time=0.5 * k, step=10 * k)
            frames.append(atoms.positions.copy())
    tr = load_trajectory(tmp_path / "run.h5md")
    assert tr.positions.shape == (9, n, 3) and tr.velocities.shape == (9, n, 3)
    assert np.allclose(tr.positions, frames)
    assert np.allclose(tr.times, 0.5 * np.arange(9))
    assert np.array_equal(tr.mobile, ~fixed)
    assert np.allclose(tr.box, (34, 2, 100)) and tr.steps[-1] == 80
    part = load_trajectory(tmp_path / "run.h5md", frames=[8, 2])
    assert np.allclose(part.positions, np.array(frames)[[8, 2]])
    assert as_trajectory(tmp_path / "run.h5md").positions.shape == (9, n, 3)
