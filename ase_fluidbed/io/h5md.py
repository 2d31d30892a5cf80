"""H5MD trajectories of sphere suspensions (h5py), readable by MDAnalysis as they are.

File layout (``F`` frames, ``N`` spheres; H5MD 1.1, https://nongnu.org/h5md/)::

    /h5md                       version=[1, 1]; author(name); creator(name, version)
    /particles/trajectory
        box                     dimension=3, boundary=("periodic"|"none",)*3
            edges/{step,time,value (F, 3)}      only for periodic scenes
        position/{step,time,value (F, N, 3)}    UNWRAPPED centres
        velocity/{step,time,value (F, N, 3)}
        terminal_velocity/{step,time,value (F, N, 3)}   when the dynamics stores it
        species (N,) int32      atomic number of the marker symbol (2 He mobile, 18 Ar fixed)
        fixed   (N,) bool       True for fixed (distributor) spheres
        radius  (N,) float64    units a
        mass    (N,) float64    1
    /observables
        E/{step,time,value (F,)}    mean |U|^2 over mobile spheres   [U0^2]
        H/{step,time,value (F,)}    mean z of mobile spheres         [a]
        dt/{step,time,value (F,)}   time between stored frames       [a/U0]
    /parameters                 attrs: units (JSON), metadata (JSON, when given)

``step`` and ``time`` are one pair of datasets hard-linked into every element (the
H5MD spec allows sharing), so they can never disagree between elements.

Why the layout is what it is (requirements of ``MDAnalysis.coordinates.H5MD``, read
from its source, MDAnalysis 2.11):

* the particle group is named ``trajectory`` because ``H5MDReader.parse_n_atoms`` --
  what ``mda.Universe(path)`` uses to build a minimal topology without a topology file
  -- looks only at ``particles/trajectory/{position,velocity,force}/value``;
* ``box`` must carry ``dimension == 3`` (else ``ValueError``); ``edges/value`` of shape
  ``(F, 3)`` is read as an orthorhombic box; no ``edges`` gives ``dimensions = None``;
* every ``unit`` attribute on ``position/value``, ``velocity/value`` and ``time`` must
  be one of the reader's known strings (an unknown one raises ``RuntimeError`` even
  with ``convert_units=False``) and must be present (absent units raise ``ValueError``
  under the default ``convert_units=True``).  There is no "reduced" unit, so the
  ``unit`` attributes are MDAnalysis' *base* units ``Angstrom``, ``ps`` and
  ``Angstrom ps-1``: the conversion factor is 1 and the numbers arrive unchanged.
  **They are reduced units** (length ``a``, time ``a/U0``, velocity ``U0``), which is
  written in a ``reduced_unit`` attribute on every dataset and in ``/parameters``;
* every group under ``/observables`` must hold a ``value`` dataset with at least ``F``
  rows (it is indexed by frame and copied into ``ts.data``);
* the reader has no notion of the frame interval, so ``u.trajectory.dt`` would default
  to 1 "ps" with a warning; ``Timestep.dt`` returns ``ts.data["dt"]`` when present,
  hence the ``/observables/dt`` series.

Crash safety: frames are buffered in memory and written in blocks of ``flush_every``,
each followed by ``H5Fflush``.  Between two flushes the library touches nothing on
disk, and a flush only *adds* compressed chunks (chunks are aligned to flush blocks) and
rewrites small uncompressed ones with unchanged old bytes, so a process killed -- even
by SIGKILL -- leaves a file that opens and holds every frame up to the last completed
flush.  The remaining risk is a kill during the few in-place metadata writes of a
flush itself (and the first flush after an append, which completes the last, partial
chunk of the earlier run).  SWMR / ``libver="latest"`` were not used: their v3
superblock marks the file "open for writing" and after a crash plain readers
(MDAnalysis) refuse it until ``h5clear -s`` is run.  HDF5's file locking also means the
file cannot be opened by a reader while the writer holds it open.
"""
from __future__ import annotations

import json
import os
import warnings

import numpy as np

from ._frames import (TERMINAL_VELOCITY, bed_observables, build_atoms, frame_arrays,
                      frame_time_step)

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


class H5MDWriter:
    """Write a run to an H5MD file, frame by frame, from the Atoms the dynamics mutates.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (``.h5md`` lets ``mda.Universe(path)`` pick the H5MD reader).
    atoms : ase.Atoms
        The suspension (:mod:`ase_fluidbed.spheres` convention).  :meth:`write` with no
        argument snapshots it; the writer keeps a reference, not a copy.
    mode : {"w", "a"}
        ``"w"`` creates/overwrites; ``"a"`` appends to an existing ase_fluidbed file
        (created if missing).  Before anything is written the existing file is checked:
        same number of spheres, same fixed mask and radii, same periodicity.
    flush_every : int
        Frames buffered in memory between writes+flushes to disk (default 10).  A
        killed run loses at most the frames since the last flush.
    metadata : dict, optional
        Run settings, stored as a JSON string in ``/parameters`` attribute ``metadata``
        (on append: ``metadata@frame<K>``, K the first appended frame).
    dynamics : ase.md.md.MolecularDynamics, optional
        Source of the time (``get_time()``, reduced ``a/U0``) and step (``nsteps``) of
        each frame.  :meth:`attach` sets it for you.
    compression : str, optional
        HDF5 filter for all datasets (default ``"gzip"``, readable everywhere).
    compression_opts : int, optional
        Filter level (default 4).

    Notes
    -----
    Time of a frame, in order of precedence: ``write(time=...)``, ``dynamics.get_time()``,
    ``atoms.info["time"]``; without any, the frame index is stored as time (and a
    warning is given once).  Units are reduced throughout; see the module docstring for
    why the ``unit`` attributes read ``Angstrom``/``ps``.

    Examples
    --------
    >>> with H5MDWriter("run.h5md", atoms, metadata=settings) as w:   # doctest: +SKIP
    ...     w.attach(dyn, interval=10)
    ...     dyn.run(1000)
    """

    def __init__(self, path, atoms, *, mode="w", flush_every=10, metadata=None,
                 dynamics=None, compression="gzip", compression_opts=4):
        h5py = _require_h5py()
        if mode not in ("w", "a"):
            raise ValueError(f"mode must be 'w' or 'a', got {mode!r}")
        flush_every = int(flush_every)
        if flush_every < 1:
            raise ValueError(f"flush_every must be >= 1, got {flush_every}")
        self.path = os.fspath(path)
        self.atoms = atoms
        self.flush_every = flush_every
        self.dynamics = dynamics
        self._compression = dict(compression=compression, compression_opts=compression_opts,
                                 shuffle=compression is not None)
        first = frame_arrays(atoms)
        self.n_atoms = len(atoms)
        self._fixed = first["fixed"]
        self._radius = first["radius"]
        self._periodic = first["box"] is not None
        self._buffer = []
        self._warned_time = False
        self._closed = False
        meta_json = None if metadata is None else json.dumps(metadata, default=_json_default,
                                                             sort_keys=True)

        if mode == "a" and os.path.exists(self.path):
            # Validate with a read-only handle first: a refused append must leave the file
            # byte-identical, and even opening r+ may touch it.
            with _open_for_read(self.path) as f:
                lay = _inspect(f, self.path, for_append=True)
            self._check_compatible(lay)
            try:
                self._f = h5py.File(self.path, "r+")
            except OSError as exc:
                raise OSError(f"{self.path}: cannot reopen for appending ({exc}); close "
                              "other handles on it first (an MDAnalysis Universe keeps "
                              "its file open until u.trajectory.close())") from exc
            self._n_written = lay.n_frames
            if lay.n_frames < max(lay.lengths.values()):
                warnings.warn(f"{self.path}: time series of unequal length {lay.lengths} "
                              f"or unreadable final chunks (killed during a flush?); truncating all "
                              f"to {lay.n_frames} "
                              "frames before appending", RuntimeWarning, stacklevel=2)
            self._bind_datasets()
            self._resize(lay.n_frames)
            self._last_time = lay.last_time
            self._last_step = lay.last_step
            self._dt0_provisional = lay.n_frames < 2
            if meta_json is not None:
                self._f["parameters"].attrs[f"metadata@frame{lay.n_frames}"] = meta_json
            self._f.flush()
        else:
            # libver "earliest" keeps superblock v0: the v3 superblock of libver="latest"
            # (and SWMR) records "open for writing", and after a SIGKILL every plain
            # reader refuses the file until `h5clear -s` is run (seen with HDF5 2.0.0,
            # h5py 3.16).
            self._f = h5py.File(self.path, "w", libver="earliest")
            self._n_written = 0
            self._last_time = None
            self._last_step = None
            self._dt0_provisional = True
            self._create_layout(first, meta_json)
            self._bind_datasets()
            self._f.flush()

    # ------------------------------------------------------------------ creation
    def _check_compatible(self, lay):
        if lay.n_atoms != self.n_atoms:
            raise ValueError(f"{self.path}: cannot append {self.n_atoms} spheres to a file "
                             f"holding {lay.n_atoms}")
        if lay.periodic != self._periodic:
            raise ValueError(f"{self.path}: cannot append a "
                             f"{'periodic' if self._periodic else 'free-space'} scene to a "
                             f"{'periodic' if lay.periodic else 'free-space'} file")
        if not np.array_equal(lay.fixed, self._fixed):
            raise ValueError(f"{self.path}: fixed mask differs from the file's "
                             f"({int(lay.fixed.sum())} fixed in file, "
                             f"{int(self._fixed.sum())} in atoms)")
        if not np.allclose(lay.radius, self._radius):
            raise ValueError(f"{self.path}: sphere radii differ from the file's")

    def _create_layout(self, first, meta_json):
        from importlib import metadata as im

        f = self._f
        n = self.n_atoms
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 1], np.int32)
        h.create_group("author").attrs["name"] = os.environ.get("USER", "unknown")
        cr = h.create_group("creator")
        cr.attrs["name"] = "ase_fluidbed"
        try:
            cr.attrs["version"] = im.version("ase_fluidbed")
        except im.PackageNotFoundError:
            cr.attrs["version"] = "unknown"

        g = f.create_group(GROUP)
        # Crash safety decides the chunking.  A compressed chunk that is rewritten gets a
        # different byte stream, so rewriting one that already holds flushed frames can
        # destroy them if the process dies mid-write (seen: 6 of 40 random SIGKILLs gave
        # "filter returned failure" with 64-frame chunks).  So per-particle series are
        # compressed in chunks of cf frames with cf | flush_every: every flush starts a
        # fresh chunk and never touches an old one.  The small 1D series (step, time,
        # observables) stay uncompressed: rewriting an uncompressed chunk writes the old
        # frames' bytes back unchanged, so large chunks are safe there.
        cf = _frames_per_chunk(self.flush_every, 24 * n)
        ct = 1024
        step = g.create_dataset("position/step", shape=(0,), maxshape=(None,), dtype=np.int64,
                                chunks=(ct,))
        time = g.create_dataset("position/time", shape=(0,), maxshape=(None,), dtype=np.float64,
                                chunks=(ct,))
        time.attrs["unit"], time.attrs["reduced_unit"] = _UNITS["time"]

        def element(parent, name, shape, unit=None, description=None):
            grp = parent.create_group(name) if name not in parent else parent[name]
            if grp.name != step.parent.name:
                grp["step"] = step     # hard links: one step/time for all elements
                grp["time"] = time
            per_frame = len(shape) > 1
            chunks = (cf if per_frame else ct,) + tuple(shape[1:])
            v = grp.create_dataset("value", shape=(0,) + tuple(shape[1:]),
                                   maxshape=(None,) + tuple(shape[1:]), dtype=np.float64,
                                   chunks=chunks, fillvalue=np.nan,
                                   **(self._compression if per_frame else {}))
            if unit is not None:
                v.attrs["unit"], v.attrs["reduced_unit"] = unit
            if description:
                v.attrs["description"] = description
            return v

        box = g.create_group("box")
        box.attrs["dimension"] = np.int32(3)
        bnd = "periodic" if self._periodic else "none"
        box.attrs["boundary"] = np.array([bnd] * 3, dtype="S8")
        if self._periodic:
            element(box, "edges", (0, 3), _UNITS["length"])
        element(g, "position", (0, n, 3), _UNITS["length"], "unwrapped sphere centres")
        element(g, "velocity", (0, n, 3), _UNITS["velocity"])
        if first[TERMINAL_VELOCITY] is not None:
            element(g, "terminal_velocity", (0, n, 3), _UNITS["velocity"],
                    "terminal (zero-inertia) velocity stored by the dynamics")
        g.create_dataset("species", data=first["numbers"].astype(np.int32))
        g["species"].attrs["description"] = "atomic number of the marker symbol: 2 (He) " \
                                            "mobile, 18 (Ar) fixed"
        g.create_dataset("fixed", data=self._fixed)
        g["fixed"].attrs["description"] = "True for fixed (distributor) spheres"
        g.create_dataset("radius", data=self._radius)
        g["radius"].attrs["unit"], g["radius"].attrs["reduced_unit"] = _UNITS["length"]
        g.create_dataset("mass", data=np.ones(n))
        g["mass"].attrs["reduced_unit"] = "m"

        obs = f.create_group("observables")
        for name, (unit, desc) in _OBSERVABLES.items():
            v = element(obs, name, (0,), None, desc)
            v.attrs["unit"] = v.attrs["reduced_unit"] = unit

        p = f.create_group("parameters")
        p.attrs["creator"] = "ase_fluidbed"
        p.attrs["layout_version"] = LAYOUT_VERSION
        p.attrs["units"] = json.dumps({
            "length": "a (sphere radius)", "time": "a/U0", "velocity": "U0 (settling speed "
            "of an isolated sphere)", "mass": "m (sphere mass)",
            "note": "unit attributes 'Angstrom', 'ps', 'Angstrom ps-1' are placeholders "
                    "with conversion factor 1 so that MDAnalysis reads the reduced numbers "
                    "unchanged; the true units are the reduced_unit attributes"})
        if meta_json is not None:
            p.attrs["metadata"] = meta_json

    def _bind_datasets(self):
        g = self._f[GROUP]
        self._ds = {"step": g["position/step"], "time": g["position/time"],
                    "position": g["position/value"], "velocity": g["velocity/value"]}
        if "edges" in g["box"]:
            self._ds["box"] = g["box/edges/value"]
        if "terminal_velocity" in g:
            self._ds[TERMINAL_VELOCITY] = g["terminal_velocity/value"]
        for name in _OBSERVABLES:
            self._ds[name] = self._f[f"observables/{name}/value"]

    def _resize(self, n):
        for ds in self._ds.values():
            if ds.shape[0] != n:
                ds.resize(n, axis=0)

    # ------------------------------------------------------------------ writing
    def attach(self, dynamics, interval=1):
        """Attach :meth:`write` to ASE ``dynamics`` and take times/steps from it.

        Parameters
        ----------
        dynamics : ase.md.md.MolecularDynamics
        interval : int
            Write every ``interval`` steps.
        """
        self.dynamics = dynamics
        dynamics.attach(self.write, interval=interval)

    def write(self, atoms=None, time=None, step=None):
        """Buffer one frame (flushed to disk every ``flush_every`` frames).

        Parameters
        ----------
        atoms : ase.Atoms, optional
            Frame to write (default: the Atoms given to the constructor).  Must have the
            same spheres (count, fixed mask) as the file.
        time : float, optional
            Reduced time ``a/U0`` (default: from the dynamics or ``atoms.info``).
        step : int, optional
            Integration step (default: from the dynamics, ``atoms.info`` or the frame
            index).
        """
        if self._closed:
            raise ValueError(f"{self.path}: writer is closed")
        atoms = self.atoms if atoms is None else atoms
        if len(atoms) != self.n_atoms:
            raise ValueError(f"{self.path}: frame has {len(atoms)} spheres, file has "
                             f"{self.n_atoms}")
        fr = frame_arrays(atoms)
        if not np.array_equal(fr["fixed"], self._fixed):
            raise ValueError(f"{self.path}: the fixed mask changed during the run")
        if (fr["box"] is not None) != self._periodic:
            raise ValueError(f"{self.path}: periodicity changed during the run")
        time, step = frame_time_step(atoms, time, step, self.dynamics)
        index = self._n_written + len(self._buffer)
        if step is None:
            step = index
        if time is None:
            if not self._warned_time:
                warnings.warn(f"{self.path}: no time source (pass time=, dynamics= or use "
                              "attach()); storing the frame index as time", stacklevel=2)
                self._warned_time = True
            time = float(index)
        fr["time"], fr["step"] = time, step
        if fr[TERMINAL_VELOCITY] is not None and TERMINAL_VELOCITY not in self._ds:
            self._add_terminal_velocity()
        self._buffer.append(fr)
        # The first flush waits for a second frame so that the frame interval (dt of
        # frame 0) is known and the dt chunk is never rewritten afterwards.
        if len(self._buffer) >= self.flush_every and self.n_frames >= 2:
            self.flush()

    def _add_terminal_velocity(self):
        # First frame carrying terminal velocities after the file was created: add the
        # element now; earlier frames read back as NaN (the fill value).
        g = self._f[GROUP]
        n = self.n_atoms
        cf = g["position/value"].chunks[0]
        grp = g.create_group("terminal_velocity")
        grp["step"] = g["position/step"]
        grp["time"] = g["position/time"]
        v = grp.create_dataset("value", shape=(self._n_written, n, 3), maxshape=(None, n, 3),
                               dtype=np.float64, chunks=(cf, n, 3), fillvalue=np.nan,
                               **self._compression)
        v.attrs["unit"], v.attrs["reduced_unit"] = _UNITS["velocity"]
        self._ds[TERMINAL_VELOCITY] = v

    def flush(self):
        """Write the buffered frames and flush the file to disk."""
        if not self._buffer:
            return
        buf, self._buffer = self._buffer, []
        n0, k = self._n_written, len(buf)
        times = np.array([b["time"] for b in buf])
        prev = np.concatenate([[self._last_time if self._last_time is not None
                                else np.nan], times[:-1]])
        dts = times - prev
        block = {
            "step": np.array([b["step"] for b in buf], np.int64),
            "time": times,
            "position": np.stack([b["positions"] for b in buf]),
            "velocity": np.stack([b["velocities"] for b in buf]),
            "dt": dts,
        }
        eh = np.array([bed_observables(b["positions"], b["velocities"], ~self._fixed)
                       for b in buf]).reshape(k, 2)
        block["E"], block["H"] = eh[:, 0], eh[:, 1]
        if "box" in self._ds:
            block["box"] = np.stack([b["box"] for b in buf])
        if TERMINAL_VELOCITY in self._ds:
            block[TERMINAL_VELOCITY] = np.stack([
                b[TERMINAL_VELOCITY] if b[TERMINAL_VELOCITY] is not None
                else np.full((self.n_atoms, 3), np.nan) for b in buf])
        self._resize(n0 + k)
        for name, data in block.items():
            self._ds[name][n0:n0 + k] = data
        # frame 0 has no previous frame: give it the first interval (once it exists)
        # so that MDAnalysis' ts.dt is right on every frame (0 while it is alone).
        if self._dt0_provisional:
            if n0 + k >= 2:
                t01 = self._ds["time"][0:2]
                self._ds["dt"][0] = t01[1] - t01[0]
                self._dt0_provisional = False
            else:
                self._ds["dt"][0] = 0.0
        self._n_written = n0 + k
        self._last_time = float(times[-1])
        self._last_step = int(block["step"][-1])
        self._f.flush()

    @property
    def n_frames(self):
        """Frames written so far (on disk plus buffered)."""
        return self._n_written + len(self._buffer)

    def close(self):
        """Flush the buffer and close the file (idempotent)."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._closed = True
            self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __call__(self):
        # lets ``dyn.attach(writer, interval=n)`` work like ``dyn.attach(writer.write)``
        self.write()


# ---------------------------------------------------------------------------- reading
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
