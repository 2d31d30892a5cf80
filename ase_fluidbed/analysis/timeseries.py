"""Compatibility module: the time-series analysis now lives in

* :mod:`ase_fluidbed.analysis.trajectory` -- :class:`Trajectory`, :func:`load_trajectory`,
  :func:`as_trajectory`, :func:`inplane_components`;
* :mod:`ase_fluidbed.analysis.windows` -- ``E(t)``, ``H(t)``, :func:`regular_window`,
  :func:`window_average`, :func:`height_variance`;
* :mod:`ase_fluidbed.analysis.diffusion` -- :func:`zero_frequency_diffusion`,
  :func:`effective_viscosity`, :func:`msd_diffusion` (and the MSD itself).

Every name is re-exported here so that code written against earlier versions keeps working.
"""
from .diffusion import (Diffusion, effective_viscosity, msd_diffusion,  # noqa: F401
                        zero_frequency_diffusion)
from .trajectory import (Trajectory, _NAMES, as_trajectory, components_name,  # noqa: F401
                         inplane_components, load_trajectory)
from .windows import (Average, Window, energy_series, given_window,  # noqa: F401
                      height_series, height_variance, regular_window, smooth_series,
                      window_average)
