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

The package: :mod:`.layout` (names, units, chunking, inspecting a file),
:mod:`.writer` (:class:`H5MDWriter`), :mod:`.reader` (frames, arrays, metadata).
"""
from __future__ import annotations

from .layout import GROUP, LAYOUT_VERSION, _inspect, _open_for_read  # noqa: F401 (io's own)
from .reader import (h5md_fixed_mask, h5md_frame_count, read_h5md, read_h5md_arrays,
                     read_h5md_metadata, read_h5md_observables, truncate_h5md)
from .writer import H5MDWriter

__all__ = ["GROUP", "H5MDWriter", "h5md_fixed_mask", "h5md_frame_count", "read_h5md",
           "read_h5md_arrays", "read_h5md_metadata", "read_h5md_observables", "truncate_h5md"]
