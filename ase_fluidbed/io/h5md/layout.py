"""The H5MD file layout of :mod:`ase_fluidbed.io.h5md`: names, units, chunking, and
the inspection of an existing file (its layout version, frames, what it holds)."""
from __future__ import annotations

import os

import numpy as np

GROUP = "particles/trajectory"

# unit attribute MDAnalysis parses (identity conversion) and the honest reduced label.
_UNITS = {
    "length": ("Angstrom", "a"),
    "time": ("ps", "a/U0"),
    "velocity": ("Angstrom ps-1", "U0"),
}
_OBSERVABLES = {
    "E": ("U0^2", "mean |U|^2 over mobile spheres"),
    "H": ("a", "mean height z of mobile spheres"),
    "dt": ("a/U0", "time between this frame and the previous stored frame "
                   "(frame 0: the next interval); read by MDAnalysis as ts.dt"),
}
LAYOUT_VERSION = 1


def _frames_per_chunk(flush_every, frame_bytes, max_bytes=64 << 10):
    """Largest divisor of ``flush_every`` whose chunk stays under ``max_bytes``.

    Small chunks because MDAnalysis reads one frame at a time and reopens the dataset
    for every frame (so HDF5's chunk cache does not help): each frame read decompresses
    a whole chunk.  64 KiB keeps that cheap while gzip still has enough data to work on.
    """
    best = 1
    for c in range(1, flush_every + 1):
        if flush_every % c == 0 and c * frame_bytes <= max_bytes:
            best = c
    return best


def _require_h5py():
    try:
        import h5py
    except ImportError as exc:  # pragma: no cover - h5py is a hard dependency
        raise ImportError("H5MD I/O needs h5py: `pip install h5py`") from exc
    return h5py


def _open_for_read(path):
    """Open ``path`` read-only, turning HDF5's errors into ones that name the file."""
    h5py = _require_h5py()
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such H5MD file")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise OSError(f"{path}: cannot be opened as HDF5 (truncated, corrupted or not an "
                      f"HDF5 file at all): {exc}") from exc


def _json_default(obj):
    # Settings dicts carry numpy scalars/arrays and Paths; store them as plain JSON.
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"metadata value {obj!r} of type {type(obj).__name__} is not "
                    "JSON-serialisable")


class _Layout:
    """What an existing file holds; built by :func:`_inspect` without writing anything."""

    def __init__(self, n_frames, n_atoms, periodic, fixed, radius, has_tv, last_time,
                 last_step, lengths, ours):
        self.n_frames = n_frames
        self.n_atoms = n_atoms
        self.periodic = periodic
        self.fixed = fixed
        self.radius = radius
        self.has_tv = has_tv
        self.last_time = last_time
        self.last_step = last_step
        self.lengths = lengths
        self.ours = ours


def _time_series(f, g):
    out = [g[k] for k in ("position/value", "position/step", "position/time", "velocity/value",
                          "terminal_velocity/value", "box/edges/value") if k in g]
    if "observables" in f:
        out += [f["observables"][k]["value"] for k in f["observables"]
                if "value" in f["observables"][k]]
    return out


def _readable_frames(f, g, n_frames, max_chunks=64):
    """Frames ``[0, n)`` whose chunks all decompress, checking from the end.

    A SIGKILL that lands inside a flush can leave the chunk index on disk pointing at a
    chunk whose bytes were never written (HDF5 may evict metadata before raw data).  Only
    the chunks of the last flush block are at risk, so the tail is read back chunk by
    chunk and the frame count cut before the first chunk that fails; the append path
    then truncates the file there.
    """
    for ds in _time_series(f, g):
        c = ds.chunks[0] if ds.chunks else max(n_frames, 1)
        for _ in range(max_chunks):
            if n_frames == 0:
                break
            start = ((n_frames - 1) // c) * c
            try:
                ds[start:n_frames]
                break
            except OSError:
                n_frames = start
    return n_frames


def _inspect(f, path, *, for_append=False):
    """Validate the structure of an open file; raise ValueError saying what is wrong."""
    if "particles" not in f or len(f["particles"]) == 0:
        raise ValueError(f"{path}: not an H5MD trajectory (no /particles group)")
    if GROUP in f:
        g = f[GROUP]
    else:
        names = list(f["particles"])
        if for_append:
            raise ValueError(f"{path}: no /{GROUP} group (found particles groups {names}); "
                             "only files written by ase_fluidbed can be appended to")
        g = f["particles"][names[0]]
    if "position" not in g or "value" not in g["position"]:
        raise ValueError(f"{path}: missing dataset {g.name}/position/value")
    pos = g["position/value"]
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise ValueError(f"{path}: {pos.name} has shape {pos.shape}, expected (F, N, 3)")
    n_atoms = pos.shape[1]
    ours = "parameters" in f and f["parameters"].attrs.get("creator") == "ase_fluidbed"
    required = ["position/value", "position/step", "position/time"]
    if for_append:
        required += ["velocity/value", "fixed", "radius"]
        if not ours:
            raise ValueError(f"{path}: not written by ase_fluidbed (no /parameters "
                             "creator mark); refusing to append")
        for name in _OBSERVABLES:
            if f"observables/{name}/value" not in f:
                raise ValueError(f"{path}: missing dataset /observables/{name}/value")
    missing = [k for k in required if k not in g]
    if missing:
        raise ValueError(f"{path}: missing dataset(s) " +
                         ", ".join(f"{g.name}/{k}" for k in missing))
    # frame counts of every time series (a kill inside a flush could leave them unequal)
    series = {k: g[k].shape[0] for k in ("position/value", "position/step", "position/time",
                                         "velocity/value", "terminal_velocity/value",
                                         "box/edges/value") if k in g}
    if "observables" in f:
        for name in f["observables"]:
            if "value" in f["observables"][name]:
                series[f"/observables/{name}/value"] = f["observables"][name]["value"].shape[0]
    for k in ("velocity/value", "terminal_velocity/value"):
        if k in g and g[k].shape[1:] != (n_atoms, 3):
            raise ValueError(f"{path}: {g.name}/{k} has shape {g[k].shape}, expected "
                             f"(F, {n_atoms}, 3) like position")
    for k in ("fixed", "radius", "species"):
        if k in g and g[k].shape != (n_atoms,):
            raise ValueError(f"{path}: {g.name}/{k} has shape {g[k].shape}, expected "
                             f"({n_atoms},)")
    n_frames = min(series.values())
    n_frames = _readable_frames(f, g, n_frames)
    periodic = "box" in g and "edges" in g["box"]
    fixed = np.asarray(g["fixed"][()], bool) if "fixed" in g else np.zeros(n_atoms, bool)
    radius = np.asarray(g["radius"][()], float) if "radius" in g else np.ones(n_atoms)
    last_time = float(g["position/time"][n_frames - 1]) if n_frames else None
    last_step = int(g["position/step"][n_frames - 1]) if n_frames else None
    return _Layout(n_frames, n_atoms, periodic, fixed, radius,
                   "terminal_velocity" in g, last_time, last_step, series, ours)
