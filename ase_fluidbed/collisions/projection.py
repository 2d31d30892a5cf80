"""Network solves: the elastic cascade, Gauss-Seidel projections and shock propagation.

:func:`_resolve` is scheme step 3 of :mod:`ase_fluidbed.collisions`: (a) the cascade of
elastic exchanges (Appendix A) through touching pairs that approach, (b) the chattering
limit for bounces the step cannot resolve (a projection of ``U``), (c) new chords, (d) a
projection of the chords of touching pairs (resting contacts).  The projections are
projected Gauss-Seidel with accumulated impulses (:func:`_gauss_seidel`), finished in
supported networks by one pass of shock propagation (:func:`_finish`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .contact import _approach, _contact, _exchange, _resolvable
from .events import EVENT_CASCADE, _log_append
from .flight import _anchor, _ff_coeffs, _rechord
from .networks import (_below, _ensure_label, _heap_pop, _heap_push, _label, _label_local,
                       _mark, _push, _push_above)
from .state import Instant, Projection

_INF = np.inf
# projections of one sphere onto its lower contacts in the shock propagation (a sphere
# in a pocket converges geometrically, at worst ~0.2 per round)
_MAX_LOCAL_SWEEPS = 64
# gaps below this fraction of the contact distance are contact to round-off: centres
# ~10 a from the origin carry ~1e-15 a of error, so touching pairs given through other
# images (or other labels) may see gaps of either sign at this level
_ROUNDOFF_GAP = 1e-12


@njit(cache=True, inline="always")
def _pair_bound(sph, step, proj, i, j, nx, ny, nz, gap, T, held):
    """Allowed approach of a touching pair, or ``inf`` for "leave it alone".

    Chords may close the gap (``gap / T``); velocities may not approach (``0``), except,
    at the end of a step (``hold_T > 0``), where the bounce of a pair that met only now
    (not ``held`` in contact) and that the next step resolves is left to it as an
    elastic collision.
    """
    if proj.chords:
        return gap / T
    if proj.hold_T > 0.0 and not held:
        g = _approach(sph, i, j, nx, ny, nz, False)
        if g > step.umin and _resolvable(sph, i, j, nx, ny, nz, g, proj.hold_T,
                                         proj.cd_hold, step.ballistic):
            return _INF
    return 0.0


@njit(cache=True)
def _yield_to_lower(sph, pairs, cache, net, step, at, proj, y):
    """Project sphere ``y`` alone onto its touching pairs with lower spheres (whose
    velocities are final), up to ``_MAX_LOCAL_SWEEPS`` rounds.  Returns whether it moved."""
    rid = cache.solve[0]
    pi = pairs.i
    pj = pairs.j
    T = at.T
    chords = proj.chords
    ry = sph[y]
    moved = False
    for it in range(_MAX_LOCAL_SWEEPS):
        worst = 0.0
        for q in range(pairs.ptr[y], pairs.ptr[y + 1]):
            p = pairs.idx[q]
            i = pi[p]
            j = pj[p]
            o = j if i == y else i
            if cache.stamp[p] != rid:
                _contact(sph, pairs, cache, step, p, at.s, T)
            if not cache.touching[p]:
                continue
            nx = cache.normal[p, 0]
            ny = cache.normal[p, 1]
            nz = cache.normal[p, 2]
            gap = cache.gap[p]
            if sph[o].im > 0.0 and net.stamp[o] != rid:
                _ensure_label(net, cache, step, pi, y, o, p)
            if not _below(net.height, o, y):
                continue
            _anchor(sph, o, at.s, step.stokes)
            bound = _pair_bound(sph, step, proj, i, j, nx, ny, nz, gap, T, pairs.held[p])
            v = _approach(sph, i, j, nx, ny, nz, chords) - bound
            if not v > proj.thr:
                continue
            worst = max(worst, v)
            pairs.held[p] = True
            sg = -1.0 if y == i else 1.0
            for c in range(3):
                nc = nx if c == 0 else (ny if c == 1 else nz)
                if chords:
                    ry.w[c] += sg * v * nc
                    ry.e[c] = ry.x0[c] + ry.w[c] * T
                else:
                    ry.u[c] += sg * v * nc
            moved = True
        if worst <= proj.thr:
            break
    return moved


@njit(cache=True)
def _finish(sph, pairs, cache, net, step, at, proj, force):
    """Shock propagation: make the touching pairs around the changed spheres feasible.

    Finishes what the Gauss-Seidel iteration left in supported networks (a pile's weight
    carried down to the fixed spheres converges slowly): spheres in order of height along
    the load, each yielding alone to its touching pairs with lower spheres, whose
    velocities are final by then.  The changed spheres and everything above them that
    they reach are visited (a heap keeps the order), so one pass makes all these
    contacts feasible at a cost local to the disturbance.  Unsupported clusters are left
    to the momentum-conserving iteration unless ``force`` (its budget ran out).
    """
    n = np.int64(0)
    for r in range(net.n_changed[0]):
        y = net.changed_list[r]
        n = _heap_push(net, n, y)
        n = _push_above(sph, pairs, cache, net, step, at, n, y)
    while n > 0:
        y, n = _heap_pop(net, n)
        if not (net.supported[y] or force):
            continue
        _anchor(sph, y, at.s, step.stokes)
        if _yield_to_lower(sph, pairs, cache, net, step, at, proj, y):
            _mark(net, y)
            if not proj.chords:
                net.u_changed[y] = True
            n = _push_above(sph, pairs, cache, net, step, at, n, y)


@njit(cache=True)
def _gauss_seidel(sph, pairs, cache, net, step, at, proj, qh, qt, tally):
    """Projected Gauss-Seidel on the queued spheres (``qh`` to ``qt``) over their
    touching pairs.

    Each touching pair keeps an accumulated normal impulse ``lam >= 0``; its approach
    (of ``U`` or of the chords) beyond :func:`_pair_bound` sets the impulse, shared by
    the weights of :func:`~.networks._label`, and the spheres it moves are queued again
    (a local disturbance costs only what it reaches).  Converged, this is the unique
    weighted projection, whatever the order.  In supported networks the iteration stops
    at a loose tolerance (or when its budget of a few projections per sphere runs out)
    and the shock propagation of :func:`_finish` brings the remainder below ``thr`` in
    one pass.
    """
    chords = proj.chords
    lam = cache.impulse_w if chords else cache.impulse_u
    pi = pairs.i
    pj = pairs.j
    rid = cache.solve[0]
    wsel = net.weight
    csup = net.supported
    s = at.s
    T = at.T
    thr = proj.thr
    N = sph.shape[0]
    NQ = net.queue.shape[0]  # N + 1: a full circular queue must not look empty
    # Supported networks only share corrections between neighbours of similar height
    # here, a few projections per queued sphere, to a loose tolerance: the shock
    # propagation finishes them (Gauss-Seidel tails there cost most and matter least).
    # Unsupported ones iterate to the tolerance, for equal and opposite impulses.
    nq = (qt - qh) % NQ
    budget_sup = 4 * nq + 64
    budget = 64 * N + 4096
    thr_gs = max(thr, 100.0 * step.umin)
    nproj = 0
    nsup = 0
    while qh != qt and nproj < budget:
        x = net.queue[qh]
        qh = (qh + 1) % NQ
        net.queued[x] = False
        if csup[x] and nsup >= budget_sup:
            _mark(net, x)  # left to the finisher
            continue
        for q in range(pairs.ptr[x], pairs.ptr[x + 1]):
            p = pairs.idx[q]
            # the hot loop: _contact, _anchor and the velocity bound written out in place
            if cache.stamp[p] != rid:
                _contact(sph, pairs, cache, step, p, s, T)
            if not cache.touching[p]:
                continue
            i = pi[p]
            j = pj[p]
            o = j if i == x else i
            ri = sph[i]
            rj = sph[j]
            if sph[o].im > 0.0 and net.stamp[o] != rid:
                _ensure_label(net, cache, step, pi, x, o, p)
            nx = cache.normal[p, 0]
            ny = cache.normal[p, 1]
            nz = cache.normal[p, 2]
            if ri.t0 != s:
                _anchor(sph, i, s, step.stokes)
            if rj.t0 != s:
                _anchor(sph, j, s, step.stokes)
            if chords:
                bound = cache.gap[p] / T
            elif proj.hold_T > 0.0:
                bound = _pair_bound(sph, step, proj, i, j, nx, ny, nz, cache.gap[p], T,
                                    pairs.held[p])
            else:
                bound = 0.0
            v = _approach(sph, i, j, nx, ny, nz, chords) - bound
            wi = wsel[i] * ri.im
            wj = wsel[j] * rj.im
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
                pairs.held[p] = True
            for c in range(3):
                nc = nx if c == 0 else (ny if c == 1 else nz)
                if wi > 0.0:
                    if chords:
                        ri.w[c] -= wi * dl * nc
                        ri.e[c] = ri.x0[c] + ri.w[c] * T
                    else:
                        ri.u[c] -= wi * dl * nc
                if wj > 0.0:
                    if chords:
                        rj.w[c] += wj * dl * nc
                        rj.e[c] = rj.x0[c] + rj.w[c] * T
                    else:
                        rj.u[c] += wj * dl * nc
            nproj += 1
            if csup[x]:
                nsup += 1
            if chords:
                tally.constraints[0] += 1
            else:
                tally.held[0] += 1
            for y in (i, j):
                if sph[y].im > 0.0:
                    _mark(net, y)
                    if not chords:
                        net.u_changed[y] = True
                    qt = _push(net, qt, y)
    force = qh != qt
    # whatever is still queued has unchecked contacts: the finisher must visit it
    while qh != qt:
        x = net.queue[qh]
        net.queued[x] = False
        _mark(net, x)
        qh = (qh + 1) % NQ
    if net.n_changed[0] > 0:
        _finish(sph, pairs, cache, net, step, at, proj, force)


@njit(cache=True, inline="always")
def _pheap_push(cache, n, key, p, ver):
    hk = cache.heap_key
    hp = cache.heap_pair
    hv = cache.heap_version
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


@njit(cache=True, inline="always")
def _pheap_pop(cache, n):
    hk = cache.heap_key
    hp = cache.heap_pair
    hv = cache.heap_version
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
def _cascade_push(sph, pairs, cache, step, at, y, n):
    """Queue the pairs of sphere ``y`` that touch and approach for an elastic exchange.

    The key is the time to contact (``gap / approach``; ``-approach`` when touching to
    round-off, so the fastest approach goes first); every pair of ``y`` gets a new
    version, so that its stale entries die.
    """
    s = at.s
    for q in range(pairs.ptr[y], pairs.ptr[y + 1]):
        p = pairs.idx[q]
        cache.version[p] += 1
        if cache.stamp[p] != cache.solve[0]:
            _contact(sph, pairs, cache, step, p, s, at.T)
        if not cache.touching[p] or pairs.held[p]:
            continue
        i = pairs.i[p]
        j = pairs.j[p]
        if sph[i].t0 != s:
            _anchor(sph, i, s, step.stokes)
        if sph[j].t0 != s:
            _anchor(sph, j, s, step.stokes)
        nx = cache.normal[p, 0]
        ny = cache.normal[p, 1]
        nz = cache.normal[p, 2]
        g = _approach(sph, i, j, nx, ny, nz, False)
        if not g > step.umin:
            continue
        if not _resolvable(sph, i, j, nx, ny, nz, g, at.T, at.cd, step.ballistic):
            continue
        # Pairs in contact to round-off (gaps the coordinates cannot tell from 0) collide
        # simultaneously; their order is then set by the geometry, fastest approach
        # first (negative keys), not by round-off in the gaps, the labels or the images.
        gap = cache.gap[p]
        key = gap / g if gap > _ROUNDOFF_GAP * step.contact else -g
        n = _pheap_push(cache, n, key, p, cache.version[p])
    return n


@njit(cache=True)
def _cascade(sph, pairs, cache, net, step, at, seeds, nseed, tally):
    """Elastic exchanges (Appendix A) through the touching pairs around ``seeds``.

    Pairs are taken in the order of their time to contact (gap over approach speed), so
    contacts a hair apart collide in their physical order whatever the labels or the
    periodic images; every exchange re-queues the pairs of the two spheres, until none
    approaches (a Newton's cradle, a force chain) or the budget runs out (the remaining
    approaches are then held by the projection that follows).
    """
    N = sph.shape[0]
    n = np.int64(0)
    for r in range(nseed):
        x = seeds[r]
        if sph[x].im == 0.0:
            continue
        n = _cascade_push(sph, pairs, cache, step, at, x, n)
    budget = 64 * N + 1024
    nex = 0
    while n > 0 and nex < budget:
        p, ver, n = _pheap_pop(cache, n)
        if ver != cache.version[p]:
            continue
        cache.version[p] += 1
        i = pairs.i[p]
        j = pairs.j[p]
        # one of the two was reached already: the other joins the labelled network
        if net.stamp[i] == cache.solve[0] and sph[j].im > 0.0:
            _ensure_label(net, cache, step, pairs.i, i, j, p)
        elif net.stamp[j] == cache.solve[0] and sph[i].im > 0.0:
            _ensure_label(net, cache, step, pairs.i, j, i, p)
        nx = cache.normal[p, 0]
        ny = cache.normal[p, 1]
        nz = cache.normal[p, 2]
        g = _approach(sph, i, j, nx, ny, nz, False)
        _exchange(sph, i, j, nx, ny, nz, g, np.bool_(True))
        nex += 1
        tally.collisions[0] += 1
        _log_append(tally, at.s, i, j, np.int64(EVENT_CASCADE))
        for y in (i, j):
            if sph[y].im == 0.0:
                continue
            net.u_changed[y] = True
            _mark(net, y)
            n = _cascade_push(sph, pairs, cache, step, at, y, n)


@njit(cache=True)
def _queue_seeds_and_changed(sph, net, qt, seeds, nseed):
    for r in range(nseed):
        if sph[seeds[r]].im > 0.0:
            qt = _push(net, qt, seeds[r])
    for r in range(net.n_changed[0]):
        qt = _push(net, qt, net.changed_list[r])
    return qt


@njit(cache=True)
def _resolve(sph, pairs, cache, net, step, s, seeds, nseed, local, tally):
    """Resolve the contact networks around ``seeds`` at time ``s`` (scheme step 3).

    (a) Cascade of elastic momentum exchanges (Appendix A) through touching pairs that
    approach, as long as any does — the simultaneous collisions of a Newton's cradle or
    a force chain — for bounces the step resolves; (b) the other approaching pairs get
    the chattering limit, no normal relative velocity (:func:`_gauss_seidel` on ``U``),
    and so do pairs already held in contact this step (``pairs.held``: their approach is
    only ``U`` relaxing towards ``V`` against a support whose reaction free flight leaves
    out); (c) new chords for the spheres whose ``U`` changed; (d) projection of the
    chords of touching pairs that would interpenetrate before ``dt`` (resting contacts).
    A pair counts as touching up to the gap :func:`~.contact._touch_eps`; its chord
    constraint lets the chords close that gap and no more (it removes an overlap over
    the step).

    ``local``: the seeds are one touching pair (an event), whose network is labelled
    lazily, as far as the solve reaches; otherwise all networks are labelled at once.
    Spheres whose chords changed are appended to ``net.changed_list``.
    """
    NQ = net.queue.shape[0]
    T = step.dt - s
    if T <= 0.0:
        return
    stokes = step.stokes
    cdT, _ = _ff_coeffs(T, stokes)
    at = Instant(s, T, cdT)
    if not local:
        _label(sph, pairs, cache, net, step, s, T, seeds, nseed)
    else:
        _label_local(sph, pairs, cache, net, step, s, T, seeds, nseed)
    qh = np.int64(0)  # typed, not literal: one compiled specialisation
    qt = np.int64(0)
    for r in range(nseed):
        k = seeds[r]
        if sph[k].im > 0.0:
            _anchor(sph, k, s, stokes)
            qt = _push(net, qt, k)
            # the finisher checks the seeds' contacts to the strict tolerance even where
            # the loose Gauss-Seidel tolerance leaves them alone (an event must not recur)
            _mark(net, k)
    if stokes > 0.0:
        while qh != qt:  # the cascade orders by pairs, not by this queue
            net.queued[net.queue[qh]] = False
            qh = (qh + 1) % NQ
        _cascade(sph, pairs, cache, net, step, at, seeds, nseed, tally)
        qt = _queue_seeds_and_changed(sph, net, qt, seeds, nseed)
        _gauss_seidel(sph, pairs, cache, net, step, at,
                      Projection(0.1 * step.umin, False, 0.0, 0.0), qh, qt, tally)
        qh = np.int64(0)
        qt = np.int64(0)
        for r in range(net.n_changed[0]):
            k = net.changed_list[r]
            if net.u_changed[k]:
                net.u_changed[k] = False
                _rechord(sph, k, T, stokes)
    qt = _queue_seeds_and_changed(sph, net, qt, seeds, nseed)
    # approach left below 0.25 delta / T closes no gap by more than delta / 4
    _gauss_seidel(sph, pairs, cache, net, step, at,
                  Projection(0.25 * step.delta / T, True, 0.0, 0.0), qh, qt, tally)
