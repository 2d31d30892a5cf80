"""A pair at contact: its geometry, and the exchange and reflection of Appendix A.

Elastic, frictionless, equal hard spheres; fixed spheres are infinitely heavy (inverse
mass ``im = 0``).  ``n`` is the unit vector from ``i`` to ``j``, a pair approaches when
``g = n.(U_i - U_j) > 0``.
"""
from __future__ import annotations

import math

from numba import njit

from .flight import _flight_disp


@njit(cache=True)
def _pair_geom(sph, pairs, p, s):
    """Separation ``d = x_j - x_i + shift`` of pair ``p`` at time ``s``, and ``w_j - w_i``."""
    ri = sph[pairs.i[p]]
    rj = sph[pairs.j[p]]
    S = pairs.shift
    ti = s - ri.t0
    tj = s - rj.t0
    dx = (rj.x0[0] + rj.w[0] * tj) - (ri.x0[0] + ri.w[0] * ti) + S[p, 0]
    dy = (rj.x0[1] + rj.w[1] * tj) - (ri.x0[1] + ri.w[1] * ti) + S[p, 1]
    dz = (rj.x0[2] + rj.w[2] * tj) - (ri.x0[2] + ri.w[2] * ti) + S[p, 2]
    wx = rj.w[0] - ri.w[0]
    wy = rj.w[1] - ri.w[1]
    wz = rj.w[2] - ri.w[2]
    return dx, dy, dz, wx, wy, wz


@njit(cache=True)
def _unit_normal(dx, dy, dz):
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    if dist == 0.0:
        # coincident centres (only from broken input): any direction separates them
        return 1.0, 0.0, 0.0, 0.0
    return dx / dist, dy / dist, dz / dist, dist


@njit(cache=True, inline="always")
def _approach(sph, i, j, nx, ny, nz, chords):
    """``n.(q_i - q_j)`` for the chords ``q = w`` (``chords``) or the velocities ``q = u``."""
    qi = sph[i].w if chords else sph[i].u
    qj = sph[j].w if chords else sph[j].u
    return nx * (qi[0] - qj[0]) + ny * (qi[1] - qj[1]) + nz * (qi[2] - qj[2])


@njit(cache=True)
def _touch_eps(sph, i, j, T, step):
    """Largest gap [a] at which pair (i, j) counts as touching in a network solve.

    Collisions less than ``_SIMULTANEITY * dt`` apart are simultaneous (``step.vwin`` is
    ``2 _SIMULTANEITY dt`` times the largest speed): a pile at ``St ~ dt`` otherwise
    cascades through its force chains in events ``1e-7 dt`` apart.
    """
    eps = 1e-10 * step.contact + step.vwin
    if step.stokes == 0.0:
        # Overdamped: contacts only constrain, so every pair the chords could close
        # (lengths doubled, as the solve redirects chords) is solved as a speculative
        # contact rather than one event at a time; the linearised constraint keeps it
        # from overlapping.  With St > 0 this would pre-empt true collisions, which must
        # happen at their time of impact.
        wi = sph[i].w
        wj = sph[j].w
        li = math.sqrt(wi[0] ** 2 + wi[1] ** 2 + wi[2] ** 2)
        lj = math.sqrt(wj[0] ** 2 + wj[1] ** 2 + wj[2] ** 2)
        eps += 2.0 * (li + lj) * T
    return eps


@njit(cache=True, inline="always")
def _contact(sph, pairs, cache, step, p, s, T):
    """``(touching, nx, ny, nz, gap)`` of pair ``p`` at time ``s``, cached per solve.

    A stale entry is recomputed and its impulses restart at 0 (each solve accumulates
    its own).
    """
    if cache.stamp[p] != cache.solve[0]:
        cache.impulse_u[p] = 0.0
        cache.impulse_w[p] = 0.0
        i = pairs.i[p]
        j = pairs.j[p]
        dx, dy, dz, wx, wy, wz = _pair_geom(sph, pairs, p, s)
        nx, ny, nz, dist = _unit_normal(dx, dy, dz)
        C = step.contact
        cache.normal[p, 0] = nx
        cache.normal[p, 1] = ny
        cache.normal[p, 2] = nz
        cache.gap[p] = dist - C
        cache.touching[p] = dist - C <= _touch_eps(sph, i, j, T, step)
        cache.stamp[p] = cache.solve[0]
    return (cache.touching[p], cache.normal[p, 0], cache.normal[p, 1], cache.normal[p, 2],
            cache.gap[p])


@njit(cache=True)
def _resolvable(sph, i, j, nx, ny, nz, g, T, cd, ballistic):
    """Whether an elastic bounce of the approaching pair is still apart after ``T``.

    Free flight (``V`` frozen) from the exchanged velocities; when it brings the pair
    back into contact within ``T`` the bounce, and the infinitely many ever smaller ones
    that follow (the sphere "chatters" on its support while ``V`` presses it down), are
    not resolved by the step.
    """
    ri = sph[i]
    rj = sph[j]
    J = 2.0 * g / (ri.im + rj.im)
    sep = 0.0
    for c in range(3):
        nc = nx if c == 0 else (ny if c == 1 else nz)
        ui = ri.u[c] - ri.im * J * nc
        uj = rj.u[c] + rj.im * J * nc
        di = _flight_disp(ui, ri.v[c], T, cd, ballistic)
        dj = _flight_disp(uj, rj.v[c], T, cd, ballistic)
        sep += nc * (dj - di)
    return sep > 0.0


@njit(cache=True)
def _exchange(sph, i, j, nx, ny, nz, g, elastic):
    """Momentum exchange at contact of a pair approaching at ``g = n.(U_i - U_j) > 0``.

    Elastic (Appendix A): impulse ``J = 2 g / (1/m_i + 1/m_j)`` — for equal masses the
    normal components are exchanged, off a fixed (infinitely heavy) sphere the normal
    component is reflected.  Otherwise the chattering limit ``J = g / (1/m_i + 1/m_j)``:
    the normal relative velocity is removed.  Both spheres must be anchored.
    """
    ri = sph[i]
    rj = sph[j]
    J = (2.0 if elastic else 1.0) * g / (ri.im + rj.im)
    ri.u[0] -= ri.im * J * nx
    ri.u[1] -= ri.im * J * ny
    ri.u[2] -= ri.im * J * nz
    rj.u[0] += rj.im * J * nx
    rj.u[1] += rj.im * J * ny
    rj.u[2] += rj.im * J * nz


@njit(cache=True)
def _constrain_chords(sph, i, j, nx, ny, nz, bound, T):
    """Remove the chords' approach ``n.(w_i - w_j)`` beyond ``bound`` (frictionless).

    The normal correction is shared by the inverse masses and the chord ends follow.
    Both spheres must be anchored.  Returns whether anything changed.
    """
    v = _approach(sph, i, j, nx, ny, nz, True) - bound
    if not v > 0.0:
        return False
    ri = sph[i]
    rj = sph[j]
    wi = ri.im
    wj = rj.im
    dl = v / (wi + wj)
    for c in range(3):
        nc = nx if c == 0 else (ny if c == 1 else nz)
        if wi > 0.0:
            ri.w[c] -= wi * dl * nc
            ri.e[c] = ri.x0[c] + ri.w[c] * T
        if wj > 0.0:
            rj.w[c] += wj * dl * nc
            rj.e[c] = rj.x0[c] + rj.w[c] * T
    return True
