"""ASE I/O plugin: ``ase.io.read/iread/write`` and ``ase gui`` for the package's H5MD files.

Registered through ASE's ``ase.ioformats`` entry point (``pyproject.toml``) as the
format ``fluidbed-h5md`` for the extension ``.h5md``, so that after a normal install::

    ase.io.read("runs/point/trajectory.h5md", index=":")   # list of Atoms
    for atoms in ase.io.iread("runs/point/trajectory.h5md"):   # streamed
        ...
    ase gui runs/point/trajectory.h5md

Each frame is what :func:`~ase_fluidbed.io.read_h5md` returns: positions [a]
(unwrapped), velocities [U0], the periodic cell, ``radius`` and ``fixed`` arrays, the
``FixAtoms`` constraint, ``terminal_velocity`` when stored, ``info["time"]`` [a/U0].
"""
from __future__ import annotations

from ase.utils.plugins import ExternalIOFormat

#: Frames read per HDF5 access while streaming (one hyperslab read each).
STREAM_BLOCK = 64

H5MD_FORMAT = ExternalIOFormat(
    desc="ase_fluidbed H5MD trajectory (spheres, reduced units a, U0, a/U0)",
    code="+S", module="ase_fluidbed.io.ase_plugin", ext="h5md")


def read_fluidbed_h5md(filename, index=None):
    """Frames ``index`` (a slice, ASE's convention; default all) of an H5MD file, streamed.

    Parameters
    ----------
    filename : str or os.PathLike
    index : slice or int, optional

    Yields
    ------
    ase.Atoms
    """
    from .h5md import h5md_frame_count, read_h5md

    n = h5md_frame_count(filename)
    if index is None:
        index = slice(None)
    if isinstance(index, int):
        index = slice(index, index + 1 if index != -1 else None)
    frames = range(*index.indices(n))
    if (not len(frames) and isinstance(index.start, int) and index.stop is not None
            and index.stop == index.start + 1 and not -n <= index.start < n):
        # ASE turns an int i into slice(i, i + 1): out of range is an IndexError
        raise IndexError(f"frame {index.start} out of range for {n} frames in {filename}")
    for k in range(0, len(frames), STREAM_BLOCK):
        block = frames[k:k + STREAM_BLOCK]
        lo, hi = min(block[0], block[-1]), max(block[0], block[-1])
        frames_read = read_h5md(filename, index=slice(lo, hi + 1, abs(block.step)))
        yield from (frames_read if block.step > 0 else reversed(frames_read))


def write_fluidbed_h5md(filename, images):
    """Write Atoms (one or a sequence, the package's sphere convention) as H5MD."""
    from ase import Atoms

    from .h5md import H5MDWriter

    frames = [images] if isinstance(images, Atoms) else list(images)
    if not frames:
        raise ValueError("no frames to write")
    with H5MDWriter(filename, frames[0]) as w:
        for a in frames:
            w.write(a)
