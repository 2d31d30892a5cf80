"""Elastic hard-sphere collisions inside one time step (pure array kernels, no ASE).

Implements the contact term ``F_c`` of eq. (1) of Ichiki & Hayakawa,
``St dU/dt = -U + V + F_c``, which their Appendix A treats "by the momentum exchange
at contact" of perfectly elastic, frictionless, equal hard spheres; fixed
(distributor) spheres are infinitely heavy.  Between contacts each mobile sphere flies
freely with its terminal velocity ``V`` frozen over the step (:func:`free_flight`).

Units are reduced (:mod:`ase_fluidbed.units`): lengths in the radius ``a`` (contact
distance 2), velocities in ``U0``, times in ``a/U0``, masses 1.

Scheme of :func:`advance_with_collisions` (one call per time step ``dt``)
---------------------------------------------------------------------------
1. *Chords.*  Every mobile sphere gets the end point that :func:`free_flight` gives
   from its current ``U`` over the rest of the step and moves on the straight chord to
   it.  Contact-free spheres end exactly (bitwise) where free flight puts them.
2. *Candidate pairs.*  A cell list over all periodic images (several images of one
   sphere when a cell length is below ``2 (contact + skin)``; a sphere's own image
   never) keeps the pairs closer than ``contact + skin``, ``skin = 3 max|chord| +
   0.05 contact``; it is rebuilt when a chord leaves its sphere's ball of radius
   ``skin / 2``.
3. *Contact networks.*  At ``t = 0``, and at every contact that is part of a network (a
   third sphere touches one of the two), the touching pairs are solved together:

   a. elastic exchanges (Appendix A) in the order of their times to contact, through
      every touching pair that approaches, until none does — the simultaneous
      collisions of a Newton's cradle or a force chain;
   b. a bounce that would bring the pair back into contact within the step (a sphere
      "chattering" on its support while ``V`` presses it down, infinitely many ever
      smaller bounces), and any pair already held in contact this step, gets instead
      the chattering limit of those bounces: its normal relative velocity is removed;
   c. new chords for the spheres whose ``U`` changed;
   d. frictionless normal impulses on the chords of touching pairs that would
      interpenetrate before ``dt`` (resting contacts).

   b and d are projections solved by Gauss-Seidel with accumulated impulses.  In a
   network without fixed spheres the weights are the equal masses: contact impulses are
   equal and opposite and conserve momentum, and the converged projection does not
   depend on labels or periodic images.  In a network resting on fixed spheres (which
   absorb its momentum) the weights fall 100-fold per diameter of depth along the load
   (``load_direction``: gravity as the dynamics passes it, else the mean ``V``) and a
   shock-propagation pass — spheres in order of height, each
   yielding to the lower ones — finishes the projection in one sweep; with equal
   weights a deep frictionless pile would need thousands.
4. *Event loop.*  The earliest time of impact on the chords (root of
   ``|d + w_rel tau| = contact``; all pairs in a tournament tree) is processed: an
   isolated pair exchanges the normal components of ``U`` (or gets the chattering limit,
   as in 3b), both get new chords, and if those still approach (``V`` pushes them
   together) their approaching normal part is removed, a constraint for the rest of the
   step; a pair in a network is solved as in 3.  Repeat until ``dt``.
5. *End of the step.*  Pairs held this step, and pairs pressed together whose bounce the
   next step could not resolve either, are held (3b), so that a resting bed reports
   ``U ~ 0``, not the ``V`` pressing it.  If the event cap was hit the chords are
   followed to ``dt`` (``capped=True``).  Any pair still overlapping by more than
   ``overlap_tol`` is pushed apart along its line of centres (fixed spheres do not move,
   ``projected=True``) until no overlap exceeds ``overlap_tol / 2``.  So after every
   step ``max_overlap <= overlap_tol`` (default ``1e-9 a``; in practice ~``3e-11 a``:
   contacts are resolved to ``overlap_tol / 8``, the end projection rarely acts).

Accuracy and limits.  A contact is located on the chord, which deviates from the exact
exponential path by at most ``dt^2 |U - V| / (8 St)``: contact time and place have an
``O(dt^2)`` local error, so collision-dominated motion is first order in ``dt`` — the
order of freezing ``V`` over the step; the scheme is exact for straight paths (``St = 0``,
``St = inf`` or ``U = V``).  Contacts less than ``1e-3 dt`` (times the largest speed)
apart are treated as simultaneous.  An elastic exchange conserves the momentum and
kinetic energy of a colliding mobile pair to round-off.  Not part of the paper's model,
and only acting where spheres are held in contact (``St`` not large against ``dt``):
the chattering limit (it dissipates the energy of unresolved bounces, conserving
momentum) and the chord constraints with their weights.  With ``St = 0`` the velocity
returned is the one the sphere moved with (``V`` where nothing held it).

Symmetries.  Nothing in a step depends on which periodic image the unwrapped coordinates
name or on a translation of the whole system: network heights are rebuilt from pair
separations, the pair list is put in a canonical order, and pairs touching to round-off
(``_ROUNDOFF_GAP``) collide in order of their approach speed, not of round-off in their
gaps.  Simultaneous collisions have no unique outcome in the hard-sphere model; this
order makes the one chosen independent of labels and images.  Relabelling the spheres
changes the outcome only where a network projection stops unconverged: jammed networks
at ``St`` ~ 0 with chords comparable to the gaps (its budget runs out) and supported
networks (loose tolerance plus the finisher), by up to ~1e-3 a in fuzzed worst cases.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = [
    "CollisionStepResult",
    "free_flight",
    "advance_with_collisions",
    "find_overlaps",
    "as_load_direction",
    "EVENT_EXCHANGE",
    "EVENT_CONSTRAINT",
    "EVENT_CASCADE",
    "EVENT_HELD",
    "EVENT_NETWORK",
]

EVENT_EXCHANGE = 0
"""Event-log kind: momentum exchange at a time of impact (event loop)."""
EVENT_CONSTRAINT = 1
"""Event-log kind: contact reached, no exchange, chords constrained (event loop)."""
EVENT_CASCADE = 2
"""Event-log kind: elastic exchange in a simultaneous-contact cascade."""
EVENT_HELD = 3
"""Event-log kind: unresolved bounce replaced by its chattering limit (event loop)."""
EVENT_NETWORK = 4
"""Event-log kind: contact inside a contact network, resolved with it (cascade follows)."""

_INF = np.inf
# projections of one sphere onto its lower contacts in the shock propagation (a sphere
# in a pocket converges geometrically, at worst ~0.2 per round)
_MAX_LOCAL_SWEEPS = 64
# contacts closer in time than this fraction of dt (times the largest speed) are
# simultaneous: a pile at St ~ dt otherwise cascades through its force chains in events
# 1e-7 dt apart (smaller values cost up to 40x more events there)
_SIMULTANEITY = 1e-3
# images per pair the candidate search may have to consider before a step is refused
_MAX_IMAGES = 1000.0
_MAX_PROJECTION_SWEEPS = 20000
# gaps below this fraction of the contact distance are contact to round-off: centres
# ~10 a from the origin carry ~1e-15 a of error, so touching pairs given through other
# images (or other labels) may see gaps of either sign at this level
_ROUNDOFF_GAP = 1e-12

# state columns of the per-sphere array ``st`` used by the kernels
_X0, _W, _E, _UR, _V, _T0 = 0, 3, 6, 9, 12, 15


class CollisionStepResult(NamedTuple):
    """Outcome of :func:`advance_with_collisions` for one step.

    Attributes
    ----------
    positions : ndarray, shape (N, 3)
        Sphere centres at the end of the step [a], unwrapped (never folded into the cell).
    velocities : ndarray, shape (N, 3)
        ``U`` at the end of the step [U0]; zero for fixed spheres.  ``St = 0``: ``V``
        where no contact held the sphere, else its constrained chord velocity.
    n_collisions : int
        Elastic momentum exchanges performed (mobile-mobile and mobile-fixed).
    max_overlap : float
        Largest ``contact - distance`` over all pairs and images at the end [a]
        (``0`` if none overlaps); ``<= overlap_tol`` unless ``projected`` failed.
    n_events : int
        Times of impact processed by the event loop (bounded by ``max_events``).
    capped : bool
        The event cap was reached; the rest of the step used the overlap projection.
    n_constraints : int
        Chord constraints applied (pairs kept from interpenetrating, not exchanges).
    n_resolves : int
        Contact-network resolutions (the one at ``t = 0`` included).
    n_rebuilds : int
        Neighbour-list rebuilds after the first one.
    n_held : int
        Velocity corrections of the chattering limit (bounces the step cannot resolve
        and pairs held in contact: normal relative velocity removed).
    projected : bool
        The end-of-step overlap projection moved spheres.
    event_log : ndarray or None
        Only with ``record=True``: structured array with fields ``time`` [a/U0], ``i``,
        ``j`` and ``kind`` (:data:`EVENT_EXCHANGE`, :data:`EVENT_CONSTRAINT`,
        :data:`EVENT_CASCADE`, :data:`EVENT_HELD`, :data:`EVENT_NETWORK`), in processing
        order.
    """

    positions: np.ndarray
    velocities: np.ndarray
    n_collisions: int
    max_overlap: float
    n_events: int
    capped: bool
    n_constraints: int = 0
    n_resolves: int = 0
    n_rebuilds: int = 0
    n_held: int = 0
    projected: bool = False
    event_log: np.ndarray | None = None


# --------------------------------------------------------------------------------------
# free flight
# --------------------------------------------------------------------------------------
@njit(cache=True)
def _ff_coeffs(t, st):
    """``(cd, cu)`` with ``x = x0 + V t + (U0 - V) cd`` and ``U = V + (U0 - V) cu``."""
    if st == 0.0:
        return 0.0, 0.0
    if math.isinf(st):
        return t, 1.0
    r = t / st
    # expm1 keeps cd = St (1 - e^{-r}) accurate for r << 1; r = inf gives cd = St.
    return -st * math.expm1(-r), math.exp(-r)


@njit(cache=True)
def _free_flight_kernel(U, V, t, st, disp, unew):
    cd, cu = _ff_coeffs(t, st)
    ballistic = math.isinf(st)
    for k in range(U.shape[0]):
        for c in range(3):
            u = U[k, c]
            v = V[k, c]
            if ballistic:
                disp[k, c] = u * t
                unew[k, c] = u
            else:
                disp[k, c] = v * t + (u - v) * cd
                unew[k, c] = v + (u - v) * cu


def free_flight(U, V, t, stokes):
    """Exact free flight of eq. (1) without contacts over a time ``t``, ``V`` frozen.

    Solves ``St dU/dt = -U + V`` (Ichiki & Hayakawa eq. (1) with ``F_c = 0``)::

        U(t) = V + (U0 - V) exp(-t/St)
        x(t) = x0 + V t + St (U0 - V) (1 - exp(-t/St))

    evaluated with ``expm1`` (no cancellation for ``t << St``, no overflow for
    ``t >> St``).  ``St = 0`` is the overdamped limit ``U = V, x = x0 + V t``;
    ``St = inf`` is ballistic ``U = U0, x = x0 + U0 t``.

    Parameters
    ----------
    U : array_like, shape (N, 3) or (3,)
        Velocities at the start [U0].
    V : array_like, same shape as U
        Terminal velocities, frozen over ``t`` [U0].
    t : float
        Flight time [a/U0], ``>= 0``.
    stokes : float
        Effective Stokes number ``St`` [a/U0], ``>= 0`` (``inf`` allowed).

    Returns
    -------
    displacement : ndarray, same shape as U
        ``x(t) - x0`` [a].
    U_new : ndarray, same shape as U
        ``U(t)`` [U0].
    """
    U = np.asarray(U, dtype=np.float64)
    V = np.asarray(V, dtype=np.float64)
    if U.shape != V.shape or U.shape[-1:] != (3,) or U.ndim > 2:
        raise ValueError(f"U and V must both have shape (N, 3) or (3,), got {U.shape} "
                         f"and {V.shape}")
    t = float(t)
    stokes = float(stokes)
    if not (np.isfinite(t) and t >= 0):
        raise ValueError(f"t must be a finite time >= 0 [a/U0], got {t!r}")
    if not stokes >= 0:
        raise ValueError(f"stokes (St) must be >= 0, got {stokes!r}")
    U2 = np.ascontiguousarray(U.reshape(-1, 3))
    V2 = np.ascontiguousarray(V.reshape(-1, 3))
    disp = np.empty_like(U2)
    unew = np.empty_like(U2)
    _free_flight_kernel(U2, V2, t, stokes, disp, unew)
    return disp.reshape(U.shape), unew.reshape(U.shape)


# --------------------------------------------------------------------------------------
# candidate pairs: cell list over all periodic images
# --------------------------------------------------------------------------------------
@njit(cache=True)
def _grow(pi, pj, S, K, cap):
    # element loops: slice assignment would compile numba's whole broadcasting machinery
    pi2 = np.empty(cap, np.int64)
    pj2 = np.empty(cap, np.int64)
    S2 = np.empty((cap, 3))
    for k in range(K):
        pi2[k] = pi[k]
        pj2[k] = pj[k]
        for c in range(3):
            S2[k, c] = S[k, c]
    return pi2, pj2, S2


@njit(cache=True)
def _build_pairs(X, skip_fixed_pairs, fixed, L, periodic, R):
    """Pairs ``(i < j, image shift S)`` with ``|X_j - X_i + S| < R``.

    ``S`` is an integer combination of the cell lengths; every image within ``R`` is a
    separate pair (a cell length below ``2 R`` admits several), the self image never.
    """
    N = X.shape[0]
    nc = np.ones(3, np.int64)
    h = np.empty(3)
    lo = np.zeros(3)
    maxcells = 4 * N + 64
    if periodic:
        for d in range(3):
            nc[d] = max(1, int(L[d] / R))
        # Sparse systems in big cells would allocate huge grids: coarsen (cells stay >= R).
        while nc[0] * nc[1] * nc[2] > maxcells:
            dm = 0
            for d in range(1, 3):
                if nc[d] > nc[dm]:
                    dm = d
            nc[dm] = max(1, nc[dm] // 2)
        for d in range(3):
            h[d] = L[d] / nc[d]
    else:
        hi = np.zeros(3)
        if N > 0:
            for d in range(3):
                lo[d] = X[0, d]
                hi[d] = X[0, d]
            for k in range(N):
                for d in range(3):
                    lo[d] = min(lo[d], X[k, d])
                    hi[d] = max(hi[d], X[k, d])
        hh = R
        while True:
            for d in range(3):
                nc[d] = int((hi[d] - lo[d]) / hh) + 1
            if nc[0] * nc[1] * nc[2] <= maxcells:
                break
            hh *= 2.0
        for d in range(3):
            h[d] = hh
    ncell = nc[0] * nc[1] * nc[2]
    cidx = np.empty(N, np.int64)
    ci = np.empty(3, np.int64)
    for k in range(N):
        for d in range(3):
            if periodic:
                xw = X[k, d] - math.floor(X[k, d] / L[d]) * L[d]
                q = int(xw / h[d])
            else:
                q = int((X[k, d] - lo[d]) / h[d])
            if q < 0:
                q = 0
            if q >= nc[d]:
                q = nc[d] - 1
            ci[d] = q
        cidx[k] = (ci[0] * nc[1] + ci[1]) * nc[2] + ci[2]
    start = np.zeros(ncell + 1, np.int64)
    for k in range(N):
        start[cidx[k] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    members = np.empty(N, np.int64)
    for k in range(N):
        members[fill[cidx[k]]] = k
        fill[cidx[k]] += 1

    cap = 16 * N + 16
    pi = np.empty(cap, np.int64)
    pj = np.empty(cap, np.int64)
    S = np.empty((cap, 3))
    K = np.int64(0)
    R2 = R * R
    offs = np.empty((3, 3), np.int64)
    noff = np.empty(3, np.int64)
    for d in range(3):
        if periodic and nc[d] == 1:
            noff[d] = 1
            offs[d, 0] = 0
        elif periodic and nc[d] == 2:
            # -1 and +1 are the same neighbour cell: visiting it twice would double pairs.
            noff[d] = 2
            offs[d, 0] = 0
            offs[d, 1] = 1
        else:
            noff[d] = 3
            offs[d, 0] = -1
            offs[d, 1] = 0
            offs[d, 2] = 1
    m0 = np.zeros(3)
    d0 = np.zeros(3)
    kmin = np.zeros(3, np.int64)
    kmax = np.zeros(3, np.int64)
    for i in range(N):
        c = cidx[i]
        cz = c % nc[2]
        cy = (c // nc[2]) % nc[1]
        cx = c // (nc[1] * nc[2])
        for ax in range(noff[0]):
            qx = cx + offs[0, ax]
            if periodic:
                qx %= nc[0]
            elif qx < 0 or qx >= nc[0]:
                continue
            for ay in range(noff[1]):
                qy = cy + offs[1, ay]
                if periodic:
                    qy %= nc[1]
                elif qy < 0 or qy >= nc[1]:
                    continue
                for az in range(noff[2]):
                    qz = cz + offs[2, az]
                    if periodic:
                        qz %= nc[2]
                    elif qz < 0 or qz >= nc[2]:
                        continue
                    q = (qx * nc[1] + qy) * nc[2] + qz
                    for mm in range(start[q], start[q + 1]):
                        j = members[mm]
                        if j <= i:
                            continue
                        if skip_fixed_pairs and fixed[i] and fixed[j]:
                            continue
                        if periodic:
                            for d in range(3):
                                dr = X[j, d] - X[i, d]
                                m0[d] = -math.floor(dr / L[d] + 0.5)
                                d0[d] = dr + m0[d] * L[d]
                                kmin[d] = int(math.ceil((-R - d0[d]) / L[d]))
                                kmax[d] = int(math.floor((R - d0[d]) / L[d]))
                            for kx in range(kmin[0], kmax[0] + 1):
                                ex = d0[0] + kx * L[0]
                                for ky in range(kmin[1], kmax[1] + 1):
                                    ey = d0[1] + ky * L[1]
                                    for kz in range(kmin[2], kmax[2] + 1):
                                        ez = d0[2] + kz * L[2]
                                        if ex * ex + ey * ey + ez * ez >= R2:
                                            continue
                                        if K == cap:
                                            cap *= 2
                                            pi, pj, S = _grow(pi, pj, S, K, cap)
                                        pi[K] = i
                                        pj[K] = j
                                        S[K, 0] = (m0[0] + kx) * L[0]
                                        S[K, 1] = (m0[1] + ky) * L[1]
                                        S[K, 2] = (m0[2] + kz) * L[2]
                                        K += 1
                        else:
                            ex = X[j, 0] - X[i, 0]
                            ey = X[j, 1] - X[i, 1]
                            ez = X[j, 2] - X[i, 2]
                            if ex * ex + ey * ey + ez * ez >= R2:
                                continue
                            if K == cap:
                                cap *= 2
                                pi, pj, S = _grow(pi, pj, S, K, cap)
                            pi[K] = i
                            pj[K] = j
                            S[K, 0] = 0.0
                            S[K, 1] = 0.0
                            S[K, 2] = 0.0
                            K += 1
    # The cells visited depend on where the wrapped centres fall, i.e. on a translation of
    # the whole system; the order of the pairs sets the order of the network solves, so it
    # is made canonical: by (i, j), the images of one pair in the order of their offsets
    # from the minimum image (the loop above already gives that order).
    key = np.empty(K, np.int64)
    for k in range(K):
        key[k] = pi[k] * N + pj[k]
    order = np.argsort(key, kind="mergesort")
    pi2 = np.empty(K, np.int64)
    pj2 = np.empty(K, np.int64)
    S2 = np.empty((K, 3))
    for r in range(K):
        k = order[r]
        pi2[r] = pi[k]
        pj2[r] = pj[k]
        for c in range(3):
            S2[r, c] = S[k, c]
    return pi2, pj2, S2


@njit(cache=True)
def _adjacency(N, pi, pj, im):
    """CSR lists of the pairs of each *mobile* sphere (fixed spheres hold no events)."""
    ptr = np.zeros(N + 1, np.int64)
    for p in range(pi.shape[0]):
        if im[pi[p]] > 0.0:
            ptr[pi[p] + 1] += 1
        if im[pj[p]] > 0.0:
            ptr[pj[p] + 1] += 1
    for k in range(N):
        ptr[k + 1] += ptr[k]
    fill = ptr[:-1].copy()
    idx = np.empty(ptr[N], np.int64)
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        if im[i] > 0.0:
            idx[fill[i]] = p
            fill[i] += 1
        if im[j] > 0.0:
            idx[fill[j]] = p
            fill[j] += 1
    return ptr, idx


# --------------------------------------------------------------------------------------
# event kernel
# --------------------------------------------------------------------------------------
@njit(cache=True)
def _u_at(st, k, s, stokes, c):
    """Component ``c`` of the true (exponential) velocity of sphere ``k`` at time ``s``."""
    if stokes == 0.0:
        return st[k, _V + c]
    if math.isinf(stokes):
        return st[k, _UR + c]
    v = st[k, _V + c]
    return v + (st[k, _UR + c] - v) * math.exp(-(s - st[k, _T0]) / stokes)


@njit(cache=True)
def _anchor(st, im, k, s, stokes):
    """Move the reference point of mobile sphere ``k`` to time ``s`` along its chord."""
    if im[k] == 0.0 or st[k, _T0] == s:
        return
    for c in range(3):
        u = _u_at(st, k, s, stokes, c)
        st[k, _X0 + c] = st[k, _X0 + c] + st[k, _W + c] * (s - st[k, _T0])
        st[k, _UR + c] = u
    st[k, _T0] = s


@njit(cache=True)
def _rechord(st, k, T, stokes):
    """New chord of an anchored sphere: free flight from its ``U`` over the time ``T`` left."""
    cd, cu = _ff_coeffs(T, stokes)
    ballistic = math.isinf(stokes)
    for c in range(3):
        u = st[k, _UR + c]
        v = st[k, _V + c]
        if ballistic:
            disp = u * T
        else:
            disp = v * T + (u - v) * cd
        st[k, _E + c] = st[k, _X0 + c] + disp
        st[k, _W + c] = disp / T


@njit(cache=True)
def _pair_geom(st, i, j, S, p, s):
    """Separation ``d = x_j - x_i + S`` at time ``s`` and relative chord velocity."""
    ti = s - st[i, _T0]
    tj = s - st[j, _T0]
    dx = (st[j, 0] + st[j, 3] * tj) - (st[i, 0] + st[i, 3] * ti) + S[p, 0]
    dy = (st[j, 1] + st[j, 4] * tj) - (st[i, 1] + st[i, 4] * ti) + S[p, 1]
    dz = (st[j, 2] + st[j, 5] * tj) - (st[i, 2] + st[i, 5] * ti) + S[p, 2]
    wx = st[j, 3] - st[i, 3]
    wy = st[j, 4] - st[i, 4]
    wz = st[j, 5] - st[i, 5]
    return dx, dy, dz, wx, wy, wz


@njit(cache=True)
def _sphere_next(st, pi, pj, S, aptr, aidx, k, s, T, C, delta):
    """Earliest contact ``(time, pair)`` of sphere ``k`` on the chords after ``s``.

    Per pair: the root of ``|d + w_rel tau| = C`` (stable form), or *now* for a pair
    already touching whose chords approach.  Only contacts after which the chords would
    overlap by more than ``delta`` count, so a pair just constrained (or approaching at
    round-off speed) cannot fire again and again, creeping through the step.  (Written
    out in one loop: a call per pair, passing four arrays, costs more than the maths.)
    """
    best = _INF
    bp = -1
    for q in range(aptr[k], aptr[k + 1]):
        p = aidx[q]
        i = pi[p]
        j = pj[p]
        ti = s - st[i, _T0]
        tj = s - st[j, _T0]
        dx = (st[j, 0] + st[j, 3] * tj) - (st[i, 0] + st[i, 3] * ti) + S[p, 0]
        dy = (st[j, 1] + st[j, 4] * tj) - (st[i, 1] + st[i, 4] * ti) + S[p, 1]
        dz = (st[j, 2] + st[j, 5] * tj) - (st[i, 2] + st[i, 5] * ti) + S[p, 2]
        wx = st[j, 3] - st[i, 3]
        wy = st[j, 4] - st[i, 4]
        wz = st[j, 5] - st[i, 5]
        b = dx * wx + dy * wy + dz * wz
        if b >= 0.0:
            continue
        a = wx * wx + wy * wy + wz * wz
        dd = dx * dx + dy * dy + dz * dz
        tm = -b / a
        if tm > T:
            tm = T
        dmin2 = dd + 2.0 * b * tm + a * tm * tm
        if dmin2 < 0.0:
            dmin2 = 0.0
        dmin = math.sqrt(dmin2)
        if dmin >= C - delta:
            continue
        c = dd - C * C
        if c <= 0.0:
            if math.sqrt(dd) - dmin > delta:
                t = s
            else:
                continue
        else:
            disc = b * b - a * c
            if disc <= 0.0:
                continue
            t = s + c / (-b + math.sqrt(disc))
        if t < best:
            best = t
            bp = p
    return best, bp


@njit(cache=True)
def _tree_build(evt, P):
    tree = np.empty(2 * P, np.int64)
    for k in range(P):
        tree[P + k] = k
    for node in range(P - 1, 0, -1):
        a = tree[2 * node]
        b = tree[2 * node + 1]
        tree[node] = a if evt[a] <= evt[b] else b
    return tree


@njit(cache=True)
def _tree_update(tree, evt, P, k):
    node = (P + k) >> 1
    while node >= 1:
        a = tree[2 * node]
        b = tree[2 * node + 1]
        tree[node] = a if evt[a] <= evt[b] else b
        node >>= 1


@njit(cache=True)
def _unit_normal(dx, dy, dz):
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    if dist == 0.0:
        # coincident centres (only from broken input): any direction separates them
        return 1.0, 0.0, 0.0, 0.0
    return dx / dist, dy / dist, dz / dist, dist


@njit(cache=True)
def _log_append(log_t, log_ij, nlog, t, i, j, kind):
    if nlog < log_t.shape[0]:
        log_t[nlog] = t
        log_ij[nlog, 0] = i
        log_ij[nlog, 1] = j
        log_ij[nlog, 2] = kind
    return nlog + 1


@njit(cache=True)
def _touch_eps(st, i, j, T, C, stokes, vwin):
    """Largest gap [a] at which pair (i, j) counts as touching in a network solve.

    Collisions less than ``_SIMULTANEITY * dt`` apart are simultaneous (``vwin`` is
    ``2 _SIMULTANEITY dt`` times the largest speed): a pile at ``St ~ dt`` otherwise
    cascades through its force chains in events ``1e-7 dt`` apart.
    """
    eps = 1e-10 * C + vwin
    if stokes == 0.0:
        # Overdamped: contacts only constrain, so every pair the chords could close
        # (lengths doubled, as the solve redirects chords) is solved as a speculative
        # contact rather than one event at a time; the linearised constraint keeps it
        # from overlapping.  With St > 0 this would pre-empt true collisions, which must
        # happen at their time of impact.
        li = math.sqrt(st[i, _W] ** 2 + st[i, _W + 1] ** 2 + st[i, _W + 2] ** 2)
        lj = math.sqrt(st[j, _W] ** 2 + st[j, _W + 1] ** 2 + st[j, _W + 2] ** 2)
        eps += 2.0 * (li + lj) * T
    return eps


@njit(cache=True)
def _contact(st, pi, pj, S, p, s, T, C, stokes, vwin, cache):
    """``(touching, nx, ny, nz, gap)`` of pair ``p`` at time ``s``, cached per solve.

    Positions at ``s`` do not change while a network is solved (only velocities do), so
    each pair's geometry is computed once per solve (``cache = (stamp, geometry, touching,
    solve id, impulse of U, impulse of w, and the cascade's version stamps and heap)``;
    the impulses restart at 0 with each solve).
    """
    cst, cgeo, ctch, rid, lamu, lamw, pver, hk, hp, hv = cache
    if cst[p] != rid[0]:
        lamu[p] = 0.0
        lamw[p] = 0.0
        i = pi[p]
        j = pj[p]
        dx, dy, dz, wx, wy, wz = _pair_geom(st, i, j, S, p, s)
        nx, ny, nz, dist = _unit_normal(dx, dy, dz)
        cgeo[p, 0] = nx
        cgeo[p, 1] = ny
        cgeo[p, 2] = nz
        cgeo[p, 3] = dist - C
        ctch[p] = dist - C <= _touch_eps(st, i, j, T, C, stokes, vwin)
        cst[p] = rid[0]
    return ctch[p], cgeo[p, 0], cgeo[p, 1], cgeo[p, 2], cgeo[p, 3]


@njit(cache=True)
def _mark(chm, chl, nch, k):
    if not chm[k]:
        chm[k] = True
        chl[nch] = k
        nch += 1
    return nch


@njit(cache=True)
def _push(queue, inq, qt, n, k):
    """Append ``k`` to the circular work queue (length ``n``) unless already queued."""
    if not inq[k]:
        inq[k] = True
        queue[qt] = k
        qt = (qt + 1) % n
    return qt


@njit(cache=True)
def _approach(st, i, j, nx, ny, nz, col):
    """``n.(q_i - q_j)`` for the velocity columns ``col`` (``U`` or chord ``w``)."""
    return (nx * (st[i, col] - st[j, col]) + ny * (st[i, col + 1] - st[j, col + 1])
            + nz * (st[i, col + 2] - st[j, col + 2]))


@njit(cache=True)
def _resolvable(st, im, i, j, nx, ny, nz, g, T, cdT, ballistic):
    """Whether an elastic bounce of the approaching pair is still apart after ``T``.

    Free flight (``V`` frozen) from the exchanged velocities; when it brings the pair
    back into contact within ``T`` the bounce, and the infinitely many ever smaller ones
    that follow (the sphere "chatters" on its support while ``V`` presses it down), are
    not resolved by the step.
    """
    J = 2.0 * g / (im[i] + im[j])
    sep = 0.0
    for c in range(3):
        nc = nx if c == 0 else (ny if c == 1 else nz)
        ui = st[i, _UR + c] - im[i] * J * nc
        uj = st[j, _UR + c] + im[j] * J * nc
        if ballistic:
            di = ui * T
            dj = uj * T
        else:
            vi = st[i, _V + c]
            vj = st[j, _V + c]
            di = vi * T + (ui - vi) * cdT
            dj = vj * T + (uj - vj) * cdT
        sep += nc * (dj - di)
    return sep > 0.0


@njit(cache=True)
def _exchange(st, im, i, j, nx, ny, nz, g, elastic):
    """Momentum exchange at contact of a pair approaching at ``g = n.(U_i - U_j) > 0``.

    Elastic (Appendix A): impulse ``J = 2 g / (1/m_i + 1/m_j)`` — for equal masses the
    normal components are exchanged, off a fixed (infinitely heavy) sphere the normal
    component is reflected.  Otherwise the chattering limit ``J = g / (1/m_i + 1/m_j)``:
    the normal relative velocity is removed.  Both spheres must be anchored.
    """
    J = (2.0 if elastic else 1.0) * g / (im[i] + im[j])
    st[i, _UR] -= im[i] * J * nx
    st[i, _UR + 1] -= im[i] * J * ny
    st[i, _UR + 2] -= im[i] * J * nz
    st[j, _UR] += im[j] * J * nx
    st[j, _UR + 1] += im[j] * J * ny
    st[j, _UR + 2] += im[j] * J * nz


@njit(cache=True)
def _constrain(st, wgt, i, j, nx, ny, nz, bound, T, thr, col):
    """Remove the approach ``n.(q_i - q_j)`` of a pair beyond ``bound`` (frictionless).

    ``col`` is ``_W`` (chords; their end points follow) or ``_UR`` (velocities).  The
    normal correction is shared by the constraint weights ``wgt``.  Both spheres must be
    anchored.  Returns whether anything changed (approach beyond ``bound + thr``).
    """
    v = _approach(st, i, j, nx, ny, nz, col) - bound
    if not v > thr:
        return False
    wi = wgt[i]
    wj = wgt[j]
    dl = v / (wi + wj)
    for c in range(3):
        nc = nx if c == 0 else (ny if c == 1 else nz)
        if wi > 0.0:
            st[i, col + c] -= wi * dl * nc
            if col == _W:
                st[i, _E + c] = st[i, _X0 + c] + st[i, _W + c] * T
        if wj > 0.0:
            st[j, col + c] += wj * dl * nc
            if col == _W:
                st[j, _E + c] = st[j, _X0 + c] + st[j, _W + c] * T
    return True


@njit(cache=True)
def _argsort(h):
    """Heapsort indices of ``h`` ascending (compiles in a fraction of np.argsort's time)."""
    n = h.shape[0]
    idx = np.arange(n)
    for start in range(n // 2 - 1, -1, -1):
        root = start
        while 2 * root + 1 < n:
            child = 2 * root + 1
            if child + 1 < n and h[idx[child]] < h[idx[child + 1]]:
                child += 1
            if h[idx[root]] < h[idx[child]]:
                idx[root], idx[child] = idx[child], idx[root]
                root = child
            else:
                break
    for end in range(n - 1, 0, -1):
        idx[0], idx[end] = idx[end], idx[0]
        root = 0
        while 2 * root + 1 < end:
            child = 2 * root + 1
            if child + 1 < end and h[idx[child]] < h[idx[child + 1]]:
                child += 1
            if h[idx[root]] < h[idx[child]]:
                idx[root], idx[child] = idx[child], idx[root]
                root = child
            else:
                break
    return idx


@njit(cache=True)
def _pair_bound(st, im, i, j, nx, ny, nz, gap, T, col, umin, holdT, cdH, ballistic, held):
    """Allowed approach of a touching pair, or ``inf`` for "leave it alone".

    Chords may close the gap (``gap / T``); velocities may not approach (``0``), except,
    at the end of a step (``holdT > 0``), where the bounce of a pair that met only now
    (not ``held`` in contact) and that the next step resolves is left to it as an
    elastic collision.
    """
    if col == _W:
        return gap / T
    if holdT > 0.0 and not held:
        g = _approach(st, i, j, nx, ny, nz, np.int64(_UR))
        if g > umin and _resolvable(st, im, i, j, nx, ny, nz, g, holdT, cdH, ballistic):
            return _INF
    return 0.0


@njit(cache=True)
def _below(hgt, a, b):
    """Strict total order "a is lower than b" along the load (ties broken by index)."""
    return hgt[a] < hgt[b] or (hgt[a] == hgt[b] and a < b)


@njit(cache=True)
def _heap_push(heap, n, inh, hgt, k):
    if inh[k]:
        return n
    inh[k] = True
    c = n
    heap[c] = k
    n += 1
    while c > 0:
        par = (c - 1) // 2
        if _below(hgt, heap[c], heap[par]):
            heap[c], heap[par] = heap[par], heap[c]
            c = par
        else:
            break
    return n


@njit(cache=True)
def _heap_pop(heap, n, inh, hgt):
    k = heap[0]
    inh[k] = False
    n -= 1
    heap[0] = heap[n]
    c = 0
    while True:
        l = 2 * c + 1
        if l >= n:
            break
        m = l
        if l + 1 < n and _below(hgt, heap[l + 1], heap[l]):
            m = l + 1
        if _below(hgt, heap[m], heap[c]):
            heap[c], heap[m] = heap[m], heap[c]
            c = m
        else:
            break
    return k, n


@njit(cache=True)
def _ensure_label(ws, cache, gax, pi, x, o, p):
    """Label sphere ``o``, reached from the labelled ``x`` through touching pair ``p``.

    Local solves label lazily, only what they reach: network position from the pair's
    separation (image-independent), height along the load, the network's support and the
    constraint weight (see :func:`_label`) relative to the solve's reference height.
    """
    queue, inq, uch, chm, chl, heap, wsel, hgt, sst, crel, csup, memb, vst, lsv = ws
    rid = cache[3][0]
    if sst[o] == rid:
        return
    cgeo = cache[1]
    sg = (cgeo[p, 3] + lsv[3]) if pi[p] == x else -(cgeo[p, 3] + lsv[3])
    for c in range(3):
        crel[o, c] = crel[x, c] + sg * cgeo[p, c]
    sst[o] = rid
    csup[o] = csup[x]
    if lsv[2] > 0.0:
        hgt[o] = -(gax[0] * crel[o, 0] + gax[1] * crel[o, 1] + gax[2] * crel[o, 2])
    else:
        hgt[o] = o
    if csup[o] and lsv[2] > 0.0:
        wsel[o] = math.exp(max(-600.0, min(600.0, lsv[1] * (hgt[o] - lsv[0]))))
    else:
        wsel[o] = 1.0


@njit(cache=True)
def _label_local(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, cache, ws, gax, kappa,
                 seeds, nseed):
    """Start the lazy labels of a local solve (:func:`_ensure_label` does the rest).

    Support: a best-first search over touching pairs, lowest sphere first along the load,
    stops at the first fixed sphere it meets — a handful of spheres down a pile — and
    explores a whole network only to prove it free.
    """
    queue, inq, uch, chm, chl, heap, wsel, hgt, sst, crel, csup, memb, vst, lsv = ws
    rid = cache[3][0]
    flat = gax[0] == 0.0 and gax[1] == 0.0 and gax[2] == 0.0
    lsv[1] = kappa
    lsv[2] = 0.0 if flat else 1.0
    lsv[3] = C
    # best-first search for a fixed sphere; hgt holds the search keys meanwhile
    n = np.int64(0)
    sup = False
    for r in range(nseed):
        k = seeds[r]
        if im[k] > 0.0 and vst[k] != rid:
            vst[k] = rid
            hgt[k] = -(gax[0] * st[k, 0] + gax[1] * st[k, 1] + gax[2] * st[k, 2])
            n = _heap_push(heap, n, inq, hgt, k)
    while n > 0 and not sup:
        x, n = _heap_pop(heap, n, inq, hgt)
        for q in range(aptr[x], aptr[x + 1]):
            p = aidx[q]
            tch, nx, ny, nz, gap = _contact(st, pi, pj, S, p, s, T, C, stokes, vwin, cache)
            if not tch:
                continue
            o = pj[p] if pi[p] == x else pi[p]
            if im[o] == 0.0:
                sup = True
                break
            if vst[o] != rid:
                vst[o] = rid
                _anchor(st, im, o, s, stokes)
                hgt[o] = -(gax[0] * st[o, 0] + gax[1] * st[o, 1] + gax[2] * st[o, 2])
                n = _heap_push(heap, n, inq, hgt, o)
    for r in range(n):
        inq[heap[r]] = False
    # the seeds start the labels: the first mobile one at its own position, the others
    # through it
    k0 = seeds[0]
    for r in range(nseed):
        if im[seeds[r]] > 0.0:
            k0 = seeds[r]
            break
    for c in range(3):
        crel[k0, c] = st[k0, c]
    sst[k0] = rid
    csup[k0] = sup
    hgt[k0] = -(gax[0] * crel[k0, 0] + gax[1] * crel[k0, 1] + gax[2] * crel[k0, 2])
    if flat:
        hgt[k0] = k0
    lsv[0] = hgt[k0] + 2.0 * C  # weights at most ~1 near the seeds
    wsel[k0] = math.exp(max(-600.0, min(600.0, kappa * (hgt[k0] - lsv[0])))) \
        if sup and not flat else 1.0
    for r in range(nseed):
        k = seeds[r]
        if im[k] == 0.0 or sst[k] == rid:
            continue
        # through the touching image of the pair (a short cell holds several)
        for q in range(aptr[k0], aptr[k0 + 1]):
            p = aidx[q]
            if pi[p] == k or pj[p] == k:
                tch, nx, ny, nz, gap = _contact(st, pi, pj, S, p, s, T, C, stokes, vwin,
                                                cache)
                if tch:
                    _ensure_label(ws, cache, gax, pi, k0, k, p)
                    break
        if sst[k] != rid:  # not a neighbour of the first seed: a start of its own
            for c in range(3):
                crel[k, c] = st[k, c]
            sst[k] = rid
            csup[k] = sup
            hgt[k] = k if flat else -(gax[0] * st[k, 0] + gax[1] * st[k, 1]
                                      + gax[2] * st[k, 2])
            wsel[k] = math.exp(max(-600.0, min(600.0, kappa * (hgt[k] - lsv[0])))) \
                if sup and not flat else 1.0


@njit(cache=True)
def _push_above(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, cache, ws, gax, n, y):
    """Queue the mobile spheres touching ``y`` from above (they may have to yield to it)."""
    heap, inq, hgt = ws[5], ws[1], ws[7]
    for q in range(aptr[y], aptr[y + 1]):
        p = aidx[q]
        o = pj[p] if pi[p] == y else pi[p]
        if im[o] == 0.0:
            continue
        if cache[0][p] != cache[3][0]:  # inline stamp test: passing the cache is dear
            _contact(st, pi, pj, S, p, s, T, C, stokes, vwin, cache)
        if not cache[2][p]:
            continue
        if ws[8][o] != cache[3][0]:
            _ensure_label(ws, cache, gax, pi, y, o, p)
        if _below(hgt, y, o):
            n = _heap_push(heap, n, inq, hgt, o)
    return n


@njit(cache=True)
def _finish(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, thr, col, umin, holdT, cdH,
            ballistic, nch, ph, cache, ws, gax, force):
    """Shock propagation: make the touching pairs around the changed spheres feasible.

    Finishes what the Gauss-Seidel iteration left in supported networks (a pile's weight
    carried down to the fixed spheres converges slowly): spheres in order of height along
    the load, each yielding alone to its touching pairs with lower spheres, whose
    velocities are final by then.  The changed spheres and everything above them that
    they reach are visited (a heap keeps the order), so one pass makes all these
    contacts feasible at a cost local to the disturbance.  Unsupported clusters are left
    to the momentum-conserving iteration unless ``force`` (its budget ran out).
    Returns the new ``nch``.
    """
    queue, inq, uch, chm, chl, heap, wsel, hgt, sst, crel, csup, memb, vst, lsv = ws
    n = np.int64(0)
    for r in range(nch):
        y = chl[r]
        n = _heap_push(heap, n, inq, hgt, y)
        n = _push_above(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, cache, ws, gax,
                        n, y)
    while n > 0:
        y, n = _heap_pop(heap, n, inq, hgt)
        if not (csup[y] or force):
            continue
        _anchor(st, im, y, s, stokes)
        moved = False
        for it in range(_MAX_LOCAL_SWEEPS):
            worst = 0.0
            for q in range(aptr[y], aptr[y + 1]):
                p = aidx[q]
                i = pi[p]
                j = pj[p]
                o = j if i == y else i
                if cache[0][p] != cache[3][0]:
                    _contact(st, pi, pj, S, p, s, T, C, stokes, vwin, cache)
                if not cache[2][p]:
                    continue
                nx = cache[1][p, 0]
                ny = cache[1][p, 1]
                nz = cache[1][p, 2]
                gap = cache[1][p, 3]
                if im[o] > 0.0 and sst[o] != cache[3][0]:
                    _ensure_label(ws, cache, gax, pi, y, o, p)
                if not _below(hgt, o, y):
                    continue
                _anchor(st, im, o, s, stokes)
                bound = _pair_bound(st, im, i, j, nx, ny, nz, gap, T, col, umin, holdT, cdH,
                                    ballistic, ph[p])
                v = _approach(st, i, j, nx, ny, nz, col) - bound
                if not v > thr:
                    continue
                worst = max(worst, v)
                ph[p] = True
                sg = -1.0 if y == i else 1.0
                for c in range(3):
                    nc = nx if c == 0 else (ny if c == 1 else nz)
                    st[y, col + c] += sg * v * nc
                    if col == _W:
                        st[y, _E + c] = st[y, _X0 + c] + st[y, _W + c] * T
                moved = True
            if worst <= thr:
                break
        if moved:
            nch = _mark(chm, chl, nch, y)
            if col == _UR:
                uch[y] = True
            n = _push_above(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, cache, ws,
                            gax, n, y)
    return nch


@njit(cache=True)
def _label(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, cache, ws, gax, kappa, seeds,
           nseed):
    """Contact networks around ``seeds`` at time ``s``: weights and heights for the solve.

    Breadth-first over touching pairs.  Positions inside a network are rebuilt from the
    pair separations, so nothing depends on which periodic image the unwrapped
    coordinates name.  A network touching a fixed sphere is *supported*: its constraint
    weights (inverse masses of the contact constraints only) fall 100-fold per diameter
    of depth along the load ``gax`` — projecting with equal weights would have to carry
    the pile's weight down to the fixed spheres by iteration, thousands of Gauss-Seidel
    sweeps for a deep frictionless (near-isostatic) pile, while this resolves it bottom-up
    in a few, in one consistent metric, and a jammed pile ends stopped either way (the
    fixed spheres absorb the momentum).  Unsupported networks keep equal weights, so
    their contact impulses are equal and opposite and conserve momentum exactly.
    """
    queue, inq, uch, chm, chl, heap, wsel, hgt, sst, crel, csup, memb, vst, lsv = ws
    rid = cache[3][0]
    flat = gax[0] == 0.0 and gax[1] == 0.0 and gax[2] == 0.0
    lsv[1] = kappa
    lsv[2] = 0.0 if flat else 1.0
    lsv[3] = C
    for r in range(nseed):
        k0 = seeds[r]
        if im[k0] == 0.0 or sst[k0] == rid:
            continue
        sst[k0] = rid
        memb[0] = k0
        nm = 1
        for c in range(3):
            crel[k0, c] = 0.0
        sup = False
        h = 0
        while h < nm:
            x = memb[h]
            h += 1
            for q in range(aptr[x], aptr[x + 1]):
                p = aidx[q]
                if cache[0][p] != rid:
                    _contact(st, pi, pj, S, p, s, T, C, stokes, vwin, cache)
                if not cache[2][p]:
                    continue
                nx = cache[1][p, 0]
                ny = cache[1][p, 1]
                nz = cache[1][p, 2]
                gap = cache[1][p, 3]
                o = pj[p] if pi[p] == x else pi[p]
                if im[o] == 0.0:
                    sup = True
                    continue
                if sst[o] == rid:
                    continue
                sst[o] = rid
                sg = (gap + C) if pi[p] == x else -(gap + C)
                crel[o, 0] = crel[x, 0] + sg * nx
                crel[o, 1] = crel[x, 1] + sg * ny
                crel[o, 2] = crel[x, 2] + sg * nz
                memb[nm] = o
                nm += 1
        htop = -_INF
        for m in range(nm):
            k = memb[m]
            if flat:
                hgt[k] = k
            else:
                hgt[k] = -(gax[0] * crel[k, 0] + gax[1] * crel[k, 1] + gax[2] * crel[k, 2])
            htop = max(htop, hgt[k])
            csup[k] = sup
        for m in range(nm):
            k = memb[m]
            if sup and not flat:
                wsel[k] = math.exp(-min(kappa * (htop - hgt[k]), 600.0))
            else:
                wsel[k] = 1.0


@njit(cache=True)
def _gauss_seidel(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, thr, col, umin, holdT,
                  cdH, ballistic, qh, qt, nch, ph, cache, ws, gax, cnt):
    """Projected Gauss-Seidel on a work list of spheres over their touching pairs.

    Each touching pair keeps an accumulated normal impulse ``lam >= 0``; its approach (of
    ``col``) beyond :func:`_pair_bound` sets the impulse, shared by the weights of
    :func:`_label`, and the spheres it moves are queued again (a local disturbance costs
    only what it reaches).  Converged, this is the unique weighted projection, whatever
    the order.  In supported networks the iteration stops at a loose tolerance (or when
    its budget of a few projections per sphere runs out) and the shock propagation of
    :func:`_finish` brings the remainder below ``thr`` in one pass.  Returns ``nch``.
    """
    queue, inq, uch, chm, chl, heap, wsel, hgt, sst, crel, csup, memb, vst, lsv = ws
    cst, cgeo, ctch, rid, lamu, lamw, pver, hk, hp, hv = cache
    lam = lamw if col == _W else lamu
    N = st.shape[0]
    NQ = queue.shape[0]  # N + 1: a full circular queue must not look empty
    # Supported networks only share corrections between neighbours of similar height
    # here, a few projections per queued sphere, to a loose tolerance: the shock
    # propagation finishes them (Gauss-Seidel tails there cost most and matter least).
    # Unsupported ones iterate to the tolerance, for equal and opposite impulses.
    nq = (qt - qh) % NQ
    budget_sup = 4 * nq + 64
    budget = 64 * N + 4096
    thr_gs = max(thr, 100.0 * umin)
    nproj = 0
    nsup = 0
    while qh != qt and nproj < budget:
        x = queue[qh]
        qh = (qh + 1) % NQ
        inq[x] = False
        if csup[x] and nsup >= budget_sup:
            nch = _mark(chm, chl, nch, x)  # left to the finisher
            continue
        for q in range(aptr[x], aptr[x + 1]):
            p = aidx[q]
            # the hot loop: _contact, _anchor and the velocity bound written out in place
            if cst[p] != rid[0]:
                _contact(st, pi, pj, S, p, s, T, C, stokes, vwin, cache)
            if not ctch[p]:
                continue
            i = pi[p]
            j = pj[p]
            o = j if i == x else i
            if im[o] > 0.0 and sst[o] != rid[0]:  # (a call passing the work space is dear)
                _ensure_label(ws, cache, gax, pi, x, o, p)
            nx = cgeo[p, 0]
            ny = cgeo[p, 1]
            nz = cgeo[p, 2]
            if st[i, _T0] != s:
                _anchor(st, im, i, s, stokes)
            if st[j, _T0] != s:
                _anchor(st, im, j, s, stokes)
            if col == _W:
                bound = cgeo[p, 3] / T
            elif holdT > 0.0:
                bound = _pair_bound(st, im, i, j, nx, ny, nz, cgeo[p, 3], T, col, umin, holdT,
                                    cdH, ballistic, ph[p])
            else:
                bound = 0.0
            v = (nx * (st[i, col] - st[j, col]) + ny * (st[i, col + 1] - st[j, col + 1])
                 + nz * (st[i, col + 2] - st[j, col + 2])) - bound
            wi = wsel[i] * im[i]
            wj = wsel[j] * im[j]
            if wi + wj == 0.0:
                continue
            ln = lam[p] + v / (wi + wj)
            if ln < 0.0:
                ln = 0.0
            dl = ln - lam[p]
            # the approach this changes, against the tolerance of the network
            if abs(dl) * (wi + wj) <= (thr_gs if csup[x] else thr):
                continue
            lam[p] = ln
            if dl > 0.0:
                ph[p] = True
            for c in range(3):
                nc = nx if c == 0 else (ny if c == 1 else nz)
                if wi > 0.0:
                    st[i, col + c] -= wi * dl * nc
                    if col == _W:
                        st[i, _E + c] = st[i, _X0 + c] + st[i, _W + c] * T
                if wj > 0.0:
                    st[j, col + c] += wj * dl * nc
                    if col == _W:
                        st[j, _E + c] = st[j, _X0 + c] + st[j, _W + c] * T
            nproj += 1
            if csup[x]:
                nsup += 1
            cnt[1 if col == _W else 2] += 1
            for y in (i, j):
                if im[y] > 0.0:
                    nch = _mark(chm, chl, nch, y)
                    if col == _UR:
                        uch[y] = True
                    qt = _push(queue, inq, qt, NQ, y)
    force = qh != qt
    # whatever is still queued has unchecked contacts: the finisher must visit it
    while qh != qt:
        x = queue[qh]
        inq[x] = False
        nch = _mark(chm, chl, nch, x)
        qh = (qh + 1) % NQ
    if nch > 0:
        nch = _finish(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, thr, col, umin,
                      holdT, cdH, ballistic, nch, ph, cache, ws, gax, force)
    return nch


@njit(cache=True)
def _pheap_push(hk, hp, hv, n, key, p, ver):
    if n >= hk.shape[0]:
        return n  # full: the remaining approaches are held by the projection instead
    c = n
    hk[c] = key
    hp[c] = p
    hv[c] = ver
    n += 1
    while c > 0:
        par = (c - 1) // 2
        if hk[c] < hk[par] or (hk[c] == hk[par] and hp[c] < hp[par]):
            hk[c], hk[par] = hk[par], hk[c]
            hp[c], hp[par] = hp[par], hp[c]
            hv[c], hv[par] = hv[par], hv[c]
            c = par
        else:
            break
    return n


@njit(cache=True)
def _pheap_pop(hk, hp, hv, n):
    p = hp[0]
    ver = hv[0]
    n -= 1
    hk[0] = hk[n]
    hp[0] = hp[n]
    hv[0] = hv[n]
    c = 0
    while True:
        l = 2 * c + 1
        if l >= n:
            break
        m = l
        if l + 1 < n and (hk[l + 1] < hk[l] or (hk[l + 1] == hk[l] and hp[l + 1] < hp[l])):
            m = l + 1
        if hk[m] < hk[c] or (hk[m] == hk[c] and hp[m] < hp[c]):
            hk[c], hk[m] = hk[m], hk[c]
            hp[c], hp[m] = hp[m], hp[c]
            hv[c], hv[m] = hv[m], hv[c]
            c = m
        else:
            break
    return p, ver, n


@njit(cache=True)
def _cascade_push(st, im, pi, pj, S, aptr, aidx, y, s, T, C, stokes, vwin, umin, cdT, ballistic,
                  ph, cache, pver, hk, hp, hv, cst, cgeo, ctch, rid, n):
    """Queue the pairs of sphere ``y`` that touch and approach for an elastic exchange.

    The key is the time to contact (``gap / approach``; ``-approach`` when touching to
    round-off, so the fastest approach goes first); every pair of
    ``y`` gets a new version, so that its stale entries die.
    """
    for q in range(aptr[y], aptr[y + 1]):
        p = aidx[q]
        pver[p] += 1
        if cst[p] != rid[0]:
            _contact(st, pi, pj, S, p, s, T, C, stokes, vwin, cache)
        if not ctch[p] or ph[p]:
            continue
        i = pi[p]
        j = pj[p]
        if st[i, _T0] != s:
            _anchor(st, im, i, s, stokes)
        if st[j, _T0] != s:
            _anchor(st, im, j, s, stokes)
        nx = cgeo[p, 0]
        ny = cgeo[p, 1]
        nz = cgeo[p, 2]
        g = (nx * (st[i, _UR] - st[j, _UR]) + ny * (st[i, _UR + 1] - st[j, _UR + 1])
             + nz * (st[i, _UR + 2] - st[j, _UR + 2]))
        if not g > umin:
            continue
        if not _resolvable(st, im, i, j, nx, ny, nz, g, T, cdT, ballistic):
            continue
        # Pairs in contact to round-off (gaps the coordinates cannot tell from 0) collide
        # simultaneously; their order is then set by the geometry, fastest approach
        # first (negative keys), not by round-off in the gaps, the labels or the images.
        gap = cgeo[p, 3]
        key = gap / g if gap > _ROUNDOFF_GAP * C else -g
        n = _pheap_push(hk, hp, hv, n, key, p, pver[p])
    return n


@njit(cache=True)
def _cascade(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, umin, cdT, ballistic, seeds,
             nseed, nch, ph, cache, ws, gax, log_t, log_ij, nlog, cnt):
    """Elastic exchanges (Appendix A) through the touching pairs around ``seeds``.

    Pairs are taken in the order of their time to contact (gap over approach speed), so
    contacts a hair apart collide in their physical order whatever the labels or the
    periodic images; every exchange re-queues the pairs of the two spheres, until none
    approaches (a Newton's cradle, a force chain) or the budget runs out (the remaining
    approaches are then held by the projection that follows).  Returns ``(nch, nlog)``.
    """
    queue, inq, uch, chm, chl, heap, wsel, hgt, sst, crel, csup, memb, vst, lsv = ws
    cst, cgeo, ctch, rid, lamu, lamw, pver, hk, hp, hv = cache
    N = st.shape[0]
    n = np.int64(0)
    for r in range(nseed):
        x = seeds[r]
        if im[x] == 0.0:
            continue
        n = _cascade_push(st, im, pi, pj, S, aptr, aidx, x, s, T, C, stokes, vwin, umin, cdT,
                          ballistic, ph, cache, pver, hk, hp, hv, cst, cgeo, ctch, rid, n)
    budget = 64 * N + 1024
    nex = 0
    while n > 0 and nex < budget:
        p, ver, n = _pheap_pop(hk, hp, hv, n)
        if ver != pver[p]:
            continue
        pver[p] += 1
        i = pi[p]
        j = pj[p]
        # one of the two was reached already: the other joins the labelled network
        if sst[i] == cache[3][0] and im[j] > 0.0:
            _ensure_label(ws, cache, gax, pi, i, j, p)
        elif sst[j] == cache[3][0] and im[i] > 0.0:
            _ensure_label(ws, cache, gax, pi, j, i, p)
        nx = cache[1][p, 0]
        ny = cache[1][p, 1]
        nz = cache[1][p, 2]
        g = _approach(st, i, j, nx, ny, nz, np.int64(_UR))
        _exchange(st, im, i, j, nx, ny, nz, g, np.bool_(True))
        nex += 1
        cnt[0] += 1
        nlog = _log_append(log_t, log_ij, nlog, s, i, j, np.int64(EVENT_CASCADE))
        for y in (i, j):
            if im[y] == 0.0:
                continue
            uch[y] = True
            nch = _mark(chm, chl, nch, y)
            n = _cascade_push(st, im, pi, pj, S, aptr, aidx, y, s, T, C, stokes, vwin, umin,
                              cdT, ballistic, ph, cache, pver, hk, hp, hv, cst, cgeo, ctch, rid,
                              n)
    return nch, nlog


@njit(cache=True)
def _resolve(st, im, pi, pj, S, aptr, aidx, s, dt, stokes, C, delta, vwin, umin, gax, kappa,
             seeds, nseed, local, nch, ph, cache, ws, log_t, log_ij, nlog, cnt):
    """Resolve the contact networks around ``seeds`` at time ``s`` (scheme step 3).

    (a) Cascade of elastic momentum exchanges (Appendix A) through touching pairs that
    approach, as long as any does — the simultaneous collisions of a Newton's cradle or
    a force chain — for bounces the step resolves; (b) the other approaching pairs get
    the chattering limit, no normal relative velocity (:func:`_gauss_seidel` on ``U``),
    and so do pairs already held in contact this step (``ph``: their approach is only
    ``U`` relaxing towards ``V`` against a support whose reaction free flight leaves
    out); (c) new chords for the spheres whose ``U`` changed; (d) projection of the
    chords of touching pairs that would interpenetrate before ``dt`` (resting contacts).
    A pair counts as touching up to the gap :func:`_touch_eps`; its chord constraint lets
    the chords close that gap and no more (it removes an overlap over the step).

    ``local``: the seeds are one touching pair (an event), whose network is labelled
    lazily, as far as the solve reaches; otherwise all networks are labelled at once.
    Spheres whose chords changed are appended to ``chl`` (mask ``chm``); returns
    ``(nch, nlog)``.  ``cnt``: ``[collisions, constraints, holds]``, updated in place.
    """
    queue, inq, uch, chm, chl, heap, wsel, hgt, sst, crel, csup, memb, vst, lsv = ws
    NQ = queue.shape[0]
    T = dt - s
    if T <= 0.0:
        return nch, nlog
    ballistic = math.isinf(stokes)
    cdT, _ = _ff_coeffs(T, stokes)
    if not local:
        _label(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, cache, ws, gax, kappa,
               seeds, nseed)
    else:
        _label_local(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, cache, ws, gax,
                     kappa, seeds, nseed)
    qh = np.int64(0)  # typed, not literal: one compiled specialisation
    qt = np.int64(0)
    for r in range(nseed):
        k = seeds[r]
        if im[k] > 0.0:
            _anchor(st, im, k, s, stokes)
            qt = _push(queue, inq, qt, NQ, k)
            # the finisher checks the seeds' contacts to the strict tolerance even where
            # the loose Gauss-Seidel tolerance leaves them alone (an event must not recur)
            nch = _mark(chm, chl, nch, k)
    if stokes > 0.0:
        while qh != qt:  # the cascade orders by pairs, not by this queue
            inq[queue[qh]] = False
            qh = (qh + 1) % NQ
        nch, nlog = _cascade(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, umin, cdT,
                             ballistic, seeds, nseed, nch, ph, cache, ws, gax, log_t, log_ij,
                             nlog, cnt)
        for r in range(nseed):
            if im[seeds[r]] > 0.0:
                qt = _push(queue, inq, qt, NQ, seeds[r])
        for r in range(nch):
            qt = _push(queue, inq, qt, NQ, chl[r])
        nch = _gauss_seidel(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, 0.1 * umin,
                            np.int64(_UR), umin, 0.0, 0.0, ballistic, qh, qt, nch, ph, cache, ws,
                            gax, cnt)
        qh = np.int64(0)
        qt = np.int64(0)
        for r in range(nch):
            k = chl[r]
            if uch[k]:
                uch[k] = False
                _rechord(st, k, T, stokes)
    for r in range(nseed):
        if im[seeds[r]] > 0.0:
            qt = _push(queue, inq, qt, NQ, seeds[r])
    for r in range(nch):
        qt = _push(queue, inq, qt, NQ, chl[r])
    # approach left below 0.25 delta / T closes no gap by more than delta / 4
    nch = _gauss_seidel(st, im, pi, pj, S, aptr, aidx, s, T, C, stokes, vwin, 0.25 * delta / T,
                        np.int64(_W), umin, 0.0, 0.0, ballistic, qh, qt, nch, ph, cache, ws, gax,
                        cnt)
    return nch, nlog


@njit(cache=True)
def _max_overlap(X, pi, pj, S, C):
    mo = 0.0
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        dx = X[j, 0] - X[i, 0] + S[p, 0]
        dy = X[j, 1] - X[i, 1] + S[p, 1]
        dz = X[j, 2] - X[i, 2] + S[p, 2]
        ov = C - math.sqrt(dx * dx + dy * dy + dz * dz)
        if ov > mo:
            mo = ov
    return mo


@njit(cache=True)
def _project_overlaps(X, wgt, fixed, L, periodic, C, tol, pi, pj, S, Pb, skin):
    """Gauss-Seidel projection of positions: push overlapping pairs to contact along n.

    Shared by the constraint weights (fixed spheres do not move).  Stops when no overlap
    exceeds ``tol / 2``.  Rebuilds its pair list when a sphere has moved more than
    ``skin / 2`` from where it was built.  Returns ``(max_overlap, sweeps)``.
    """
    N = X.shape[0]
    half = 0.5 * skin
    for sweep in range(_MAX_PROJECTION_SWEEPS):
        # pairs are valid while every sphere stays within skin/2 of its build position
        rebuild = False
        for k in range(N):
            ex = X[k, 0] - Pb[k, 0]
            ey = X[k, 1] - Pb[k, 1]
            ez = X[k, 2] - Pb[k, 2]
            if ex * ex + ey * ey + ez * ez > half * half:
                rebuild = True
                break
        if rebuild:
            mo = _max_overlap(X, pi, pj, S, C)
            skin = max(0.05 * C, 4.0 * mo)
            half = 0.5 * skin
            pi, pj, S = _build_pairs(X, np.bool_(True), fixed, L, periodic, C + skin)
            Pb = X.copy()
        maxov = 0.0
        for p in range(pi.shape[0]):
            i = pi[p]
            j = pj[p]
            dx = X[j, 0] - X[i, 0] + S[p, 0]
            dy = X[j, 1] - X[i, 1] + S[p, 1]
            dz = X[j, 2] - X[i, 2] + S[p, 2]
            nx, ny, nz, dist = _unit_normal(dx, dy, dz)
            ov = C - dist
            if ov <= 0.0:
                continue
            if ov > maxov:
                maxov = ov
            dl = ov / (wgt[i] + wgt[j])
            X[i, 0] -= wgt[i] * dl * nx
            X[i, 1] -= wgt[i] * dl * ny
            X[i, 2] -= wgt[i] * dl * nz
            X[j, 0] += wgt[j] * dl * nx
            X[j, 1] += wgt[j] * dl * ny
            X[j, 2] += wgt[j] * dl * nz
        if maxov <= 0.5 * tol:
            return _max_overlap(X, pi, pj, S, C), sweep + 1
    return _max_overlap(X, pi, pj, S, C), _MAX_PROJECTION_SWEEPS


@njit(cache=True)
def _rebuild(st, im, fixed, L, periodic, s, C):
    N = st.shape[0]
    X = np.empty((N, 3))
    maxchord = 0.0
    for k in range(N):
        l2 = 0.0
        for c in range(3):
            X[k, c] = st[k, _X0 + c]
            e = st[k, _E + c] - st[k, _X0 + c]
            l2 += e * e
        maxchord = max(maxchord, math.sqrt(l2))
    # 3 chords: one's own plus the one a collision partner may hand over
    skin = 3.0 * maxchord + 0.05 * C
    pi, pj, S = _build_pairs(X, np.bool_(True), fixed, L, periodic, C + skin)
    aptr, aidx = _adjacency(N, pi, pj, im)
    return pi, pj, S, aptr, aidx, X, skin


@njit(cache=True)
def _chord_valid(st, Pb, k, half):
    ex = st[k, _E] - Pb[k, 0]
    ey = st[k, _E + 1] - Pb[k, 1]
    ez = st[k, _E + 2] - Pb[k, 2]
    return ex * ex + ey * ey + ez * ez <= half * half


@njit(cache=True)
def _new_cache(K, rid):
    """Per-pair solve cache for ``K`` candidate pairs (see :func:`_contact`)."""
    return (np.zeros(K, np.int64), np.empty((K, 4)), np.zeros(K, np.bool_), rid, np.zeros(K),
            np.zeros(K), np.zeros(K, np.int64), np.empty(4 * K + 64),
            np.empty(4 * K + 64, np.int64), np.empty(4 * K + 64, np.int64))


@njit(cache=True)
def _step_kernel(pos, U, V, fixed, L, periodic, dt, stokes, C, tol, max_events, record, load):
    """One step of :func:`advance_with_collisions` (validated arrays; see the module
    docstring for the scheme).  Returns positions, velocities, counters, max overlap,
    capped, projected and the event log."""
    N = pos.shape[0]
    ballistic = math.isinf(stokes)
    st = np.zeros((N, 16))
    im = np.zeros(N)
    cd, cu = _ff_coeffs(dt, stokes)
    vm = np.zeros(3)
    vrms = 0.0
    nmob = 0
    vmax = 0.0
    for k in range(N):
        for c in range(3):
            st[k, _X0 + c] = pos[k, c]
            st[k, _E + c] = pos[k, c]
        if fixed[k]:
            continue
        im[k] = 1.0
        nmob += 1
        w2 = 0.0
        u2 = 0.0
        for c in range(3):
            u = U[k, c]
            v = V[k, c]
            st[k, _UR + c] = u
            st[k, _V + c] = v
            vm[c] += v
            vrms += v * v
            # same expression as free_flight: contact-free spheres end bitwise there
            if ballistic:
                disp = u * dt
            else:
                disp = v * dt + (u - v) * cd
            st[k, _E + c] = pos[k, c] + disp
            st[k, _W + c] = disp / dt
            w2 += st[k, _W + c] ** 2
            u2 += u * u
        vmax = max(vmax, math.sqrt(w2), math.sqrt(u2))
    vwin = 2.0 * _SIMULTANEITY * dt * vmax
    # Velocity approaches below umin are not collisions (holds leave <= umin / 10): a
    # cascade fed by round-off would otherwise run through a whole pile every step.
    vscale = vmax
    for k in range(N):
        if im[k] > 0.0:
            vscale = max(vscale, math.sqrt(V[k, 0] ** 2 + V[k, 1] ** 2 + V[k, 2] ** 2))
    umin = 1e-8 * vscale
    # load direction for the constraint weights of supported networks (_label): the one
    # given (gravity), else the mean V when that has a clear direction
    gax = np.zeros(3)
    nl = math.sqrt(load[0] ** 2 + load[1] ** 2 + load[2] ** 2)
    if nl > 0.0:
        for c in range(3):
            gax[c] = load[c] / nl
    elif nmob > 0:
        nv = math.sqrt(vm[0] ** 2 + vm[1] ** 2 + vm[2] ** 2) / nmob
        if nv > 0.1 * math.sqrt(vrms / nmob):
            for c in range(3):
                gax[c] = vm[c] / (nv * nmob)
    kappa = math.log(100.0) / C
    delta = 0.125 * tol
    cnt = np.zeros(3, np.int64)  # elastic collisions, chord constraints, chattering holds
    nlog = np.int64(0)
    if record:
        logcap = 4 * max_events + 64 * N + 1024
    else:
        logcap = 0
    log_t = np.empty(logcap)
    log_ij = np.empty((logcap, 3), np.int64)

    pi, pj, S, aptr, aidx, Pb, skin = _rebuild(st, im, fixed, L, periodic, 0.0, C)
    n_rebuilds = 0
    seeds = np.empty(N, np.int64)
    ph = np.zeros(pi.shape[0], np.bool_)  # pair held in contact this step
    rid = np.ones(1, np.int64)
    K = pi.shape[0]
    cache = _new_cache(K, rid)
    # work space of the network solves: queue, queued, U changed, changed mask and list,
    # heap, weights, heights, label stamp, network positions, supported, members, search
    # stamp, per-solve scalars (reference height, kappa, load direction flag)
    ws = (np.empty(N + 1, np.int64), np.zeros(N, np.bool_), np.zeros(N, np.bool_),
          np.zeros(N, np.bool_), np.empty(N, np.int64), np.empty(max(N, 1), np.int64),
          np.zeros(N), np.zeros(N), np.zeros(N, np.int64), np.zeros((N, 3)),
          np.zeros(N, np.bool_), np.empty(max(N, 1), np.int64), np.zeros(N, np.int64),
          np.zeros(4))
    queue, inq, uch, chm, chl, heap, wsel, hgt, sst, crel, csup, memb, vst, lsv = ws
    NQ = queue.shape[0]
    for k in range(N):
        if im[k] == 0.0:
            hgt[k] = -_INF
    # All contacts present at t = 0, bottom of the pile first.  Heights come from the
    # networks' own geometry (labels rooted at each network's lowest-indexed sphere), not
    # from the unwrapped coordinates: the order of the solve, and so its outcome, must
    # not depend on which periodic image a sphere's coordinates name.
    nseed = np.int64(0)
    for k in range(N):
        if im[k] > 0.0:
            seeds[nseed] = k
            nseed += 1
    _label(st, im, pi, pj, S, aptr, aidx, 0.0, dt, C, stokes, vwin, cache, ws, gax, kappa,
           seeds, nseed)
    hstart = np.empty(nseed)
    for r in range(nseed):
        hstart[r] = hgt[seeds[r]]
    ordk = _argsort(hstart)
    byidx = seeds[:nseed].copy()
    for r in range(nseed):
        seeds[r] = byidx[ordk[r]]
    nch, nlog = _resolve(st, im, pi, pj, S, aptr, aidx, 0.0, dt, stokes, C, delta, vwin, umin,
                         gax, kappa, seeds, nseed, np.bool_(False), np.int64(0), ph, cache, ws,
                         log_t, log_ij, nlog, cnt)
    n_resolves = 1
    for r in range(nch):
        chm[chl[r]] = False
    for k in range(N):
        if im[k] > 0.0 and not _chord_valid(st, Pb, k, 0.5 * skin):
            pi, pj, S, aptr, aidx, Pb, skin = _rebuild(st, im, fixed, L, periodic, 0.0, C)
            ph = np.zeros(pi.shape[0], np.bool_)
            K = pi.shape[0]
            cache = _new_cache(K, rid)
            n_rebuilds += 1
            break

    P = 1
    while P < max(N, 1):
        P *= 2
    evt = np.full(P, _INF)
    evp = np.full(P, -1, np.int64)
    for k in range(N):
        if im[k] > 0.0:
            evt[k], evp[k] = _sphere_next(st, pi, pj, S, aptr, aidx, k, 0.0, dt, C, delta)
    tree = _tree_build(evt, P)

    n_events = 0
    capped = False
    while True:
        k = tree[1]
        s = evt[k]
        if not s < dt:
            break
        if n_events >= max_events:
            capped = True
            break
        n_events += 1
        p = evp[k]
        i = pi[p]
        j = pj[p]
        T = dt - s
        _anchor(st, im, i, s, stokes)
        _anchor(st, im, j, s, stokes)
        dx, dy, dz, wx, wy, wz = _pair_geom(st, i, j, S, p, s)
        nx, ny, nz, dist = _unit_normal(dx, dy, dz)
        nch = np.int64(0)
        # A pair inside a contact network (a third sphere touches i or j) passes its
        # momentum on and is held by its neighbours: resolve the network around it now.
        # Pairwise, the same would take a Gauss-Seidel chain of events at this instant.
        crowded = False
        for x in (i, j):
            if im[x] == 0.0 or crowded:
                continue
            for q in range(aptr[x], aptr[x + 1]):
                p2 = aidx[q]
                if p2 == p:
                    continue
                i2 = pi[p2]
                j2 = pj[p2]
                ex, ey, ez, _, _, _ = _pair_geom(st, i2, j2, S, p2, s)
                if (math.sqrt(ex * ex + ey * ey + ez * ez) - C
                        <= _touch_eps(st, i2, j2, T, C, stokes, vwin)):
                    crowded = True
                    break
        if crowded:
            if record:
                nlog = _log_append(log_t, log_ij, nlog, s, i, j, np.int64(EVENT_NETWORK))
            n_resolves += 1
            rid[0] += 1
            seeds[0] = i
            seeds[1] = j
            nch, nlog = _resolve(st, im, pi, pj, S, aptr, aidx, s, dt, stokes, C, delta, vwin,
                                 umin, gax, kappa, seeds, np.int64(2), np.bool_(True), nch, ph,
                                 cache, ws, log_t, log_ij, nlog, cnt)
        else:
            kind = np.int64(EVENT_CONSTRAINT)
            g = _approach(st, i, j, nx, ny, nz, np.int64(_UR))
            if stokes > 0.0 and g > 0.0:
                cdT, _ = _ff_coeffs(T, stokes)
                elastic = not ph[p] and _resolvable(st, im, i, j, nx, ny, nz, g, T, cdT,
                                                    ballistic)
                if not elastic:
                    ph[p] = True
                _exchange(st, im, i, j, nx, ny, nz, g, elastic)
                if elastic:
                    cnt[0] += 1
                    kind = np.int64(EVENT_EXCHANGE)
                else:
                    cnt[2] += 1
                    kind = np.int64(EVENT_HELD)
                for y in (i, j):
                    if im[y] > 0.0:
                        _rechord(st, y, T, stokes)
                        nch = _mark(chm, chl, nch, y)
            if record:
                nlog = _log_append(log_t, log_ij, nlog, s, i, j, kind)
            # Still approaching on the new chords (V presses the pair together): remove
            # the approaching normal part for the rest of the step.  A new chord is only
            # drawn after an exchange, so earlier constraints stay in force otherwise.
            if _constrain(st, im, i, j, nx, ny, nz, max(dist - C, 0.0) / T, T, 0.0,
                          np.int64(_W)):
                ph[p] = True
                cnt[1] += 1
        for x in (i, j):
            if im[x] > 0.0:
                nch = _mark(chm, chl, nch, x)

        need = False
        for r in range(nch):
            if not _chord_valid(st, Pb, chl[r], 0.5 * skin):
                need = True
                break
        if need:
            for r in range(nch):
                chm[chl[r]] = False
            for q in range(N):
                _anchor(st, im, q, s, stokes)
            pi, pj, S, aptr, aidx, Pb, skin = _rebuild(st, im, fixed, L, periodic, s, C)
            ph = np.zeros(pi.shape[0], np.bool_)
            K = pi.shape[0]
            cache = _new_cache(K, rid)
            n_rebuilds += 1
            for q in range(N):
                if im[q] > 0.0:
                    evt[q], evp[q] = _sphere_next(st, pi, pj, S, aptr, aidx, q, s, T, C, delta)
                else:
                    evt[q] = _INF
                    evp[q] = -1
            tree = _tree_build(evt, P)
            continue
        # Changed spheres need new events; so does every neighbour whose event was with one.
        for r in range(nch):
            x = chl[r]
            evt[x], evp[x] = _sphere_next(st, pi, pj, S, aptr, aidx, x, s, T, C, delta)
            _tree_update(tree, evt, P, x)
        for r in range(nch):
            x = chl[r]
            for q in range(aptr[x], aptr[x + 1]):
                p2 = aidx[q]
                o = pj[p2] if pi[p2] == x else pi[p2]
                if chm[o] or im[o] == 0.0:
                    continue
                po = evp[o]
                if po >= 0 and (chm[pi[po]] or chm[pj[po]]):
                    evt[o], evp[o] = _sphere_next(st, pi, pj, S, aptr, aidx, o, s, T, C,
                                                  delta)
                    _tree_update(tree, evt, P, o)
        for r in range(nch):
            chm[chl[r]] = False

    # End of the step: every sphere at its chord end E, with its U(dt).
    for k in range(N):
        _anchor(st, im, k, dt, stokes)
    if stokes > 0.0 and not capped:
        # Touching pairs whose U still presses them together and whose bounce the next
        # step could not resolve either are held (chattering limit), so that a resting
        # bed reports U ~ 0 rather than the V it is pressed with.
        qh = np.int64(0)
        qt = np.int64(0)
        for r in range(nseed):
            qt = _push(queue, inq, qt, NQ, seeds[r])
        cdH, _ = _ff_coeffs(dt, stokes)
        rid[0] += 1
        # A pair held at some time of the step stays held at its end even if it has slid
        # apart since: its U relaxed towards V against a support that free flight leaves
        # out, and must not arrive at the next contact as a spurious impact.
        for p in range(pi.shape[0]):
            if ph[p]:
                _contact(st, pi, pj, S, p, dt, 0.0, C, stokes, vwin, cache)
                cache[2][p] = True
        _label(st, im, pi, pj, S, aptr, aidx, dt, 0.0, C, stokes, vwin, cache, ws, gax, kappa,
               seeds, nseed)
        nch = _gauss_seidel(st, im, pi, pj, S, aptr, aidx, dt, 0.0, C, stokes, vwin,
                            0.1 * umin, np.int64(_UR), umin, dt, cdH, ballistic, qh, qt,
                            np.int64(0), ph, cache, ws, gax, cnt)
        for r in range(nch):
            chm[chl[r]] = False
            uch[chl[r]] = False
    Xout = np.empty((N, 3))
    Uout = np.zeros((N, 3))
    for k in range(N):
        for c in range(3):
            Xout[k, c] = st[k, _E + c]
        if im[k] == 0.0:
            continue
        if stokes > 0.0:
            for c in range(3):
                Uout[k, c] = st[k, _UR + c]
        else:
            # Overdamped: U is the velocity the sphere moved with — V where nothing held
            # it (kept bitwise), the constrained chord velocity where contacts did.
            held = False
            for c in range(3):
                if abs(st[k, _W + c] - st[k, _V + c]) > 1e-12 * (abs(st[k, _V + c]) + vmax):
                    held = True
            for c in range(3):
                Uout[k, c] = st[k, _W + c] if held else st[k, _V + c]
    max_ov = _max_overlap(Xout, pi, pj, S, C)
    projected = False
    if max_ov > tol or (capped and max_ov > 0.5 * tol):
        projected = True
        max_ov, _ = _project_overlaps(Xout, im, fixed, L, periodic, C, tol, pi, pj, S, Pb,
                                      skin)
    counters = np.array([cnt[0], n_events, cnt[1], n_resolves, n_rebuilds, cnt[2]], np.int64)
    return (Xout, Uout, counters, max_ov, capped, projected, log_t[:min(nlog, logcap)].copy(),
            log_ij[:min(nlog, logcap)].copy())


# --------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------
def _as_positions(name, a, n=None):
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and a.shape[0] != n):
        want = "(N, 3)" if n is None else f"({n}, 3)"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains non-finite values")
    return np.ascontiguousarray(a)


def _as_cell(cell, contact):
    if cell is None:
        return np.ones(3), False
    L = np.asarray(cell, dtype=np.float64)
    if L.shape != (3,):
        raise ValueError(f"cell must be None or the orthorhombic lengths (Lx, Ly, Lz), "
                         f"got shape {L.shape}")
    if not (np.isfinite(L).all() and (L >= contact).all()):
        raise ValueError(f"cell lengths must be finite and >= contact = {contact} [a] "
                         f"(a sphere may not overlap its own image), got {L.tolist()}")
    return np.ascontiguousarray(L), True


def as_load_direction(load_direction):
    """Validated load direction for :func:`advance_with_collisions`, shape ``(3,)``.

    Raises ``ValueError`` unless it is a finite, non-zero 3-vector (its length does not
    matter).
    """
    load = np.asarray(load_direction, dtype=float).reshape(-1)
    if load.shape != (3,) or not np.isfinite(load).all() or not (load != 0).any():
        raise ValueError(f"load_direction must be a finite non-zero 3-vector, got "
                         f"{load_direction!r}")
    return np.ascontiguousarray(load)


def advance_with_collisions(positions, U, V, fixed, cell, dt, stokes, *, contact=2.0,
                            overlap_tol=1e-9, max_events=None, record=False,
                            load_direction=None):
    """Advance hard spheres over one time step with elastic collisions inside the step.

    Integrates eq. (1) of Ichiki & Hayakawa, ``St dU/dt = -U + V + F_c``, with ``V``
    frozen over the step: free flight (:func:`free_flight`) between contacts and, as
    ``F_c``, the elastic momentum exchange at contact of their Appendix A.  For equal
    masses and the unit vector ``n`` from ``i`` to ``j``, an approaching pair
    (``n.(U_i - U_j) > 0``) exchanges the normal components::

        U_i' = U_i - (n.(U_i - U_j)) n,    U_j' = U_j + (n.(U_i - U_j)) n

    and a mobile sphere approaching a fixed one (infinitely heavy) is reflected,
    ``U_i' = U_i - 2 (n.U_i) n``.  Contacts are found inside the step by time of impact on
    straight chords; see the module docstring for the scheme, its order of accuracy
    (exact for straight paths, ``O(dt^2)`` local error per contact otherwise) and how
    resting contacts (held: the chattering limit of bounces the step cannot resolve) and
    simultaneous collisions (cascades through contact networks) are handled.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres [a], unwrapped (may lie outside the periodic cell).
    U : array_like, shape (N, 3)
        Sphere velocities at the start of the step [U0] (ignored for fixed spheres).
    V : array_like, shape (N, 3)
        Terminal velocities (eq. (2)), frozen over the step [U0] (ignored for fixed).
    fixed : array_like of bool, shape (N,)
        True for fixed spheres: they never move and are infinitely heavy.
    cell : None or array_like, shape (3,)
        ``None`` for free space, else the orthorhombic periodic lengths
        ``(Lx, Ly, Lz)`` [a], each ``>= contact``.  Contacts with every periodic image
        count (several images of one sphere in thin cells); a sphere's own image never.
    dt : float
        Time step [a/U0], ``> 0``.
    stokes : float
        Effective Stokes number ``St`` [a/U0], ``>= 0`` (``0``: overdamped,
        ``inf``: ballistic).
    contact : float, optional
        Contact distance of the centres [a] (``2`` for unit spheres).
    overlap_tol : float, optional
        Largest overlap ``contact - distance`` [a] any pair may have after the step;
        ``> 0``.  Guaranteed by the end-of-step projection (``max_overlap <=
        overlap_tol``); values below the round-off of the coordinates
        (``~1e-15 max|x|``) cannot be met.  Pre-existing overlaps are removed too.
    max_events : int, optional
        Cap of time-of-impact events per step (default ``64 N + 1000``).  When reached
        the rest of the step follows the current chords and overlaps are projected away
        (``capped=True``).
    record : bool, optional
        Return the event log in ``event_log`` (for diagnostics and tests).
    load_direction : array_like, shape (3,), optional
        Direction of the load that presses contact networks onto the fixed spheres
        (gravity: ``(0, 0, -1)`` in the paper's bed).  It orders a supported network from
        its support up for the constraint weights and the shock propagation (scheme step
        3).  Default: the mean ``V`` of the mobile spheres where that has a clear
        direction — which in a fluidized bed can point up, away from the distributor,
        and then makes the projection fight itself: pass the gravity direction.

    Returns
    -------
    CollisionStepResult
        End positions ``(N, 3)`` [a] (unwrapped), end velocities ``(N, 3)`` [U0] and
        the statistics of the step.  With ``St = 0`` the velocity is the one each sphere
        moved with: ``V`` (bitwise) where no contact held it, else the constrained chord
        velocity (``U = V + F_c``).  Fixed spheres: zero velocity, positions unchanged.

    Raises
    ------
    ValueError
        For wrong shapes, non-finite values, ``dt <= 0``, ``stokes < 0`` or NaN, a cell
        length below ``contact``, ``overlap_tol <= 0``, or steps so long that a sphere
        would cross the periodic cell many times (image search; reduce ``dt``).

    Notes
    -----
    Cost: ``O(N)`` for the pair search plus the contacts resolved; measured ~1-2 ms per
    step for the paper's settled 266-sphere bed (``dt = 0.05``, ``St = 0`` or ``1``).
    """
    X = _as_positions("positions", positions)
    n = X.shape[0]
    U = _as_positions("U", U, n)
    V = _as_positions("V", V, n)
    fixed = np.asarray(fixed)
    if fixed.shape != (n,):
        raise ValueError(f"fixed must have shape ({n},), got {fixed.shape}")
    fixed = np.ascontiguousarray(fixed, dtype=np.bool_)
    contact = float(contact)
    if not (np.isfinite(contact) and contact > 0):
        raise ValueError(f"contact must be a positive distance [a], got {contact!r}")
    L, periodic = _as_cell(cell, contact)
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite time > 0 [a/U0], got {dt!r}")
    stokes = float(stokes)
    if not stokes >= 0:
        raise ValueError(f"stokes (St) must be >= 0, got {stokes!r}")
    overlap_tol = float(overlap_tol)
    if not (np.isfinite(overlap_tol) and overlap_tol > 0):
        raise ValueError(f"overlap_tol must be a finite length > 0 [a], got {overlap_tol!r}")
    if periodic and n > 0:
        # Every image of every neighbour within contact + 3 chords is a candidate: chords
        # many cell lengths long would enumerate millions of images per pair.
        d, _ = free_flight(U[~fixed], V[~fixed], dt, stokes)
        chord = float(np.sqrt((d * d).sum(1)).max()) if len(d) else 0.0
        reach = contact * 1.05 + 3.0 * chord
        images = float(np.prod(2.0 * reach / L + 1.0))
        if not images <= _MAX_IMAGES:
            raise ValueError(
                f"a sphere moves {chord:.3g} a in one step (dt = {dt:g}), against periodic "
                f"lengths {L.tolist()}: about {images:.3g} images per pair would have to be "
                f"searched; reduce dt")
    if max_events is None:
        max_events = 64 * n + 1000
    max_events = int(max_events)
    if max_events < 0:
        raise ValueError(f"max_events must be >= 0, got {max_events}")
    load = np.zeros(3) if load_direction is None else as_load_direction(load_direction)
    Xo, Uo, cnt, max_ov, capped, projected, log_t, log_ij = _step_kernel(
        X, U, V, fixed, L, periodic, dt, stokes, contact, overlap_tol, max_events,
        bool(record), load)
    log = None
    if record:
        log = np.zeros(len(log_t), dtype=[("time", "f8"), ("i", "i8"), ("j", "i8"),
                                          ("kind", "i8")])
        log["time"] = log_t
        log["i"] = log_ij[:, 0]
        log["j"] = log_ij[:, 1]
        log["kind"] = log_ij[:, 2]
    return CollisionStepResult(
        positions=Xo, velocities=Uo, n_collisions=int(cnt[0]), max_overlap=float(max_ov),
        n_events=int(cnt[1]), capped=bool(capped), n_constraints=int(cnt[2]),
        n_resolves=int(cnt[3]), n_rebuilds=int(cnt[4]), n_held=int(cnt[5]),
        projected=bool(projected),
        event_log=log)


def find_overlaps(positions, cell, *, contact=2.0, tol=0.0, return_shifts=False):
    """Pairs of spheres closer than ``contact - tol``, over all periodic images.

    A diagnostic of the hard-core condition of Appendix A (cell list, all images).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres [a], unwrapped allowed.
    cell : None or array_like, shape (3,)
        Periodic lengths ``(Lx, Ly, Lz)`` [a] (each ``>= contact``) or ``None``.
    contact : float, optional
        Contact distance [a].
    tol : float, optional
        Only overlaps ``contact - distance > tol`` [a] are reported; ``>= 0``.
    return_shifts : bool, optional
        Also return the image shift of each row.

    Returns
    -------
    pairs : ndarray of int, shape (K, 2)
        ``(i, j)`` with ``i < j``; a pair appears once per overlapping image of ``j``.
        A sphere is never paired with its own image.
    overlap : ndarray, shape (K,)
        ``contact - |x_j - x_i + shift|`` [a].
    shifts : ndarray, shape (K, 3)
        Only with ``return_shifts``: the lattice vector added to ``x_j - x_i`` [a].
    """
    X = _as_positions("positions", positions)
    contact = float(contact)
    if not (np.isfinite(contact) and contact > 0):
        raise ValueError(f"contact must be a positive distance [a], got {contact!r}")
    tol = float(tol)
    if not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol must be a finite length >= 0 [a], got {tol!r}")
    L, periodic = _as_cell(cell, contact)
    fixed = np.zeros(X.shape[0], np.bool_)
    pi, pj, S = _build_pairs(X, False, fixed, L, periodic, contact)
    d = X[pj] - X[pi] + S
    ov = contact - np.sqrt(np.einsum("ij,ij->i", d, d))
    keep = ov > tol
    pairs = np.stack([pi[keep], pj[keep]], axis=1).astype(np.int64)
    out = (pairs.reshape(-1, 2), ov[keep])
    if return_shifts:
        out = out + (S[keep].reshape(-1, 3),)
    return out
