"""Non-uniform FFTs of sphere forces and velocities behind one interface (3 backends).

Lengths in ``a``.  A backend is built for a periodic box ``lengths`` (``d = 2`` or 3 axes)
and a set of Fourier modes ``k = 2 pi q / L`` (``q`` in FFT order along each axis, the
count per axis ``modes``), gets the points once (:meth:`set_points`) and then computes,
for ``ntrans`` complex strengths ``c`` at a time,

* :meth:`forward`: ``C(k) = sum_j c_j exp(-i k . x_j)`` (a type-1 NUFFT), shape
  ``(ntrans, *modes)``;
* :meth:`adjoint`: ``u_j = sum_k U(k) exp(+i k . x_j)`` (type 2), shape ``(ntrans, N)``.

Backends
--------
``"finufft"``
    FINUFFT (Barnett, Magland & af Klinteberg, SIAM J. Sci. Comput. 41, C479, 2019):
    "exponential of semicircle" kernel on a grid oversampled 2x (1.25x where that is
    cheaper, its own choice), FFTW.  Relative accuracy ``eps`` of each transform.
``"ducc0"``
    ducc0's nufft (M. Reinecke): the same kernel family, oversampling chosen per call
    between 1.2 and 2.5 from its own cost model, pocketfft.
``"gaussian"``
    The package's own loops: Gaussian windows on a grid *not* oversampled, the spectral
    Ewald method of Lindbo & Tornberg (J. Comput. Phys. 229, 8994, 2010; 230, 8744,
    2011).  It is only correct inside an Ewald sum: the window's transform
    ``ghat(k) = exp(-eta k^2 / (8 xi^2))`` (times a constant) is divided out, so the
    aliased images of the window are suppressed by the Ewald factor ``exp(-k^2/4 xi^2)``
    that the caller's multiplier carries (eq. 3.9 of the 2011 paper); hence it needs
    ``xi``.  No optional dependency: the fallback when neither library is installed.

:func:`make_nufft` picks one (``"auto"``: ducc0, then finufft, then the own loops).  ducc0
comes first because it was the faster of the two in every product timed on one thread
(``benchmarks/bench_fast_ewald.py``, 3D beds at phi = 0.3, Ewald tolerance 1e-5, the same
modes and error 4–7e-7 for both): 16.7 against 21.0 ms at N = 1000, 20.5 against 34.6 ms
at N = 2000, 37.2 against 45.1 ms at N = 4000 (the dense product there: 64.6 ms).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

BACKENDS = ("finufft", "ducc0", "gaussian")


def available_backends():
    """The backends whose library imports here, fastest first (``"gaussian"`` always)."""
    out = []
    for name in ("ducc0", "finufft"):
        try:
            __import__(name)
            out.append(name)
        except ImportError:
            pass
    return out + ["gaussian"]


def _scaled(points, lengths):
    """Coordinates scaled to period ``2 pi`` and wrapped to ``[0, 2 pi)``, shape (N, d)."""
    x = np.asarray(points, float) * (2.0 * np.pi / np.asarray(lengths, float))
    return np.mod(x, 2.0 * np.pi)


class FinufftNufft:
    """FINUFFT type-1 / type-2 plans for fixed points (see the module docstring)."""

    name = "finufft"

    def __init__(self, lengths, modes, eps, ntrans, nthreads=1):
        import finufft

        self.lengths = np.asarray(lengths, float)
        self.modes = tuple(int(m) for m in modes)
        opts = dict(modeord=1, nthreads=int(nthreads))
        self._t1 = finufft.Plan(1, self.modes, n_trans=ntrans, eps=eps, isign=-1, **opts)
        self._t2 = finufft.Plan(2, self.modes, n_trans=ntrans, eps=eps, isign=+1, **opts)
        self.ntrans = ntrans

    def set_points(self, points):
        x = _scaled(points, self.lengths)
        cols = [np.ascontiguousarray(x[:, d]) for d in range(x.shape[1])]
        self._t1.setpts(*cols)
        self._t2.setpts(*cols)
        self._cols = cols  # finufft keeps pointers to these arrays

    def forward(self, c):
        return self._t1.execute(np.ascontiguousarray(c, complex)).reshape(
            (self.ntrans, *self.modes))

    def adjoint(self, u):
        return self._t2.execute(np.ascontiguousarray(u, complex)).reshape(self.ntrans, -1)


class DuccNufft:
    """ducc0.nufft plan for fixed points (see the module docstring)."""

    name = "ducc0"

    def __init__(self, lengths, modes, eps, ntrans, nthreads=1):
        self.lengths = np.asarray(lengths, float)
        self.modes = tuple(int(m) for m in modes)
        self.eps = float(eps)
        self.ntrans = ntrans
        self.nthreads = int(nthreads)

    def set_points(self, points):
        import ducc0

        self._plan = ducc0.nufft.plan(nu2u=True, coord=_scaled(points, self.lengths),
                                      grid_shape=self.modes, epsilon=self.eps,
                                      nthreads=self.nthreads, fft_order=True)

    def forward(self, c):
        out = np.empty((self.ntrans, *self.modes), complex)
        return self._plan.nu2u(forward=True, points=np.ascontiguousarray(c, complex), out=out)

    def adjoint(self, u):
        return self._plan.u2nu(forward=False, grid=np.ascontiguousarray(u, complex))


# ----------------------------------------------------------------------------------
# The package's own Gaussian gridding (Lindbo & Tornberg)
# ----------------------------------------------------------------------------------

@nb.njit(cache=True)
def _window_weights(x, h, m, p, inv2s2, w, idx):
    """Gaussian weights ``w[j, d, :]`` and wrapped grid indices ``idx[j, d, :]`` per point."""
    n, dim = x.shape
    for j in range(n):
        for d in range(dim):
            first = int(math.floor(x[j, d] / h[d])) - p // 2 + 1
            for q in range(p):
                g = first + q
                r = g * h[d] - x[j, d]
                w[j, d, q] = math.exp(-r * r * inv2s2)
                idx[j, d, q] = g % m[d]


@nb.njit(cache=True)
def _spread3(c, w, idx, out):
    ntrans, n = c.shape
    p = w.shape[2]
    for j in range(n):
        for a in range(p):
            ga = idx[j, 0, a]
            for b in range(p):
                wab = w[j, 0, a] * w[j, 1, b]
                gb = idx[j, 1, b]
                for t in range(ntrans):
                    cw = c[t, j] * wab
                    for q in range(p):
                        out[t, ga, gb, idx[j, 2, q]] += cw * w[j, 2, q]


@nb.njit(cache=True, parallel=True)
def _gather3(field, w, idx, out):
    ntrans, n = out.shape
    p = w.shape[2]
    for j in nb.prange(n):
        for t in range(ntrans):
            s = 0.0j
            for a in range(p):
                ga = idx[j, 0, a]
                for b in range(p):
                    wab = w[j, 0, a] * w[j, 1, b]
                    gb = idx[j, 1, b]
                    acc = 0.0j
                    for q in range(p):
                        acc += w[j, 2, q] * field[t, ga, gb, idx[j, 2, q]]
                    s += wab * acc
            out[t, j] = s


@nb.njit(cache=True)
def _spread2(c, w, idx, out):
    ntrans, n = c.shape
    p = w.shape[2]
    for j in range(n):
        for a in range(p):
            ga = idx[j, 0, a]
            for t in range(ntrans):
                cw = c[t, j] * w[j, 0, a]
                for q in range(p):
                    out[t, ga, idx[j, 1, q]] += cw * w[j, 1, q]


@nb.njit(cache=True, parallel=True)
def _gather2(field, w, idx, out):
    ntrans, n = out.shape
    p = w.shape[2]
    for j in nb.prange(n):
        for t in range(ntrans):
            s = 0.0j
            for a in range(p):
                ga = idx[j, 0, a]
                acc = 0.0j
                for q in range(p):
                    acc += w[j, 1, q] * field[t, ga, idx[j, 1, q]]
                s += w[j, 0, a] * acc
            out[t, j] = s


def gaussian_window(xi, k_cut, eps, *, eta=0.9):
    """Window width ``sigma`` [a] and the grid spacing bound of the Gaussian backend.

    ``sigma^2 = eta / (4 xi^2)`` puts the share ``eta`` of the Ewald Gaussian into the two
    windows (Lindbo & Tornberg 2011, sec. 3); the grid must resolve ``k_cut``
    (``h <= pi / k_cut``).  The aliased images of the window at the mode ``k`` are damped
    by ``exp(-k^2/(4 xi^2) - eta ((2 k_N - k)^2 - k^2) / (8 xi^2))`` with ``k_N = pi / h``,
    at most ``exp(-eta (2 - eta) k_N^2 / (4 xi^2))``: below ``eps`` once the Ewald factor at
    ``k_cut`` is, for ``eta`` near 1.

    Returns
    -------
    sigma : float
        [a].
    half_width : float
        Truncation radius [a] of the window, ``exp(-r^2 / (2 sigma^2)) = eps``.
    """
    if not 0 < eta <= 1:
        raise ValueError(f"eta must be in (0, 1], got {eta!r}")
    sigma = math.sqrt(eta) / (2.0 * xi)
    return sigma, sigma * math.sqrt(2.0 * math.log(1.0 / eps))


class GaussianNufft:
    """Own spectral Ewald gridding (see the module docstring); needs the Ewald ``xi``.

    The grid has ``modes`` points per axis (no oversampling; the caller makes
    ``pi modes / L > k_cut``), the window width follows :func:`gaussian_window`.
    """

    name = "gaussian"

    def __init__(self, lengths, modes, eps, ntrans, nthreads=1, *, xi, k_cut):
        self.lengths = np.asarray(lengths, float)
        self.modes = tuple(int(m) for m in modes)
        self.ntrans = ntrans
        self.nthreads = int(nthreads)
        dim = len(self.modes)
        self.h = self.lengths / np.asarray(self.modes)
        if np.any(np.pi / self.h < k_cut * (1 - 1e-12)):
            raise ValueError("the Gaussian grid does not resolve k_cut")
        self.sigma, half = gaussian_window(xi, k_cut, eps)
        self.support = int(math.ceil(2.0 * half / self.h.min())) + 1
        # a window wider than the grid wraps onto itself: the periodized Gaussian, still right
        ks = np.meshgrid(*[2 * np.pi * np.fft.fftfreq(m, d=hh)
                           for m, hh in zip(self.modes, self.h)], indexing="ij", sparse=True)
        k2 = sum(k * k for k in ks)
        # 1 / ghat(k), ghat = (2 pi sigma^2)^(d/2) exp(-sigma^2 k^2 / 2), times h^d (quadrature)
        self._deconv = (np.exp(0.5 * self.sigma ** 2 * k2)
                        * float(np.prod(self.h)) / (2 * np.pi * self.sigma ** 2) ** (dim / 2))

    def set_points(self, points):
        x = np.mod(np.asarray(points, float), self.lengths)
        n, dim = x.shape
        self._w = np.empty((n, dim, self.support))
        self._idx = np.empty((n, dim, self.support), np.int64)
        _window_weights(x, self.h, np.asarray(self.modes, np.int64), self.support,
                        1.0 / (2.0 * self.sigma ** 2), self._w, self._idx)

    def forward(self, c):
        import scipy.fft

        c = np.ascontiguousarray(c, complex)
        grid = np.zeros((self.ntrans, *self.modes), complex)
        (_spread3 if len(self.modes) == 3 else _spread2)(c, self._w, self._idx, grid)
        axes = tuple(range(1, grid.ndim))
        out = scipy.fft.fftn(grid, axes=axes, overwrite_x=True, workers=self.nthreads)
        out *= self._deconv
        return out

    def adjoint(self, u):
        import scipy.fft

        axes = tuple(range(1, u.ndim))
        g = np.asarray(u, complex) * self._deconv
        # sum_k g(k) exp(+i k x_grid): the unnormalized inverse FFT
        field = scipy.fft.ifftn(g, axes=axes, overwrite_x=True, norm="forward",
                                workers=self.nthreads)
        out = np.empty((self.ntrans, self._w.shape[0]), complex)
        (_gather3 if len(self.modes) == 3 else _gather2)(field, self._w, self._idx, out)
        return out


def make_nufft(backend, lengths, modes, eps, ntrans, *, xi, k_cut, nthreads=1):
    """Build a backend (``"auto"``: ducc0, then finufft, then ``"gaussian"``).

    Raises
    ------
    ImportError
        When the named library is not installed (with the ``pip install`` that fixes it).
    """
    if backend == "auto":
        backend = available_backends()[0]
    if backend not in BACKENDS:
        raise ValueError(f"nufft backend must be 'auto' or one of {BACKENDS}, got {backend!r}")
    if backend == "gaussian":
        return GaussianNufft(lengths, modes, eps, ntrans, nthreads, xi=xi, k_cut=k_cut)
    try:
        __import__(backend)
    except ImportError as exc:
        raise ImportError(f"the {backend!r} NUFFT backend needs `pip install {backend}` "
                          "(or `pip install ase_fluidbed[large]`); backend='gaussian' needs "
                          "nothing") from exc
    cls = FinufftNufft if backend == "finufft" else DuccNufft
    return cls(lengths, modes, eps, ntrans, nthreads)
