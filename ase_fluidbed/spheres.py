"""How a sphere suspension is stored in an :class:`ase.Atoms` (the thin ASE layer).

Convention (used by the calculator, the dynamics, the scenes and all writers):

* one atom per sphere; mobile spheres have the symbol ``Si``, fixed (distributor)
  spheres ``Ar`` -- only so that viewers colour them apart and draw them at their size
  (``ase gui`` draws 0.89 x the covalent radius in Å: 0.99 for Si, 0.94 for Ar, against
  the sphere radius 1); the symbol carries no physics.  Files written before 0.2 marked
  mobile spheres ``He``; readers map that legacy marker to ``Si``;
* ``atoms.arrays["radius"]``: ``(N,)`` float, sphere radius in units of ``a`` (all 1);
* ``atoms.arrays["fixed"]``: ``(N,)`` bool, True for fixed spheres, *and* an
  :class:`ase.constraints.FixAtoms` constraint on the same indices (the constraint is
  what ASE tools understand; the array survives formats that drop constraints);
* masses are 1 (reduced units, see :mod:`ase_fluidbed.units`), so momenta are velocities;
* ``atoms.cell`` is the periodic cell ``diag(Lx, Ly, Lz)`` in units of ``a``;
  ``pbc`` is all True (Ewald far field) or all False (free space).
"""
from __future__ import annotations

import numpy as np

from .units import MASS, RADIUS

MOBILE_SYMBOL = "Si"
FIXED_SYMBOL = "Ar"
#: The mobile marker of files written before 0.2 (``ase gui`` drew it at 0.25 of its size).
LEGACY_MOBILE_SYMBOL = "He"


def make_spheres(positions, cell=None, fixed=None, velocities=None):
    """Build the :class:`ase.Atoms` of a sphere suspension.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres in units of ``a``.
    cell : array_like, shape (3,), optional
        Orthorhombic periodic lengths ``(Lx, Ly, Lz)`` in units of ``a``; ``None``
        means free space (``pbc=False``).
    fixed : array_like of bool, shape (N,), optional
        True for fixed spheres (default: none fixed).
    velocities : array_like, shape (N, 3), optional
        Sphere velocities in units of ``U0`` (fixed spheres are set to zero).

    Returns
    -------
    ase.Atoms
    """
    from ase import Atoms
    from ase.constraints import FixAtoms

    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    n = len(positions)
    fixed = np.zeros(n, bool) if fixed is None else np.asarray(fixed, dtype=bool).reshape(n)
    symbols = [FIXED_SYMBOL if f else MOBILE_SYMBOL for f in fixed]
    if cell is None:
        atoms = Atoms(symbols, positions=positions, pbc=False)
    else:
        cell = np.asarray(cell, dtype=float).reshape(3)
        atoms = Atoms(symbols, positions=positions, cell=np.diag(cell), pbc=True)
    atoms.set_masses(np.full(n, MASS))
    atoms.new_array("radius", np.full(n, RADIUS))
    atoms.new_array("fixed", fixed.copy())
    if fixed.any():
        atoms.set_constraint(FixAtoms(mask=fixed))
    if velocities is not None:
        v = np.array(velocities, dtype=float).reshape(n, 3)
        v[fixed] = 0.0
        atoms.set_velocities(v)
    return atoms


def fixed_mask(atoms):
    """The ``(N,)`` bool mask of fixed spheres of ``atoms``.

    Read from the :class:`ase.constraints.FixAtoms` constraints (what ASE users set),
    falling back to ``atoms.arrays["fixed"]`` for files that drop constraints.
    """
    from ase.constraints import FixAtoms

    mask = np.zeros(len(atoms), bool)
    found = False
    for c in atoms.constraints:
        if isinstance(c, FixAtoms):
            mask[c.index] = True
            found = True
    if not found and "fixed" in atoms.arrays:
        mask = np.asarray(atoms.arrays["fixed"], bool).copy()
    return mask


def periodic_lengths(atoms):
    """``(Lx, Ly, Lz)`` of an orthorhombic periodic ``atoms``, or ``None`` if not periodic.

    Raises
    ------
    ValueError
        For mixed periodicity or a non-orthorhombic cell (not supported).
    """
    pbc = np.asarray(atoms.pbc, bool)
    if not pbc.any():
        return None
    if not pbc.all():
        raise ValueError(
            f"mixed periodicity pbc={pbc.tolist()} is not supported: use all True "
            "(Ewald-summed periodic far field) or all False (free space)")
    cell = np.asarray(atoms.cell[:], float)
    off = cell - np.diag(np.diag(cell))
    if np.abs(off).max() > 1e-12 * max(1.0, np.abs(cell).max()):
        raise ValueError("only orthorhombic cells are supported; got cell\n" + str(cell))
    return np.diag(cell).copy()
