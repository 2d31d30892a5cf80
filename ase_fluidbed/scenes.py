"""Scenes: the paper's bed and other beds of fixed (distributor) and mobile spheres.

Units are reduced (:mod:`ase_fluidbed.units`).  The paper's scene (Sec. II): 256 mobile
and 10 fixed spheres in the periodic cell ``(34, 2, 100)``, all at ``y = 0``; the fixed
spheres form the distributor at the bottom and the mobile spheres start "in the fixed
phase ... constructed from simulations with u^inf = 0".  :func:`bed` reproduces that
construction: mobile spheres on a jittered lattice above the distributor, then settled
by the effective-Stokes dynamics at zero flow.  Settled beds are cached on disk (and
in memory), keyed by every argument; the paper's bed for seed 0 ships with the package.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from .spheres import make_spheres

PAPER_N_MOBILE = 256
PAPER_N_FIXED = 10
PAPER_CELL = (34.0, 2.0, 100.0)
SCENE_FORMAT = 1  # bump when the construction changes, so stale caches are not reused

_DATA = Path(__file__).parent / "data"
_memory_cache: dict = {}


def cache_dir():
    """Directory of cached scenes: ``$ASE_FLUIDBED_CACHE`` or ``~/.cache/ase_fluidbed``."""
    root = os.environ.get("ASE_FLUIDBED_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "ase_fluidbed")
    return Path(root) / "scenes"


def distributor_positions(n_fixed, cell, planar=True):
    """Fixed spheres evenly spaced at the bottom (``z = 1``), shape ``(n_fixed, 3)`` [a].

    Planar: along x at ``y = 0``.  3D: on an ``nx x ny`` grid (``nx ny = n_fixed``) with
    the aspect ratio closest to ``Lx : Ly``.
    """
    lx, ly, _ = cell
    if planar:
        x = (np.arange(n_fixed) + 0.5) * lx / n_fixed
        return np.stack([x, np.zeros(n_fixed), np.ones(n_fixed)], axis=1)
    best = None
    for nx in range(1, n_fixed + 1):
        if n_fixed % nx:
            continue
        ny = n_fixed // nx
        score = abs(math.log((lx / nx) / (ly / ny)))
        if best is None or score < best[0]:
            best = (score, nx, ny)
    _, nx, ny = best
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * lx / nx, (np.arange(ny) + 0.5) * ly / ny,
                         indexing="ij")
    return np.stack([gx.ravel(), gy.ravel(), np.ones(n_fixed)], axis=1)


def loose_packing(n_mobile, cell, fixed_positions, rng, planar=True, spacing=2.2, jitter=0.05):
    """Mobile spheres on a jittered lattice above the distributor, shape ``(n_mobile, 3)``.

    Planar: staggered rows in the ``xz`` plane; 3D: a simple cubic lattice.  Neighbours are
    at least ``spacing - 2 jitter`` apart (> 2), so the result never overlaps.
    """
    lx, ly, lz = cell
    z0 = float(fixed_positions[:, 2].max()) + spacing + 0.2 if len(fixed_positions) else 1.0
    if planar:
        per_row = max(1, int(lx // spacing))
        dx = lx / per_row
        dz = max(spacing, math.sqrt(max(spacing ** 2 - (dx / 2) ** 2, 0.0)) + 2 * jitter)
        k = np.arange(n_mobile)
        row, col = k // per_row, k % per_row
        x = (col + 0.5 + 0.5 * (row % 2)) * dx
        z = z0 + row * dz
        pos = np.stack([x, np.zeros(n_mobile), z], axis=1)
        pos[:, [0, 2]] += rng.uniform(-jitter, jitter, (n_mobile, 2))
    else:
        nx = max(1, int(lx // spacing))
        ny = max(1, int(ly // spacing))
        k = np.arange(n_mobile)
        layer, rem = k // (nx * ny), k % (nx * ny)
        x = (rem // ny + 0.5) * lx / nx
        y = (rem % ny + 0.5) * ly / ny
        z = z0 + layer * spacing
        pos = np.stack([x, y, z], axis=1) + rng.uniform(-jitter, jitter, (n_mobile, 3))
    if pos[:, 2].max() + 1.0 > lz:
        raise ValueError(f"{n_mobile} mobile spheres do not fit below the cell height Lz = {lz}")
    return pos


def relax_overlaps(positions, cell=None, fixed=None, *, contact=2.0, max_iter=10000, tol=1e-9):
    """Push overlapping spheres apart (fixed spheres stay) until no overlap exceeds ``tol``.

    The documented remedy for an overlapping starting configuration: the overlap
    projection of the collision step (:func:`ase_fluidbed.collisions.overlaps.project_overlaps`),
    Gauss-Seidel sweeps that move each overlapping pair to contact along its line of
    centres (a mobile-fixed pair moves only the mobile sphere).  Planar configurations
    stay planar.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Centres [a].
    cell : array_like, shape (3,), optional
        Periodic lengths [a].
    fixed : array_like of bool, shape (N,), optional
    contact : float
        Contact distance [a].
    max_iter : int
        Sweeps over the pairs before giving up.
    tol : float
        Overlap [a] the result may keep.

    Returns
    -------
    ndarray, shape (N, 3)
        Relaxed positions [a].

    Raises
    ------
    ValueError
        Two fixed spheres overlap (they are never moved), or a pair overlaps through two
        periodic images at once (a cell side below two diameters), which projection cannot
        undo.
    RuntimeError
        No overlap-free state within ``max_iter`` sweeps (a jammed packing).
    """
    from .collisions import find_overlaps
    from .collisions.overlaps import project_overlaps

    pos = np.array(positions, float)
    fixed = np.zeros(len(pos), bool) if fixed is None else np.asarray(fixed, bool)
    pairs, overlap = find_overlaps(pos, cell, contact=contact, tol=tol)
    for (i, j), ov in zip(pairs, overlap):
        if fixed[i] and fixed[j]:
            raise ValueError(f"fixed spheres {i} and {j} overlap by {ov:.3g} a: fixed spheres "
                             "are never moved, so relax_overlaps cannot separate them; move "
                             "one of them (the distributor is part of the scene's input)")
    _refuse_two_images(pairs, contact)
    if len(pairs) == 0:
        return pos
    out, _, _ = project_overlaps(pos, None if cell is None else np.asarray(cell, float), fixed,
                                 contact=contact, tol=tol, max_sweeps=max_iter)
    pairs, overlap = find_overlaps(out, cell, contact=contact, tol=tol)
    if len(pairs) == 0:
        return out
    _refuse_two_images(pairs, contact)
    worst = int(np.argmax(overlap))
    raise RuntimeError(f"relax_overlaps did not converge in {max_iter} sweeps: {len(pairs)} "
                       f"pairs still overlap, worst spheres {tuple(int(k) for k in pairs[worst])} "
                       f"by {overlap[worst]:.3g} a (a jammed packing: too many spheres for "
                       "the cell?)")


def _refuse_two_images(pairs, contact):
    seen = set()
    for i, j in pairs:
        key = (min(i, j), max(i, j))
        if key in seen:
            raise ValueError(
                f"spheres {key[0]} and {key[1]} overlap through two periodic images at "
                f"once (a cell side shorter than two diameters, {2 * contact:g} a): "
                "pushing them apart along one image pushes them into the other")
        seen.add(key)


def _key(**kw):
    text = json.dumps(dict(kw, format=SCENE_FORMAT), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def settle(atoms, *, stokes=0.1, timestep=0.05, max_time=200.0, energy_tol=1e-8,
           progress=False, **calc_kwargs):
    """Let ``atoms`` settle at zero flow with the full dynamics (paper Sec. II).

    Runs :class:`~ase_fluidbed.EffectiveStokesDynamics` with a
    :class:`~ase_fluidbed.StokesianCalculator` at ``flow = 0`` (the ``"paper"`` preset
    unless ``calc_kwargs`` name another: the cached and shipped beds were built so) until the kinetic energy
    per mobile sphere ``E`` stays below ``energy_tol`` [U0^2] over ``1 / timestep``
    consecutive steps (one time unit) or ``max_time`` [a/U0] has passed.  Velocities are
    zeroed at the end.  Returns the simulated time.
    """
    from .observables import kinetic_energy
    from .calculator import StokesianCalculator
    from .dynamics import EffectiveStokesDynamics
    from .spheres import fixed_mask

    atoms.calc = StokesianCalculator(flow=0.0, **{"preset": "paper", **calc_kwargs})
    dyn = EffectiveStokesDynamics(atoms, timestep=timestep, stokes=stokes)
    mobile = ~fixed_mask(atoms)
    n_steps = int(math.ceil(max_time / timestep))
    quiet_needed = max(1, int(round(1.0 / timestep)))
    quiet = 0
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_steps, desc="settling bed", unit="step", leave=False)
    try:
        for _ in dyn.irun(n_steps):
            if bar is not None:
                bar.update(1)
            quiet = quiet + 1 if kinetic_energy(atoms.get_velocities(), mobile) < energy_tol else 0
            if quiet >= quiet_needed:
                break
    finally:
        if bar is not None:
            bar.close()
    atoms.set_velocities(np.zeros((len(atoms), 3)))
    atoms.calc = None
    return dyn.get_time()


def bed(n_mobile, n_fixed, cell, planar=True, seed=0, *, settled=True, cache=True,
        progress=False, **settle_kwargs):
    """A bed of ``n_fixed`` distributor spheres and ``n_mobile`` mobile spheres.

    Parameters
    ----------
    n_mobile, n_fixed : int
        Numbers of mobile and fixed spheres (``n_fixed >= 1`` supports the bed).
    cell : tuple of float, shape (3,)
        Periodic lengths ``(Lx, Ly, Lz)`` [a].
    planar : bool
        All spheres at ``y = 0`` (the paper's quasi-2D scene) or a 3D bed.
    seed : int
        Seed of the lattice jitter (``numpy.random.default_rng``); deterministic.
    settled : bool
        Settle the bed at zero flow (:func:`settle`); otherwise return the loose packing.
    cache : bool
        Reuse a bed built before with the same arguments (memory, then disk).
    progress : bool
        Show a progress bar while settling.
    **settle_kwargs
        Passed to :func:`settle` (``stokes``, ``timestep``, ``max_time``, calculator knobs).

    Returns
    -------
    ase.Atoms
        A fresh copy (callers may modify it freely).
    """
    n_mobile, n_fixed = int(n_mobile), int(n_fixed)
    if n_mobile < 1:
        raise ValueError(f"n_mobile must be >= 1, got {n_mobile}")
    if n_fixed < 0:
        raise ValueError(f"n_fixed must be >= 0, got {n_fixed}")
    cell = tuple(float(c) for c in cell)
    if len(cell) != 3 or min(cell) < 2.0:
        raise ValueError(f"cell must be three periodic lengths >= 2 a, got {cell}")
    if settled and n_fixed == 0:
        raise ValueError("a bed with no fixed spheres has no support: it would sediment "
                         "forever; give n_fixed >= 1 or settled=False")
    key = _key(n_mobile=n_mobile, n_fixed=n_fixed, cell=cell, planar=bool(planar), seed=int(seed),
               settled=bool(settled), settle=sorted(settle_kwargs.items()))
    if cache and key in _memory_cache:
        return _memory_cache[key].copy()
    atoms = None
    files = [_DATA / f"bed_{key}.npz", cache_dir() / f"bed_{key}.npz"]
    if cache:
        for f in files:
            if f.exists():
                atoms = _read_scene(f)
                break
    if atoms is None:
        rng = np.random.default_rng(seed)
        fpos = distributor_positions(n_fixed, cell, planar)
        mpos = loose_packing(n_mobile, cell, fpos, rng, planar)
        atoms = make_spheres(np.concatenate([fpos, mpos]), cell,
                             fixed=np.r_[np.ones(n_fixed, bool), np.zeros(n_mobile, bool)],
                             velocities=np.zeros((n_fixed + n_mobile, 3)))
        if settled:
            t = settle(atoms, progress=progress, **settle_kwargs)
            atoms.info["settle_time"] = t
        atoms.info.update(scene="bed", n_mobile=n_mobile, n_fixed=n_fixed, planar=bool(planar),
                          seed=int(seed), scene_key=key)
        if cache:
            _write_scene(files[1], atoms)
    _memory_cache[key] = atoms.copy()
    return atoms


def paper_bed(seed=0, **kwargs):
    """The paper's scene: 256 mobile + 10 fixed spheres, cell (34, 2, 100), planar, settled.

    Parameters
    ----------
    seed : int
        Seed of the initial lattice jitter; seed 0 ships pre-built with the package.
    **kwargs
        Passed to :func:`bed`.
    """
    return bed(PAPER_N_MOBILE, PAPER_N_FIXED, PAPER_CELL, planar=True, seed=seed, **kwargs)


def _write_scene(path, atoms):
    """Store a scene exactly (float64 ``.npz``; text formats round the positions)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    info = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in atoms.info.items()
            if isinstance(v, (int, float, str, bool, np.generic))}
    with open(tmp, "wb") as fh:
        np.savez(fh, positions=atoms.positions, velocities=atoms.get_velocities(),
                 fixed=np.asarray(atoms.arrays["fixed"], bool), cell=np.diag(atoms.cell[:]),
                 info=np.array(json.dumps(info, sort_keys=True)))
    os.replace(tmp, path)  # atomic: a crash never leaves a half-written cache entry


def _read_scene(path):
    with np.load(path, allow_pickle=False) as z:
        atoms = make_spheres(z["positions"], z["cell"], fixed=z["fixed"],
                             velocities=z["velocities"])
        atoms.info.update(json.loads(str(z["info"])))
    return atoms


def tall_paper_bed(seed=0, **kwargs):
    """The paper's scene in a cell twice as tall: 256 mobile + 10 fixed spheres, cell
    (34, 2, 200), planar, settled.

    In the paper's cell (L_z = 100 a, periodic in z) a bed expanded by u_inf >~ 0.6 reaches
    the underside of the distributor's periodic image and packs against it; this scene
    tells what the bed does with room to expand (the full grid's report compares).

    Parameters
    ----------
    seed : int
        Seed of the initial lattice jitter (built and cached on first use).
    **kwargs
        Passed to :func:`bed`.
    """
    cell = (PAPER_CELL[0], PAPER_CELL[1], 2 * PAPER_CELL[2])
    return bed(PAPER_N_MOBILE, PAPER_N_FIXED, cell, planar=True, seed=seed, **kwargs)


WIDE_SETTLE = {"preset": "fast", "timestep": 0.25}


def wide_paper_bed(width=2, seed=0, **kwargs):
    """The paper's scene ``width`` times as wide: ``256 width`` mobile + ``10 width`` fixed
    spheres, cell ``(34 width, 2, 100)``, planar, settled.

    Same sphere density, bed height and distributor spacing (3.4 a) as :func:`paper_bed`,
    for finite-size studies along x (issue 17: L_x = 34, 68, 136, ...).  Wide beds are
    settled with the fast preset at dt 0.25 (:data:`WIDE_SETTLE`) rather than the paper
    preset at dt 0.05: at N >~ 500 the strict model's 4000 settling steps cost hours, and
    the settled start is forgotten within the transient that every run discards.

    Parameters
    ----------
    width : int
        Multiple of the paper's width 34 a (``>= 1``).
    seed : int
        Seed of the initial lattice jitter (built and cached on first use).
    **kwargs
        Passed to :func:`bed` (they replace :data:`WIDE_SETTLE` where they overlap).

    Returns
    -------
    ase.Atoms
        ``266 width`` spheres, the fixed ones first (as :func:`bed`).
    """
    if isinstance(width, bool) or int(width) != width or width < 1:
        raise ValueError(f"width must be an integer >= 1, got {width!r}")
    width = int(width)
    cell = (width * PAPER_CELL[0], PAPER_CELL[1], PAPER_CELL[2])
    return bed(width * PAPER_N_MOBILE, width * PAPER_N_FIXED, cell, planar=True, seed=seed,
               **{**WIDE_SETTLE, **kwargs})


def _wide(width):
    def scene(seed=0, **kwargs):
        return wide_paper_bed(width, seed=seed, **kwargs)
    scene.__name__ = f"wide_paper_bed_x{width}"
    scene.__doc__ = f"{wide_paper_bed.__name__} with width {width}: cell ({34 * width}, 2, 100)."
    return scene


SCENES = {"paper_bed": paper_bed, "tall_paper_bed": tall_paper_bed,
          **{f"wide_paper_bed_x{w}": _wide(w) for w in (2, 4, 8)}}


def get_scene(name, **kwargs):
    """Scene by name (``"paper_bed"``); unknown names raise with the list of known ones."""
    if name not in SCENES:
        raise ValueError(f"unknown scene {name!r}; known scenes: {sorted(SCENES)}")
    return SCENES[name](**kwargs)
