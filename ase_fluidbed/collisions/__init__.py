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
   ``max_step_overlap`` (old name ``overlap_tol``, an accepted alias) is pushed apart
   along its line of centres (fixed spheres do not move, ``projected=True``) until no
   overlap exceeds ``max_step_overlap / 2``.  So after every step ``max_overlap <=
   max_step_overlap`` (default ``1e-9 a``; in practice ~``3e-11 a``: contacts are
   resolved to ``max_step_overlap / 8``, the end projection rarely acts).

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
from .api import (CollisionStepResult, advance_with_collisions, as_load_direction,
                  find_overlaps)
from .events import (EVENT_CASCADE, EVENT_CONSTRAINT, EVENT_EXCHANGE, EVENT_HELD,
                     EVENT_NETWORK)
from .flight import free_flight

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
