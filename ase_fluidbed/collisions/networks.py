"""Contact networks: labelling, support, constraint weights and the order along the load.

A network is a set of mobile spheres connected by touching pairs.  Its spheres' positions
are rebuilt from the pair separations (so nothing depends on which periodic image the
unwrapped coordinates name), ordered by height along the load, and a network touching a
fixed sphere is *supported*: its constraint weights fall 100-fold per diameter of depth
(``step.kappa``), so the projections of :mod:`.projection` resolve it bottom-up.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .contact import _contact
from .flight import _anchor

_INF = np.inf


@njit(cache=True, inline="always")
def _mark(net, k):
    """Append ``k`` to the spheres changed by this solve (once)."""
    if not net.changed[k]:
        net.changed[k] = True
        net.changed_list[net.n_changed[0]] = k
        net.n_changed[0] += 1


@njit(cache=True, inline="always")
def _clear_changed(net):
    for r in range(net.n_changed[0]):
        net.changed[net.changed_list[r]] = False
    net.n_changed[0] = 0


@njit(cache=True, inline="always")
def _push(net, qt, k):
    """Append ``k`` to the circular work queue unless already queued; returns the tail."""
    if not net.queued[k]:
        net.queued[k] = True
        net.queue[qt] = k
        qt = (qt + 1) % net.queue.shape[0]
    return qt


@njit(cache=True, inline="always")
def _below(hgt, a, b):
    """Strict total order "a is lower than b" along the load (ties broken by index)."""
    return hgt[a] < hgt[b] or (hgt[a] == hgt[b] and a < b)


@njit(cache=True, inline="always")
def _heap_push(net, n, k):
    """Push ``k`` on the height heap (``net.queued`` marks its members); returns its size."""
    heap = net.heap
    inh = net.queued
    hgt = net.height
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


@njit(cache=True, inline="always")
def _heap_pop(net, n):
    """Lowest sphere of the height heap and the new size."""
    heap = net.heap
    hgt = net.height
    k = heap[0]
    net.queued[k] = False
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


@njit(cache=True, inline="always")
def _sift_down(h, idx, root, end):
    """Restore the max-heap of ``h[idx[:end]]`` below ``root``."""
    while 2 * root + 1 < end:
        child = 2 * root + 1
        if child + 1 < end and h[idx[child]] < h[idx[child + 1]]:
            child += 1
        if h[idx[root]] < h[idx[child]]:
            idx[root], idx[child] = idx[child], idx[root]
            root = child
        else:
            break


@njit(cache=True)
def _argsort(h):
    """Heapsort indices of ``h`` ascending (compiles in a fraction of np.argsort's time)."""
    n = h.shape[0]
    idx = np.arange(n)
    for start in range(n // 2 - 1, -1, -1):
        _sift_down(h, idx, start, n)
    for end in range(n - 1, 0, -1):
        idx[0], idx[end] = idx[end], idx[0]
        _sift_down(h, idx, 0, end)
    return idx


@njit(cache=True, inline="always")
def _height_of(step, net, x, y, z):
    """Height of a point along the load [a], counted away from the support of the
    solve's network (``net.orient``)."""
    g = step.load
    h = -(g[0] * x + g[1] * y + g[2] * z)
    return h if net.orient[0] > 0.0 else -h


@njit(cache=True, inline="always")
def _support_above(step, sg, normal):
    """Whether a fixed sphere at separation ``sg * normal`` from a mobile one lies above
    it along the load (the mobile sphere hangs from it)."""
    g = step.load
    return -(g[0] * normal[0] + g[1] * normal[1] + g[2] * normal[2]) * sg > 0.0


@njit(cache=True, inline="always")
def _seed_weight(step, sup, h, href):
    if sup and not step.flat:
        return math.exp(max(-600.0, min(600.0, step.kappa * (h - href))))
    return 1.0


@njit(cache=True, inline="always")
def _ensure_label(net, cache, step, pi, x, o, p):
    """Label sphere ``o``, reached from the labelled ``x`` through touching pair ``p``.

    Local solves label lazily, only what they reach: network position from the pair's
    separation (image-independent), height along the load, the network's support and the
    constraint weight (see :func:`_label`) relative to the solve's reference height.
    """
    rid = cache.solve[0]
    if net.stamp[o] == rid:
        return
    C = step.contact
    sg = (cache.gap[p] + C) if pi[p] == x else -(cache.gap[p] + C)
    for c in range(3):
        net.rel[o, c] = net.rel[x, c] + sg * cache.normal[p, c]
    net.stamp[o] = rid
    net.supported[o] = net.supported[x]
    if not step.flat:
        net.height[o] = _height_of(step, net, net.rel[o, 0], net.rel[o, 1], net.rel[o, 2])
    else:
        net.height[o] = o
    net.weight[o] = _seed_weight(step, net.supported[o], net.height[o], net.ref_height[0])


@njit(cache=True)
def _label(sph, pairs, cache, net, step, s, T, seeds, nseed):
    """Contact networks around ``seeds`` at time ``s``: weights and heights for the solve.

    Breadth-first over touching pairs.  Positions inside a network are rebuilt from the
    pair separations, so nothing depends on which periodic image the unwrapped
    coordinates name.  A network touching a fixed sphere is *supported*: its constraint
    weights (inverse masses of the contact constraints only) fall 100-fold per diameter
    of depth along the load — projecting with equal weights would have to carry the
    pile's weight down to the fixed spheres by iteration, thousands of Gauss-Seidel
    sweeps for a deep frictionless (near-isostatic) pile, while this resolves it bottom-up
    in a few, in one consistent metric, and a jammed pile ends stopped either way (the
    fixed spheres absorb the momentum).  Unsupported networks keep equal weights, so
    their contact impulses are equal and opposite and conserve momentum exactly.

    Depth is counted away from the support (``net.orient``): a network whose fixed
    contacts lie mostly above it along the load — spheres carried by the flow up to
    the top of a z-periodic cell, against the underside of the distributor's image — is
    ordered the other way up.  Ordered along the load alone, the spheres next to the
    support were the lightest and Gauss-Seidel moved the support's reaction through the
    pile a factor ~100 per diameter at a time: events at one instant until the step's
    event cap (``benchmarks/results/collision_inputs_under_distributor_u0.6_St0.1.npz``).
    """
    rid = cache.solve[0]
    pi = pairs.i
    pj = pairs.j
    C = step.contact
    rel = net.rel
    memb = net.members
    for r in range(nseed):
        k0 = seeds[r]
        if sph[k0].im == 0.0 or net.stamp[k0] == rid:
            continue
        net.stamp[k0] = rid
        memb[0] = k0
        nm = 1
        for c in range(3):
            rel[k0, c] = 0.0
        sup = False
        hang = 0
        h = 0
        while h < nm:
            x = memb[h]
            h += 1
            for q in range(pairs.ptr[x], pairs.ptr[x + 1]):
                p = pairs.idx[q]
                if cache.stamp[p] != rid:
                    _contact(sph, pairs, cache, step, p, s, T)
                if not cache.touching[p]:
                    continue
                o = pj[p] if pi[p] == x else pi[p]
                if sph[o].im == 0.0:
                    sup = True
                    sg = (cache.gap[p] + C) if pi[p] == x else -(cache.gap[p] + C)
                    hang += 1 if _support_above(step, sg, cache.normal[p]) else -1
                    continue
                if net.stamp[o] == rid:
                    continue
                net.stamp[o] = rid
                gap = cache.gap[p]
                sg = (gap + C) if pi[p] == x else -(gap + C)
                rel[o, 0] = rel[x, 0] + sg * cache.normal[p, 0]
                rel[o, 1] = rel[x, 1] + sg * cache.normal[p, 1]
                rel[o, 2] = rel[x, 2] + sg * cache.normal[p, 2]
                memb[nm] = o
                nm += 1
        # heights grow away from the support, whichever side of the network it is on
        net.orient[0] = -1.0 if sup and hang > 0 else 1.0
        htop = -_INF
        for m in range(nm):
            k = memb[m]
            if step.flat:
                net.height[k] = k
            else:
                net.height[k] = _height_of(step, net, rel[k, 0], rel[k, 1], rel[k, 2])
            htop = max(htop, net.height[k])
            net.supported[k] = sup
        for m in range(nm):
            k = memb[m]
            if sup and not step.flat:
                net.weight[k] = math.exp(-min(step.kappa * (htop - net.height[k]), 600.0))
            else:
                net.weight[k] = 1.0
    net.orient[0] = 1.0


@njit(cache=True)
def _find_support(sph, pairs, cache, net, step, s, T, seeds, nseed):
    """Best-first search from the seeds over touching pairs, lowest sphere first along
    the load, for a fixed sphere: stops at the first one it meets — a handful of spheres
    down a pile — and explores a whole network only to prove it free.  The search keys
    live in ``net.height`` meanwhile.  Sets ``net.orient`` to -1 when that fixed sphere
    lies above the sphere touching it (the network hangs from its support), else +1."""
    rid = cache.solve[0]
    n = np.int64(0)
    sup = False
    net.orient[0] = 1.0
    for r in range(nseed):
        k = seeds[r]
        if sph[k].im > 0.0 and net.visited[k] != rid:
            net.visited[k] = rid
            x0 = sph[k].x0
            net.height[k] = _height_of(step, net, x0[0], x0[1], x0[2])
            n = _heap_push(net, n, k)
    while n > 0 and not sup:
        x, n = _heap_pop(net, n)
        for q in range(pairs.ptr[x], pairs.ptr[x + 1]):
            p = pairs.idx[q]
            tch, nx, ny, nz, gap = _contact(sph, pairs, cache, step, p, s, T)
            if not tch:
                continue
            o = pairs.j[p] if pairs.i[p] == x else pairs.i[p]
            if sph[o].im == 0.0:
                sup = True
                sg = (gap + step.contact) if pairs.i[p] == x else -(gap + step.contact)
                if _support_above(step, sg, cache.normal[p]):
                    net.orient[0] = -1.0  # the network hangs from it: heights reversed
                break
            if net.visited[o] != rid:
                net.visited[o] = rid
                _anchor(sph, o, s, step.stokes)
                x0 = sph[o].x0
                net.height[o] = _height_of(step, net, x0[0], x0[1], x0[2])
                n = _heap_push(net, n, o)
    for r in range(n):
        net.queued[net.heap[r]] = False
    return sup


@njit(cache=True)
def _label_local(sph, pairs, cache, net, step, s, T, seeds, nseed):
    """Start the lazy labels of a local solve (:func:`_ensure_label` does the rest).

    The support comes from :func:`_find_support`; the first mobile seed is labelled at
    its own position, the others through it (or on their own when not its neighbours).
    """
    rid = cache.solve[0]
    sup = _find_support(sph, pairs, cache, net, step, s, T, seeds, nseed)
    k0 = seeds[0]
    for r in range(nseed):
        if sph[seeds[r]].im > 0.0:
            k0 = seeds[r]
            break
    for c in range(3):
        net.rel[k0, c] = sph[k0].x0[c]
    net.stamp[k0] = rid
    net.supported[k0] = sup
    net.height[k0] = _height_of(step, net, net.rel[k0, 0], net.rel[k0, 1], net.rel[k0, 2])
    if step.flat:
        net.height[k0] = k0
    net.ref_height[0] = net.height[k0] + 2.0 * step.contact  # weights at most ~1 near the seeds
    net.weight[k0] = _seed_weight(step, sup, net.height[k0], net.ref_height[0])
    for r in range(nseed):
        k = seeds[r]
        if sph[k].im == 0.0 or net.stamp[k] == rid:
            continue
        # through the touching image of the pair (a short cell holds several)
        for q in range(pairs.ptr[k0], pairs.ptr[k0 + 1]):
            p = pairs.idx[q]
            if pairs.i[p] == k or pairs.j[p] == k:
                tch, nx, ny, nz, gap = _contact(sph, pairs, cache, step, p, s, T)
                if tch:
                    _ensure_label(net, cache, step, pairs.i, k0, k, p)
                    break
        if net.stamp[k] != rid:  # not a neighbour of the first seed: a start of its own
            x0 = sph[k].x0
            for c in range(3):
                net.rel[k, c] = x0[c]
            net.stamp[k] = rid
            net.supported[k] = sup
            net.height[k] = k if step.flat else _height_of(step, net, x0[0], x0[1], x0[2])
            net.weight[k] = _seed_weight(step, sup, net.height[k], net.ref_height[0])


@njit(cache=True)
def _push_above(sph, pairs, cache, net, step, at, n, y):
    """Push on the height heap the mobile spheres touching ``y`` from above (they may
    have to yield to it); returns the heap size."""
    rid = cache.solve[0]
    for q in range(pairs.ptr[y], pairs.ptr[y + 1]):
        p = pairs.idx[q]
        o = pairs.j[p] if pairs.i[p] == y else pairs.i[p]
        if sph[o].im == 0.0:
            continue
        if cache.stamp[p] != rid:  # inline stamp test: the call is dear
            _contact(sph, pairs, cache, step, p, at.s, at.T)
        if not cache.touching[p]:
            continue
        if net.stamp[o] != rid:
            _ensure_label(net, cache, step, pairs.i, y, o, p)
        if _below(net.height, y, o):
            n = _heap_push(net, n, o)
    return n
