"""Sparse factor of the shifted near-field resistance: the matrix-free solve's preconditioner.

Units: resistance in ``6 pi mu a``, lengths in ``a``.

Fiore & Swan (J. Fluid Mech. 878, 544, 2019, sec. 3.2) precondition the saddle-point form
of ``[(M^inf)^-1 + R_lub] W = F`` by replacing ``M^inf`` with its self part ``m0 I`` and
``R_lub`` with a near field pruned to the closest pairs; the Schur complement that is left
to factor is the sparse, symmetric positive-definite

    A = R_nf + I / m0,

``R_nf`` the lubrication of the pairs closer than ``prune`` (the nearly touching ones,
whose ``1 / gap`` stiffness is what the iterations cannot resolve; a range of 2–2.5 a
keeps a few pairs per sphere).  :class:`NearFieldFactor` factors ``A`` by a sparse
Cholesky with a fill-reducing ordering (CHOLMOD through scikit-sparse, AMD/METIS; Chen et
al., ACM TOMS 35, 22, 2008).  The pairs come from a Verlet list at range ``prune`` with a
skin (:class:`~.pairs.VerletPairs`): every candidate of the list enters ``A`` with its
current lubrication, so the sparsity pattern — and with it the ordering and the symbolic
factorization — stays the same for as long as the list does, across time steps; only the
numeric factorization is redone per solve (the gaps change fast).

Without scikit-sparse the same matrix is factored by SuperLU (``scipy.sparse.linalg.splu``
with the minimum-degree ordering of ``A + A^T``): the same preconditioner, the same
iterations, a slower and larger factor, and no symbolic reuse.
"""
from __future__ import annotations

import numpy as np

from .lubrication import lubrication_pairs, _block_entries
from .pairs import VerletPairs

DEFAULT_PRUNE = 2.1
"""Centre distance [a] of the pairs kept in the preconditioner (Fiore & Swan 2019 use ~2.1–2.5).

Measured (``benchmarks/bench_matrix_free.py --prune --prune-skin``, 3D phi = 0.3,
N = 4000): 2.1 a with a 0.1 a skin gives the same GMRES iterations as 2.5 a with a 0.5 a
skin (26 and 26) at a factor 65 times smaller (nnz(L) 5.2e4 against 3.3e6): pairs of gap
> 0.1 a are soft enough for GMRES, and below ~2.2 a the pair graph no longer percolates,
so the factor has no fill.
"""

DEFAULT_SKIN = 0.1
"""Verlet skin [a] of the preconditioner's pair list: every candidate (to ``prune + skin``)
enters the factored matrix, so a wide skin is fill, not accuracy."""

FACTOR_METHODS = ("auto", "cholmod", "splu")


def cholmod_available():
    """Whether scikit-sparse's CHOLMOD imports here."""
    try:
        import sksparse.cholmod  # noqa: F401
    except ImportError:
        return False
    return True


class NearFieldFactor:
    """Factor of ``R_nf,MM + I / m0`` for the mobile spheres, reused along a trajectory.

    Parameters
    ----------
    prune : float
        Range [a] of the pairs kept (> 2).
    shift : float
        Diagonal shift ``1 / m0`` [6 pi mu a].
    min_gap : float
        As for the lubrication [a].
    components : tuple of int
        ``(0, 1, 2)`` or ``(0, 2)`` (planar).
    method : "auto" | "cholmod" | "splu"
        ``"auto"``: CHOLMOD when scikit-sparse is installed, SuperLU otherwise.
    skin : float
        Verlet skin [a] of the pruned pair list.

    Attributes
    ----------
    analyses, factorizations : int
        Symbolic analyses (orderings) and numeric factorizations so far.
    factor_nonzeros : int
        Stored entries of the last factor (``L`` for CHOLMOD, ``L + U`` for SuperLU): its
        fill, which sets the cost of a factorization and of a solve.
    """

    def __init__(self, prune=DEFAULT_PRUNE, shift=2.0, *, min_gap=1e-6, components=(0, 1, 2),
                 method="auto", skin=DEFAULT_SKIN):
        if not prune > 2.0:
            raise ValueError(f"prune must exceed contact (2 a), got {prune!r}")
        if not shift > 0:
            raise ValueError(f"shift must be positive, got {shift!r}")
        if method not in FACTOR_METHODS:
            raise ValueError(f"method must be one of {FACTOR_METHODS}, got {method!r}")
        if method == "auto":
            method = "cholmod" if cholmod_available() else "splu"
        elif method == "cholmod" and not cholmod_available():
            raise ImportError("method='cholmod' needs scikit-sparse (`pip install "
                              "scikit-sparse`, with SuiteSparse: `apt-get install "
                              "libsuitesparse-dev`); method='splu' needs nothing")
        self.prune = float(prune)
        self.shift = float(shift)
        self.min_gap = float(min_gap)
        self.components = tuple(components)
        self.method = method
        self.pairs = VerletPairs(self.prune, skin)
        self.analyses = 0
        self.factorizations = 0
        self._symbolic = self._key = None
        self._solve = None
        self.factor_nonzeros = 0

    def _matrix(self, positions, cell, mobile):
        """``A`` (CSC) on the mobile rows; the pattern depends only on the pair list."""
        import scipy.sparse as sp

        pos = np.ascontiguousarray(positions, float)
        ii, jj, rv = self.pairs.candidates(pos, cell)
        ii, jj, rv, coef = lubrication_pairs(pos, cell, cutoff=self.prune + 2 * self.pairs.skin,
                                             min_gap=self.min_gap,
                                             pairs=lambda p, c: (ii, jj, rv))
        comps = np.asarray(self.components, np.int64)
        nc = comps.size
        rows, cols, vals = _block_entries(ii, jj, rv, coef, comps)
        where = np.flatnonzero(mobile)
        new = -np.ones(mobile.size, np.int64)
        new[where] = np.arange(where.size)
        keep = (new[rows // nc] >= 0) & (new[cols // nc] >= 0)
        rows = new[rows[keep] // nc] * nc + rows[keep] % nc
        cols = new[cols[keep] // nc] * nc + cols[keep] % nc
        m = where.size * nc
        diag = np.arange(m)
        a = sp.coo_matrix((np.concatenate([vals[keep], np.full(m, self.shift)]),
                           (np.concatenate([rows, diag]), np.concatenate([cols, diag]))),
                          shape=(m, m)).tocsc()  # duplicates summed, zeros kept
        a.sort_indices()
        return a

    def factor(self, positions, cell, mobile):
        """Factor ``A`` at ``positions`` (N, 3) [a] for the mobile mask ``mobile`` (N,)."""
        mobile = np.asarray(mobile, bool)
        a = self._matrix(positions, cell, mobile)
        key = (self.pairs.builds, mobile.tobytes(), a.shape)
        if self.method == "cholmod":
            from sksparse.cholmod import analyze

            if self._key != key:
                self._symbolic = analyze(a, ordering_method="default")
                self._key = key
                self.analyses += 1
            self._symbolic.cholesky_inplace(a)
            self._solve = self._symbolic.solve_A
            self.factor_nonzeros = int(self._symbolic.L().nnz)
        else:
            from scipy.sparse.linalg import splu

            lu = splu(a, permc_spec="MMD_AT_PLUS_A")
            self._solve = lu.solve
            self.factor_nonzeros = int(lu.L.nnz + lu.U.nnz)
            self.analyses += 1
        self.factorizations += 1
        return self

    def solve(self, r):
        """``A^-1 r`` for ``r`` of shape ``(nc N_M,)``."""
        return self._solve(r)
