"""The settings of the hydrodynamics: :class:`HydroSettings`, planar scenes, the far field's builder.

Every approximation knob of ``R = (M^inf)^-1 + R_lub`` (paper eqs. A6-A8) in one validated,
frozen structure, and the two choices made from it: whether a scene is planar (the
``(x, z)`` problem decouples, :mod:`.resistance`) and how its periodic far field is built
(direct Ewald sums, Beenakker 1986, or the planar table of :mod:`.planar_table`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..aliases import KNOB_ALIASES, dataclass_aliases
from ..geometry.periodic import is_planar as _is_planar
from .iterative import PRECISIONS
from .lubrication import DEFAULT_CUTOFF, DEFAULT_MIN_GAP
from .validation import DEFAULT_OVERLAP_TOL

PLANAR_TOL = 1e-12
FAR_FIELD_PRECISIONS = PRECISIONS


def is_planar(positions, tol=PLANAR_TOL):
    """True when all sphere centres share one ``y``, to ``tol`` times the largest ``|y|``
    (at least 1): :func:`ase_fluidbed.geometry.is_planar`, the package's one test."""
    return _is_planar(positions, 1, rtol=tol)


def _components(positions, planar):
    if planar == "auto":
        planar = is_planar(positions)
    elif planar and not is_planar(positions):
        raise ValueError("planar=True but the spheres do not share one y")
    return (0, 2) if planar else (0, 1, 2)


# Interpolation error of the planar table is ~TABLE_ERROR_COEFF * spacing^4 (measured on
# the paper's bed, benchmarks/bench_hydro.py: 5.6e-7 at spacing 0.1, 3.6e-8 at 0.05).
TABLE_ERROR_COEFF = 1e-2
TABLE_MIN_SPACING = 0.05


def table_spacing_for(tol):
    """Planar-table grid spacing [a] whose interpolation error is below ``tol`` (None: too fine)."""
    h = (tol / TABLE_ERROR_COEFF) ** 0.25
    return None if h < TABLE_MIN_SPACING else min(h, 0.25)


def far_field_method(cell, comps, settings):
    """Which far-field builder a scene uses: ``"free"``, ``"table"`` or ``"ewald"``."""
    if cell is None:
        asked = [k for k, on in (("far_field=" + repr(settings.far_field),
                                  settings.far_field != "auto"),
                                 ("xi=" + repr(settings.xi), settings.xi is not None)) if on]
        if asked:
            raise ValueError(f"{', '.join(asked)} sets up the Ewald sum of a periodic cell, but "
                             "this scene has no periodic cell (pbc False: free-space RPY); "
                             "drop the knob or make the cell periodic")
        return "free"
    if settings.far_field == "ewald" or comps != (0, 2):
        return "ewald"
    usable = cell[0] >= 4.0 and cell[2] >= 4.0 and settings.xi is None
    spacing = settings.table_spacing or table_spacing_for(settings.ewald_tol)
    if settings.far_field == "table":
        if not usable or spacing is None:
            raise ValueError("far_field='table' needs a planar scene with Lx, Lz >= 4 and "
                             "table_spacing set (or an ewald_tol >= 1e-7)")
        return "table"
    return "table" if usable and spacing is not None else "ewald"


#: Old field names of :class:`HydroSettings` (accepted aliases, :mod:`ase_fluidbed.aliases`).
HYDRO_ALIASES = {k: KNOB_ALIASES[k] for k in ("tol", "overlap_tol")}


@dataclass_aliases(HYDRO_ALIASES)
@dataclass(frozen=True)
class HydroSettings:
    """Every approximation knob of the hydrodynamics, validated at construction.

    The functional API keeps its own tight defaults and knows nothing of the presets of
    :mod:`ase_fluidbed.presets` (which configure the ASE calculator and the dynamics).

    The old names ``tol`` and ``overlap_tol`` are accepted aliases of ``ewald_tol`` and
    ``max_input_overlap`` in construction (``dataclasses.replace`` takes the new names) and
    readable as read-only attributes; giving both raises ``TypeError``.

    Attributes
    ----------
    ewald_tol : float
        Ewald accuracy of ``M^inf`` [1/(6 pi mu a)].  ``tol``: accepted alias of
        ``ewald_tol``.
    xi : float or None
        Ewald splitting parameter override [1/a].
    lubrication : bool
        Add the pairwise lubrication ``R_lub`` (paper eq. A6).
    lub_cutoff : float
        Centre distance [a] below which pairs get lubrication.
    min_gap : float
        Smallest gap [a] in the two-body functions (paper appendix B cut-off length).
    max_input_overlap : float
        Largest overlap [a] of the input positions accepted; larger overlaps raise
        ``ValueError``.  ``overlap_tol``: accepted alias of ``max_input_overlap``.
    planar : "auto" | bool
        Solve only the ``(x, z)`` system when all spheres share one ``y``.
    far_field : "auto" | "ewald" | "table"
        How the periodic ``M^inf`` of a planar scene is built: direct Ewald sums, or
        interpolation in a per-cell table of the pair tensor (:mod:`.planar_table`);
        ``"auto"`` takes the table when its interpolation error can be kept below
        ``ewald_tol`` with a grid spacing >= 0.05 a (``ewald_tol >= ~6e-8``).
    table_spacing : float or None
        Grid spacing [a] of the planar table (None: chosen from ``ewald_tol``).
    far_field_precision : "double" | "single"
        Arithmetic of the inversion ``(M^inf)^-1`` (LAPACK ``potrf``/``potri``).  The far
        field is smooth and well conditioned, so single precision (~2x faster) costs an
        error of ~``cond(M^inf) * 6e-8`` relative; measured against ``ewald_tol`` in
        ``benchmarks/bench_performance.py``.  Lubrication and the solve stay double.
    """

    ewald_tol: float = 1e-10
    xi: float | None = None
    lubrication: bool = True
    lub_cutoff: float = DEFAULT_CUTOFF
    min_gap: float = DEFAULT_MIN_GAP
    max_input_overlap: float = DEFAULT_OVERLAP_TOL
    planar: object = "auto"
    far_field: str = "auto"
    table_spacing: float | None = None
    far_field_precision: str = "double"

    def __post_init__(self):
        if not (np.isfinite(self.ewald_tol) and self.ewald_tol > 0):
            raise ValueError(f"ewald_tol (alias tol) must be positive, got {self.ewald_tol!r}")
        if self.xi is not None and not self.xi > 0:
            raise ValueError(f"xi must be positive, got {self.xi!r}")
        if not self.lub_cutoff > 2.0:
            raise ValueError(f"lub_cutoff must exceed 2 (contact), got {self.lub_cutoff!r}")
        if not self.min_gap > 0:
            raise ValueError(f"min_gap must be positive, got {self.min_gap!r}")
        if not self.max_input_overlap >= 0:
            raise ValueError(f"max_input_overlap (alias overlap_tol) must be >= 0 [a], got "
                             f"{self.max_input_overlap!r}")
        if self.planar not in ("auto", True, False):
            raise ValueError(f"planar must be 'auto', True or False, got {self.planar!r}")
        if self.far_field not in ("auto", "ewald", "table"):
            raise ValueError(f"far_field must be 'auto', 'ewald' or 'table', got {self.far_field!r}")
        if self.table_spacing is not None and not self.table_spacing > 0:
            raise ValueError(f"table_spacing must be positive, got {self.table_spacing!r}")
        if self.far_field_precision not in FAR_FIELD_PRECISIONS:
            raise ValueError(f"far_field_precision must be one of {FAR_FIELD_PRECISIONS}, "
                             f"got {self.far_field_precision!r}")
