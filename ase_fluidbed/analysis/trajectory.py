"""Trajectories of a run as arrays: loading (H5MD through :mod:`ase_fluidbed.io`) and
the components a scene moves in.

The kernels of :mod:`ase_fluidbed.analysis` work on

* ``times`` (T,) [a/U0], equally spaced (a few functions accept unequal spacing, see
  each docstring),
* ``positions`` (T, N, 3) [a], **unwrapped** centres,
* ``velocities`` (T, N, 3) [U0],
* ``mobile`` (N,) bool (True for mobile spheres; fixed distributor spheres are False).

:func:`load_trajectory` is the thin loader from an H5MD file written by
:class:`ase_fluidbed.io.H5MDWriter`; :func:`as_trajectory` accepts a path, a
:class:`Trajectory`, a dict or a tuple of arrays.
"""
from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

# ---------------------------------------------------------------------- loading
class Trajectory(NamedTuple):
    """Arrays of one run (reduced units)."""

    times: np.ndarray
    """(T,) [a/U0]"""
    positions: np.ndarray
    """(T, N, 3) unwrapped centres [a]"""
    velocities: np.ndarray
    """(T, N, 3) [U0]"""
    mobile: np.ndarray
    """(N,) bool"""
    radius: np.ndarray | None = None
    """(N,) [a]"""
    box: np.ndarray | None = None
    """(3,) periodic lengths ``(Lx, Ly, Lz)`` [a] (last frame), None in free space"""
    steps: np.ndarray | None = None
    """(T,) integration step of each frame"""
    metadata: dict | None = None
    """Run settings stored in the file (``/parameters`` attribute ``metadata``)."""


def load_trajectory(path, frames=None):
    """Read a run from an H5MD file into a :class:`Trajectory`.

    Parameters
    ----------
    path : str or os.PathLike
        File written by :class:`ase_fluidbed.io.H5MDWriter` (particle group
        ``/particles/trajectory``; any other H5MD ``/particles/<group>`` is read too,
        with no fixed spheres and radius 1 when it lacks ``fixed``/``radius``).
    frames : slice, int or sequence of int, optional
        Frames to read (default all).  A slice is read as a hyperslab (fast).

    Returns
    -------
    Trajectory
        Velocities are zeros when the file has none.

    Raises
    ------
    FileNotFoundError, OSError, ValueError
        Missing or unreadable file, or no frames.
    """
    from ..io.h5md import read_h5md_arrays

    d = read_h5md_arrays(path, frames)
    return Trajectory(d["times"], d["positions"], d["velocities"], ~d["fixed"], d["radius"],
                      d["box"], d["steps"], d["metadata"])


def as_trajectory(source):
    """Coerce a path, :class:`Trajectory`, dict or tuple into a :class:`Trajectory`.

    Parameters
    ----------
    source : str, os.PathLike, Trajectory, dict or tuple
        A path is loaded with :func:`load_trajectory`; a dict needs keys ``times``,
        ``positions``, ``velocities`` and optionally ``mobile`` (default all), ``box``;
        a tuple is ``(times, positions, velocities[, mobile])``.

    Returns
    -------
    Trajectory
    """
    if isinstance(source, Trajectory):
        return source
    if isinstance(source, (str, os.PathLike)):
        return load_trajectory(source)
    if isinstance(source, dict):
        d = dict(source)
    else:
        items = tuple(source)
        keys = ("times", "positions", "velocities", "mobile")
        d = dict(zip(keys, items))
    t = np.asarray(d["times"], float)
    pos = np.asarray(d["positions"], float)
    vel = np.asarray(d["velocities"], float)
    if pos.ndim != 3 or pos.shape[-1] != 3 or vel.shape != pos.shape or len(t) != len(pos):
        raise ValueError(f"need times (T,), positions and velocities (T, N, 3); got "
                         f"{t.shape}, {pos.shape}, {vel.shape}")
    mob = d.get("mobile")
    mob = np.ones(pos.shape[1], bool) if mob is None else np.asarray(mob, bool)
    return Trajectory(t, pos, vel, mob, d.get("radius"), d.get("box"), d.get("steps"),
                      d.get("metadata"))


# ------------------------------------------------------------------ components
_NAMES = "xyz"


def inplane_components(positions, mobile=None, atol=1e-6):
    """Cartesian components that move: ``(0, 2)`` (x, z) for a planar scene, else
    ``(0, 1, 2)``.

    Planar = every mobile sphere at one ``y`` (within ``atol`` [a]) in the first and
    last frames (the paper's bed is confined to the vertical x--z plane, Sec. II).

    Parameters
    ----------
    positions : array_like, shape (T, N, 3)
    mobile : array_like of bool, shape (N,), optional

    Returns
    -------
    tuple of int
    """
    p = np.asarray(positions, float)
    if mobile is not None:
        p = p[:, np.asarray(mobile, bool)]
    y = p[[0, -1], :, 1]
    return (0, 2) if np.ptp(y) <= atol else (0, 1, 2)


def components_name(components):
    """``(0, 2) -> "xz"`` (the MDAnalysis ``msd_type`` spelling)."""
    return "".join(_NAMES[c] for c in components)


