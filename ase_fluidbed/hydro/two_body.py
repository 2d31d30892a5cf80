"""Exact translational resistance functions of two equal spheres (Jeffrey & Onishi 1984).

Units: sphere radius ``a = 1`` (so ``s = r/a`` is the centre–centre distance and
``xi = s - 2`` the gap), resistances in ``6 pi mu a``.  Sign convention of Jeffrey &
Onishi (1984, J. Fluid Mech. 139, 261; "J&O" below): the force on sphere 1 is

    F1 = -[(X11A dd + Y11A (I - dd)) U1 + (X12A dd + Y12A (I - dd)) U2]

with ``d`` the unit vector between the centres, so ``X11A, Y11A -> 1`` and
``X12A -> -3/(2s)``, ``Y12A -> -3/(4s)`` as ``s -> inf``.

Method
------
1. *Twin-multipole series* (J&O §3 for X^A, §4 for Y^A).  The far-field expansion is
   ``X11A = sum_{k even} f_k(lam) (1+lam)^-k s^-k`` and
   ``X12A = -2/(1+lam) sum_{k odd} ...`` (J&O eq. 3.15, same for Y^A), with
   ``f_k(lam) = 2^k sum_q P_{1(k-q)q} lam^q`` and the P, V (and, for Y^A, Q)
   coefficients from J&O's recurrences (X^A: §3; Y^A: eqs 4.6-4.11; in the form
   restated by Townsend 2018, arXiv:1802.08226, eqs 5-8).  For ``lam = 1`` the
   weight ``lam^q`` is 1, and summing each recurrence over the splits ``p + q = k``
   closes it on the totals ``T_n(k) = sum_{p+q=k} P_{npq}`` (every term on the right
   is some ``P_{s p' q'}`` with ``p' + q' = k - n - s + const``, and the splits map
   one-to-one).  That two-index recurrence is *exactly* J&O's, specialized to equal
   spheres, and costs O(K^3) instead of O(K^4) operations, which is what makes
   ``K = 1000`` affordable.  (``tests/test_two_body.py`` checks it term by term,
   in rational arithmetic, against the full three-index recurrence.)
2. *Near-contact matching* (J&O §3-4, "lubrication" forms; constants eqs 3.22-3.23,
   4.17-4.18).  The singular functions ``1/xi``, ``ln(1/xi)``, ``xi ln(1/xi)`` with
   J&O's ``g1, g2, g3`` are written as the closed forms ``g1/(1-x^2)``,
   ``-g2 ln(1-x^2)``, ``-g3 (1-x^2) ln(1-x^2)`` (even part, ``x = 2/s``) and
   ``g1 x/(1-x^2)``, ``g2 ln((1+x)/(1-x))``, ``g3 (1-x^2) ln((1+x)/(1-x)) + 2 g3 x``
   (odd part), and their Taylor coefficients are subtracted from the series term by
   term.  What is left converges at contact (``x = 1``) and is summed to ``K``.

Accuracy with the default K = 1000 (``tests/test_two_body.py``): against a K = 2000
summation the four functions differ by < 6e-10 relative (< 7e-8 absolute, at contact,
for X11A and X12A, which are then > 1e7) for all ``s > 2``, the rigid sums by < 7e-9
absolute (at ``s = 2``; < 4e-11 for ``s >= 2.01``); the rigid X sum matches the exact
Stimson & Jeffery (1926) solution to 7e-9 and X11A - X12A the exact squeeze-flow
solution to ~1e-10 relative.  The remainder coefficients decay only like ``m^-4``
times a slowly oscillating factor (presumably the exponentially small near-contact
terms of the bispherical solution), which is why K is large.  The coefficients are
computed once, on first use (about 1 s and 150 MB transient); an evaluation then
costs ~1 us per separation.
"""
from __future__ import annotations

from functools import lru_cache

import math

import numba as nb
import numpy as np

__all__ = [
    "DEFAULT_ORDER",
    "near_contact_constants",
    "two_body_resistance",
    "two_body_resistance_xi",
    "two_body_rigid_sums",
]

DEFAULT_ORDER = 1000
"""Highest power ``(2/s)^K`` kept in the matched series (see the module docstring)."""

# J&O's near-contact coefficients (of their eq. 3.17) at lam = 1; the lam-dependence,
# as restated by Townsend 2018 (eqs 10-12): g1 = 2 lam^2/(1+lam)^3,
# g2 = lam (1 + 7 lam + lam^2) / (5 (1+lam)^3),
# g3 = (1 + 18 lam - 29 lam^2 + 18 lam^3 + lam^4) / (42 (1+lam)^3).
X_G1, X_G2, X_G3 = 1.0 / 4.0, 9.0 / 40.0, 3.0 / 112.0
# Y^A (J&O eqs 4.15-4.16): no 1/xi term; g2 = 4 lam (2 + lam + 2 lam^2) / (15 (1+lam)^3),
# g3 = 2 (16 - 45 lam + 58 lam^2 - 45 lam^3 + 16 lam^4) / (375 (1+lam)^3) = 0 at lam = 1.
Y_G1, Y_G2, Y_G3 = 0.0, 1.0 / 6.0, 0.0

# Below this x = 2/s (i.e. s > 4) the logarithms are taken from x (log1p/atanh);
# above it from xi = s - 2, which is exact there and keeps the log(1/xi) terms accurate.
_X_SWITCH = 0.5


# --------------------------------------------------------------------------------------
# twin-multipole coefficients
# --------------------------------------------------------------------------------------
def _scaled_binomials(n):
    """``B[a, b] = C(a + b, a) / 2^(a + b)`` for ``0 <= a, b < n``.

    Built by Pascal's rule along anti-diagonals: every entry is within an ulp or two
    (gamma-function binomials lose ~1e-13 at these sizes), and the 2^-(a+b) scaling keeps
    them in range, mirroring the 2^-k scaling of the multipole sums.
    """
    B = np.zeros((n, n))
    B[0, 0] = 1.0
    for d in range(1, 2 * n - 1):
        a = np.arange(max(0, d - n + 1), min(d, n - 1) + 1)
        b = d - a
        v = np.zeros(a.size)
        m = a >= 1
        v[m] += B[a[m] - 1, b[m]]
        m = b >= 1
        v[m] += B[a[m], b[m] - 1]
        B[a, b] = 0.5 * v
    return B


def _multipole_coefficients(order, family):
    """Equal-sphere twin-multipole coefficients ``u_k = f_k(1) / 4^k``, ``k = 0..order``.

    ``u_k`` is the coefficient of ``(2/s)^k``: ``X11A = sum_{k even} u_k (2/s)^k``,
    ``X12A = -sum_{k odd} u_k (2/s)^k`` (J&O eq. 3.15 at lam = 1), likewise for Y.

    J&O's recurrences (X^A, §3; Y^A, eqs 4.6-4.11; as restated in Townsend 2018 eqs 5-8),
    with ``P_100 = V_100 = 1``, ``Q_100 = 0``, all sums over ``s = 1..q``:

    X^A: ``P_npq = sum C(n+s, n) [ n(2n+1)(2ns-n-s+2) / (2(n+1)(2s-1)(n+s)) P_s(q-s)(p-n+1)
    - n(2n-1)/(2(n+1)) P_s(q-s)(p-n-1) - n(4n^2-1)/(2(n+1)(2s+1)) V_s(q-s-2)(p-n+1) ]``,
    ``V_npq = P_npq - 2n/((n+1)(2n+3)) sum C(n+s, n) P_s(q-s)(p-n-1)``.

    Y^A: ``P_npq = sum C(n+s, n+1) [ (2n+1)/(2(n+1)) (3(n+s) - (ns+1)(2ns-s-n+2)) /
    (s(n+s)(2s-1)) P_s(q-s)(p-n+1) + n(2n-1)/(2(n+1)) P_s(q-s)(p-n-1)
    + n(4n^2-1)/(2(n+1)(2s+1)) V_s(q-s-2)(p-n+1) - 2(4n^2-1)/(3(n+1)) Q_s(q-s-1)(p-n+1) ]``,
    ``V_npq = P_npq + 2n/((n+1)(2n+3)) sum C(n+s, n+1) P_s(q-s)(p-n-1)``,
    ``Q_npq = sum C(n+s, n+1) [ s/(n+1) Q_s(q-s-1)(p-n) - 3/(2ns(n+1)) P_s(q-s)(p-n) ]``.

    Summed over ``p + q = k`` (lam = 1), a term ``P_s(q-s-a)(p-n+b)`` becomes
    ``T_s(k - n - s + b - a)``, so the totals obey the same recurrences with the index
    shift ``d = b - a`` in {+1, 0, -1}.  They are carried scaled, ``u_n(k) = T_n(k) / 2^k``
    (then ``u_1(k) = f_k(1)/4^k -> g1`` stays O(1)), with ``C(., .) / 2^(n+s)``.

    Parameters
    ----------
    order : int
        Highest k.
    family : {"X", "Y"}
        J&O's X^A (P, V) or Y^A (P, V, Q) functions.

    Returns
    -------
    ndarray, shape (order + 1,)
    """
    K = int(order)
    N = K + 2
    y_family = family == "Y"
    B = _scaled_binomials(N + 2)
    if y_family:
        cb = np.zeros((N, N))
        cb[:, 1:] = B[1:N + 1, 0:N - 1]          # C(n+s, n+1) / 2^(n+s) = B[n+1, s-1]
    else:
        cb = B[:N, :N].copy()                     # C(n+s, n) / 2^(n+s)
    del B
    cb[0, :] = 0.0                                # n, s >= 1 in every sum
    cb[:, 0] = 0.0
    n = np.arange(N, dtype=float)[:, None]
    s = np.arange(N, dtype=float)[None, :]
    nc = n[:, 0]

    def weighted(shift, expr):
        # T_s(k-n-s+d) enters u_n(k) with weight cb 2^d; the n = 0 / s = 0 rows, where
        # the rational factors divide by zero, carry cb = 0 and are cleared.
        with np.errstate(divide="ignore", invalid="ignore"):
            m = (2.0 ** shift) * cb * expr
        m[~np.isfinite(m)] = 0.0
        return m

    with np.errstate(divide="ignore", invalid="ignore"):
        if y_family:
            m_p1 = weighted(1, (2 * n + 1) / (2 * (n + 1))
                            * (3 * (n + s) - (n * s + 1) * (2 * n * s - s - n + 2))
                            / (s * (n + s) * (2 * s - 1)))
            coef_p = -nc * (2 * nc - 1) / (2 * (nc + 1))      # of sum cb/2 T(k-n-s-1)
            m_v = weighted(-1, -(n * (4 * n * n - 1)) / (2 * (n + 1) * (2 * s + 1)))
            m_q = weighted(0, 2 * (4 * n * n - 1) / (3 * (n + 1)) + 0 * s)
            m_qq = weighted(-1, s / (n + 1))
            m_qp = weighted(0, 3 / (2 * n * s * (n + 1)))
            vfac = 2 * nc / ((nc + 1) * (2 * nc + 3))
        else:
            m_p1 = weighted(1, n * (2 * n + 1) * (2 * n * s - n - s + 2)
                            / (2 * (n + 1) * (2 * s - 1) * (n + s)))
            coef_p = nc * (2 * nc - 1) / (2 * (nc + 1))
            m_v = weighted(-1, n * (4 * n * n - 1) / (2 * (n + 1) * (2 * s + 1)))
            vfac = -2 * nc / ((nc + 1) * (2 * nc + 3))
    coef_p[0] = 0.0
    vfac[0] = 0.0
    m_m1 = 0.5 * cb                                # plain sum cb/2 T(k-n-s-1)
    del cb, n, s

    u = np.zeros((N, K + 2))                       # u[n, k]; v, r likewise for V, Q
    v = np.zeros_like(u)
    r = np.zeros_like(u)
    u[1, 0] = v[1, 0] = 1.0                        # P_100 = V_100 = 1, Q_100 = 0
    # Column c of the skewed array z[s, c] = u[s, c - s] is complete once all orders
    # below c are; the matrix-vector products with it are stored by that column, and
    # every recurrence term of a later order is then a lookup: the sum over s of
    # M[n, s] u[s, k + d - n - s] is prod_M[n, k + d - n].
    shape = (N, K + 2)
    p_p1, p_m1, p_v = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    if y_family:
        p_q, p_qq, p_qp = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    for k in range(1, K + 1):
        sidx = np.arange(1, k + 1)
        kidx = k - sidx
        rows = slice(1, min(K + 2 - k, N - 1) + 1)   # only n + k <= K + 1 is ever needed
        cols = slice(1, k + 1)
        z = u[sidx, kidx]
        p_p1[rows, k] = m_p1[rows, cols] @ z
        p_m1[rows, k] = m_m1[rows, cols] @ z
        p_v[rows, k] = m_v[rows, cols] @ v[sidx, kidx]
        if y_family:
            zr = r[sidx, kidx]
            p_q[rows, k] = m_q[rows, cols] @ zr
            p_qq[rows, k] = m_qq[rows, cols] @ zr
            p_qp[rows, k] = m_qp[rows, cols] @ z
        # T_n(k) vanishes for n > k; orders n + k > K + 1 never feed u_1(K)
        nn = np.arange(1, min(k, K + 1 - k) + 1)
        c_m1 = np.maximum(k - 1 - nn, 0)             # column 0 of every product is zero
        c_0 = k - nn
        sum_m1 = p_m1[nn, c_m1]
        t = p_p1[nn, k + 1 - nn] - coef_p[nn] * sum_m1 - p_v[nn, c_m1]
        if y_family:
            t -= p_q[nn, c_0]
            r[nn, k] = p_qq[nn, c_m1] - p_qp[nn, c_0]
        u[nn, k] = t
        v[nn, k] = t + vfac[nn] * sum_m1
    return u[1, :K + 1].copy()


def _subtracted_taylor(g1, g2, g3, order):
    """Taylor coefficients (in x = 2/s) of the closed-form singular parts, index m = 0..order.

    Even m: of ``g1/(1-x^2) - g2 ln(1-x^2) - g3 (1-x^2) ln(1-x^2)``, i.e.
    ``g1 + 2 g2/m - 4 g3/(m (m-2))`` (m >= 4), ``g1 + g2 + g3`` (m = 2) — J&O's
    ``m1 = -2`` rule.  Odd m: of ``g1 x/(1-x^2) + (g2 + g3 (1-x^2)) ln((1+x)/(1-x)) + 2 g3 x``,
    i.e. ``g1 + 2 g2/m - 4 g3/(m (m-2))`` for all odd m (m = 1 gives ``+4 g3``).
    """
    m = np.arange(order + 1, dtype=float)
    c = np.zeros(order + 1)
    mm = m[1:]
    with np.errstate(divide="ignore", invalid="ignore"):   # m = 2 is overwritten below
        c[1:] = g1 + 2.0 * g2 / mm - 4.0 * g3 / (mm * (mm - 2.0))
    if order >= 2:
        c[2] = g1 + g2 + g3
    c[0] = g1
    return c


@lru_cache(maxsize=4)
def _tables(order=DEFAULT_ORDER):
    """Remainder coefficients in the variable y = x^2 and the contact constants.

    Returns a dict with ``coef`` of shape (4, J): rows are the even X, odd X, even Y,
    odd Y remainders ``sum_j coef[i, j] y^j`` (odd rows still to be multiplied by x),
    and ``const``: J&O's A11X, A12X, A11Y, A12Y.
    """
    K = int(order)
    if K < 4:
        raise ValueError(f"order must be >= 4, got {order}")
    rows = []
    consts = []
    for fam, (g1, g2, g3) in (("X", (X_G1, X_G2, X_G3)), ("Y", (Y_G1, Y_G2, Y_G3))):
        b = _multipole_coefficients(K, fam) - _subtracted_taylor(g1, g2, g3, K)
        b[0] = 0.0       # the m = 0 remainder, 1 - g1, is added in closed form
        even = b[0::2]                       # coefficient of y^j, j = m/2
        odd = b[1::2]                        # coefficient of x y^j, j = (m-1)/2
        J = max(even.size, odd.size)
        rows.append(np.pad(even, (0, J - even.size)))
        rows.append(np.pad(odd, (0, J - odd.size)))
        # contact values: see _evaluate for the limits of the closed forms at x = 1
        consts.append(1.0 - g1 / 4.0 + even.sum())                                 # A11
        consts.append(g1 / 4.0 + 2.0 * g2 * np.log(2.0) + 2.0 * g3 + odd.sum())   # A12
    J = max(r.size for r in rows)
    coef = np.stack([np.pad(r, (0, J - r.size)) for r in rows])
    # Horner needs only as many terms as y^j * |coef| stays above the last bit; store
    # the per-row tail bound so _horner can stop early for small y.
    return {"coef": coef, "const": tuple(consts),
            "tail": np.max(np.abs(coef), axis=0)[::-1].cumsum()[::-1]}


@nb.njit(cache=True, inline="always")
def _horner_point(coef, tail, yp, out, p):
    """``out[:, p] = sum_j coef[:, j] yp^j``, truncated where the terms vanish."""
    nrow, J = coef.shape
    # Points far apart need few terms: stop where tail[j] y^j < 1e-18 (tail is the
    # non-increasing bound on the remaining coefficients).
    nterm = J
    ay = abs(yp)  # |y|: the u-table's padding nodes beyond y = 0 have y < 0
    if ay < 1.0:
        w = 1.0
        for j in range(J):
            if tail[j] * w < 1e-18:
                nterm = max(j, 1)
                break
            w *= ay
    for r in range(nrow):
        acc = coef[r, nterm - 1]
        for j in range(nterm - 2, -1, -1):
            acc = acc * yp + coef[r, j]
        out[r, p] = acc


@nb.njit(cache=True)
def _horner_kernel(coef, tail, y, out):
    for p in range(y.size):
        _horner_point(coef, tail, y[p], out, p)


def _horner(coef, tail, y):
    """``sum_j coef[:, j] y^j`` for every y, shape (4, n); truncated where terms vanish."""
    out = np.zeros((coef.shape[0], y.size))
    if y.size:
        _horner_kernel(np.ascontiguousarray(coef), np.ascontiguousarray(tail),
                       np.ascontiguousarray(y, dtype=float), out)
    return out


# Near contact the remainder series needs up to ``order`` terms per separation.  As a
# function of u = ln(1 - y) the remainder is smooth (its non-analytic pieces at y = 1 are
# (1 - y)^k ln(1 - y) = u e^{ku}), so it is tabulated once on a uniform u grid and
# interpolated with 4-point Lagrange polynomials (error ~ h^4, ~1e-15 at h = 0.001,
# tests/test_two_body.py).  The table spans y in [0.05, 1), s < 8.9: the whole range of a
# lubrication cutoff; there its 4-point stencil costs less than Horner (~20 against
# ~100 ns a pair at y ~ 0.2, the cutoffs 4-6 of the paper's thin cell) and agrees with it
# to 3e-14.  Beyond, Horner needs at most 14 terms and is exact at s = inf.
_TABLE_Y_MIN = 0.05
_TABLE_U_MIN = math.log(1e-15)
_TABLE_H = 0.001


@nb.njit(cache=True, inline="always")
def _interp_point(values, u0, h, up, out, p):
    """``out[:, p]`` = the u-table of the remainder series interpolated at ``up`` (4-point)."""
    nrow, nu = values.shape
    f = (up - u0) / h
    i = int(math.floor(f))
    if i < 1:
        i = 1
    if i > nu - 3:
        i = nu - 3
    t = f - i
    w0 = -t * (t - 1.0) * (t - 2.0) / 6.0
    w1 = (t + 1.0) * (t - 1.0) * (t - 2.0) / 2.0
    w2 = -(t + 1.0) * t * (t - 2.0) / 2.0
    w3 = (t + 1.0) * t * (t - 1.0) / 6.0
    for r in range(nrow):
        out[r, p] = (w0 * values[r, i - 1] + w1 * values[r, i] + w2 * values[r, i + 1]
                     + w3 * values[r, i + 2])


_SERIES_TABLES = {}


def _series_table(order):
    key = (order, _TABLE_Y_MIN)
    if key not in _SERIES_TABLES:
        tab = _tables(order)
        u_max = math.log1p(-_TABLE_Y_MIN) + 3 * _TABLE_H
        n = int(math.ceil((u_max - _TABLE_U_MIN) / _TABLE_H)) + 4
        u0 = _TABLE_U_MIN - 2 * _TABLE_H
        u = u0 + _TABLE_H * np.arange(n)
        y = -np.expm1(u)
        _SERIES_TABLES[key] = (np.ascontiguousarray(_horner(tab["coef"], tab["tail"], y)), u0,
                               tab["coef"].sum(axis=1))
    return _SERIES_TABLES[key]


_TABLE_CONTACT = math.exp(_TABLE_U_MIN)


@nb.njit(cache=True, inline="always")
def _series_point(xi, coef, tail, values, u0, h, at_contact, x_switch, y_min, ser):
    """The remainder series at one gap ``xi = s - 2`` into ``ser[:, 0]``; returns
    ``(s, x, y, near, 1 - y)`` with ``x = 2/s``, ``y = x^2``, ``near = x > x_switch``.

    Horner far apart (``y < y_min``), the u-table nearer (see ``_TABLE_Y_MIN``), the
    contact value beyond the table.
    """
    s = 2.0 + xi
    x = 2.0 / s
    y = x * x
    near = x > x_switch
    # 1 - x^2 = xi (4 + xi) / s^2 avoids the cancellation near contact; far away (and
    # at s = inf) 1 - y itself is exact enough.
    one_m_y = xi * (4.0 + xi) / (s * s) if near else 1.0 - y
    if y < y_min:
        _horner_point(coef, tail, y, ser, 0)
    elif one_m_y <= _TABLE_CONTACT:
        # beyond the table (1 - y < 1e-15) the remainder equals its contact value to ~1e-40
        for r in range(ser.shape[0]):
            ser[r, 0] = at_contact[r]
    else:
        _interp_point(values, u0, h, math.log(one_m_y), ser, 0)
    return s, x, y, near, one_m_y


@nb.njit(cache=True, inline="always")
def _resistance_point(xi, coef, tail, values, u0, h, at_contact, x_switch, y_min, ser):
    """``X11A, X12A, Y11A, Y12A`` at one gap ``xi = s - 2 > 0`` (``inf`` allowed).

    The matched form of the module docstring: J&O's singular parts in closed form
    (eqs 3.17, 4.15-4.16) plus the remainder series (:func:`_series_point`);
    ``x_switch`` is where the logarithms change variable (``_X_SWITCH``), ``y_min`` where
    the u-table starts (``_TABLE_Y_MIN``) and ``ser`` a (4, 1) scratch array.  Jitted so
    that the lubrication of a whole pair list is one compiled loop (:mod:`.lubrication`).
    """
    s, x, y, near, one_m_y = _series_point(xi, coef, tail, values, u0, h, at_contact,
                                           x_switch, y_min, ser)
    # logs from whichever variable is exact: xi near contact, x far away
    if near:
        log_1my = math.log(xi) + math.log(4.0 + xi) - 2.0 * math.log(s)   # ln(1 - x^2)
        log_ratio = math.log(4.0 + xi) - math.log(xi)                      # ln((1+x)/(1-x))
    else:
        log_1my = math.log1p(-y)
        log_ratio = 2.0 * math.atanh(x)
    # even: J&O's X11A/Y11A closed singular part + (f0 - g1); odd: minus X12A/Y12A's
    x11 = (X_G1 / one_m_y - X_G2 * log_1my - X_G3 * one_m_y * log_1my + (1.0 - X_G1)
           + ser[0, 0])
    x12 = -(X_G1 * x / one_m_y + (X_G2 + X_G3 * one_m_y) * log_ratio + 2.0 * X_G3 * x
            + x * ser[1, 0])
    y11 = (Y_G1 / one_m_y - Y_G2 * log_1my - Y_G3 * one_m_y * log_1my + (1.0 - Y_G1)
           + ser[2, 0])
    y12 = -(Y_G1 * x / one_m_y + (Y_G2 + Y_G3 * one_m_y) * log_ratio + 2.0 * Y_G3 * x
            + x * ser[3, 0])
    return x11, x12, y11, y12


@nb.njit(cache=True)
def _series_kernel(xi, coef, tail, values, u0, h, at_contact, x_switch, y_min, x_out,
                   one_m_y_out, out):
    """:func:`_series_point` over an array of gaps (the rigid sums' series)."""
    ser = np.empty((coef.shape[0], 1))
    for p in range(xi.size):
        _, x, _, _, one_m_y = _series_point(xi[p], coef, tail, values, u0, h, at_contact,
                                            x_switch, y_min, ser)
        x_out[p] = x
        one_m_y_out[p] = one_m_y
        for r in range(coef.shape[0]):
            out[r, p] = ser[r, 0]


@nb.njit(cache=True)
def _resistance_kernel(xi, coef, tail, values, u0, h, at_contact, x_switch, y_min, out):
    ser = np.empty((coef.shape[0], 1))
    for p in range(xi.size):
        x11, x12, y11, y12 = _resistance_point(xi[p], coef, tail, values, u0, h, at_contact,
                                               x_switch, y_min, ser)
        out[0, p] = x11
        out[1, p] = x12
        out[2, p] = y11
        out[3, p] = y12


@lru_cache(maxsize=4)
def _point_arrays(order, y_min):
    tab = _tables(order)
    values, u0, at_contact = _series_table(order)
    return (np.ascontiguousarray(tab["coef"]), np.ascontiguousarray(tab["tail"]), values,
            float(u0), float(_TABLE_H), np.ascontiguousarray(at_contact))


def point_tables(order=DEFAULT_ORDER):
    """The arguments of :func:`_resistance_point` after ``xi`` (bar the scratch array).

    The switches ``_X_SWITCH`` and ``_TABLE_Y_MIN`` are read here, at call time, not
    compiled into the kernel.
    """
    return _point_arrays(int(order), float(_TABLE_Y_MIN)) + (float(_X_SWITCH),
                                                              float(_TABLE_Y_MIN))


def _evaluate(xi, order=DEFAULT_ORDER, rigid=False):
    """Core evaluation on gaps ``xi = s - 2 >= 0`` (flat float array, validated by caller)."""
    if not rigid:
        out = np.empty((4, xi.size))
        if xi.size:
            _resistance_kernel(np.ascontiguousarray(xi, dtype=float), *point_tables(order),
                               out)
        return out[0], out[1], out[2], out[3]
    xi = np.ascontiguousarray(xi, dtype=float)
    x, one_m_y = np.empty(xi.size), np.empty(xi.size)
    series = np.empty((4, xi.size))                    # Xe, Xo/x, Ye, Yo/x
    _series_kernel(xi, *point_tables(order), x, one_m_y, series)
    # X11A + X12A: the closed forms combine to g1/(1+x) - 2 g2 ln(1+x)
    # - g3 [2 (1-x^2) ln(1+x) + 2x], all regular at x = 1 (the singular
    # pieces cancel identically), so this is valid at contact.
    l1p = np.log1p(x)
    out = []
    for (g1, g2, g3), ev, od in (((X_G1, X_G2, X_G3), series[0], series[1]),
                                ((Y_G1, Y_G2, Y_G3), series[2], series[3])):
        closed = (g1 / (1.0 + x) - 2.0 * g2 * l1p - g3 * (2.0 * one_m_y * l1p + 2.0 * x)
                  + (1.0 - g1))
        out.append(closed + ev - x * od)
    return out[0], out[1]


def _as_gap_array(s, name, allow_contact):
    arr = np.asarray(s, dtype=float)
    if np.isnan(arr).any():
        raise ValueError(f"{name}: separation contains NaN")
    lim = arr.min(initial=np.inf)
    if allow_contact:
        if lim < 2.0:
            raise ValueError(f"{name} requires s >= 2 (centre distance in sphere radii); "
                             f"got min(s) = {lim!r} (overlapping spheres)")
    elif lim <= 2.0:
        raise ValueError(f"{name} requires s > 2 (centre distance in sphere radii); "
                         f"got min(s) = {lim!r} (touching or overlapping spheres, where "
                         f"X11A, Y11A diverge)")
    return arr


def two_body_resistance(s):
    """Exact translational resistance functions of two equal spheres.

    Jeffrey & Onishi (1984) X11A, X12A, Y11A, Y12A for ``lam = 1``: the twin-multipole
    series (J&O eq. 3.15 with the recurrences of §3 and eqs 4.6-4.11) in the matched
    near-contact form of J&O §3-4 (singular parts of eqs 3.17, 4.15-4.16 in closed form,
    remainder summed to ``(2/s)^1000``).

    Parameters
    ----------
    s : float or array_like
        Centre–centre distance(s) in sphere radii, ``s > 2``; ``inf`` is allowed.

    Returns
    -------
    X11A, X12A, Y11A, Y12A : ndarray
        Each of ``s``'s shape (0-d for a scalar), in units of ``6 pi mu a``, J&O's sign
        convention: ``F1 = -[(X11A dd + Y11A (I-dd)) U1 + (X12A dd + Y12A (I-dd)) U2]``.
        Near contact ``X11A ~ 1/(4 xi)``, ``Y11A ~ (1/6) ln(1/xi)`` with ``xi = s - 2``.

    Raises
    ------
    ValueError
        If any ``s <= 2`` or NaN.

    Notes
    -----
    ``s`` carries an absolute rounding of ~4e-16, i.e. a relative error 4e-16/xi in the
    gap; for gaps below ~1e-8 use :func:`two_body_resistance_xi`.
    """
    arr = _as_gap_array(s, "two_body_resistance", allow_contact=False)
    flat = arr.ravel()
    out = _evaluate(flat - 2.0)
    return tuple(o.reshape(arr.shape) for o in out)


def two_body_resistance_xi(xi):
    """:func:`two_body_resistance` as a function of the gap ``xi = s - 2`` (``xi > 0``).

    Same equations and units; the gap is taken as given, so tiny gaps keep their full
    relative precision.

    Parameters
    ----------
    xi : float or array_like
        Surface gap(s) in sphere radii, ``xi > 0`` (``inf`` allowed).

    Returns
    -------
    X11A, X12A, Y11A, Y12A : ndarray
        Each of ``xi``'s shape, in ``6 pi mu a``.
    """
    arr = np.asarray(xi, dtype=float)
    if np.isnan(arr).any():
        raise ValueError("two_body_resistance_xi: gap contains NaN")
    if arr.min(initial=np.inf) <= 0.0:
        raise ValueError(f"two_body_resistance_xi requires xi > 0; got min(xi) = "
                         f"{arr.min()!r}")
    out = _evaluate(arr.ravel())
    return tuple(o.reshape(arr.shape) for o in out)


def two_body_rigid_sums(s):
    """Rigid-translation combinations ``X11A + X12A`` and ``Y11A + Y12A``.

    The force per sphere, in ``6 pi mu a``, when two equal spheres translate with the
    same velocity without rotating (``X`` along, ``Y`` across the line of centres).  The
    ``1/xi`` and ``ln(1/xi)`` terms of J&O eqs 3.17 and 4.15-4.16 cancel in closed form
    (see the module docstring), so the sums stay finite and are evaluated directly, also
    at contact: ``X11A + X12A -> A11X - A12X ~ 0.6451`` (the Stimson & Jeffery 1926
    value), ``Y11A + Y12A -> A11Y - A12Y ~ 0.7247`` at ``s = 2``.

    Parameters
    ----------
    s : float or array_like
        Centre–centre distance(s) in sphere radii, ``s >= 2`` (``inf`` allowed).

    Returns
    -------
    XS, YS : ndarray
        Each of ``s``'s shape, in ``6 pi mu a``; both -> 1 as ``s -> inf``.

    Raises
    ------
    ValueError
        If any ``s < 2`` or NaN.
    """
    arr = _as_gap_array(s, "two_body_rigid_sums", allow_contact=True)
    flat = arr.ravel()
    xs, ys = _evaluate(flat - 2.0, rigid=True)
    return xs.reshape(arr.shape), ys.reshape(arr.shape)


def near_contact_constants(order=DEFAULT_ORDER):
    """J&O's contact constants for equal spheres, from the matched series summed to ``order``.

    Defined by (J&O eqs 3.17, 4.15-4.16 at ``lam = 1``)
    ``X11A = g1/xi + g2 ln(1/xi) + A11X + g3 xi ln(1/xi) + O(xi)``,
    ``-X12A = g1/xi + g2 ln(1/xi) + A12X + g3 xi ln(1/xi) + O(xi)``, and likewise for Y with
    ``g1 = g3 = 0``; the series forms are J&O eqs 3.22-3.23 and 4.17-4.18.

    Parameters
    ----------
    order : int
        Truncation order of the matched series.

    Returns
    -------
    dict
        ``{"A11X", "A12X", "A11Y", "A12Y"}`` (about 0.99536, 0.35022, 0.99832, 0.27366),
        dimensionless (units of ``6 pi mu a``).
    """
    a11x, a12x, a11y, a12y = _tables(int(order))["const"]
    return {"A11X": float(a11x), "A12X": float(a12x), "A11Y": float(a11y), "A12Y": float(a12y)}
