"""A fast *synthetic* stand-in for the simulation, for tests of the sweep, analysis and
report pipeline (not physics; moved here from ``ase_fluidbed.sweep``: the package's
sweep module is orchestration only)."""
import math
import time
from pathlib import Path

import numpy as np

def synthetic_simulate_point(flow, stokes, *, seed=0, total_time=200.0, dt=0.05,
                             sample_interval=0.5, out_dir=".", n_mobile=32, n_fixed=4,
                             u_c=0.1, A_E=1.0, cell=(34.0, 2.0, 100.0), fail=False,
                             **knobs):
    """A fast *synthetic* stand-in for the simulation: writes an H5MD file with the
    runner's layout and a known answer, for testing the sweep/analysis pipeline.

    **Not physics.**  Mobile spheres get independent Ornstein--Uhlenbeck velocities in
    x and z with variance ``E_target / 2`` per component, ``E_target = A_E (u - u_c)``
    (0 below ``u_c``), correlation time ``tau = 0.5 + St / 20``, times a start-up
    envelope (a peak of ``E`` at ``t = 0.1 total_time``); ``H(t)`` oscillates with
    amplitude ``0.2 sqrt(max(St, 3) / 3)`` a, so ``V_H = 0.02 max(St, 3) / 3`` a^2: a
    plateau below ``St* = 3`` ("channeling") and ``V_H ∝ St`` above ("bubbling"), the
    shape :func:`ase_fluidbed.analysis.transition.hinge_fit` looks for.  The
    summary carries ``settings.result.synthetic = True`` and the report flags it.

    Returns
    -------
    dict
        ``{"trajectory", "seconds", "steps", "synthetic": True}``.
    """
    from ase_fluidbed.io import H5MDWriter
    from ase_fluidbed.spheres import make_spheres

    if fail:
        raise RuntimeError(f"synthetic failure requested at u={flow}, St={stokes}")
    t0 = time.perf_counter()
    rng = np.random.default_rng([int(seed), int(round(flow * 1e6)), int(round(stokes * 1e6))])
    n_frames = int(round(total_time / sample_interval)) + 1
    t = np.arange(n_frames) * sample_interval
    e_target = A_E * max(flow - u_c, 0.0)
    sigma = math.sqrt(e_target / 2.0) if e_target > 0 else 1e-5
    tau = 0.5 + stokes / 20.0
    a = math.exp(-sample_interval / tau)
    u = np.zeros((n_frames, n_mobile, 3))
    u[0, :, [0, 2]] = rng.normal(0, sigma, (2, n_mobile))
    for k in range(1, n_frames):
        u[k, :, [0, 2]] = a * u[k - 1, :, [0, 2]] + rng.normal(
            0, sigma * math.sqrt(1 - a * a), (2, n_mobile))
    env = 1.0 + 1.5 * np.exp(-((t - 0.1 * total_time) / (0.03 * total_time)) ** 2)
    u *= np.sqrt(env)[:, None, None]
    x = np.zeros_like(u)
    x[1:] = np.cumsum(0.5 * (u[1:] + u[:-1]) * sample_interval, axis=0)
    lx = cell[0]
    x0 = np.stack([rng.random(n_mobile) * lx, np.zeros(n_mobile),
                   3.0 + rng.random(n_mobile) * 20.0], axis=1)
    amp = 0.2 * math.sqrt(max(stokes, 3.0) / 3.0)
    period = 0.1 * total_time
    x[:, :, 2] -= x[:, :, 2].mean(axis=1, keepdims=True)   # H(t) set by hand below
    x = x + x0[None]
    x[:, :, 2] += amp * np.sin(2 * np.pi * t / period)[:, None]
    fixed_pos = np.stack([(np.arange(n_fixed) + 0.5) * lx / n_fixed, np.zeros(n_fixed),
                          np.ones(n_fixed)], axis=1)
    fixed = np.r_[np.zeros(n_mobile, bool), np.ones(n_fixed, bool)]
    atoms = make_spheres(np.r_[x[0], fixed_pos], cell=cell, fixed=fixed,
                         velocities=np.r_[u[0], np.zeros((n_fixed, 3))])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "trajectory.h5md"
    steps_per = max(1, int(round(sample_interval / dt)))
    meta = {"flow": flow, "stokes": stokes, "seed": seed, "synthetic": True,
            "total_time": total_time, "dt": dt, "sample_interval": sample_interval}
    with H5MDWriter(path, atoms, metadata=meta, flush_every=50) as w:
        for k in range(n_frames):
            atoms.positions[:n_mobile] = x[k]
            v = np.zeros((n_mobile + n_fixed, 3))
            v[:n_mobile] = u[k]
            atoms.set_velocities(v)
            w.write(time=float(t[k]), step=k * steps_per)
    return {"trajectory": str(path), "seconds": time.perf_counter() - t0,
            "steps": (n_frames - 1) * steps_per, "synthetic": True}
