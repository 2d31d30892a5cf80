"""Analysis of fluidized-bed runs: observables, diffusion, structure."""
from .observables import kinetic_energy, mean_height

__all__ = ["kinetic_energy", "mean_height", "BedObservables", "PlanarRDF",
           "ZeroFrequencyDiffusion", "VoidStatistics"]


def __getattr__(name):
    # MDAnalysis is imported only when its analyses are asked for
    if name in ("BedObservables", "PlanarRDF", "ZeroFrequencyDiffusion", "VoidStatistics"):
        from . import mda
        return getattr(mda, name)
    raise AttributeError(f"module 'ase_fluidbed.analysis' has no attribute {name!r}")

# Time series, statistics, phases, fits and run summaries (paper Sec. III--IV).
from .fits import (fit_all, fit_arrhenius, fit_energy_flow, fit_linear,  # noqa: E402
                   fit_log_height, transition_stokes)
from .phases import classify_phase, classify_table  # noqa: E402
from .statistics import (block_average, cumulants, non_gaussian_parameter,  # noqa: E402
                         velocity_distribution)
from .summary import aggregate_points, read_table, summarize_run, write_table  # noqa: E402
from .classify import classify_grid, otsu_threshold  # noqa: E402
from .diffusion import (effective_viscosity, msd_diffusion,  # noqa: E402
                        zero_frequency_diffusion)
from .trajectory import Trajectory, as_trajectory, load_trajectory  # noqa: E402
from .transport import diffusion_by_component, segment_diffusion  # noqa: E402
from .windows import (energy_series, height_series, height_variance,  # noqa: E402
                      regular_window, window_average)

__all__ += [
    "Trajectory", "load_trajectory", "as_trajectory", "classify_grid", "otsu_threshold",
    "diffusion_by_component", "segment_diffusion", "energy_series", "height_series", "regular_window",
    "window_average", "height_variance", "zero_frequency_diffusion", "effective_viscosity",
    "msd_diffusion", "block_average", "cumulants", "non_gaussian_parameter",
    "velocity_distribution", "classify_phase", "classify_table", "fit_energy_flow",
    "fit_arrhenius", "fit_log_height", "fit_linear", "transition_stokes", "fit_all",
    "summarize_run", "read_table", "write_table", "aggregate_points",
]
