"""Events of the step: time of impact on the chords, the tournament tree, the event log."""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.experimental import structref

from .state import _StructType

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


class EventQueue(structref.StructRefProxy):
    """Each mobile sphere's next contact, in a tournament tree (complete binary tree).

    ``P`` leaves (a power of two >= N); ``tree[1]`` is the sphere with the earliest event.

    Attributes
    ----------
    time : ndarray, shape (P,)
        Time of the sphere's next contact [a/U0] (inf: none).
    pair : ndarray of int64, shape (P,)
        The pair of that contact (-1: none).
    tree : ndarray of int64, shape (2 P,)
        Winners: node ``n`` over nodes ``2n`` and ``2n + 1``.
    """


@structref.register
class _EventQueueType(_StructType):
    pass


structref.define_proxy(EventQueue, _EventQueueType, ["time", "pair", "tree"])


@njit(cache=True)
def _new_events(N):
    P = 1
    while P < max(N, 1):
        P *= 2
    return EventQueue(np.full(P, _INF), np.full(P, -1, np.int64), np.empty(2 * P, np.int64))


@njit(cache=True)
def _sphere_next(sph, pairs, k, s, T, C, delta):
    """Earliest contact ``(time, pair)`` of sphere ``k`` on the chords after ``s``.

    Per pair: the root of ``|d + w_rel tau| = C`` (stable form), or *now* for a pair
    already touching whose chords approach.  Only contacts after which the chords would
    overlap by more than ``delta`` count, so a pair just constrained (or approaching at
    round-off speed) cannot fire again and again, creeping through the step.  (Written
    out in one loop: a call per pair costs more than the maths.)
    """
    pi = pairs.i
    pj = pairs.j
    S = pairs.shift
    best = _INF
    bp = -1
    for q in range(pairs.ptr[k], pairs.ptr[k + 1]):
        p = pairs.idx[q]
        ri = sph[pi[p]]
        rj = sph[pj[p]]
        ti = s - ri.t0
        tj = s - rj.t0
        dx = (rj.x0[0] + rj.w[0] * tj) - (ri.x0[0] + ri.w[0] * ti) + S[p, 0]
        dy = (rj.x0[1] + rj.w[1] * tj) - (ri.x0[1] + ri.w[1] * ti) + S[p, 1]
        dz = (rj.x0[2] + rj.w[2] * tj) - (ri.x0[2] + ri.w[2] * ti) + S[p, 2]
        wx = rj.w[0] - ri.w[0]
        wy = rj.w[1] - ri.w[1]
        wz = rj.w[2] - ri.w[2]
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
def _schedule(ev, sph, pairs, k, s, T, step):
    """Predict the next event of mobile sphere ``k`` (the tree is not updated)."""
    ev.time[k], ev.pair[k] = _sphere_next(sph, pairs, k, s, T, step.contact, step.delta)


@njit(cache=True)
def _tree_build(ev):
    P = ev.time.shape[0]
    evt = ev.time
    tree = ev.tree
    for k in range(P):
        tree[P + k] = k
    for node in range(P - 1, 0, -1):
        a = tree[2 * node]
        b = tree[2 * node + 1]
        tree[node] = a if evt[a] <= evt[b] else b


@njit(cache=True)
def _tree_update(ev, k):
    P = ev.time.shape[0]
    evt = ev.time
    tree = ev.tree
    node = (P + k) >> 1
    while node >= 1:
        a = tree[2 * node]
        b = tree[2 * node + 1]
        tree[node] = a if evt[a] <= evt[b] else b
        node >>= 1


@njit(cache=True)
def _schedule_all(ev, sph, pairs, s, T, step):
    """Predict every mobile sphere's next event and rebuild the tree."""
    for q in range(sph.shape[0]):
        if sph[q].im > 0.0:
            _schedule(ev, sph, pairs, q, s, T, step)
        else:
            ev.time[q] = _INF
            ev.pair[q] = -1
    _tree_build(ev)


@njit(cache=True)
def _log_append(tally, t, i, j, kind):
    n = tally.n_log[0]
    if n < tally.log_time.shape[0]:
        tally.log_time[n] = t
        tally.log_ij[n, 0] = i
        tally.log_ij[n, 1] = j
        tally.log_ij[n, 2] = kind
    tally.n_log[0] = n + 1
