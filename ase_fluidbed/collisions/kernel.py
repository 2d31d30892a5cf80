"""One collision step as a composition of its stages (scheme of :mod:`ase_fluidbed.collisions`).

:func:`_step_kernel` = :func:`_setup` (chords, step constants) -> candidate pairs ->
:func:`_initial_resolve` (contact networks at ``t = 0``) -> :func:`_event_loop` (times of
impact; each event by :func:`_process_event`) -> :func:`_hold_at_end` (chattering limit
of resting contacts) -> :func:`_output` -> the overlap projection.

Numba caches each module's kernels on their own: after editing one of this package's
modules, delete ``__pycache__/*.nbi``/``*.nbc`` of the package, as numba does not see
that a cached caller inlined an edited callee (installs replace every file at once).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .contact import (_approach, _constrain_chords, _contact, _exchange, _pair_geom,
                      _resolvable, _touch_eps, _unit_normal)
from .events import (EVENT_CONSTRAINT, EVENT_EXCHANGE, EVENT_HELD, EVENT_NETWORK, _log_append,
                     _new_events, _schedule, _schedule_all, _tree_update)
from .flight import _anchor, _ff_coeffs, _flight_disp, _rechord
from .neighbours import _chord_valid, _chords_valid, _rebuild
from .networks import _argsort, _clear_changed, _label, _mark, _push
from .overlaps import _MAX_PROJECTION_SWEEPS, _max_overlap, _project_overlaps
from .projection import _gauss_seidel, _resolve
from .state import (Candidates, Instant, Projection, Step, _new_cache, _new_network,
                    _new_spheres, _new_tally)

_INF = np.inf
# contacts closer in time than this fraction of dt (times the largest speed) are
# simultaneous: a pile at St ~ dt otherwise cascades through its force chains in events
# 1e-7 dt apart (smaller values cost up to 40x more events there)
_SIMULTANEITY = 1e-3


@njit(cache=True, inline="always")
def _load_axis(load, vm, vrms, nmob):
    """Unit load direction of the constraint weights: the one given (gravity), else the
    mean ``V`` (summed in ``vm``) when that has a clear direction, else zeros."""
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
    return gax


@njit(cache=True, inline="always")
def _setup(pos, U, V, fixed, cfg):
    """Chords of free flight over the whole step for every mobile sphere; the step's
    constants.  Returns ``(spheres, Step)`` (:data:`~.state.SPHERE` records)."""
    N = pos.shape[0]
    dt = cfg.dt
    stokes = cfg.stokes
    ballistic = math.isinf(stokes)
    sph = _new_spheres(N)
    cd, cu = _ff_coeffs(dt, stokes)
    vm = np.zeros(3)
    vrms = 0.0
    nmob = np.int64(0)
    vmax = 0.0
    for k in range(N):
        r = sph[k]
        for c in range(3):
            r.x0[c] = pos[k, c]
            r.e[c] = pos[k, c]
        if fixed[k]:
            continue
        r.im = 1.0
        nmob += 1
        w2 = 0.0
        u2 = 0.0
        for c in range(3):
            u = U[k, c]
            v = V[k, c]
            r.u[c] = u
            r.v[c] = v
            vm[c] += v
            vrms += v * v
            disp = _flight_disp(u, v, dt, cd, ballistic)
            r.e[c] = pos[k, c] + disp
            r.w[c] = disp / dt
            w2 += r.w[c] ** 2
            u2 += u * u
        vmax = max(vmax, math.sqrt(w2), math.sqrt(u2))
    vwin = 2.0 * _SIMULTANEITY * dt * vmax
    # Velocity approaches below umin are not collisions (holds leave <= umin / 10): a
    # cascade fed by round-off would otherwise run through a whole pile every step.
    vscale = vmax
    for k in range(N):
        if sph[k].im > 0.0:
            vscale = max(vscale, math.sqrt(V[k, 0] ** 2 + V[k, 1] ** 2 + V[k, 2] ** 2))
    gax = _load_axis(cfg.load, vm, vrms, nmob)
    flat = gax[0] == 0.0 and gax[1] == 0.0 and gax[2] == 0.0
    C = cfg.contact
    step = Step(dt, stokes, C, 0.125 * cfg.overlap_tol, vwin, 1e-8 * vscale, vmax,
                math.log(100.0) / C, flat, gax, ballistic)
    return sph, step


@njit(cache=True, inline="always")
def _rebuild_step(sph, fixed, cfg, step, solve):
    """New candidate pairs (nothing held) and their solve cache."""
    pairs = _rebuild(sph, fixed, cfg.lengths, cfg.periodic, step.contact)
    return pairs, _new_cache(pairs.i.shape[0], solve)


@njit(cache=True, inline="always")
def _initial_resolve(sph, pairs, cache, net, step, seeds, tally):
    """All contacts present at ``t = 0``, bottom of the pile first; returns the number
    of seeds (the mobile spheres, in ``seeds`` by height).

    Heights come from the networks' own geometry (labels rooted at each network's
    lowest-indexed sphere), not from the unwrapped coordinates: the order of the solve,
    and so its outcome, must not depend on which periodic image a sphere's coordinates
    name.
    """
    N = sph.shape[0]
    for k in range(N):
        if sph[k].im == 0.0:
            net.height[k] = -_INF
    nseed = np.int64(0)
    for k in range(N):
        if sph[k].im > 0.0:
            seeds[nseed] = k
            nseed += 1
    _label(sph, pairs, cache, net, step, 0.0, step.dt, seeds, nseed)
    hstart = np.empty(nseed)
    for r in range(nseed):
        hstart[r] = net.height[seeds[r]]
    ordk = _argsort(hstart)
    byidx = seeds[:nseed].copy()
    for r in range(nseed):
        seeds[r] = byidx[ordk[r]]
    # same solve id as the labels above: _resolve's own labelling finds them done
    _resolve(sph, pairs, cache, net, step, 0.0, seeds, nseed, np.bool_(False), tally)
    _clear_changed(net)
    return nseed


@njit(cache=True, inline="always")
def _in_network(sph, pairs, step, p, s, T):
    """Whether a third sphere touches one of the spheres of pair ``p`` at time ``s``."""
    for x in (pairs.i[p], pairs.j[p]):
        if sph[x].im == 0.0:
            continue
        for q in range(pairs.ptr[x], pairs.ptr[x + 1]):
            p2 = pairs.idx[q]
            if p2 == p:
                continue
            ex, ey, ez, _, _, _ = _pair_geom(sph, pairs, p2, s)
            if (math.sqrt(ex * ex + ey * ey + ez * ez) - step.contact
                    <= _touch_eps(sph, pairs.i[p2], pairs.j[p2], T, step)):
                return True
    return False


@njit(cache=True, inline="always")
def _pair_event(sph, pairs, net, step, record, p, s, tally):
    """An isolated pair at contact: exchange (or its chattering limit), then keep the new
    chords from approaching (``V`` may still press the pair together)."""
    i = pairs.i[p]
    j = pairs.j[p]
    T = step.dt - s
    stokes = step.stokes
    dx, dy, dz, wx, wy, wz = _pair_geom(sph, pairs, p, s)
    nx, ny, nz, dist = _unit_normal(dx, dy, dz)
    kind = np.int64(EVENT_CONSTRAINT)
    g = _approach(sph, i, j, nx, ny, nz, False)
    if stokes > 0.0 and g > 0.0:
        cdT, _ = _ff_coeffs(T, stokes)
        elastic = not pairs.held[p] and _resolvable(sph, i, j, nx, ny, nz, g, T, cdT,
                                                    step.ballistic)
        if not elastic:
            pairs.held[p] = True
        _exchange(sph, i, j, nx, ny, nz, g, elastic)
        if elastic:
            tally.collisions[0] += 1
            kind = np.int64(EVENT_EXCHANGE)
        else:
            tally.held[0] += 1
            kind = np.int64(EVENT_HELD)
        for y in (i, j):
            if sph[y].im > 0.0:
                _rechord(sph, y, T, stokes)
                _mark(net, y)
    if record:
        _log_append(tally, s, i, j, kind)
    # A new chord is only drawn after an exchange, so earlier constraints stay in force
    # otherwise.
    if _constrain_chords(sph, i, j, nx, ny, nz, max(dist - step.contact, 0.0) / T, T):
        pairs.held[p] = True
        tally.constraints[0] += 1


@njit(cache=True, inline="always")
def _process_event(sph, pairs, cache, net, step, record, p, s, seeds, tally):
    """Contact of pair ``p`` at time ``s``; returns whether its network was resolved.

    A pair inside a contact network passes its momentum on and is held by its
    neighbours: the network around it is resolved now (pairwise, the same would take a
    Gauss-Seidel chain of events at this instant).  The local solve writes its seeds
    into ``seeds[:2]``, which the end-of-step holds read again (an order kept for
    reproducibility).
    """
    i = pairs.i[p]
    j = pairs.j[p]
    _anchor(sph, i, s, step.stokes)
    _anchor(sph, j, s, step.stokes)
    crowded = _in_network(sph, pairs, step, p, s, step.dt - s)
    if crowded:
        if record:
            _log_append(tally, s, i, j, np.int64(EVENT_NETWORK))
        cache.solve[0] += 1
        seeds[0] = i
        seeds[1] = j
        _resolve(sph, pairs, cache, net, step, s, seeds, np.int64(2), np.bool_(True), tally)
    else:
        _pair_event(sph, pairs, net, step, record, p, s, tally)
    for x in (i, j):
        if sph[x].im > 0.0:
            _mark(net, x)
    return crowded


@njit(cache=True, inline="always")
def _reschedule(ev, sph, pairs, net, step, s):
    """New events for the changed spheres and for every neighbour whose event was with one."""
    T = step.dt - s
    n = net.n_changed[0]
    for r in range(n):
        x = net.changed_list[r]
        _schedule(ev, sph, pairs, x, s, T, step)
        _tree_update(ev, x)
    for r in range(n):
        x = net.changed_list[r]
        for q in range(pairs.ptr[x], pairs.ptr[x + 1]):
            p2 = pairs.idx[q]
            o = pairs.j[p2] if pairs.i[p2] == x else pairs.i[p2]
            if net.changed[o] or sph[o].im == 0.0:
                continue
            po = ev.pair[o]
            if po >= 0 and (net.changed[pairs.i[po]] or net.changed[pairs.j[po]]):
                _schedule(ev, sph, pairs, o, s, T, step)
                _tree_update(ev, o)


@njit(cache=True, inline="always")
def _event_loop(sph, fixed, cfg, step, pairs, cache, net, seeds, tally):
    """Process the earliest time of impact until ``dt`` or the event cap.

    Returns ``(pairs, cache, n_events, capped, n_resolves, n_rebuilds)`` (the pairs and
    their cache are rebuilt when a chord leaves the candidate list's reach).
    """
    ev = _new_events(sph.shape[0])
    _schedule_all(ev, sph, pairs, 0.0, step.dt, step)
    n_events = 0
    n_resolves = 0
    n_rebuilds = 0
    capped = False
    while True:
        k = ev.tree[1]
        s = ev.time[k]
        if not s < step.dt:
            break
        if n_events >= cfg.max_events:
            capped = True
            break
        n_events += 1
        if _process_event(sph, pairs, cache, net, step, cfg.record, ev.pair[k], s, seeds,
                          tally):
            n_resolves += 1
        if not _chords_valid(sph, pairs, net.changed_list, net.n_changed[0]):
            _clear_changed(net)
            for q in range(sph.shape[0]):
                _anchor(sph, q, s, step.stokes)
            pairs, cache = _rebuild_step(sph, fixed, cfg, step, cache.solve)
            n_rebuilds += 1
            _schedule_all(ev, sph, pairs, s, step.dt - s, step)
            continue
        _reschedule(ev, sph, pairs, net, step, s)
        _clear_changed(net)
    return pairs, cache, n_events, capped, n_resolves, n_rebuilds


@njit(cache=True, inline="always")
def _hold_at_end(sph, pairs, cache, net, step, seeds, nseed, tally):
    """Touching pairs whose ``U`` still presses them together and whose bounce the next
    step could not resolve either are held (chattering limit), so that a resting bed
    reports ``U ~ 0`` rather than the ``V`` it is pressed with."""
    dt = step.dt
    qh = np.int64(0)
    qt = np.int64(0)
    for r in range(nseed):
        qt = _push(net, qt, seeds[r])
    cdH, _ = _ff_coeffs(dt, step.stokes)
    cache.solve[0] += 1
    # A pair held at some time of the step stays held at its end even if it has slid
    # apart since: its U relaxed towards V against a support that free flight leaves
    # out, and must not arrive at the next contact as a spurious impact.
    for p in range(pairs.i.shape[0]):
        if pairs.held[p]:
            _contact(sph, pairs, cache, step, p, dt, 0.0)
            cache.touching[p] = True
    _label(sph, pairs, cache, net, step, dt, 0.0, seeds, nseed)
    _gauss_seidel(sph, pairs, cache, net, step, Instant(dt, 0.0, 0.0),
                  Projection(0.1 * step.umin, False, dt, cdH), qh, qt, tally)
    for r in range(net.n_changed[0]):
        net.u_changed[net.changed_list[r]] = False
    _clear_changed(net)


@njit(cache=True, inline="always")
def _output(sph, step):
    """End positions (the chord ends) and velocities ``(N, 3)``."""
    N = sph.shape[0]
    Xout = np.empty((N, 3))
    Uout = np.zeros((N, 3))
    for k in range(N):
        for c in range(3):
            Xout[k, c] = sph[k].e[c]
        if sph[k].im == 0.0:
            continue
        r = sph[k]
        if step.stokes > 0.0:
            for c in range(3):
                Uout[k, c] = r.u[c]
        else:
            # Overdamped: U is the velocity the sphere moved with — V where nothing held
            # it (kept bitwise), the constrained chord velocity where contacts did.
            held = False
            for c in range(3):
                if abs(r.w[c] - r.v[c]) > 1e-12 * (abs(r.v[c]) + step.vmax):
                    held = True
            for c in range(3):
                Uout[k, c] = r.w[c] if held else r.v[c]
    return Xout, Uout


@njit(cache=True)
def _step_kernel(pos, U, V, fixed, cfg):
    """One step of :func:`~.api.advance_with_collisions` on validated arrays (``cfg``: a
    :class:`~.state.StepConfig`).  Returns positions, velocities, counters, max overlap,
    capped, projected and the event log."""
    N = pos.shape[0]
    sph, step = _setup(pos, U, V, fixed, cfg)
    tally = _new_tally(4 * cfg.max_events + 64 * N + 1024 if cfg.record else 0)
    solve = np.ones(1, np.int64)
    pairs, cache = _rebuild_step(sph, fixed, cfg, step, solve)
    net = _new_network(N)
    seeds = np.empty(N, np.int64)
    nseed = _initial_resolve(sph, pairs, cache, net, step, seeds, tally)
    n_rebuilds = 0
    for k in range(N):
        if sph[k].im > 0.0 and not _chord_valid(sph, pairs, k):
            pairs, cache = _rebuild_step(sph, fixed, cfg, step, solve)
            n_rebuilds += 1
            break
    pairs, cache, n_events, capped, n_resolves, n_rb = _event_loop(sph, fixed, cfg, step,
                                                                   pairs, cache, net, seeds,
                                                                   tally)
    for k in range(N):
        _anchor(sph, k, step.dt, step.stokes)
    if step.stokes > 0.0 and not capped:
        _hold_at_end(sph, pairs, cache, net, step, seeds, nseed, tally)
    Xout, Uout = _output(sph, step)
    C = step.contact
    tol = cfg.overlap_tol
    max_ov = _max_overlap(Xout, pairs.i, pairs.j, pairs.shift, C)
    projected = False
    if max_ov > tol or (capped and max_ov > 0.5 * tol):
        projected = True
        wgt = np.empty(N)
        for k in range(N):
            wgt[k] = sph[k].im
        max_ov, _ = _project_overlaps(Xout, wgt, fixed, cfg.lengths, cfg.periodic, C, tol,
                                      _MAX_PROJECTION_SWEEPS,
                                      Candidates(pairs.i, pairs.j, pairs.shift, pairs.built_at,
                                                 pairs.skin))
    counters = np.array([tally.collisions[0], n_events, tally.constraints[0],
                         1 + n_resolves, n_rebuilds + n_rb, tally.held[0]], np.int64)
    nlog = min(tally.n_log[0], tally.log_time.shape[0])
    return (Xout, Uout, counters, max_ov, capped, projected, tally.log_time[:nlog].copy(),
            tally.log_ij[:nlog].copy())
