"""Geometry of the simulation cell (imports nothing from the rest of the package).

:mod:`.periodic`: orthorhombic periodic boundary conditions — minimum image,
displacement, wrap and the pair searches over all periodic images that every other
layer uses (:mod:`ase_fluidbed.hydro.pairs`, :mod:`ase_fluidbed.collisions`,
:mod:`ase_fluidbed.scenes`).  :mod:`.min_image_pairs`: the faster searches for cells whose
every side exceeds twice the cutoff (minimum images only), used by the Ewald real-space sum.
"""
from .periodic import (CELL_LIST_MIN_SPHERES, PLANAR_RTOL, cell_list_bins, free_space,
                       is_planar, minimum_image, minimum_image_scaled, nearest_image,
                       neighbour_pairs, periodic_space, wrap, wrap_images)
from .min_image_pairs import fine_cell_pairs, kdtree_pairs, minimum_image_pairs

__all__ = ["periodic_space", "free_space", "minimum_image", "minimum_image_scaled",
           "nearest_image", "wrap", "wrap_images", "cell_list_bins", "neighbour_pairs", "is_planar",
           "PLANAR_RTOL", "CELL_LIST_MIN_SPHERES", "fine_cell_pairs", "kdtree_pairs",
           "minimum_image_pairs"]
