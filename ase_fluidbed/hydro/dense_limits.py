"""When the dense solve stops paying (or fitting): the switch to the matrix-free path.

The dense path (:mod:`.resistance`) holds ``(nc N)^2`` doubles per matrix — ``M^inf``, its
inverse, ``R`` and the Cholesky factor of ``R_MM`` at the peak, ~7 GB each at ``N = 10^4``
in 3D — and costs ``O((nc N)^3)``; the matrix-free path (:mod:`.matrix_free`) costs
``O(N log N)`` per GMRES iteration.
"""
from __future__ import annotations

import os

MATRIX_FREE_CROSSOVER = 1500
"""Solved unknowns ``nc N`` (3N in 3D, 2N planar) from which
:class:`~.resistance.TerminalVelocitySolver` takes the matrix-free path by itself.

Measured (``benchmarks/bench_scaling.py --full-steps``, whole steps of the fast preset at
u = 0.3, St = 10, one thread, in ratios to a Cholesky(798) timed in the same process;
``results/bench_scaling.json``), matrix-free against dense: planar wide paper beds of
266 / 532 / 798 / 1064 spheres (532 / 1064 / 1596 / 2128 unknowns) 5.9 / 8.7 / 15.8 / 18.3
against 1.7 / 7.0 / 19.1 / 34.6; 3D beds (phi = 0.3) of 500 / 1000 spheres (1500 / 3000
unknowns) 19 / 43 against 38 / 193.  The two cross between 1064 and 1596 unknowns in
planar beds and below 1500 in 3D; the paper's bed (532 unknowns) stays dense.  The dense
path also gives forces (the matrix-free path terminal velocities only), so what needs
forces (:func:`~ase_fluidbed.analysis.fluidization.fluidization_point`) asks for it."""

MATRIX_FREE_GMRES_TOL = 1e-7
"""Loosest GMRES tolerance of the matrix-free path in :class:`~.resistance.TerminalVelocitySolver`
(``min(solve_rtol, this)``): at a relative residual of 1e-6 the velocities of a 3D bed of 2000
spheres (phi = 0.3) were 7.1e-5 of max |V| from the dense solve, of a planar one 1.1e-4."""

DENSE_PEAK_MATRICES = 4
"""Dense ``(nc N)^2`` float64 matrices alive at once in a dense solve (``M^inf`` while it is
inverted, its inverse, ``R``, the factor's copy)."""


def dense_bytes(n_unknowns):
    """Peak memory [bytes] of a dense solve with ``n_unknowns`` generalized velocities."""
    return DENSE_PEAK_MATRICES * 8 * int(n_unknowns) ** 2


def available_memory():
    """Memory [bytes] the system can give this process now (``MemAvailable``), or None."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_dense_fits(n_unknowns):
    """Refuse a dense solve whose matrices would not fit in the available memory.

    Raises
    ------
    MemoryError
        Naming the memory needed and the matrix-free alternative.
    """
    need = dense_bytes(n_unknowns)
    have = available_memory()
    if have is not None and need > have:
        raise MemoryError(
            f"the dense solve needs ~{need / 2 ** 30:.1f} GiB for its "
            f"matrices ({DENSE_PEAK_MATRICES} of {n_unknowns} x {n_unknowns}), only "
            f"{have / 2 ** 30:.1f} GiB are available; use linear_solver='matrix_free' "
            "(spectral Ewald products and sparse lubrication, no dense matrix)")
