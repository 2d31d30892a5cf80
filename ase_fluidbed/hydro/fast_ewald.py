"""Fast matrix-free periodic RPY mobility: cached real-space pairs plus a NUFFT reciprocal sum.

Units: lengths in ``a``, mobility in ``1/(6 pi mu a)``, forces in ``6 pi mu a U0``.
Layout: forces and velocities as ``(N, nc)`` arrays in the components ``(0, 1, 2)`` (3D)
or ``(0, 2)`` (a planar scene: all spheres at one ``y``).

``u = M^inf f`` with Beenakker's (1986) splitting, eqs. (5)–(7):

* real space (eq. 6) and self term (eq. 5): the pairs within ``r_cut`` and their
  coefficients are evaluated once per configuration (:mod:`.real_space`), each product
  is a sweep over them;
* reciprocal space (eq. 7), ``u_i = sum_{k != 0} m(k) (I - khat khat) . F(k) e^{i k x_i}``
  with ``F(k) = sum_j f_j e^{-i k x_j}``: both sums over spheres are non-uniform FFTs
  (:mod:`.nufft`: FINUFFT, ducc0, or the package's own Gaussian gridding of Lindbo &
  Tornberg 2011).  Two force components travel as one complex transform
  (``f_x + i f_y``; Hermitian symmetry separates them), so a 3D product is two forward
  and two backward transforms and a planar one a single pair.

Planar scenes: with every ``y_i`` equal, ``exp(i k_y (y_i - y_j)) = 1``, so the sum over
``k_y = 2 pi n / L_y`` is done once per in-plane mode, giving the 2D multiplier
``K_ab(k_x, k_z) = sum_n m(k) (delta_ab - k_a k_b / k^2)``, ``a, b in {x, z}``
(:func:`planar_multiplier`; the ``n != 0`` terms at ``k_x = k_z = 0`` are kept), and
the transforms are 2D.  The ``xy``/``yz`` couplings cancel between ``+-k_y`` as in the
dense planar path of :mod:`.resistance`.

Splitting
---------
For an accuracy ``tol`` the cutoffs follow from ``xi`` (:func:`.ewald._cutoffs`); the
real-space work grows like ``N rho r_cut^3`` and the reciprocal work like the number of
modes ``~ V (k_cut)^3 ~ V / r_cut^3``, so there is one best ``xi``.
:func:`fast_ewald_parameters` picks it from an operation-count model of one solve, one
:meth:`FastEwaldMobility.bind` (finding the pairs and their coefficients) and
:data:`PRODUCTS_PER_BIND` products, in units of one real-space pair swept.  Its
constants, the cost of a Fourier mode per backend (:data:`MODE_COST_PER_PAIR`, planar
:data:`MODE_COST_PER_PAIR_PLANAR`) and of binding one image pair
(:data:`BIND_COST_PER_PAIR`), are measured by ``benchmarks/bench_fast_ewald.py``, which
also scans ``r_cut`` directly and reports the fastest, so they can be checked.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .ewald import _cutoffs, reciprocal_weight
from .nufft import available_backends, make_nufft
from .real_space import real_space_apply, real_space_pairs

# Cost of one Fourier mode of a product (forward + backward transforms of the packed
# components) relative to one real-space pair sweep, per backend, 3D and planar.  Measured
# by benchmarks/bench_fast_ewald.py --calibrate (the least-squares split of each scanned
# product into spreading ~ N, modes ~ K log K and pairs; one thread, sweep paused):
# ducc0 3D over N = 1000-16000, finufft and the own gridding over 1000-4000, planar all
# over 1064-4256 spheres (results/bench_fast_ewald*_calib*.json; it was 3.0 and 1.5 from
# a loaded machine, which put r_cut ~2 a too short: products up to 1.8x slower).  It
# steers only the choice of xi, never the accuracy.
MODE_COST_PER_PAIR = {"finufft": 8.2, "ducc0": 12.6, "gaussian": 18.4}
MODE_COST_PER_PAIR_PLANAR = {"finufft": 6.9, "ducc0": 5.9, "gaussian": 4.8}

#: Cost of finding one image pair and evaluating its coefficients (:meth:`bind`) relative to
#: one pair sweep of a product: measured 120-175 ns against 11-23 ns (one thread, 3D beds
#: of 2000 and 16000 spheres, the planar bed of 4256, r_cut 6-14 a).
BIND_COST_PER_PAIR = 11.0
#: Products per :meth:`bind` the splitting is balanced for: a dynamics step binds once and
#: multiplies ~20-35 times (the GMRES iterations of one solve and its residual checks).
#: Whole steps at N = 4000 with 10 / 30 / 100 (``benchmarks/bench_knobs.py``): 194 / 192 /
#: 186 Cholesky(798), within the runs' spread; velocities within 7e-6 of each other.
PRODUCTS_PER_BIND = 30.0

#: NUFFT tolerance relative to the Ewald tolerance.  The product's error is the Ewald
#: truncation's: at tol 1e-5 (3D N = 2000, planar 2128, random and uniform forces) it is
#: 5.9e-7 / 6.5e-6 / 6.2e-8 / 2.7e-7 of max |M f| with the NUFFT at 0.1 tol, and within
#: 2 % of that at 1.0 tol, where the product is 10-35 % faster; 0.5 keeps a margin.
NUFFT_EPS_FACTOR = 0.5


@dataclass(frozen=True)
class FastEwaldParameters:
    """Splitting, cutoffs and modes of one fast Ewald sum.

    Attributes
    ----------
    xi : float
        Splitting parameter [1/a].
    r_cut : float
        Real-space cutoff [a].
    k_cut : float
        Reciprocal cutoff [1/a]: modes with ``|k| >= k_cut`` are dropped.
    modes : tuple of int
        Fourier modes per transformed axis (FFT order).
    cell : tuple of float
        ``(Lx, Ly, Lz)`` [a].
    tol : float
        Target accuracy [1/(6 pi mu a)].
    components : tuple of int
        ``(0, 1, 2)`` or ``(0, 2)`` (planar).
    backend : str
        NUFFT backend (:mod:`.nufft`).
    """

    xi: float
    r_cut: float
    k_cut: float
    modes: tuple
    cell: tuple
    tol: float
    components: tuple
    backend: str


def _fast_len(n):
    """Smallest ``2^a 3^b 5^c >= n``."""
    best = 2 ** int(math.ceil(math.log2(max(n, 1))))
    for b in range(0, 13):
        for c in range(0, 9):
            v = 3 ** b * 5 ** c
            if v > best:
                break
            while v < n:
                v *= 2
            best = min(best, v)
    return best


def _axes(components):
    return (0, 2) if tuple(components) == (0, 2) else (0, 1, 2)


def _modes(k_cut, lengths, backend):
    """Modes per transformed axis resolving ``|k_d| < k_cut``."""
    if backend == "gaussian":  # a grid whose Nyquist wavenumber exceeds k_cut
        return tuple(_fast_len(int(math.ceil(k_cut * L / np.pi)) + 1) for L in lengths)
    return tuple(2 * int(math.floor(k_cut * L / (2 * np.pi))) + 1 for L in lengths)


def _pair_count(n, lengths, r_cut, planar):
    """Expected real-space entries and image pairs of ``n`` uniformly spread spheres within
    ``r_cut``: ``(swept, found)``.

    3D: one entry per pair, both counts equal.  Planar: the pair search finds every ``y``
    image within ``r_cut``, summed into one entry per in-plane pair
    (:func:`.real_space.real_space_pairs`), so the sweep counts the in-plane disc.
    """
    lx, ly, lz = lengths
    if not planar:
        pairs = 0.5 * n * n * (4.0 / 3.0) * np.pi * r_cut ** 3 / (lx * ly * lz)
        return pairs, pairs
    m = int(r_cut // ly)
    rows = sum(max(r_cut ** 2 - (q * ly) ** 2, 0.0) for q in range(-m, m + 1))
    disc = 0.5 * n * n * np.pi / (lx * lz)
    return disc * r_cut ** 2, disc * rows


@lru_cache(maxsize=64)
def fast_ewald_parameters(cell, tol=1e-6, components=(0, 1, 2), backend="auto", n=1000,
                          r_cut=None):
    """Choose ``xi``, the cutoffs and the modes for accuracy ``tol``.

    Parameters
    ----------
    cell : tuple of float, shape (3,)
        Periodic lengths [a].
    tol : float
        Accuracy of each lattice sum [1/(6 pi mu a)] (as :func:`.ewald.ewald_parameters`).
    components : tuple of int
        ``(0, 1, 2)``, or ``(0, 2)`` for a planar scene (2D transforms).
    backend : str
        NUFFT backend or ``"auto"`` (:func:`.nufft.make_nufft`).
    n : int
        Number of spheres (balances the real-space against the reciprocal work).
    r_cut : float, optional
        Force this real-space cutoff [a] (the smallest ``xi`` that meets it); default: the
        ``xi`` of least modelled cost.

    Returns
    -------
    FastEwaldParameters
    """
    lengths = np.asarray(cell, float)
    if lengths.shape != (3,) or not np.all(lengths > 0):
        raise ValueError(f"cell must be 3 positive periodic lengths [a], got {cell!r}")
    if not 0 < tol < 1:
        raise ValueError(f"tol must be in (0, 1), got {tol!r}")
    if backend == "auto":
        backend = available_backends()[0]
    planar = tuple(components) == (0, 2)
    axes = _axes(components)
    vol13 = float(np.prod(lengths)) ** (1 / 3) if not planar else math.sqrt(
        lengths[0] * lengths[2])
    mode_cost = (MODE_COST_PER_PAIR_PLANAR if planar else MODE_COST_PER_PAIR)[backend]
    best = None
    # up to xi = 4/a (r_cut ~ 1 a at tol 1e-6) whatever the cell: a wide planar cell has a
    # large area scale but its pair search visits the many short-side images.
    for x in np.geomspace(0.3 / vol13, max(60.0 / vol13, 4.0), 121):
        rc, kc = _cutoffs(float(x), float(tol), lengths)
        if r_cut is not None:
            if rc <= r_cut:
                best = (0.0, x, rc, kc)
                break
            continue
        modes = _modes(kc, lengths[list(axes)], backend)
        n_modes = float(np.prod(modes))
        swept, found = _pair_count(n, lengths, max(rc, 2.0), planar)
        cost = (swept + BIND_COST_PER_PAIR / PRODUCTS_PER_BIND * found
                + mode_cost * (len(axes) - 1) * n_modes
                * math.log2(max(n_modes, 2.0)) / 20.0)
        if best is None or cost < best[0]:
            best = (cost, x, rc, kc)
    if best is None:
        raise ValueError(f"no splitting meets r_cut = {r_cut!r} at tol = {tol!r}")
    _, x, rc, kc = best
    modes = _modes(kc, lengths[list(axes)], backend)
    return FastEwaldParameters(float(x), float(rc), float(kc), modes,
                               tuple(map(float, lengths)), float(tol), tuple(components),
                               backend)


def _hermitian_parts(g):
    """``(A, B)`` with ``g = A + i B`` and ``A, B`` the transforms of real strengths.

    ``A(k) = (g(k) + conj g(-k)) / 2``, ``B(k) = (g(k) - conj g(-k)) / (2 i)``; ``g`` in FFT
    order, so ``g(-k)`` is the array reversed and rolled by one along every axis.
    """
    rev = g
    for ax in range(g.ndim):
        rev = np.roll(np.flip(rev, axis=ax), 1, axis=ax)
    rc = np.conj(rev)
    return 0.5 * (g + rc), -0.5j * (g - rc)


def _wavevectors(params):
    lengths = np.asarray(params.cell, float)[list(_axes(params.components))]
    return np.meshgrid(*[2 * np.pi * np.fft.fftfreq(m) * m / L
                         for m, L in zip(params.modes, lengths)], indexing="ij", sparse=True)


def spatial_multiplier(params):
    """3D: ``(w, k, 1/k^2)`` with ``w = m(k)`` (Beenakker eq. 7) on the modes, 0 at ``k = 0``
    and for ``|k| >= k_cut``; ``k`` the sparse wavevector grids [1/a]."""
    k = _wavevectors(params)
    k2 = sum(kk * kk for kk in k)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = reciprocal_weight(k2, params.xi, float(np.prod(params.cell)))
    w = np.where((k2 > 0) & (k2 < params.k_cut ** 2), w, 0.0)
    return w, k, 1.0 / np.where(k2 > 0, k2, 1.0)


def planar_multiplier(params):
    """Planar: ``(K_xx, K_xz, K_zz)`` on the in-plane modes, summed over ``k_y`` (module doc).

    Returns
    -------
    tuple of ndarray, each of shape ``modes``
        [1/(6 pi mu a)] per unit force transform (``m(k)`` includes ``1/V``).
    """
    kx, kz = _wavevectors(params)
    lengths = np.asarray(params.cell, float)
    volume = float(np.prod(lengths))
    kxx = np.zeros(params.modes)
    kxz = np.zeros(params.modes)
    kzz = np.zeros(params.modes)
    n_max = int(params.k_cut * lengths[1] / (2 * np.pi))
    for q in range(-n_max, n_max + 1):
        ky = 2 * np.pi * q / lengths[1]
        k2 = kx * kx + ky * ky + kz * kz
        with np.errstate(divide="ignore", invalid="ignore"):
            w = reciprocal_weight(k2, params.xi, volume)
            w = np.where((k2 > 0) & (k2 < params.k_cut ** 2), w, 0.0)
            inv = 1.0 / np.where(k2 > 0, k2, 1.0)
        kxx += w * (1.0 - kx * kx * inv)
        kxz -= w * kx * kz * inv
        kzz += w * (1.0 - kz * kz * inv)
    return kxx, kxz, kzz


class FastEwaldMobility:
    """``u = M^inf f`` for spheres in an orthorhombic periodic cell, without the matrix.

    Parameters
    ----------
    cell : array_like, shape (3,)
        Periodic lengths [a].
    tol : float
        Accuracy of both Ewald sums [1/(6 pi mu a)] (the dense path's ``tol``).
    components : tuple of int
        ``(0, 1, 2)``, or ``(0, 2)`` for planar scenes (2D transforms; the positions
        given later must then share one ``y``).
    backend : "auto" | "finufft" | "ducc0" | "gaussian"
        Reciprocal-space NUFFT (:mod:`.nufft`).
    n : int
        Number of spheres the splitting is balanced for.
    r_cut : float, optional
        Real-space cutoff [a] instead of the balanced one.
    nthreads : int
        Threads of the NUFFT library.

    Examples
    --------
    >>> op = FastEwaldMobility((20.0, 20.0, 20.0), 1e-6, n=len(pos))   # doctest: +SKIP
    >>> op.bind(pos)                                                   # doctest: +SKIP
    >>> u = op.apply(forces)                   # (N, 3) -> (N, 3)      # doctest: +SKIP
    """

    def __init__(self, cell, tol=1e-6, *, components=(0, 1, 2), backend="auto", n=1000,
                 r_cut=None, nthreads=1):
        comps = tuple(int(c) for c in components)
        if comps not in ((0, 1, 2), (0, 2)):
            raise ValueError(f"components must be (0, 1, 2) or (0, 2), got {components!r}")
        self.params = p = fast_ewald_parameters(tuple(float(c) for c in cell), float(tol),
                                                comps, backend, int(n),
                                                None if r_cut is None else float(r_cut))
        self.components = comps
        self.planar = comps == (0, 2)
        if self.planar:
            self._mult = planar_multiplier(p)
        else:
            self._mult = spatial_multiplier(p)
        lengths = np.asarray(p.cell, float)[list(_axes(comps))]
        self.nufft = make_nufft(p.backend, lengths, p.modes, float(tol) * NUFFT_EPS_FACTOR,
                                1 if self.planar else 2, xi=p.xi, k_cut=p.k_cut,
                                nthreads=nthreads)
        self._pos = None
        self.pairs = None

    def bind(self, positions):
        """Set the sphere centres (N, 3) [a]: real-space pairs and NUFFT points, once."""
        pos = np.array(positions, float)
        if self.planar and np.ptp(pos[:, 1]) > 1e-9 * max(1.0, np.abs(pos[:, 1]).max()):
            raise ValueError("a planar (0, 2) operator needs all spheres at one y")
        self.pairs = real_space_pairs(pos, self.params.cell, self.params.xi, self.params.r_cut,
                                      planar=self.planar)
        self.nufft.set_points(pos[:, list(_axes(self.components))])
        self._pos = pos

    def _reciprocal(self, f, out):
        if self.planar:
            g = self.nufft.forward((f[:, 0] + 1j * f[:, 1])[None])[0]
            fx, fz = _hermitian_parts(g)
            kxx, kxz, kzz = self._mult
            u = self.nufft.adjoint((kxx * fx + kxz * fz + 1j * (kxz * fx + kzz * fz))[None])[0]
            out[:, 0] += u.real
            out[:, 1] += u.imag
            return out
        w, (kx, ky, kz), inv_k2 = self._mult
        g = self.nufft.forward(np.stack([f[:, 0] + 1j * f[:, 1], f[:, 2] + 0j]))
        fx, fy = _hermitian_parts(g[0])
        fz = _hermitian_parts(g[1])[0]
        kdotf = (kx * fx + ky * fy + kz * fz) * inv_k2
        ux = w * (fx - kx * kdotf)
        uy = w * (fy - ky * kdotf)
        uz = w * (fz - kz * kdotf)
        u = self.nufft.adjoint(np.stack([ux + 1j * uy, uz]))
        out[:, 0] += u[0].real
        out[:, 1] += u[0].imag
        out[:, 2] += u[1].real
        return out

    def apply(self, forces):
        """``M^inf f`` [U0] at the bound positions; ``forces`` shape ``(N, nc)``."""
        if self._pos is None:
            raise RuntimeError("bind(positions) first")
        f = np.ascontiguousarray(forces, float).reshape(self._pos.shape[0], -1)
        out = real_space_apply(self.pairs, f, self.components)
        return self._reciprocal(f, out)

    def ensure_bound(self, positions):
        """:meth:`bind` ``positions`` (N, 3) [a] unless they are the bound ones."""
        if self._pos is None or not np.array_equal(self._pos, positions):
            self.bind(positions)

    def matvec(self, positions, forces):
        """``M^inf f`` at ``positions`` (bound again only if they changed)."""
        self.ensure_bound(positions)
        return self.apply(forces)
