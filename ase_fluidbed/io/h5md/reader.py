"""Reading H5MD trajectories back: ``ase.Atoms`` frames, plain arrays, metadata and
observables, truncation (layout in :mod:`ase_fluidbed.io.h5md`)."""
from __future__ import annotations

import json
import os
import warnings

import numpy as np

from .._frames import build_atoms
from .layout import GROUP, _inspect, _open_for_read, _require_h5py


def _normalise_index(index, n_frames):
    if isinstance(index, str):
        from ase.io.formats import string2index
        index = string2index(index)
    if isinstance(index, (int, np.integer)):
        i = int(index)
        if not -n_frames <= i < n_frames:
            raise IndexError(f"frame {i} out of range for {n_frames} frames")
        return [i % n_frames], True
    if isinstance(index, slice):
        return list(range(n_frames))[index], False
    raise TypeError(f"index must be int, slice or str, got {type(index).__name__}")


def read_h5md(path, index=-1):
    """Read frames of an H5MD file back into ``ase.Atoms``.

    Parameters
    ----------
    path : str or os.PathLike
        File written by :class:`H5MDWriter` (other H5MD files with a
        ``particles/<group>/position`` element are read too, with defaults for what they
        lack: no fixed spheres, radius 1).
    index : int, slice or str
        Frame(s), ASE-style (``-1`` last, ``":"`` all, ``"::10"``...).  Default ``-1``.

    Returns
    -------
    ase.Atoms or list of ase.Atoms
        One Atoms for an integer index, else a list.  Each has the unwrapped positions
        (units ``a``), velocities (``U0``), cell/pbc, ``radius``/``fixed`` arrays,
        ``FixAtoms`` constraint, ``terminal_velocity`` when stored, and
        ``info["time"]`` (``a/U0``) / ``info["step"]``.

    Raises
    ------
    FileNotFoundError, OSError
        Missing, truncated or non-HDF5 file.
    ValueError
        HDF5 file without the required datasets or with inconsistent shapes.
    """
    with _open_for_read(path) as f:
        lay = _inspect(f, os.fspath(path))
        if lay.n_frames < max(lay.lengths.values()):
            warnings.warn(f"{path}: time series of unequal length {lay.lengths} or unreadable "
                          f"final chunks (killed during a flush?); reading "
                          f"the first {lay.n_frames} frames", RuntimeWarning, stacklevel=2)
        if lay.n_frames == 0:
            raise ValueError(f"{path}: holds no frame")
        frames, single = _normalise_index(index, lay.n_frames)
        g = f[GROUP] if GROUP in f else f["particles"][list(f["particles"])[0]]
        sel = np.array(frames, int)

        def take(name):
            if name not in g:
                return None
            ds = g[name]
            if not len(sel):
                return np.empty((0,) + ds.shape[1:], ds.dtype)
            steps = np.diff(sel)
            if len(sel) == 1 or (steps[0] > 0 and np.all(steps == steps[0])):
                # regular stride: a hyperslab read (fast) instead of fancy indexing
                stride = int(steps[0]) if len(sel) > 1 else 1
                return ds[int(sel[0]):int(sel[-1]) + 1:stride]
            # h5py fancy indexing needs increasing unique indices: read sorted, reorder
            uniq, inv = np.unique(sel, return_inverse=True)
            return ds[uniq.tolist()][inv]

        pos = take("position/value")
        vel = take("velocity/value")
        tv = take("terminal_velocity/value")
        box = take("box/edges/value")
        t = take("position/time")
        st = take("position/step")
        species = np.asarray(g["species"][()]) if "species" in g else None
        out = []
        for j in range(len(sel)):
            b = None
            if box is not None:
                b = np.asarray(box[j], float)
                if b.shape == (3, 3):   # H5MD allows a matrix; we only write the diagonal
                    b = np.diag(b)
            out.append(build_atoms(
                pos[j], box=b, fixed=lay.fixed,
                velocities=None if vel is None else vel[j], radius=lay.radius,
                numbers=species, terminal_velocity=None if tv is None else tv[j],
                time=None if t is None else t[j], step=None if st is None else st[j]))
    return out[0] if single else out


def read_h5md_arrays(path, frames=None):
    """Whole-trajectory arrays of an H5MD file (the analysis layer reads files this way).

    Parameters
    ----------
    path : str or os.PathLike
        File written by :class:`H5MDWriter` (any other H5MD ``/particles/<group>`` is
        read too, with no fixed spheres and radius 1 where it lacks ``fixed``/``radius``).
    frames : slice, int or sequence of int, optional
        Frames to read (default all).  A slice is read as a hyperslab (fast).

    Returns
    -------
    dict
        ``times`` (F,) [a/U0], ``positions`` (F, N, 3) [a] (unwrapped), ``velocities``
        (F, N, 3) [U0] (zeros when the file has none), ``fixed`` (N,) bool, ``radius``
        (N,) [a], ``box`` (3,) [a] or None, ``steps`` (F,) or None, ``metadata`` (dict or
        None).

    Raises
    ------
    FileNotFoundError, OSError, ValueError
        Missing or unreadable file, or no frames.
    """
    path = os.fspath(path)
    with _open_for_read(path) as f:
        lay = _inspect(f, path)
        n = lay.n_frames
        if n == 0:
            raise ValueError(f"{path}: holds no frame")
        g = f[GROUP] if GROUP in f else f["particles"][list(f["particles"])[0]]
        if frames is None:
            sel = slice(0, n)
        elif isinstance(frames, slice):
            sel = slice(*frames.indices(n))
        elif np.isscalar(frames):
            i = int(frames) % n
            sel = slice(i, i + 1)
        else:
            idx = np.asarray(frames, int) % n
            uniq, inv = np.unique(idx, return_inverse=True)
            sel = (uniq, inv)

        def take(name):
            ds = g[name]
            if isinstance(sel, slice):
                return np.asarray(ds[sel])
            return np.asarray(ds[sel[0].tolist()])[sel[1]]

        pos = take("position/value").astype(float)
        vel = take("velocity/value").astype(float) if "velocity" in g else np.zeros_like(pos)
        t = take("position/time").astype(float)
        steps = take("position/step") if "step" in g["position"] else None
        box = None
        if "box" in g and "edges" in g["box"]:
            b = np.asarray(g["box/edges/value"][n - 1], float)
            box = np.diag(b) if b.shape == (3, 3) else b
        meta = None
        if "parameters" in f and "metadata" in f["parameters"].attrs:
            try:
                meta = json.loads(f["parameters"].attrs["metadata"])
            except (TypeError, ValueError):
                meta = None
    return dict(times=t, positions=pos, velocities=vel, fixed=np.asarray(lay.fixed, bool),
                radius=np.asarray(lay.radius), box=box, steps=steps, metadata=meta)


def h5md_fixed_mask(path):
    """The fixed-sphere mask ``(N,)`` an H5MD file stores, or None where it marks none."""
    with _open_for_read(path) as f:
        g = f[GROUP] if GROUP in f else f["particles"][list(f["particles"])[0]]
        return np.asarray(g["fixed"][()], bool) if "fixed" in g else None


def h5md_frame_count(path):
    """Number of complete, readable frames of an H5MD file (what :func:`read_h5md` reads)."""
    with _open_for_read(path) as f:
        return int(_inspect(f, os.fspath(path)).n_frames)


def read_h5md_metadata(path):
    """The run metadata stored by :class:`H5MDWriter`.

    Returns
    -------
    dict
        ``{"metadata": {...}, "metadata@frame<K>": {...}, ...}`` (decoded JSON), empty
        if none was stored.
    """
    with _open_for_read(path) as f:
        if "parameters" not in f:
            return {}
        return {k: json.loads(v) for k, v in f["parameters"].attrs.items()
                if k.startswith("metadata")}


def read_h5md_observables(path):
    """The ``/observables`` time series of an H5MD file.

    Returns
    -------
    dict of str -> ndarray, shape (F,)
        ``"time"`` (``a/U0``), ``"step"``, ``"E"`` (``U0^2``), ``"H"`` (``a``), ``"dt"``.
    """
    with _open_for_read(path) as f:
        lay = _inspect(f, os.fspath(path))
        n = lay.n_frames
        out = {}
        if "observables" in f:
            for name, grp in f["observables"].items():
                if "value" in grp:
                    out[name] = np.asarray(grp["value"][:n])
                    if "time" not in out and "time" in grp:
                        out["time"] = np.asarray(grp["time"][:n])
                        out["step"] = np.asarray(grp["step"][:n]) if "step" in grp else None
        return out


def truncate_h5md(path, n_frames):
    """Drop every frame after the first ``n_frames`` of an H5MD file written here.

    Used when resuming from a checkpoint older than the last flushed frame, so the
    resumed run does not duplicate frames.  Only time-series datasets (``value``, ``step``,
    ``time`` of the particle and observable groups) are resized; a request to *grow*
    the file raises.
    """
    h5py = _require_h5py()
    n_frames = int(n_frames)
    with h5py.File(path, "r+") as f:
        series = []

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and name.rsplit("/", 1)[-1] in ("value", "step", "time") \
                    and (name.startswith("particles/") or name.startswith("observables/")) \
                    and obj.ndim >= 1 and obj.maxshape[0] is None:
                series.append(obj)
        f.visititems(visit)
        for d in series:
            if d.shape[0] < n_frames:
                raise ValueError(f"{path}: {d.name} holds {d.shape[0]} frames < {n_frames}")
        for d in series:
            if d.shape[0] > n_frames:
                d.resize(n_frames, axis=0)
