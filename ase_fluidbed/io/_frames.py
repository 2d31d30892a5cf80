"""Glue shared by the writers: ``ase.Atoms`` <-> plain arrays, and the bed observables.

Every format module goes through :func:`frame_arrays` (Atoms -> arrays) and
:func:`build_atoms` (arrays -> Atoms), so the sphere convention of
:mod:`ase_fluidbed.spheres` (symbols, ``radius``/``fixed`` arrays, ``FixAtoms``,
masses 1, orthorhombic cell) is encoded in exactly one place on the I/O side.
The pure array kernels (:func:`bed_observables`) know nothing about ASE.
"""
from __future__ import annotations

import numpy as np

from ase.data import atomic_numbers

from ..spheres import (FIXED_SYMBOL, LEGACY_MOBILE_SYMBOL, MOBILE_SYMBOL, fixed_mask,
                       make_spheres, periodic_lengths)

TERMINAL_VELOCITY = "terminal_velocity"
"""Name of the optional ``(N, 3)`` per-atom array the dynamics may store."""


# --------------------------------------------------------------------------- kernels
def bed_observables(positions, velocities, mobile):
    """Bed observables of one frame (pure array kernel).

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Unwrapped sphere centres, units of ``a``.
    velocities : ndarray, shape (N, 3)
        Sphere velocities, units of ``U0``.
    mobile : ndarray of bool, shape (N,)
        True for mobile spheres (only those enter the averages).

    Returns
    -------
    E : float
        ``mean |U|^2`` over mobile spheres, units of ``U0^2`` (NaN if none is mobile).
    H : float
        Mean height ``z`` of the mobile spheres, units of ``a`` (NaN if none).
    """
    # one definition of E and H in the package: ase_fluidbed.observables (paper Sec. III A)
    from ..observables import kinetic_energy, mean_height

    mobile = np.asarray(mobile, bool)
    if not mobile.any():          # e.g. a distributor-only scene: no warning, just NaN
        return float("nan"), float("nan")
    return float(kinetic_energy(velocities, mobile)), float(mean_height(positions, mobile))


# --------------------------------------------------------------------------- Atoms -> arrays
def frame_arrays(atoms):
    """Everything a writer needs from one frame, as plain arrays.

    Parameters
    ----------
    atoms : ase.Atoms
        A sphere suspension following :mod:`ase_fluidbed.spheres`.

    Returns
    -------
    dict
        ``positions`` (N, 3) float, units ``a`` (as stored: unwrapped);
        ``velocities`` (N, 3) float, units ``U0``;
        ``box`` (3,) float ``(Lx, Ly, Lz)`` or ``None`` for free space;
        ``fixed`` (N,) bool; ``radius`` (N,) float, units ``a``;
        ``numbers`` (N,) int (atomic numbers of the marker symbols);
        ``terminal_velocity`` (N, 3) float or ``None``.
    """
    n = len(atoms)
    fixed = fixed_mask(atoms)
    radius = np.asarray(atoms.arrays["radius"], float).copy() if "radius" in atoms.arrays \
        else np.ones(n)
    tv = atoms.arrays.get(TERMINAL_VELOCITY)
    return {
        "positions": np.array(atoms.positions, float),
        # ASE stores momenta; masses are 1 by convention but divide anyway so that a
        # foreign Atoms with real masses still yields velocities.
        "velocities": np.array(atoms.get_velocities(), float) if atoms.has("momenta")
        else np.zeros((n, 3)),
        "box": periodic_lengths(atoms),
        "fixed": fixed,
        "radius": radius,
        "numbers": np.array(atoms.numbers, int),
        TERMINAL_VELOCITY: None if tv is None else np.array(tv, float).reshape(n, 3),
    }


def frame_time_step(atoms, time=None, step=None, dynamics=None):
    """Resolve the (time, step) of a frame from the available sources.

    Precedence: explicit arguments, then ``dynamics.get_time()`` / ``dynamics.nsteps``,
    then ``atoms.info["time"]`` / ``atoms.info["step"]``.  Missing entries are returned
    as ``None`` (the caller decides the fallback).

    Returns
    -------
    time : float or None
        Reduced time, units ``a/U0``.
    step : int or None
        Integration step.
    """
    if dynamics is not None:
        if time is None and hasattr(dynamics, "get_time"):
            time = dynamics.get_time()
        if step is None and hasattr(dynamics, "nsteps"):
            step = dynamics.nsteps
    info = getattr(atoms, "info", {}) or {}
    if time is None and "time" in info:
        time = info["time"]
    if step is None and "step" in info:
        step = info["step"]
    return (None if time is None else float(time)), (None if step is None else int(step))


# --------------------------------------------------------------------------- arrays -> Atoms
def build_atoms(positions, *, box=None, fixed=None, velocities=None, radius=None,
                numbers=None, terminal_velocity=None, time=None, step=None):
    """Inverse of :func:`frame_arrays`: an ``ase.Atoms`` following the sphere convention.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres (kept as given, i.e. unwrapped), units ``a``.
    box : array_like, shape (3,), optional
        ``(Lx, Ly, Lz)``; ``None`` means free space.
    fixed : array_like of bool, shape (N,), optional
    velocities : array_like, shape (N, 3), optional
        Units ``U0`` (fixed spheres end at 0: ``FixAtoms`` adjusts their momenta).
    radius : array_like, shape (N,), optional
        Units ``a`` (default 1).
    numbers : array_like of int, shape (N,), optional
        Atomic numbers; default from ``fixed`` (Si mobile, Ar fixed; the legacy He
        marker of older files reads as Si).
    terminal_velocity : array_like, shape (N, 3), optional
        Stored in ``atoms.arrays["terminal_velocity"]``; skipped if all NaN.
    time, step : float, int, optional
        Stored in ``atoms.info``.

    Returns
    -------
    ase.Atoms
    """
    atoms = make_spheres(positions, cell=box, fixed=fixed)
    n = len(atoms)
    if numbers is not None:
        numbers = np.asarray(numbers, int).reshape(n)
        # Only override when the file carries real element numbers (foreign files may
        # store 0-based species ids; the fixed mask already chose He/Ar then).
        if np.all(numbers > 0):
            # the legacy mobile marker (He, drawn at a quarter of the sphere's size)
            legacy = atomic_numbers[LEGACY_MOBILE_SYMBOL]
            atoms.numbers = np.where(numbers == legacy, atomic_numbers[MOBILE_SYMBOL], numbers)
    if radius is not None:
        atoms.arrays["radius"][:] = np.asarray(radius, float).reshape(n)
    if velocities is not None:
        # set_velocities goes through the masses (1), i.e. momenta == velocities.
        atoms.set_velocities(np.asarray(velocities, float).reshape(n, 3))
    if terminal_velocity is not None:
        tv = np.asarray(terminal_velocity, float).reshape(n, 3)
        if not np.all(np.isnan(tv)):
            atoms.new_array(TERMINAL_VELOCITY, tv)
    if time is not None:
        atoms.info["time"] = float(time)
    if step is not None:
        atoms.info["step"] = int(step)
    return atoms


def symbols_for(fixed):
    """Marker symbols (``Si`` mobile, ``Ar`` fixed) for a ``(N,)`` bool mask."""
    return np.where(np.asarray(fixed, bool), FIXED_SYMBOL, MOBILE_SYMBOL)


def as_frames(source):
    """Normalise ``Atoms`` or a sequence of ``Atoms`` to a non-empty list.

    Raises
    ------
    ValueError
        If there is no frame, or the frames disagree on the number of spheres.
    """
    from ase import Atoms

    frames = [source] if isinstance(source, Atoms) else list(source)
    if not frames:
        raise ValueError("no frames given")
    n = len(frames[0])
    bad = [i for i, a in enumerate(frames) if len(a) != n]
    if bad:
        raise ValueError(f"frames have different numbers of spheres: frame 0 has {n}, "
                         f"frame {bad[0]} has {len(frames[bad[0]])}")
    return frames
