"""Hydrodynamics of the F-level Stokesian-dynamics model (pure array kernels, no ASE).

Entry points (units: radius ``a = 1``, mobility ``1/(6 pi mu a)``, resistance
``6 pi mu a``; positions ``(N, 3)``, generalized vectors interleaved ``(3N,)``):

* :func:`mobility_matrix` — periodic (Beenakker 1986) or free-space RPY ``M^inf``;
* :func:`two_body_resistance` — Jeffrey & Onishi (1984) ``X11A, X12A, Y11A, Y12A``;
* :func:`resistance_matrix` — ``R = (M^inf)^-1 + R_lub``;
* :func:`terminal_velocities` — ``V`` of the paper's eq. (2);
* :func:`matrix_free_terminal_velocities` / :class:`MatrixFreeSolver` — the same ``V`` for
  large beds (3D or planar) without dense matrices (fast Ewald products with NUFFTs,
  sparse ``R_lub``, GMRES preconditioned by the sparse near-field Cholesky factor);
* :class:`FastEwaldMobility` — ``u = M^inf f`` matrix-free (real-space pairs + NUFFT).
"""
from .ewald import EwaldParameters, ewald_parameters, free_space_mobility, periodic_mobility
from .lubrication import lubrication_matrix, lubrication_sparse
from .fast_ewald import FastEwaldMobility
from .matrix_free import MatrixFreeSolver, matrix_free_terminal_velocities
from .resistance import (HydroSolution, mobility_matrix, resistance_matrix,
                         solve_terminal_velocities, terminal_velocities, TerminalVelocitySolver)
from .settings import HydroSettings, is_planar
from .two_body import two_body_resistance, two_body_rigid_sums

__all__ = [
    "EwaldParameters", "FastEwaldMobility", "HydroSettings", "MatrixFreeSolver", "HydroSolution", "ewald_parameters",
    "free_space_mobility", "is_planar", "lubrication_matrix", "lubrication_sparse",
    "matrix_free_terminal_velocities", "mobility_matrix",
    "periodic_mobility", "resistance_matrix", "solve_terminal_velocities",
    "terminal_velocities", "TerminalVelocitySolver", "two_body_resistance", "two_body_rigid_sums",
]
