"""LAMMPS data and dump files for ``atom_style sphere`` (what ASE's LAMMPS formats lack).

Conventions (reduced units: ``units lj`` in LAMMPS with sigma = a, so numbers carry over):

* atom types: 1 mobile, 2 fixed;
* ``diameter = 2 * radius``, ``density = 3 / (4 pi r^3)`` so that LAMMPS' per-atom mass
  ``density * 4/3 pi r^3`` is 1 (for r = 1: ``density = 3/(4 pi)``);
* periodic scenes: box ``[0, L)`` in every dimension, coordinates written *wrapped*
  with image flags ``ix iy iz`` (``unwrapped = x + ix * L``), which is how LAMMPS
  itself stores them; free-space scenes: a box enclosing all spheres with a margin,
  image flags 0;
* data files: ``Atoms # sphere`` lines ``id type diameter density x y z ix iy iz`` and a
  ``Velocities`` section ``id vx vy vz wx wy wz`` (angular velocities written 0);
  the title line records ``pbc=T T T`` / ``pbc=F F F`` so the reader can restore it;
* dump files: ``ITEM: TIMESTEP / NUMBER OF ATOMS / BOX BOUNDS pp pp pp / ATOMS``, columns
  ``id type xu yu zu vx vy vz radius`` (default) or ``id type x y z ix iy iz vx vy vz
  radius``.  There is no ``ITEM: TIME`` line: MDAnalysis' ``DumpReader`` counts exactly
  ``N + 9`` lines per frame.  Times are ``step * dt``, as in LAMMPS: pass ``dt`` (reduced
  time per step) to :func:`read_lammps_dump` or ``mda.Universe(..., dt=dt)``.

Read back in MDAnalysis with::

    mda.Universe("x.data", atom_style="id type diameter density x y z")
    mda.Universe("x.data", "x.lammpstrj", format="LAMMPSDUMP",
                 atom_style="id type diameter density x y z")
"""
from __future__ import annotations

import os
import warnings

import numpy as np

from ._frames import as_frames, build_atoms, frame_arrays, frame_time_step
from ..geometry.periodic import wrap_images

MOBILE_TYPE = 1
FIXED_TYPE = 2
ATOM_STYLE = "sphere"
#: the ``atom_style`` string MDAnalysis' DATAParser needs for our data files
MDA_ATOM_STYLE = "id type diameter density x y z"


# ---------------------------------------------------------------------------- kernels
def sphere_density(radius, mass=1.0):
    """LAMMPS ``density`` giving ``mass`` to a sphere of ``radius`` (array kernel).

    Parameters
    ----------
    radius : array_like, shape (N,)
        Units ``a``.
    mass : float or array_like, shape (N,)
        Units ``m``.

    Returns
    -------
    ndarray, shape (N,)
        ``3 m / (4 pi r^3)``.
    """
    r = np.asarray(radius, float)
    return 3.0 * np.asarray(mass, float) / (4.0 * np.pi * r ** 3)


def wrap_positions(positions, lo, lengths):
    """Split unwrapped positions into wrapped ones and image flags (array kernel).

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Unwrapped positions.
    lo : ndarray, shape (3,)
        Lower box bounds.
    lengths : ndarray, shape (3,)
        Box lengths.

    Returns
    -------
    wrapped : ndarray, shape (N, 3)
        In ``[lo, lo + L)`` up to round-off.
    images : ndarray of int, shape (N, 3)
        With ``positions == wrapped + images * lengths``.
    """
    return wrap_images(positions, lengths, lo)


def _free_box(positions, radius):
    # Enclose every sphere with a margin of one diameter so LAMMPS' fixed ("f")
    # boundaries do not lose atoms and a planar scene gets a non-degenerate y extent.
    margin = 2.0 * max(1.0, float(np.max(radius)) if len(radius) else 1.0)
    if len(positions):
        lo = positions.min(axis=0) - margin
        hi = positions.max(axis=0) + margin
    else:
        lo, hi = -np.full(3, margin), np.full(3, margin)
    return lo, hi


def _box_and_images(fr):
    if fr["box"] is not None:
        lo = np.zeros(3)
        hi = np.asarray(fr["box"], float)
        x, img = wrap_positions(fr["positions"], lo, hi - lo)
    else:
        lo, hi = _free_box(fr["positions"], fr["radius"])
        x, img = fr["positions"], np.zeros((len(fr["positions"]), 3), np.int64)
    return lo, hi, x, img


def _types(fixed):
    return np.where(np.asarray(fixed, bool), FIXED_TYPE, MOBILE_TYPE)


_F = "{:.17g}"   # round-trip exact floats


# ---------------------------------------------------------------------------- data file
def write_lammps_data(path, atoms):
    """Write a LAMMPS data file (``atom_style sphere``) of a sphere suspension.

    Parameters
    ----------
    path : str or os.PathLike
    atoms : ase.Atoms
        Positions (units ``a``, may be unwrapped), velocities (``U0``), radius, fixed
        mask; orthorhombic periodic cell or free space.

    Notes
    -----
    Load in LAMMPS with ``units lj``, ``atom_style sphere``, ``boundary p p p`` (or
    ``f f f`` for a free-space scene) and ``read_data path``.
    """
    fr = frame_arrays(atoms)
    lo, hi, x, img = _box_and_images(fr)
    n = len(atoms)
    typ = _types(fr["fixed"])
    dens = sphere_density(fr["radius"])
    pbc = "T T T" if fr["box"] is not None else "F F F"
    lines = [f"# LAMMPS data file written by ase_fluidbed: atom_style sphere, reduced "
             f"units (length a, velocity U0, mass m), pbc={pbc}", "",
             f"{n} atoms", "2 atom types", ""]
    for d, name in enumerate("xyz"):
        lines.append(f"{_F.format(lo[d])} {_F.format(hi[d])} {name}lo {name}hi")
    lines += ["", f"Atoms # {ATOM_STYLE}", ""]
    for i in range(n):
        lines.append(" ".join([str(i + 1), str(typ[i]), _F.format(2.0 * fr["radius"][i]),
                               _F.format(dens[i])] + [_F.format(c) for c in x[i]]
                              + [str(k) for k in img[i]]))
    lines += ["", "Velocities", ""]
    v = fr["velocities"]
    for i in range(n):
        lines.append(" ".join([str(i + 1)] + [_F.format(c) for c in v[i]] + ["0", "0", "0"]))
    with open(os.fspath(path), "w") as fh:
        fh.write("\n".join(lines) + "\n")


def _sections(lines, path):
    """Split data-file lines (comments stripped) into header lines and named sections."""
    known = {"Atoms", "Velocities", "Masses", "Ellipsoids", "Lines", "Triangles", "Bodies",
             "Bonds", "Angles", "Dihedrals", "Impropers", "Pair Coeffs", "PairIJ Coeffs",
             "Bond Coeffs", "Angle Coeffs", "Dihedral Coeffs", "Improper Coeffs"}
    header, sections, cur, comments = [], {}, None, {}
    for raw in lines[1:]:                      # line 1 is the title (skipped by LAMMPS)
        body, _, comment = raw.partition("#")
        body = body.strip()
        if not body:
            continue
        if body in known:
            cur = body
            if cur in sections:
                raise ValueError(f"{path}: section {cur} appears twice")
            sections[cur] = []
            comments[cur] = comment.strip()
        elif cur is None:
            header.append(body)
        else:
            sections[cur].append(body.split())
    return header, sections, comments


def read_lammps_data(path):
    """Read a LAMMPS ``atom_style sphere`` data file into ``ase.Atoms``.

    Reads files from :func:`write_lammps_data` and LAMMPS' own ``write_data``.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    ase.Atoms
        Unwrapped positions (``x + i L``, box origin moved to 0), velocities, radius
        (``diameter / 2``), fixed mask and ``FixAtoms`` from type 2, orthorhombic cell;
        ``pbc`` from the title's ``pbc=`` mark when present, else all True (LAMMPS'
        default ``boundary p p p``).

    Raises
    ------
    ValueError
        Not a sphere data file, truncated sections, unknown atom types, tilted box.
    """
    path = os.fspath(path)
    with open(path) as fh:
        lines = fh.read().splitlines()
    if not lines:
        raise ValueError(f"{path}: empty file")
    header, sections, comments = _sections(lines, path)
    n_atoms, box = None, {}
    for h in header:
        tok = h.split()
        if len(tok) >= 2 and tok[-1] == "atoms" and len(tok) == 2:
            n_atoms = int(tok[0])
        elif tok[-2:] in (["xlo", "xhi"], ["ylo", "yhi"], ["zlo", "zhi"]):
            box[tok[-1][0]] = (float(tok[0]), float(tok[1]))
        elif tok[-3:] == ["xy", "xz", "yz"]:
            if any(float(t) != 0.0 for t in tok[:3]):
                raise ValueError(f"{path}: tilted (triclinic) box is not supported")
    if n_atoms is None:
        raise ValueError(f"{path}: not a LAMMPS data file (no 'N atoms' header line)")
    if sorted(box) != ["x", "y", "z"]:
        raise ValueError(f"{path}: box bounds missing for {sorted(set('xyz') - set(box))}")
    if "Atoms" not in sections:
        raise ValueError(f"{path}: no Atoms section")
    style = comments.get("Atoms", "")
    if style and style.split()[0] != ATOM_STYLE:
        raise ValueError(f"{path}: Atoms section is atom_style {style.split()[0]!r}, "
                         f"expected {ATOM_STYLE!r}")
    rows = sections["Atoms"]
    if len(rows) != n_atoms:
        raise ValueError(f"{path}: header says {n_atoms} atoms, Atoms section has "
                         f"{len(rows)} lines (truncated?)")
    if any(len(r) not in (7, 10) for r in rows):
        bad = next(r for r in rows if len(r) not in (7, 10))
        raise ValueError(f"{path}: Atoms line {' '.join(bad)!r} has {len(bad)} fields; "
                         "atom_style sphere has 7 (id type diameter density x y z) or 10 "
                         "(+ ix iy iz)")
    a = np.array([r[:7] for r in rows], float)
    ids = a[:, 0].astype(np.int64)
    order = np.argsort(ids)
    img = np.array([r[7:10] if len(r) == 10 else ["0", "0", "0"] for r in rows], np.int64)
    types = a[:, 1].astype(int)
    if not set(np.unique(types)) <= {MOBILE_TYPE, FIXED_TYPE}:
        raise ValueError(f"{path}: atom types {sorted(set(types.tolist()))}; expected "
                         f"{MOBILE_TYPE} (mobile) and {FIXED_TYPE} (fixed)")
    radius = 0.5 * a[:, 2]
    mass = a[:, 3] * 4.0 / 3.0 * np.pi * radius ** 3
    if not np.allclose(mass, 1.0, rtol=1e-6):
        warnings.warn(f"{path}: sphere masses {mass.min():g}..{mass.max():g} differ from 1; "
                      "ase_fluidbed uses mass 1 (reduced units)", RuntimeWarning, stacklevel=2)
    lo = np.array([box[k][0] for k in "xyz"])
    lengths = np.array([box[k][1] - box[k][0] for k in "xyz"])
    pbc = True
    title = lines[0]
    if "pbc=" in title:
        pbc = title.split("pbc=")[1].split()[0] == "T"
    pos = a[:, 4:7] + img * lengths
    if pbc:
        pos = pos - lo
    vel = None
    if "Velocities" in sections:
        vrows = sections["Velocities"]
        if len(vrows) != n_atoms or any(len(r) < 4 for r in vrows):
            raise ValueError(f"{path}: Velocities section has {len(vrows)} usable lines for "
                             f"{n_atoms} atoms (truncated?)")
        v = np.array([r[:4] for r in vrows], float)
        vmap = dict(zip(v[:, 0].astype(np.int64).tolist(), range(len(v))))
        try:
            vel = v[[vmap[i] for i in ids.tolist()], 1:4]
        except KeyError as exc:
            raise ValueError(f"{path}: atom id {exc.args[0]} has no velocity line") from None
    return build_atoms(pos[order], box=lengths if pbc else None,
                       fixed=(types == FIXED_TYPE)[order],
                       velocities=None if vel is None else vel[order], radius=radius[order])


# ---------------------------------------------------------------------------- dump file
_COLUMNS = {
    "unwrapped": ["id", "type", "xu", "yu", "zu", "vx", "vy", "vz", "radius"],
    "image": ["id", "type", "x", "y", "z", "ix", "iy", "iz", "vx", "vy", "vz", "radius"],
}


def write_lammps_dump(path, frames_or_atoms, *, coordinates="unwrapped", steps=None,
                      append=False):
    """Write frames as a LAMMPS text dump (``dump custom`` layout).

    Parameters
    ----------
    path : str or os.PathLike
    frames_or_atoms : ase.Atoms or sequence of ase.Atoms
    coordinates : {"unwrapped", "image"}
        ``"unwrapped"``: columns ``id type xu yu zu vx vy vz radius``; ``"image"``:
        ``id type x y z ix iy iz vx vy vz radius`` (wrapped + image flags).
    steps : sequence of int, shape (F,), optional
        ``ITEM: TIMESTEP`` values (default ``atoms.info["step"]``, else the frame index).
    append : bool
        Append frames to an existing dump.
    """
    if coordinates not in _COLUMNS:
        raise ValueError(f"coordinates must be one of {sorted(_COLUMNS)}, got {coordinates!r}")
    frames = as_frames(frames_or_atoms)
    if steps is not None and len(steps) != len(frames):
        raise ValueError(f"{len(steps)} steps given for {len(frames)} frames")
    cols = _COLUMNS[coordinates]
    out = []
    for k, atoms in enumerate(frames):
        fr = frame_arrays(atoms)
        lo, hi, x, img = _box_and_images(fr)
        step = steps[k] if steps is not None else frame_time_step(atoms)[1]
        step = k if step is None else int(step)
        flag = "pp" if fr["box"] is not None else "ff"
        out += ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(len(atoms)),
                f"ITEM: BOX BOUNDS {flag} {flag} {flag}"]
        out += [f"{_F.format(lo[d])} {_F.format(hi[d])}" for d in range(3)]
        out.append("ITEM: ATOMS " + " ".join(cols))
        typ = _types(fr["fixed"])
        v, r = fr["velocities"], fr["radius"]
        p = fr["positions"] if coordinates == "unwrapped" else x
        for i in range(len(atoms)):
            row = [str(i + 1), str(typ[i])] + [_F.format(c) for c in p[i]]
            if coordinates == "image":
                row += [str(c) for c in img[i]]
            row += [_F.format(c) for c in v[i]] + [_F.format(r[i])]
            out.append(" ".join(row))
    with open(os.fspath(path), "a" if append else "w") as fh:
        fh.write("\n".join(out) + "\n")


def read_lammps_dump(path, dt=None):
    """Read a LAMMPS text dump of spheres into a list of ``ase.Atoms``.

    Parameters
    ----------
    path : str or os.PathLike
        Dump with ``id`` and positions as ``xu yu zu``, ``x y z`` (+ ``ix iy iz``), or
        scaled ``xs ys zs`` / ``xsu ysu zsu``; optional ``type`` (2 = fixed), ``vx vy
        vz``, ``radius`` or ``diameter``.  An ``ITEM: TIME`` block is honoured.
    dt : float, optional
        Reduced time per step: sets ``info["time"] = step * dt`` (unless the dump has
        ``ITEM: TIME``).

    Returns
    -------
    list of ase.Atoms
        Unwrapped positions (box origin moved to 0 for periodic boxes), sorted by id;
        ``info["step"]`` (and ``info["time"]``).

    Raises
    ------
    ValueError
        Truncated frames, missing columns, changing atom count, mixed or tilted boxes.
    """
    path = os.fspath(path)
    with open(path) as fh:
        lines = fh.read().splitlines()
    frames, i, n_ref = [], 0, None

    def need(k, what):
        if k >= len(lines):
            raise ValueError(f"{path}: truncated: expected {what} at line {k + 1}, "
                             "file ended")
        return lines[k]

    while i < len(lines):
        if not lines[i].strip():
            i += 1
            continue
        time = None
        if lines[i].strip() == "ITEM: TIME":
            time = float(need(i + 1, "the time"))
            i += 2
        if not need(i, "ITEM: TIMESTEP").startswith("ITEM: TIMESTEP"):
            raise ValueError(f"{path}: line {i + 1}: expected 'ITEM: TIMESTEP', got "
                             f"{lines[i][:40]!r} (not a LAMMPS dump?)")
        step = int(need(i + 1, "the timestep"))
        if not need(i + 2, "ITEM: NUMBER OF ATOMS").startswith("ITEM: NUMBER OF ATOMS"):
            raise ValueError(f"{path}: line {i + 3}: expected 'ITEM: NUMBER OF ATOMS'")
        n = int(need(i + 3, "the number of atoms"))
        if n_ref is not None and n != n_ref:
            raise ValueError(f"{path}: frame {len(frames)} has {n} atoms, frame 0 had {n_ref}")
        n_ref = n
        bb = need(i + 4, "ITEM: BOX BOUNDS").split()
        if bb[:3] != ["ITEM:", "BOX", "BOUNDS"]:
            raise ValueError(f"{path}: line {i + 5}: expected 'ITEM: BOX BOUNDS'")
        flags = [f for f in bb[3:] if f not in ("xy", "xz", "yz")]
        if len(flags) > 3 or any(f in ("xy", "xz", "yz") for f in bb[3:]):
            raise ValueError(f"{path}: tilted (triclinic) box is not supported")
        periodic = [f == "pp" for f in flags] if flags else [True] * 3
        if len(set(periodic)) > 1:
            raise ValueError(f"{path}: mixed boundaries {flags} are not supported")
        bounds = np.array([need(i + 5 + d, "box bounds").split()[:2] for d in range(3)], float)
        lo, lengths = bounds[:, 0], bounds[:, 1] - bounds[:, 0]
        head = need(i + 8, "ITEM: ATOMS").split()
        if head[:2] != ["ITEM:", "ATOMS"]:
            raise ValueError(f"{path}: line {i + 9}: expected 'ITEM: ATOMS ...'")
        cols = {c: k for k, c in enumerate(head[2:])}
        if i + 9 + n > len(lines):
            raise ValueError(f"{path}: truncated: frame {len(frames)} (step {step}) has "
                             f"{len(lines) - i - 9} of {n} atom lines")
        body = lines[i + 9:i + 9 + n]
        try:
            data = np.array([ln.split() for ln in body], float)
        except ValueError:
            raise ValueError(f"{path}: frame {len(frames)}: malformed atom lines "
                             "(truncated or non-numeric)") from None
        if data.shape != (n, len(cols)):
            raise ValueError(f"{path}: frame {len(frames)}: atom lines do not have the "
                             f"{len(cols)} columns of the header")
        i += 9 + n

        def col(*names):
            return data[:, [cols[c] for c in names]] if all(c in cols for c in names) else None

        if "id" not in cols:
            raise ValueError(f"{path}: dump has no 'id' column")
        if (pos := col("xu", "yu", "zu")) is None:
            if (s := col("xsu", "ysu", "zsu")) is not None:
                pos = lo + s * lengths
            else:
                pos = col("x", "y", "z")
                if pos is None and (s := col("xs", "ys", "zs")) is not None:
                    pos = lo + s * lengths
                if pos is None:
                    raise ValueError(f"{path}: no position columns (xu yu zu, x y z, xs ys "
                                     f"zs or xsu ysu zsu) in {head[2:]}")
                if (im := col("ix", "iy", "iz")) is not None:
                    pos = pos + im * lengths
        pbc = periodic[0]
        if pbc:
            pos = pos - lo
        ids = data[:, cols["id"]].astype(np.int64)
        order = np.argsort(ids)
        fixed = data[:, cols["type"]].astype(int) == FIXED_TYPE if "type" in cols \
            else np.zeros(n, bool)
        if "radius" in cols:
            radius = data[:, cols["radius"]]
        elif "diameter" in cols:
            radius = 0.5 * data[:, cols["diameter"]]
        else:
            radius = None
        vel = col("vx", "vy", "vz")
        if time is None and dt is not None:
            time = step * float(dt)
        frames.append(build_atoms(
            pos[order], box=lengths if pbc else None, fixed=fixed[order],
            velocities=None if vel is None else vel[order],
            radius=None if radius is None else radius[order], time=time, step=step))
    if not frames:
        raise ValueError(f"{path}: no frame (empty file?)")
    return frames
