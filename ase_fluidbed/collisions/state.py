"""The state of one collision step, as named structures the numba kernels compile.

The spheres are a structured array of :data:`SPHERE` records (``sph[k].u``).  The work
structures that go with them through every kernel (:class:`Pairs`, :class:`PairCache`,
:class:`Network`, :class:`Tally`, and :class:`~.events.EventQueue`) are numba
*structrefs*: one reference-counted object each, so a call passes one reference where a
tuple of fifteen arrays costs fifteen reference-count updates on the way in and out (most
of a step's time, measured).  The small constant ones (:class:`StepConfig`,
:class:`Step`, :class:`Instant`, :class:`Projection`, :class:`Candidates`) are
:class:`typing.NamedTuple` records of scalars.  Either way the kernels read ``net.height``,
not ``ws[7]``.  What a kernel changes in place is an array; scalars that change during a
step are 1-element arrays (``cache.solve``, ``net.n_changed``).

Units are reduced (:mod:`ase_fluidbed.units`): lengths in ``a``, velocities in ``U0``,
times in ``a/U0``.  ``N`` is the number of spheres, ``K`` the number of candidate pairs.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.experimental import structref


class StepConfig(NamedTuple):
    """Validated arguments of one step (built by :func:`~.api.advance_with_collisions`)."""

    lengths: np.ndarray
    """(3,) periodic lengths [a] (ones in free space)."""
    periodic: bool
    dt: float
    """time step [a/U0]"""
    stokes: float
    """effective Stokes number St [a/U0] (0: overdamped, inf: ballistic)"""
    contact: float
    """contact distance of the centres [a]"""
    overlap_tol: float
    """largest overlap allowed after the step [a] (``max_step_overlap`` of
    :func:`~.api.advance_with_collisions`)"""
    max_events: int
    record: bool
    load: np.ndarray
    """(3,) load direction (zeros: take the mean V)"""


class Step(NamedTuple):
    """Constants of one step, derived from the inputs by :func:`~.kernel._setup`."""

    dt: float
    stokes: float
    contact: float
    """contact distance ``C`` [a]"""
    delta: float
    """overlap a contact may leave, ``overlap_tol / 8`` [a]"""
    vwin: float
    """gap [a] closed within the simultaneity window by the fastest sphere"""
    umin: float
    """velocity approaches below this are round-off, not collisions [U0]"""
    vmax: float
    """largest chord or sphere speed at the start [U0]"""
    kappa: float
    """decay of the constraint weights along the load, ``ln(100) / C`` [1/a]"""
    flat: bool
    """no load direction: supported networks keep equal weights"""
    load: np.ndarray
    """(3,) unit load direction (zeros when ``flat``)"""
    ballistic: bool
    """``St = inf``"""


SPHERE = np.dtype([("x0", np.float64, 3), ("w", np.float64, 3), ("e", np.float64, 3),
                   ("u", np.float64, 3), ("v", np.float64, 3), ("t0", np.float64),
                   ("im", np.float64)])
"""Layout of one sphere's state in a step (a record; the spheres are an ``(N,)`` array).

Each mobile sphere moves on a straight chord, anchored at ``x0`` at time ``t0`` and
ending at ``e`` at ``dt``; ``u`` is its true velocity ``U`` at ``t0``, which relaxes
towards ``v`` by eq. (1).  Fixed spheres have ``im = 0``, zero velocities and ``e = x0``.

==== ===== =====================================================
x0   (3,)  anchor of the chord [a]
w    (3,)  chord velocity [U0]
e    (3,)  end of the chord at dt [a]
u    (3,)  velocity U at t0 [U0]
v    (3,)  terminal velocity V, frozen over the step [U0]
t0         time of the anchor [a/U0]
im         inverse mass: 1 mobile, 0 fixed
==== ===== =====================================================

One record per sphere (not one array per field): kernels reach a sphere's whole state
through one array argument, ``sph[k].x0[c]``, at no reference-counting cost.
"""


class Candidates(NamedTuple):
    """Candidate pairs ``(i < j, image shift)`` built at ``built_at`` within ``C + skin``."""

    i: np.ndarray
    """(K,) int"""
    j: np.ndarray
    """(K,) int"""
    shift: np.ndarray
    """(K, 3) lattice vector with ``d = x_j - x_i + shift`` [a]"""
    built_at: np.ndarray
    """(N, 3) positions the list was built at [a]"""
    skin: float
    """the list holds while no sphere is more than ``skin / 2`` from ``built_at`` [a]"""


class Pairs(structref.StructRefProxy):
    """:class:`Candidates` with the pairs of each mobile sphere and the held flags.

    Attributes
    ----------
    i, j : ndarray of int64, shape (K,)
        The pair ``(i < j)``.
    shift : ndarray, shape (K, 3)
        Lattice vector with ``d = x_j - x_i + shift`` [a].
    built_at : ndarray, shape (N, 3)
        Positions the list was built at [a].
    skin : float
        The list holds while no chord end is more than ``skin / 2`` from ``built_at`` [a].
    ptr : ndarray of int64, shape (N + 1,)
        CSR offsets into ``idx`` of each sphere's pairs (fixed spheres: none).
    idx : ndarray of int64
        Pair indices, sphere by sphere.
    held : ndarray of bool, shape (K,)
        Pair held in contact at some time of the step.
    """


class PairCache(structref.StructRefProxy):
    """Per-pair geometry and impulses of one network solve (see :func:`~.contact._contact`).

    Positions do not change while a network is solved (only velocities do), so a pair's
    geometry is computed once per solve: entries are valid where ``stamp == solve[0]``.

    Attributes
    ----------
    stamp : ndarray of int64, shape (K,)
        Solve that computed the entry.
    normal : ndarray, shape (K, 3)
        Unit vector from ``i`` to ``j``.
    gap : ndarray, shape (K,)
        Distance minus contact [a].
    touching : ndarray of bool, shape (K,)
    solve : ndarray of int64, shape (1,)
        The current solve (shared by the caches of every rebuild of a step).
    impulse_u, impulse_w : ndarray, shape (K,)
        Accumulated normal impulses of the current solve on ``U`` [U0] and on the chords.
    version : ndarray of int64, shape (K,)
        Cascade version of each pair (stale heap entries die).
    heap_key : ndarray, shape (4 K + 64,)
        Cascade heap: time to contact [a/U0] (or minus the approach speed).
    heap_pair, heap_version : ndarray of int64, shape (4 K + 64,)
    """


class Network(structref.StructRefProxy):
    """Work space of the contact-network solves (labels, queues, heaps).

    Attributes
    ----------
    queue : ndarray of int64, shape (N + 1,)
        Circular work queue (a full one must not look empty).
    queued : ndarray of bool, shape (N,)
        In the queue, or in the height heap.
    u_changed : ndarray of bool, shape (N,)
        ``U`` changed: the chord must be redrawn.
    changed : ndarray of bool, shape (N,)
        In ``changed_list``.
    changed_list : ndarray of int64, shape (N,)
        Spheres whose chord or velocity changed in this solve.
    n_changed : ndarray of int64, shape (1,)
        Length of ``changed_list``.
    heap : ndarray of int64, shape (max(N, 1),)
        Spheres in order of height.
    weight : ndarray, shape (N,)
        Constraint weight (inverse mass of the contact constraints).
    height : ndarray, shape (N,)
        Height along the load in the network's own coordinates [a].
    stamp : ndarray of int64, shape (N,)
        Solve that labelled the sphere.
    rel : ndarray, shape (N, 3)
        Position in the network, rebuilt from pair separations [a].
    supported : ndarray of bool, shape (N,)
        The sphere's network touches a fixed sphere.
    members : ndarray of int64, shape (max(N, 1),)
        Breadth-first list of a network.
    visited : ndarray of int64, shape (N,)
        Solve whose support search reached the sphere.
    ref_height : ndarray, shape (1,)
        Reference height of the weights of the last local solve [a].
    orient : ndarray, shape (1,)
        Sign of the heights of the current solve: ``+1`` along the load, ``-1`` for a
        network hanging from its support (spheres carried up to the top of a z-periodic
        cell, against the periodic image of the distributor): heights always grow away
        from the support.
    """


class Instant(NamedTuple):
    """When a network solve happens."""

    s: float
    """time of the solve [a/U0]"""
    T: float
    """time left in the step [a/U0]"""
    cd: float
    """free-flight coefficient over T (:func:`~.flight._ff_coeffs`)"""


class Projection(NamedTuple):
    """What a Gauss-Seidel projection constrains (:func:`~.projection._gauss_seidel`)."""

    thr: float
    """tolerance on the approach [U0]"""
    chords: bool
    """project the chords (else the velocities U)"""
    hold_T: float
    """end of step: time the next step has to resolve a bounce (0 otherwise) [a/U0]"""
    cd_hold: float
    """free-flight coefficient over hold_T"""


class Tally(structref.StructRefProxy):
    """Counters and event log of one step, filled in place.

    Attributes
    ----------
    collisions, constraints, held : ndarray of int64, shape (1,)
        Elastic exchanges, chord constraints, chattering holds.
    log_time : ndarray, shape (cap,)
        Time of each logged event [a/U0] (``cap = 0`` without ``record``).
    log_ij : ndarray of int64, shape (cap, 3)
        ``i``, ``j``, kind of each logged event.
    n_log : ndarray of int64, shape (1,)
        Events logged (may exceed ``cap``; only ``cap`` are stored).
    """


class _StructType(types.StructRef):
    """Numba type of the mutable work structures (fields typed from their values)."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


@structref.register
class _PairsType(_StructType):
    pass


@structref.register
class _PairCacheType(_StructType):
    pass


@structref.register
class _NetworkType(_StructType):
    pass


@structref.register
class _TallyType(_StructType):
    pass


structref.define_proxy(Pairs, _PairsType,
                       ["i", "j", "shift", "built_at", "skin", "ptr", "idx", "held"])
structref.define_proxy(PairCache, _PairCacheType,
                       ["stamp", "normal", "gap", "touching", "solve", "impulse_u", "impulse_w",
                        "version", "heap_key", "heap_pair", "heap_version"])
structref.define_proxy(Network, _NetworkType,
                       ["queue", "queued", "u_changed", "changed", "changed_list", "n_changed",
                        "heap", "weight", "height", "stamp", "rel", "supported", "members",
                        "visited", "ref_height", "orient"])
structref.define_proxy(Tally, _TallyType,
                       ["collisions", "constraints", "held", "log_time", "log_ij", "n_log"])


@njit(cache=True)
def _new_spheres(N):
    return np.zeros(N, SPHERE)


@njit(cache=True)
def _new_cache(K, solve):
    """Per-pair solve cache for ``K`` candidate pairs; ``solve`` is the step's solve id."""
    return PairCache(np.zeros(K, np.int64), np.empty((K, 3)), np.empty(K),
                     np.zeros(K, np.bool_), solve, np.zeros(K), np.zeros(K),
                     np.zeros(K, np.int64), np.empty(4 * K + 64),
                     np.empty(4 * K + 64, np.int64), np.empty(4 * K + 64, np.int64))


@njit(cache=True)
def _new_network(N):
    return Network(np.empty(N + 1, np.int64), np.zeros(N, np.bool_), np.zeros(N, np.bool_),
                   np.zeros(N, np.bool_), np.empty(N, np.int64), np.zeros(1, np.int64),
                   np.empty(max(N, 1), np.int64), np.zeros(N), np.zeros(N),
                   np.zeros(N, np.int64), np.zeros((N, 3)), np.zeros(N, np.bool_),
                   np.empty(max(N, 1), np.int64), np.zeros(N, np.int64), np.zeros(1),
                   np.ones(1))


@njit(cache=True)
def _new_tally(cap):
    return Tally(np.zeros(1, np.int64), np.zeros(1, np.int64), np.zeros(1, np.int64),
                 np.empty(cap), np.empty((cap, 3), np.int64), np.zeros(1, np.int64))
