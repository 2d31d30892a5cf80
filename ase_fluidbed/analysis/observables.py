"""Instantaneous observables E(t), H(t): the kernels of :mod:`ase_fluidbed.observables`.

Re-exported here for the analysis API; the kernels live below ``io`` and the dynamics,
which use them too (layers point one way: kernels <- io <- analysis).
"""
from ..observables import kinetic_energy, mean_height

__all__ = ["kinetic_energy", "mean_height"]
