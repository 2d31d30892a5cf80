"""Writing H5MD trajectories: :class:`H5MDWriter` (layout and crash safety in
:mod:`ase_fluidbed.io.h5md`)."""
from __future__ import annotations

import json
import os
import warnings

import numpy as np

from .._frames import TERMINAL_VELOCITY, bed_observables, frame_arrays, frame_time_step
from .layout import (GROUP, LAYOUT_VERSION, _OBSERVABLES, _UNITS, _frames_per_chunk, _inspect,
                     _json_default, _open_for_read, _require_h5py)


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
