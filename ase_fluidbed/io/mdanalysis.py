"""Runs as :class:`MDAnalysis.Universe` objects (H5MD files or in-memory frames).

Units
-----
MDAnalysis labels lengths Å, times ps and velocities Å/ps.  Our numbers are reduced
(length ``a``, time ``a/U0``, velocity ``U0``) and pass through *unchanged*:
``ts.positions`` are in ``a``, ``ts.time`` and ``u.trajectory.dt`` in ``a/U0``, and
everything MDAnalysis derives (MSD in ``a^2``, lag times in ``a/U0``) keeps those
units even where MDAnalysis prints "ps" or "Å".

Topology
--------
Every Universe built here carries ``types`` (``"mobile"`` / ``"fixed"``), ``names``
(``"Si"`` / ``"Ar"``, the marker symbols), ``elements``, ``radii`` (``a``) and
``masses`` (1), so ``u.select_atoms("type mobile")`` picks the mobile spheres.
"""
from __future__ import annotations

import contextlib
import os
import warnings

import numpy as np

from ..spheres import FIXED_SYMBOL, MOBILE_SYMBOL
from ._frames import as_frames, frame_arrays, frame_time_step

MOBILE_TYPE = "mobile"
FIXED_TYPE = "fixed"
MOBILE_SELECTION = f"type {MOBILE_TYPE}"
"""MDAnalysis selection string of the mobile spheres in a Universe from :func:`to_universe`."""


def _require_mda():
    try:
        import MDAnalysis
    except ImportError as exc:
        raise ImportError("this needs MDAnalysis: `pip install MDAnalysis` (it is a "
                          "dependency of ase_fluidbed; your environment lacks it)") from exc
    return MDAnalysis


@contextlib.contextmanager
def _quiet():
    # MDAnalysis warns that it cannot guess types/masses of a minimal topology; we add
    # them right after, so the warnings would only mislead.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*no reference attributes.*")
        yield


def _add_topology(u, fixed, radius):
    fixed = np.asarray(fixed, bool)
    u.add_TopologyAttr("types", np.where(fixed, FIXED_TYPE, MOBILE_TYPE).astype(object))
    u.add_TopologyAttr("names", np.where(fixed, FIXED_SYMBOL, MOBILE_SYMBOL).astype(object))
    u.add_TopologyAttr("elements", np.where(fixed, FIXED_SYMBOL, MOBILE_SYMBOL).astype(object))
    u.add_TopologyAttr("radii", np.asarray(radius, float))
    u.add_TopologyAttr("masses", np.ones(len(fixed)))
    return u


def _timed_memory_reader():
    """A MemoryReader whose frames carry arbitrary times (reduced units)."""
    from MDAnalysis.coordinates.memory import MemoryReader
    from MDAnalysis.lib.util import store_init_arguments

    class TimedMemoryReader(MemoryReader):
        # No ``format`` attribute on purpose: MDAnalysis' metaclass registers a reader
        # only when its class body defines ``format``, so this one stays private and
        # does not replace MemoryReader for "MEMORY".
        @store_init_arguments
        def __init__(self, coordinate_array, times=None, **kwargs):
            self._times = None if times is None else np.asarray(times, float)
            super().__init__(coordinate_array, **kwargs)

        def _read_next_timestep(self, ts=None):
            ts = super()._read_next_timestep(ts)
            if self._times is not None:
                ts.time = self._times[ts.frame]
            return ts

        def copy(self):
            new = TimedMemoryReader(
                self.coordinate_array.copy(), times=self._times, order=self.stored_order,
                dimensions=self.dimensions_array.copy(), dt=self.ts.dt,
                filename=self.filename,
                velocities=None if self.velocity_array is None else self.velocity_array.copy(),
                forces=None if self.force_array is None else self.force_array.copy())
            new[self.ts.frame]
            for auxname, auxread in self._auxs.items():
                new.add_auxiliary(auxname, auxread.copy())
            return new

    return TimedMemoryReader


def frames_to_universe(frames, times=None):
    """In-memory frames -> Universe (the glue behind :func:`to_universe`).

    Parameters
    ----------
    frames : ase.Atoms or sequence of ase.Atoms
        The run; all frames have the same spheres.
    times : array_like, shape (F,), optional
        Reduced times ``a/U0``; default ``atoms.info["time"]`` of each frame, else the
        frame index.

    Returns
    -------
    MDAnalysis.Universe
    """
    mda = _require_mda()
    frames = as_frames(frames)
    nf, n = len(frames), len(frames[0])
    arrays = [frame_arrays(a) for a in frames]
    if times is None:
        ts_ = [frame_time_step(a)[0] for a in frames]
        times = np.arange(nf, dtype=float) if any(t is None for t in ts_) \
            else np.array(ts_, float)
    times = np.asarray(times, float).reshape(-1)
    if len(times) != nf:
        raise ValueError(f"{len(times)} times given for {nf} frames")
    pos = np.stack([a["positions"] for a in arrays]).astype(np.float32)
    vel = np.stack([a["velocities"] for a in arrays]).astype(np.float32)
    if arrays[0]["box"] is not None:
        dims = np.zeros((nf, 6), np.float32)
        dims[:, :3] = np.stack([a["box"] for a in arrays])
        dims[:, 3:] = 90.0
    else:
        dims = None
    dt = float(times[1] - times[0]) if nf > 1 else 0.0
    u = mda.Universe.empty(n, n_residues=1, n_segments=1,
                           atom_resindex=np.zeros(n, int), trajectory=False)
    u.load_new(pos, format=_timed_memory_reader(), order="fac", dimensions=dims,
               velocities=vel, dt=dt, times=times)
    return _add_topology(u, arrays[0]["fixed"], arrays[0]["radius"])


def h5md_to_universe(path):
    """H5MD file (:class:`~ase_fluidbed.io.H5MDWriter`) -> Universe, topology added.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    MDAnalysis.Universe
        Backed by MDAnalysis' own ``H5MDReader`` (streams from disk); observables
        ``E``, ``H``, ``dt`` are in ``ts.data``.
    """
    from .h5md import GROUP, _inspect, _open_for_read

    mda = _require_mda()
    path = os.fspath(path)
    with _open_for_read(path) as f:   # clear errors for foreign/truncated files
        lay = _inspect(f, path)
        if lay.n_frames == 0:
            raise ValueError(f"{path}: holds no frame")
        if lay.n_frames < max(lay.lengths.values()):
            raise ValueError(
                f"{path}: only the first {lay.n_frames} frames are readable (the writer was "
                f"killed during a flush); `ase_fluidbed.io.truncate_h5md(path, "
                f"{lay.n_frames})` drops the rest (resuming the run does it too)")
        if GROUP not in f:
            raise ValueError(f"{path}: MDAnalysis needs the particle group /{GROUP} to "
                             "build a topology-free Universe")
    with _quiet():
        u = mda.Universe(path, format="H5MD", topology_format="MINIMAL")
    return _add_topology(u, lay.fixed, lay.radius)


def to_universe(source, times=None):
    """A run as an :class:`MDAnalysis.Universe`, in reduced units.

    Parameters
    ----------
    source : str, os.PathLike, ase.Atoms or sequence of ase.Atoms
        An H5MD file written by :class:`~ase_fluidbed.io.H5MDWriter`, or in-memory
        frames (e.g. collected from the dynamics).
    times : array_like, shape (F,), optional
        Only for in-memory frames: reduced times ``a/U0`` (default
        ``atoms.info["time"]``, else the frame index).

    Returns
    -------
    MDAnalysis.Universe
        Positions unwrapped (``a``), velocities (``U0``), ``dimensions``
        ``[Lx, Ly, Lz, 90, 90, 90]`` (``None`` in free space), ``ts.time`` and
        ``u.trajectory.dt`` in ``a/U0`` -- MDAnalysis calls these ps, the numbers are
        reduced and unchanged.  Mobile spheres: ``u.select_atoms("type mobile")``.
    """
    if isinstance(source, (str, os.PathLike)):
        if times is not None:
            raise ValueError("times= only applies to in-memory frames; an H5MD file "
                             "carries its own times")
        return h5md_to_universe(source)
    return frames_to_universe(source, times=times)
