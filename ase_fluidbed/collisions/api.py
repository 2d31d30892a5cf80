"""Public interface of the collision step: validation, the step, the overlap diagnostic."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..aliases import STEP_ALIASES, accepts_aliases
from .flight import free_flight
from .kernel import _step_kernel
from .neighbours import _build_pairs
from .state import StepConfig

# images per pair the candidate search may have to consider before a step is refused
_MAX_IMAGES = 1000.0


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
        (``0`` if none overlaps); ``<= max_step_overlap`` unless ``projected`` failed.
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


@accepts_aliases(STEP_ALIASES, "advance_with_collisions")
def advance_with_collisions(positions, U, V, fixed, cell, dt, stokes, *, contact=2.0,
                            max_step_overlap=1e-9, max_events=None, record=False,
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
    max_step_overlap : float, optional
        Largest overlap ``contact - distance`` [a] any pair may have after the step;
        ``> 0``.  Guaranteed by the end-of-step projection (``max_overlap <=
        max_step_overlap``); values below the round-off of the coordinates
        (``~1e-15 max|x|``) cannot be met.  Pre-existing overlaps are removed too.
        ``overlap_tol``: accepted alias of ``max_step_overlap``.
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
        length below ``contact``, ``max_step_overlap <= 0``, or steps so long that a sphere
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
    max_step_overlap = float(max_step_overlap)
    if not (np.isfinite(max_step_overlap) and max_step_overlap > 0):
        raise ValueError(f"max_step_overlap (alias overlap_tol) must be a finite length > 0 "
                         f"[a], got {max_step_overlap!r}")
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
    cfg = StepConfig(L, periodic, dt, stokes, contact, max_step_overlap, max_events,
                     bool(record), load)
    Xo, Uo, cnt, max_ov, capped, projected, log_t, log_ij = _step_kernel(X, U, V, fixed, cfg)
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
