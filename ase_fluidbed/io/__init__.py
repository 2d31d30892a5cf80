"""File formats for sphere suspensions: H5MD, extended XYZ, LAMMPS, MDAnalysis.

==========================  ==============================================================
:class:`H5MDWriter`         H5MD trajectory (h5py), readable by ``MDAnalysis.Universe(path)``
:func:`read_h5md`           H5MD -> ``ase.Atoms`` (one or a list)
:func:`write_extxyz`        extended XYZ with velocity columns for ``ase gui``
:func:`to_universe`         H5MD file or in-memory frames -> ``MDAnalysis.Universe``
:func:`write_lammps_data`   LAMMPS data file, ``atom_style sphere``
:func:`read_lammps_data`    ... and back
:func:`write_lammps_dump`   LAMMPS text dump (``xu yu zu`` or ``x y z ix iy iz``)
:func:`read_lammps_dump`    ... and back (list of Atoms)
:func:`write_checkpoint`    atomic checkpoint of a run; :func:`read_checkpoint` to resume
==========================  ==============================================================

All numbers are in the reduced units of :mod:`ase_fluidbed.units` (length ``a``, time
``a/U0``, velocity ``U0``), including where a foreign tool labels them Å or ps.
MDAnalysis is imported only by the functions that need it.
"""
from ._frames import frame_arrays
from .checkpoint import read_checkpoint, restore_checkpoint, write_checkpoint
from .extxyz import write_extxyz
from .h5md import (H5MDWriter, h5md_fixed_mask, h5md_frame_count, read_h5md,
                   read_h5md_arrays, read_h5md_metadata, read_h5md_observables, truncate_h5md)
from .lammps import read_lammps_data, read_lammps_dump, write_lammps_data, write_lammps_dump
from .mdanalysis import to_universe

__all__ = [
    "H5MDWriter",
    "frame_arrays",
    "read_h5md",
    "read_h5md_metadata",
    "h5md_frame_count",
    "h5md_fixed_mask",
    "read_h5md_arrays",
    "read_h5md_observables",
    "truncate_h5md",
    "write_checkpoint",
    "read_checkpoint",
    "restore_checkpoint",
    "write_extxyz",
    "to_universe",
    "write_lammps_data",
    "read_lammps_data",
    "write_lammps_dump",
    "read_lammps_dump",
]
