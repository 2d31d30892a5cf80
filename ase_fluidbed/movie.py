"""Movies and snapshot figures of a planar bed (x-z plane), spheres at their true size.

Every frame shares one equal-aspect set of axes over the whole movie: x over the
periodic cell ``[0, Lx]`` (centres wrapped into it), z from the distributor to above the
highest sphere of the movie.  Spheres are drawn as circles of their radius in data
units, coloured by speed ``|U|`` [U0] on one colour scale for the whole movie; the
optional shading is the coarse-grained solid (area) fraction of the x-z plane, each
sphere's disc ``pi a^2`` spread by a Gaussian kernel of width ``kernel`` [a] (periodic in
x), over the cell's area.  The movie is an MP4 written through ``imageio-ffmpeg`` (the
ffmpeg binary ships in its wheel), or a GIF through Pillow where that is missing.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _frames(trajectory, every):
    from .analysis.trajectory import as_trajectory

    tr = as_trajectory(trajectory)
    sel = np.arange(0, len(tr.times), max(1, int(every)))
    return tr, sel


def solid_fraction_map(x, z, lx, z_max, *, kernel=2.0, bins=2.0):
    """Coarse-grained area fraction on an x-z grid, shape (nz, nx), rows from z = 0 up
    (:func:`ase_fluidbed.analysis.voids.solid_fraction` of discs at ``x``, ``z`` [a])."""
    from .analysis.voids import solid_fraction

    pos = np.column_stack([np.asarray(x, float), np.zeros(len(x)), np.asarray(z, float)])
    return solid_fraction(pos, lx, z_max=z_max, spacing=bins, kernel=kernel).phi


class _Painter:
    """One figure, redrawn per frame (fixed axes and colour scale)."""

    def __init__(self, tr, sel, *, shade, vmax, title, dpi, width_in):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.collections import EllipseCollection

        self.tr, self.shade = tr, shade
        self.lx = float(tr.box[0]) if tr.box is not None else float(np.ptp(tr.positions[..., 0]))
        zmax = float(tr.positions[sel][..., 2].max()) + 2.0
        self.zmax = zmax
        height_in = max(2.5, width_in * zmax / self.lx + 0.8)
        self.fig, self.ax = plt.subplots(figsize=(width_in, height_in), dpi=dpi)
        ax = self.ax
        ax.set_xlim(0, self.lx)
        ax.set_ylim(0, zmax)
        ax.set_aspect("equal")
        ax.set_xlabel("x [a]")
        ax.set_ylabel("z [a]")
        n = tr.positions.shape[1]
        r = 2.0 * np.ones(n)
        self.discs = EllipseCollection(r, r, np.zeros(n), units="xy", offsets=np.zeros((n, 2)),
                                       offset_transform=ax.transData, cmap="viridis",
                                       edgecolors="k", linewidths=0.3)
        self.discs.set_clim(0, vmax)
        ax.add_collection(self.discs)
        self.fig.colorbar(self.discs, ax=ax, label="|U| [U0]", fraction=0.04, pad=0.02)
        self.image = None
        if shade:
            self.image = ax.imshow(np.zeros((2, 2)), extent=(0, self.lx, 0, zmax),
                                   origin="lower", cmap="Greys", vmin=0, vmax=0.9, alpha=0.35,
                                   zorder=0)
        self.stamp = ax.set_title(title)
        self.title = title

    def draw(self, k):
        tr = self.tr
        pos = tr.positions[k]
        vel = tr.velocities[k] if tr.velocities is not None else np.zeros_like(pos)
        xz = np.column_stack([pos[:, 0] % self.lx, pos[:, 2]])
        self.discs.set_offsets(xz)
        speed = np.linalg.norm(vel, axis=1)
        speed[~np.asarray(tr.mobile, bool)] = 0.0
        self.discs.set_array(speed)
        if self.image is not None:
            self.image.set_data(solid_fraction_map(xz[:, 0], xz[:, 1], self.lx, self.zmax))
        self.stamp.set_text(f"{self.title}   t = {tr.times[k]:7.1f} a/U0")
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self):
        import matplotlib.pyplot as plt

        plt.close(self.fig)


def _speed_scale(tr, sel):
    if tr.velocities is None:
        return 1.0
    mob = np.asarray(tr.mobile, bool)
    s = np.linalg.norm(tr.velocities[sel][:, mob], axis=2)
    return float(max(np.percentile(s, 99.5), 1e-3))


def write_movie(trajectory, out, *, every=1, fps=20, shade=False, title="", dpi=100,
                width_in=6.0, progress=False):
    """Render a trajectory to ``out`` (``.mp4``; ``.gif`` if ffmpeg is missing).

    Parameters
    ----------
    trajectory : path or Trajectory
        H5MD file (or arrays, :func:`~ase_fluidbed.analysis.timeseries.as_trajectory`).
    out : path-like
        Output file; its suffix ``.mp4`` is replaced by ``.gif`` when imageio-ffmpeg
        cannot be imported.
    every : int
        Use every ``every``-th frame.
    fps : int
        Frames per second of the movie.
    shade : bool
        Shade the coarse-grained solid fraction (module docstring).
    title : str
    dpi, width_in : float
        Resolution and width [inch] of a frame.
    progress : bool
        A progress bar over frames.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    tr, sel = _frames(trajectory, every)
    out = Path(out)
    painter = _Painter(tr, sel, shade=shade, vmax=_speed_scale(tr, sel), title=title,
                       dpi=dpi, width_in=width_in)
    it = sel
    if progress:
        from tqdm import tqdm
        it = tqdm(sel, desc="movie", unit="frame")
    try:
        try:
            import imageio_ffmpeg
        except ImportError:
            imageio_ffmpeg = None
        if imageio_ffmpeg is not None and out.suffix != ".gif":
            first = painter.draw(sel[0])
            h, w = first.shape[:2]
            h2, w2 = h - h % 2, w - w % 2  # yuv420p wants even sizes
            writer = imageio_ffmpeg.write_frames(str(out), (w2, h2), fps=fps, quality=7,
                                                 macro_block_size=1)
            writer.send(None)
            try:
                for k in it:
                    writer.send(np.ascontiguousarray(painter.draw(k)[:h2, :w2]))
            finally:
                writer.close()
            return out
        from PIL import Image

        out = out.with_suffix(".gif")
        images = [Image.fromarray(painter.draw(k)) for k in it]
        images[0].save(out, save_all=True, append_images=images[1:],
                       duration=int(1000 / fps), loop=0)
        return out
    finally:
        painter.close()


def snapshots_figure(trajectory, out, times, *, shade=True, title=""):
    """Panels of the bed at ``times`` [a/U0] (nearest frames), on shared axes and scale.

    Returns
    -------
    pathlib.Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection

    tr, _ = _frames(trajectory, 1)
    t = np.asarray(tr.times, float)
    ks = [int(np.argmin(np.abs(t - x))) for x in times]
    lx = float(tr.box[0]) if tr.box is not None else float(np.ptp(tr.positions[..., 0]))
    zmax = float(tr.positions[ks][..., 2].max()) + 2.0
    vmax = _speed_scale(tr, np.array(ks))
    mob = np.asarray(tr.mobile, bool)
    fig, axes = plt.subplots(1, len(ks), figsize=(2.0 * len(ks) + 1.0, 2.0 * zmax / lx + 1.2),
                             sharey=True, squeeze=False)
    for ax, k in zip(axes[0], ks):
        pos = tr.positions[k]
        xz = np.column_stack([pos[:, 0] % lx, pos[:, 2]])
        if shade:
            ax.imshow(solid_fraction_map(xz[:, 0], xz[:, 1], lx, zmax), extent=(0, lx, 0, zmax),
                      origin="lower", cmap="Greys", vmin=0, vmax=0.9, alpha=0.35)
        speed = np.zeros(len(pos)) if tr.velocities is None else \
            np.linalg.norm(tr.velocities[k], axis=1) * mob
        n = len(pos)
        discs = EllipseCollection(2 * np.ones(n), 2 * np.ones(n), np.zeros(n), units="xy",
                                  offsets=xz, offset_transform=ax.transData, cmap="viridis",
                                  edgecolors="k", linewidths=0.2)
        discs.set_array(speed)
        discs.set_clim(0, vmax)
        ax.add_collection(discs)
        ax.set_xlim(0, lx)
        ax.set_ylim(0, zmax)
        ax.set_aspect("equal")
        ax.set_title(f"t = {t[k]:.0f}", fontsize=9)
        ax.set_xlabel("x [a]")
    axes[0][0].set_ylabel("z [a]")
    fig.colorbar(discs, ax=axes[0].tolist(), label="|U| [U0]", fraction=0.03)
    if title:
        fig.suptitle(title)
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
