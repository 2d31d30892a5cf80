"""Thread policy for the numerical kernels (numba ``prange`` and the BLAS/LAPACK pool).

On few cores, OpenBLAS and numba worker threads that spin between many small calls cost
more than they save: on the 2-core reference machine (two hyperthreads of one core) a
28-sphere step ran 4x faster on one thread than on two, and a Cholesky of 798 unknowns
took 7.5 ms on one thread against 13 ms on two under load (timed by hand when the policy
was set; no benchmark repeats it, so re-time it before moving ``SMALL_PROBLEM`` on other
hardware).
:func:`kernel_threads` therefore picks one thread below ``SMALL_PROBLEM`` unknowns and
all available threads above it, and :func:`limit_threads` applies a choice to both pools
for the duration of a block.  ``ASE_FLUIDBED_THREADS`` overrides the choice.
"""
from __future__ import annotations

import contextlib
import os

import numba

SMALL_PROBLEM = 1500
"""Unknowns (``nc N``) below which one thread is used: two threads lost at 532 and 798 unknowns
on the shared 2-core machine (7.5 ms vs 13 ms for a 798 Cholesky under load)."""


def kernel_threads(n_unknowns):
    """Number of threads to use for a problem with ``n_unknowns`` generalized velocities."""
    env = os.environ.get("ASE_FLUIDBED_THREADS")
    if env:
        return max(1, min(int(env), numba.config.NUMBA_NUM_THREADS))
    if n_unknowns < SMALL_PROBLEM:
        return 1
    return numba.config.NUMBA_NUM_THREADS


_state = {"controller": None, "blas": None}


def _blas_limit(n):
    # threadpoolctl's introspection costs ~0.1 ms a call: keep one controller and only
    # touch the BLAS pool when the wanted size changes.
    if _state["blas"] == n:
        return
    from threadpoolctl import ThreadpoolController

    if _state["controller"] is None:
        _state["controller"] = ThreadpoolController()
    _state["controller"].limit(limits=int(n), user_api="blas")
    _state["blas"] = n


@contextlib.contextmanager
def limit_threads(n):
    """Run the block with ``n`` numba threads and at most ``n`` BLAS threads.

    The BLAS pool keeps the last size set (changing it is what is expensive); numba's
    thread count is restored on exit.
    """
    n = max(1, min(int(n), numba.config.NUMBA_NUM_THREADS))
    old = numba.get_num_threads()
    numba.set_num_threads(n)
    _blas_limit(n)
    try:
        yield
    finally:
        numba.set_num_threads(old)
