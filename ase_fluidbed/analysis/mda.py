"""MDAnalysis analyses of a bed: ``AnalysisBase`` subclasses that run on any Universe.

They follow MDAnalysis' conventions (``run(start, stop, step)``, ``results``, per-frame
arrays; https://userguide.mdanalysis.org/stable/examples/analysis/custom_trajectory_analysis.html)
and take positions (and velocities where needed) from whatever reader the Universe has —
the package's H5MD files (``mda.Universe("trajectory.h5md")`` or
:func:`~ase_fluidbed.io.to_universe`), LAMMPS dumps, others.  Units are the file's: the
package writes reduced ones (``a``, ``U0``, ``a/U0``).

Which spheres count (``mobile=None``): the mobile spheres as the package's files mark
them — the ``types`` of :func:`~ase_fluidbed.io.to_universe` (``"fixed"``/``"mobile"``) or
the ``fixed`` dataset of an H5MD file the Universe reads — and all atoms of files that
mark none.  ``mobile=`` takes an AtomGroup, a selection string or a boolean mask.
"""
from __future__ import annotations

import numpy as np
from MDAnalysis.analysis.base import AnalysisBase

from ..observables import kinetic_energy, mean_height


def default_mobile(atomgroup):
    """Boolean mask ``(n,)`` of the mobile spheres of ``atomgroup`` (module docstring)."""
    from ..io.mdanalysis import FIXED_TYPE

    ag = atomgroup.atoms
    if hasattr(ag, "types") and np.any(ag.types == FIXED_TYPE):
        return np.asarray(ag.types != FIXED_TYPE)
    fname = getattr(ag.universe.trajectory, "filename", None)
    if isinstance(fname, str) and fname.endswith((".h5md", ".h5")):
        from ..io.h5md import h5md_fixed_mask

        try:
            fixed = h5md_fixed_mask(fname)
        except (OSError, ValueError, KeyError):
            fixed = None
        if fixed is not None and len(fixed) == ag.universe.atoms.n_atoms:
            return ~fixed[ag.indices]
    return np.ones(ag.n_atoms, bool)


def _select(atomgroup, mobile):
    ag = atomgroup.atoms
    if mobile is None:
        return ag[default_mobile(ag)]
    if isinstance(mobile, str):
        return ag.select_atoms(mobile)
    if hasattr(mobile, "indices"):
        return mobile
    mask = np.asarray(mobile, bool)
    if mask.shape != (ag.n_atoms,):
        raise ValueError(f"mobile mask has shape {mask.shape}, the group {ag.n_atoms} atoms")
    return ag[mask]


class BedObservables(AnalysisBase):
    """Kinetic energy and height of the mobile spheres per frame (paper Sec. III A).

    ``E(t) = (1/N_M) sum_i |U_i|^2`` (the paper's kinetic energy per sphere, mass 1) and
    ``H(t) = (1/N_M) sum_i z_i``; over the frames analysed: ``E_mean`` and ``H_mean``
    with Flyvbjerg–Petersen blocking errors, and ``V_H``, the variance of ``H(t)``
    (the paper's ``V_H = <(H - H-bar)^2>``).

    Parameters
    ----------
    universe_or_atomgroup : MDAnalysis.Universe or AtomGroup
    mobile : AtomGroup, str, array_like of bool, optional
        The spheres to average over (module docstring for the default).

    Attributes
    ----------
    results.kinetic_energy : ndarray, shape (n_frames,)
        ``E(t)`` [U0^2] (NaN per frame where the trajectory has no velocities).
    results.height : ndarray, shape (n_frames,)
        ``H(t)`` [a].
    results.times : ndarray, shape (n_frames,)
    results.E_mean, results.E_err, results.H_mean, results.H_err, results.V_H,
    results.V_H_err : float
        The averages of :func:`~ase_fluidbed.analysis.summarize_run` over the frames
        analysed (the same functions: ``window_average``, ``height_variance``).
    """

    def __init__(self, universe_or_atomgroup, mobile=None, **kwargs):
        ag = universe_or_atomgroup.atoms
        super().__init__(ag.universe.trajectory, **kwargs)
        self.mobile = _select(ag, mobile)
        if self.mobile.n_atoms == 0:
            raise ValueError("no mobile sphere selected")

    def _prepare(self):
        self.results.kinetic_energy = np.full(self.n_frames, np.nan)
        self.results.height = np.full(self.n_frames, np.nan)
        self.results.times = np.full(self.n_frames, np.nan)

    def _single_frame(self):
        # the package's one definition of E and H (ase_fluidbed.observables)
        i = self._frame_index
        self.results.height[i] = mean_height(self.mobile.positions)
        self.results.times[i] = self._ts.time
        if self._ts.has_velocities:
            self.results.kinetic_energy[i] = kinetic_energy(self.mobile.velocities)

    def _conclude(self):
        from .windows import height_variance, window_average

        e = window_average(self.results.kinetic_energy)
        h = window_average(self.results.height)
        v = height_variance(self.results.height)
        self.results.E_mean, self.results.E_err = e.mean, e.error
        self.results.H_mean, self.results.H_err = h.mean, h.error
        self.results.V_H, self.results.V_H_err = v.mean, v.error


class _Collect(AnalysisBase):
    """Collects the selected spheres' positions (and velocities) frame by frame."""

    def __init__(self, universe_or_atomgroup, mobile=None, **kwargs):
        ag = universe_or_atomgroup.atoms
        super().__init__(ag.universe.trajectory, **kwargs)
        self.mobile = _select(ag, mobile)
        if self.mobile.n_atoms < 2:
            raise ValueError("need at least 2 selected spheres")

    def _prepare(self):
        n = self.mobile.n_atoms
        self._pos = np.empty((self.n_frames, n, 3))
        self._vel = np.full((self.n_frames, n, 3), np.nan)
        self._times = np.empty(self.n_frames)
        self._box = None

    def _single_frame(self):
        i = self._frame_index
        self._pos[i] = self.mobile.positions
        if self._ts.has_velocities:
            self._vel[i] = self.mobile.velocities
        self._times[i] = self._ts.time
        if self._box is None and self._ts.dimensions is not None:
            self._box = np.asarray(self._ts.dimensions[:3], float)


class PlanarRDF(_Collect):
    """In-plane pair distribution ``g(r)`` of a planar bed (x-z plane), averaged over frames.

    Wraps :func:`~ase_fluidbed.analysis.structure.rdf_planar` (2D minimum image in the
    periodic x-z cell, ideal-gas normalisation ``N (N-1) / A`` per frame).

    Parameters
    ----------
    universe_or_atomgroup : MDAnalysis.Universe or AtomGroup
    mobile : AtomGroup, str, array_like of bool, optional
        Spheres counted (module docstring for the default).
    r_max : float, optional
        Largest distance [a] (default ``min(Lx, Lz) / 2``).
    nbins : int

    Attributes
    ----------
    results.bins, results.rdf, results.sigma : ndarray, shape (nbins,)
        Bin centres [a], ``g(r)`` and its frame-to-frame standard error.
    """

    def __init__(self, universe_or_atomgroup, mobile=None, *, r_max=None, nbins=100, **kwargs):
        super().__init__(universe_or_atomgroup, mobile, **kwargs)
        self.r_max, self.nbins = r_max, int(nbins)

    def _conclude(self):
        from .structure import rdf_planar

        if self._box is None:
            raise ValueError("the trajectory has no periodic box: g(r) needs one")
        res = rdf_planar(self._pos, self._box, r_max=self.r_max, nbins=self.nbins)
        self.results.bins, self.results.rdf, self.results.sigma = res.r, res.g, res.sigma


class ZeroFrequencyDiffusion(_Collect):
    """``D_p`` from the zero-frequency velocity spectrum (paper Sec. III B), per component.

    Wraps :func:`~ase_fluidbed.analysis.timeseries.zero_frequency_diffusion` over the
    frames analysed (pass the developed part: ``run(start=...)``); needs velocities.

    Attributes
    ----------
    results.D_p, results.error : float
        Per-dimension ``D_p`` [a U0] and its error.
    results.per_component : dict
        ``{"x": D_x, "z": D_z, ...}``.
    """

    def __init__(self, universe_or_atomgroup, mobile=None, *, components="auto",
                 remove_drift="com", **kwargs):
        super().__init__(universe_or_atomgroup, mobile, **kwargs)
        self.components, self.remove_drift = components, remove_drift

    def _conclude(self):
        from .diffusion import zero_frequency_diffusion

        if np.isnan(self._vel).any():
            raise ValueError("the trajectory has no velocities: D_p needs them")
        d = zero_frequency_diffusion(self._times, self._vel, positions=self._pos,
                                     components=self.components,
                                     remove_drift=self.remove_drift)
        self.results.D_p, self.results.error = d.D_p, d.error
        self.results.per_component = dict(d.per_component)


class VoidStatistics(_Collect):
    """Bubbles and channels of a planar bed (:mod:`ase_fluidbed.analysis.voids`).

    Wraps :func:`~ase_fluidbed.analysis.voids.void_statistics_of_frames` over the frames
    analysed (pass the developed part, with frames close enough to follow a bubble:
    ``run(start=..., step=...)``).  The distributor's height is the highest of the
    spheres left out of ``mobile`` (0 when every atom is mobile).

    Parameters
    ----------
    universe_or_atomgroup : MDAnalysis.Universe or AtomGroup
    mobile : AtomGroup, str, array_like of bool, optional
    **voids
        ``spacing``, ``kernel``, ``threshold``, ``min_area``, ``max_jump``,
        ``min_lifetime`` of :func:`~ase_fluidbed.analysis.voids.void_statistics`.

    Attributes
    ----------
    results : the keys of :func:`~ase_fluidbed.analysis.voids.void_statistics`
        (``bubble_rate``, ``rise_velocity``, ``bubble_area``, ``channel_fraction``, ...).
    """

    _VOID_KEYS = ("spacing", "kernel", "threshold", "min_area", "max_jump", "min_lifetime")

    def __init__(self, universe_or_atomgroup, mobile=None, **kwargs):
        voids = {k: kwargs.pop(k) for k in self._VOID_KEYS if k in kwargs}
        super().__init__(universe_or_atomgroup, mobile, **kwargs)
        self._voids = voids
        ag = universe_or_atomgroup.atoms
        self._others = ag.universe.atoms[np.setdiff1d(ag.universe.atoms.indices,
                                                      self.mobile.indices)]

    def _conclude(self):
        from .voids import void_statistics_of_frames

        if self._box is None:
            raise ValueError("the trajectory has no periodic box: voids need its width")
        bottom = float(self._others.positions[:, 2].max()) if self._others.n_atoms else 0.0
        stats = void_statistics_of_frames(self._times, self._pos, float(self._box[0]),
                                          bottom=bottom, **self._voids)
        for k, v in stats.items():
            self.results[k] = v
