"""Voids of a planar bed: the solid-fraction field, bubbles and channels, and their tracks.

The paper (Sec. III A) tells its phases apart by structure: in the channeling phase
"a path of fluid" runs through the bed from the distributor to the surface and persists;
in the bubbling phase closed low-density regions rise through the bed.  This module
measures both on the x-z plane of a planar bed (units ``a``, ``a/U0``):

1. **Solid fraction** ``phi(x, z)``: each sphere's disc area ``pi a^2`` spread by a
   Gaussian kernel of width ``kernel`` (a coarse-graining of the area fraction, as in
   Goldhirsch 2010, *Granular Matter* 12, 239, for granular fields), on a grid of
   spacing ``spacing``, periodic in x.  The densest 2D packing of unit discs has
   ``phi = pi / (2 sqrt 3) = 0.907``.
2. **Voids**: connected regions (4-connectivity, periodic in x; ``scipy.ndimage.label``)
   where ``phi < threshold``.  The region that contains the top of the grid is the
   freeboard above the bed.  A *bubble* is a void that is not connected to the freeboard
   and not to the distributor, of area at least ``min_area``; a *channel* is a void
   connected to the freeboard that reaches down to within ``bottom_gap`` of the
   distributor — the fluid's path through the whole bed.
3. **Tracks**: bubbles matched between consecutive frames by nearest centroid (within
   ``max_jump``), giving each bubble's lifetime and rise velocity (least-squares slope
   of its centroid height).

The thresholds are parameters: :func:`bed_solid_fraction` gives the dense bed's solid
fraction (the mode of the measured distribution), and the default void threshold is
half of it; ``min_area`` defaults to the area of two sphere discs (smaller voids are the
gaps between neighbouring spheres).  Reports show the measured distributions these come
from.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

DISC_AREA = np.pi
"""Area of a unit sphere's disc in the x-z plane [a^2]."""

PHI_BINS = np.linspace(0.0, 1.0, 51)
"""Bin edges of the solid-fraction histogram ``phi_hist`` (fixed, so runs add up)."""


class SolidFraction(NamedTuple):
    """A coarse-grained solid (area) fraction field on the x-z plane."""

    phi: np.ndarray
    """(nz, nx) area fraction, rows from z = 0 up."""
    dx: float
    """Grid spacing along x [a]."""
    dz: float
    """Grid spacing along z [a]."""
    lx: float
    """Periodic width [a]."""


class Void(NamedTuple):
    """One connected low-density region."""

    area: float
    """[a^2]"""
    x: float
    """Centroid x [a] (circular mean: periodic)."""
    z: float
    """Centroid z [a]."""
    z_min: float
    z_max: float
    open_top: bool
    """Connected to the freeboard above the bed."""
    touches_bottom: bool
    """Reaches within ``bottom_gap`` of the distributor."""
    label: int = 0
    """Its region's id in :func:`void_labels` of the same field and threshold."""


def solid_fraction(positions, lx, *, z_max, spacing=1.0, kernel=1.5, radius=1.0):
    """Coarse-grained area fraction of the discs at ``positions`` (module docstring, 1).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres [a] (x may be unwrapped).
    lx : float
        Periodic width [a].
    z_max : float
        Top of the grid [a].
    spacing, kernel, radius : float
        Grid spacing, Gaussian width and disc radius [a].

    Returns
    -------
    SolidFraction
    """
    from scipy.ndimage import gaussian_filter

    p = np.asarray(positions, float)
    nx = max(4, int(round(lx / spacing)))
    nz = max(4, int(round(z_max / spacing)))
    dx, dz = lx / nx, z_max / nz
    h, _, _ = np.histogram2d(p[:, 2], p[:, 0] % lx, bins=(nz, nx), range=((0, z_max), (0, lx)))
    phi = gaussian_filter(h * np.pi * radius ** 2 / (dx * dz), sigma=(kernel / dz, kernel / dx),
                          mode=("constant", "wrap"))
    return SolidFraction(phi, dx, dz, float(lx))


def bed_solid_fraction(phis, floor=0.1, bins=45):
    """The dense bed's solid fraction: the mode of the values above ``floor``.

    Parameters
    ----------
    phis : array_like
        Values of ``phi`` (any shape, e.g. several frames' fields).
    floor : float
        Values at or below it (the freeboard) are left out.

    Returns
    -------
    float
    """
    v = np.asarray(phis, float).ravel()
    v = v[v > floor]
    if not v.size:
        raise ValueError("no solid fraction above the floor: an empty field")
    h, e = np.histogram(v, bins=bins, range=(floor, 1.0))
    k = int(np.argmax(h))
    return float(0.5 * (e[k] + e[k + 1]))


def _label_periodic(mask):
    from scipy.ndimage import label

    lab, n = label(mask)
    # join the regions that meet across the periodic x boundary (union-find over labels)
    parent = np.arange(n + 1)

    def root(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in zip(lab[:, 0], lab[:, -1]):
        if a and b:
            ra, rb = root(a), root(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([root(a) for a in range(n + 1)])
    return roots[lab]


def void_labels(field, threshold):
    """(nz, nx) int array: the id of the connected void region of each cell (0: solid),
    regions joined across the periodic x boundary."""
    return _label_periodic(np.asarray(field.phi) < threshold)


def find_voids(field, threshold, *, bottom=1.0, bottom_gap=3.0):
    """Connected regions of ``phi < threshold`` (module docstring, 2).

    Parameters
    ----------
    field : SolidFraction
    threshold : float
        Solid fraction below which a cell is void.
    bottom : float
        Height of the distributor's centres [a].
    bottom_gap : float
        A void reaching below ``bottom + bottom_gap`` [a] touches the distributor.

    Returns
    -------
    list of Void
    """
    phi = field.phi
    nz, nx = phi.shape
    lab = void_labels(field, threshold)
    top = set(np.unique(lab[-1])) - {0}
    zc = (np.arange(nz) + 0.5) * field.dz
    xc = (np.arange(nx) + 0.5) * field.dx
    out = []
    for r in np.unique(lab):
        if r == 0:
            continue
        iz, ix = np.nonzero(lab == r)
        ang = 2 * np.pi * xc[ix] / field.lx
        x = (np.arctan2(np.sin(ang).mean(), np.cos(ang).mean()) * field.lx / (2 * np.pi)) % field.lx
        out.append(Void(area=float(len(iz) * field.dx * field.dz), x=float(x),
                        z=float(zc[iz].mean()), z_min=float(zc[iz].min() - 0.5 * field.dz),
                        z_max=float(zc[iz].max() + 0.5 * field.dz), open_top=bool(r in top),
                        touches_bottom=bool(zc[iz].min() - 0.5 * field.dz < bottom + bottom_gap),
                        label=int(r)))
    return out


def bubbles_and_channels(voids, min_area=2 * DISC_AREA):
    """``(bubbles, channels)``: closed voids of ``area >= min_area`` that do not touch the
    distributor, and open voids that reach it (module docstring, 2)."""
    bubbles = [v for v in voids if not v.open_top and not v.touches_bottom
               and v.area >= min_area]
    channels = [v for v in voids if v.open_top and v.touches_bottom]
    return bubbles, channels


class Track(NamedTuple):
    """One bubble followed over frames."""

    times: np.ndarray
    x: np.ndarray
    z: np.ndarray
    area: np.ndarray

    @property
    def lifetime(self):
        """[a/U0]"""
        return float(self.times[-1] - self.times[0])

    @property
    def rise_velocity(self):
        """Least-squares slope of the centroid height [U0] (NaN for one frame)."""
        if len(self.times) < 2:
            return float("nan")
        return float(np.polyfit(self.times, self.z, 1)[0])


def track_bubbles(times, bubbles_per_frame, lx, max_jump=4.0):
    """Link bubbles of consecutive frames by nearest centroid (module docstring, 3).

    Parameters
    ----------
    times : array_like, shape (F,)
        Frame times [a/U0].
    bubbles_per_frame : list of list of Void
    lx : float
        Periodic width [a] (x distances by minimum image).
    max_jump : float
        Largest centroid displacement [a] between two frames of one bubble.

    Returns
    -------
    list of Track
    """
    open_tracks, done = [], []
    for t, bubbles in zip(times, bubbles_per_frame):
        taken = set()
        still = []
        for tr in open_tracks:
            last = tr[-1]
            best, best_d = None, max_jump
            for k, b in enumerate(bubbles):
                if k in taken:
                    continue
                ddx = (b.x - last[1] + 0.5 * lx) % lx - 0.5 * lx
                d = float(np.hypot(ddx, b.z - last[2]))
                if d <= best_d:
                    best, best_d = k, d
            if best is None:
                done.append(tr)
            else:
                b = bubbles[best]
                taken.add(best)
                tr.append((t, b.x, b.z, b.area))
                still.append(tr)
        for k, b in enumerate(bubbles):
            if k not in taken:
                still.append([(t, b.x, b.z, b.area)])
        open_tracks = still
    done += open_tracks
    return [Track(*(np.array(c, float) for c in zip(*tr))) for tr in done]


def void_statistics(trajectory, *, t_start=None, t_end=None, every=2, spacing=1.0,
                    kernel=1.5, threshold=None, min_area=2 * DISC_AREA, max_jump=4.0,
                    min_lifetime=2.0):
    """Bubbles and channels of a run (module docstring).

    Parameters
    ----------
    trajectory : path or Trajectory
        :func:`~ase_fluidbed.analysis.timeseries.as_trajectory` source of a planar bed.
    t_start, t_end : float, optional
        Window [a/U0] (default: the whole run).
    every : int
        Use every n-th frame (tracking needs frames closer than ``max_jump / |v|``).
    threshold : float, optional
        Void threshold (default: half of :func:`bed_solid_fraction` of the window).
    min_lifetime : float
        Tracks shorter than this [a/U0] are not counted as bubbles (flickering gaps).

    Returns
    -------
    dict
        Scalars: ``bed_fraction``, ``threshold``, ``bubble_rate`` (tracked bubbles per
        a/U0), ``bubbles_per_frame``, ``bubble_area`` (mean over tracks, a^2),
        ``rise_velocity`` (median over tracks, U0), ``lifetime`` (median, a/U0),
        ``rise_distance`` (median height a bubble climbs while tracked, a),
        ``channel_fraction`` (fraction of frames with a spanning channel),
        ``channel_persistence`` and ``channel_longest`` (mean and longest run of
        consecutive frames with a channel, a/U0), ``gap_height`` (mean over frames of
        how far above the distributor a closed void rooted at it reaches, a: the gap
        from which bubbles and channels grow, paper Sec. III A).  Arrays: per track
        ``track_area``, ``track_rise``, ``track_lifetime``, ``track_climb``,
        ``track_z0`` (height of first detection); per analysed frame ``frame_times``,
        ``frame_bubbles``, ``frame_channel``, ``frame_gap``; ``phi_hist`` (counts of the field's
        values in :data:`PHI_BINS`) and a subsample ``phi_values``.
    """
    from .trajectory import as_trajectory

    tr = as_trajectory(trajectory)
    t = np.asarray(tr.times, float)
    sel = np.ones(len(t), bool)
    if t_start is not None:
        sel &= t >= t_start - 1e-9
    if t_end is not None:
        sel &= t <= t_end + 1e-9
    idx = np.flatnonzero(sel)[::max(1, int(every))]
    mob = np.asarray(tr.mobile, bool)
    bottom = float(tr.positions[0][~mob, 2].max()) if (~mob).any() else 0.0
    return void_statistics_of_frames(t[idx], tr.positions[idx][:, mob], float(tr.box[0]),
                                     bottom=bottom, spacing=spacing, kernel=kernel,
                                     threshold=threshold, min_area=min_area,
                                     max_jump=max_jump, min_lifetime=min_lifetime)


def void_statistics_of_frames(times, positions, lx, *, bottom=1.0, spacing=1.0, kernel=1.5,
                              threshold=None, min_area=2 * DISC_AREA, max_jump=4.0,
                              min_lifetime=2.0):
    """:func:`void_statistics` of arrays: ``times`` (F,) [a/U0], the mobile spheres'
    ``positions`` (F, N, 3) [a], the periodic width ``lx`` and the distributor's height
    ``bottom`` [a]."""
    t = np.asarray(times, float)
    pos = np.asarray(positions, float)
    if len(t) < 2:
        raise ValueError("fewer than 2 frames in the window")
    idx = np.arange(len(t))
    z_max = float(pos[..., 2].max()) + 4 * kernel + 2.0
    fields = [solid_fraction(pos[k], lx, z_max=z_max, spacing=spacing, kernel=kernel)
              for k in idx]
    phis = np.array([f.phi for f in fields])
    bed = bed_solid_fraction(phis)
    thr = 0.5 * bed if threshold is None else float(threshold)
    per_frame, channel_flags, gaps = [], [], []
    for f in fields:
        voids = find_voids(f, thr, bottom=bottom)
        b, c = bubbles_and_channels(voids, min_area)
        per_frame.append(b)
        channel_flags.append(bool(c))
        # the thin fluid layer between distributor and bed is always there; a gap is
        # how far a closed void rooted at the distributor reaches up into the bed
        gaps.append(max([v.z_max - bottom for v in voids
                         if v.touches_bottom and not v.open_top], default=0.0))
    channel_flags = np.array(channel_flags, bool)
    gaps = np.array(gaps, float)
    tracks = [k for k in track_bubbles(t[idx], per_frame, lx, max_jump)
              if k.lifetime >= min_lifetime]
    span = float(t[idx[-1]] - t[idx[0]])
    areas = np.array([k.area.mean() for k in tracks])
    rises = np.array([k.rise_velocity for k in tracks])
    lives = np.array([k.lifetime for k in tracks])
    climb = np.array([k.z[-1] - k.z[0] for k in tracks])
    z0 = np.array([k.z[0] for k in tracks])
    runs = _run_lengths(channel_flags) * (span / max(1, len(idx) - 1))
    hist, _ = np.histogram(phis, bins=PHI_BINS)
    return dict(bed_fraction=bed, threshold=thr, n_frames=len(idx), window=span,
                bubble_rate=len(tracks) / span if span > 0 else float("nan"),
                bubbles_per_frame=float(np.mean([len(b) for b in per_frame])),
                bubble_area=float(areas.mean()) if len(areas) else float("nan"),
                rise_velocity=float(np.median(rises)) if len(rises) else float("nan"),
                lifetime=float(np.median(lives)) if len(lives) else float("nan"),
                rise_distance=float(np.median(climb)) if len(climb) else float("nan"),
                channel_fraction=float(channel_flags.mean()),
                channel_persistence=float(runs.mean()) if len(runs) else 0.0,
                channel_longest=float(runs.max()) if len(runs) else 0.0,
                gap_height=float(np.mean(gaps)),
                track_area=areas, track_rise=rises, track_lifetime=lives,
                track_climb=climb, track_z0=z0, frame_times=t[idx],
                frame_bubbles=np.array([len(b) for b in per_frame]),
                frame_channel=channel_flags, frame_gap=gaps, phi_hist=hist,
                phi_values=phis[:, : max(1, int(np.ceil(z_max / spacing)))].ravel()[::7])


def _run_lengths(flags):
    """Lengths (in frames) of the runs of consecutive True values of ``flags``."""
    f = np.r_[False, np.asarray(flags, bool), False].astype(np.int8)
    d = np.diff(f)
    return (np.flatnonzero(d == -1) - np.flatnonzero(d == 1)).astype(float)
