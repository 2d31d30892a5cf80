"""Shared helpers of the benchmarks: timing by medians and the machine-independent unit."""
from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla

RESULTS = Path(__file__).parent / "results"


def median_time(fn, repeat=5, warmup=1):
    """Median wall time [s] of ``fn()`` over ``repeat`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def cholesky_unit(n=798, repeat=15, threads=None):
    """Median time [s] of one LAPACK Cholesky factorization of an ``n x n`` SPD matrix.

    The machine-independent unit of every benchmark (the issue's "798 x 798 Cholesky"):
    798 = 3 x 266 is the size of the paper's full 3D resistance problem.  It is timed
    under the same thread policy as the code it is compared with: ``threads=None`` uses
    the policy of :mod:`ase_fluidbed.threads` for a problem of ``n`` unknowns (one thread
    on 2 cores, where two BLAS threads lose to spinning on a shared machine).
    """
    from ase_fluidbed.threads import kernel_threads, limit_threads

    rng = np.random.default_rng(0)
    a = rng.standard_normal((n, n))
    a = a @ a.T + n * np.eye(n)
    with limit_threads(kernel_threads(n) if threads is None else threads):
        return median_time(lambda: sla.cho_factor(a, check_finite=False), repeat=repeat, warmup=3)


def machine():
    import threadpoolctl

    import os

    return dict(python=platform.python_version(), machine=platform.machine(),
                processor=platform.processor(), cpus=os.cpu_count(),
                load_average_at_start=os.getloadavg(),
                blas=[{k: d.get(k) for k in ("internal_api", "num_threads", "version")}
                      for d in threadpoolctl.threadpool_info()])


def save(name, payload):
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(payload, indent=2, default=float))
    print(f"saved {path}")
    return path


def save_figure(fig, name, dpi=110):
    """Lay out ``fig`` and write ``results/<name>.png``; returns the path."""
    fig.tight_layout()
    path = RESULTS / f"{name}.png"
    fig.savefig(path, dpi=dpi)
    print(f"saved {path}")
    return path
