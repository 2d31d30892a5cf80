"""Old knob names kept as accepted aliases of the names that say what they bound.

One word used to mean several things: ``tol`` the Ewald accuracy of the periodic far
field, ``cg_tol`` the relative residual at which the iterative solves stop, and
``overlap_tol`` both the largest overlap of the *input* positions a solve accepts and
the largest overlap a collision *step* may leave.  The public settings now say which:

=================  ======================  ===========================================
old name           new name                what it bounds
=================  ======================  ===========================================
``tol``            ``ewald_tol``           Ewald accuracy of ``M^inf`` [1/(6 pi mu a)]
``cg_tol``         ``solve_rtol``          relative residual of CG / GMRES
``gmres_tol``      ``solve_rtol``          (the matrix-free solver's own old name)
``overlap_tol``    ``max_input_overlap``   overlap [a] of the input positions accepted
                                           before a solve raises (hydrodynamics)
``overlap_tol``    ``max_step_overlap``    overlap [a] a collision step may leave
                                           (dynamics, ``advance_with_collisions``)
=================  ======================  ===========================================

The old names are accepted wherever the new ones are (keyword arguments, presets,
stored records of runs and sweeps), silently: giving both raises ``TypeError``.
``dataclasses.replace`` of :class:`~ase_fluidbed.hydro.HydroSettings` takes the new
field names only.  Everything the
package writes holds the new names.  This module imports nothing from the package.
"""
from __future__ import annotations

import functools
from collections.abc import Mapping

#: Knobs of the hydrodynamic settings, the calculator, presets, runs and sweeps.
KNOB_ALIASES = {"tol": "ewald_tol", "cg_tol": "solve_rtol", "overlap_tol": "max_input_overlap"}
#: The collision step's bound (:class:`~ase_fluidbed.EffectiveStokesDynamics`,
#: :func:`~ase_fluidbed.collisions.advance_with_collisions`).
STEP_ALIASES = {"overlap_tol": "max_step_overlap"}
#: :class:`~ase_fluidbed.hydro.MatrixFreeSolver` and
#: :func:`~ase_fluidbed.hydro.matrix_free_terminal_velocities`.
MATRIX_FREE_ALIASES = {"tol": "ewald_tol", "gmres_tol": "solve_rtol",
                       "overlap_tol": "max_input_overlap"}


def rename_aliases(kwargs, aliases, owner):
    """``kwargs`` with every old name of ``aliases`` replaced by its new name.

    Parameters
    ----------
    kwargs : Mapping
        Keyword arguments as given.
    aliases : Mapping
        Old name -> new name.
    owner : str
        Who takes the arguments (named in the error).

    Returns
    -------
    dict
        A new dict; the values are untouched, the order of the other keys kept.

    Raises
    ------
    TypeError
        When an old name and its new name are both given.
    """
    out = dict(kwargs)
    for old, new in aliases.items():
        if old in out:
            if new in out:
                raise TypeError(f"{owner} got both {new!r} and {old!r} (an accepted alias "
                                f"of {new!r}); give one of them (dataclasses.replace "
                                f"takes only {new!r})")
            out[new] = out.pop(old)
    return out


def normalize_names(record, aliases):
    """A stored record's keys under today's names (for comparisons, never raising).

    Old names become new ones; a record holding both keeps the new one when they agree
    and both when they do not (so that it compares unequal to any current setting).
    Values are untouched; anything but a Mapping is returned as it is.
    """
    if not isinstance(record, Mapping):
        return record
    out = dict(record)
    for old, new in aliases.items():
        if old in out:
            if new not in out:
                out[new] = out.pop(old)
            elif out[new] == out[old]:
                del out[old]
    return out


def normalize_settings(settings, aliases=KNOB_ALIASES):
    """A run's settings (a dict with a ``knobs`` dict) with the knob names normalised.

    For comparing stored records of runs and sweeps (``run.json``, checkpoints,
    ``summary.json``) with today's settings: records written before the renaming hold
    ``tol``, ``cg_tol`` (:data:`KNOB_ALIASES`).
    """
    if not isinstance(settings, Mapping):
        return settings
    out = dict(settings)
    if isinstance(out.get("knobs"), Mapping):
        out["knobs"] = normalize_names(out["knobs"], aliases)
    return out


def accepts_aliases(aliases, owner=None):
    """Decorator: the function (or method) also takes the old keyword names of ``aliases``.

    ``owner`` names it in the ``TypeError`` of old and new given together (default: its
    qualified name, ``Class`` for ``Class.__init__``).
    """
    def decorate(f):
        name = owner or f.__qualname__.removesuffix(".__init__")

        @functools.wraps(f)
        def wrapper(*args, **kwargs):
            if kwargs:
                kwargs = rename_aliases(kwargs, aliases, name)
            return f(*args, **kwargs)

        wrapper.aliases = dict(aliases)
        return wrapper
    return decorate


def dataclass_aliases(aliases):
    """Class decorator for a dataclass: old field names accepted by its constructor.

    The constructor takes the old keyword names of ``aliases``; read-only properties keep
    the old attribute names readable.  ``dataclasses.replace`` takes the field names
    only: it passes every field, so an old name given to it arrives together with the
    new one and is refused with a ``TypeError`` that names the field.  Apply it above
    ``@dataclass``.
    """
    def decorate(cls):
        init = cls.__init__
        owner = cls.__name__

        @functools.wraps(init)
        def __init__(self, *args, **kwargs):
            if kwargs:
                kwargs = rename_aliases(kwargs, aliases, owner)
            init(self, *args, **kwargs)

        cls.__init__ = __init__
        for old, new in aliases.items():
            setattr(cls, old, property(lambda self, _new=new: getattr(self, _new),
                                       doc=f"Accepted alias of ``{new}`` (read-only)."))
        cls.aliases = dict(aliases)
        return cls
    return decorate


class AliasedMapping(Mapping):
    """A read-only mapping under new names that also answers lookups by old names.

    Iteration, ``len``, ``dict(m)`` and equality see the new names only (what records
    hold); ``m[old]`` and ``m.get(old)`` read the new entry.
    """

    __slots__ = ("_data", "_aliases")

    def __init__(self, data, aliases):
        self._data = dict(data)
        self._aliases = dict(aliases)

    def __getitem__(self, key):
        if key not in self._data and key in self._aliases:
            key = self._aliases[key]
        return self._data[key]

    def __iter__(self):
        return iter(self._data)

    def __len__(self):
        return len(self._data)

    def __repr__(self):
        return f"{type(self).__name__}({self._data!r})"

    def __reduce__(self):
        return type(self), (self._data, self._aliases)
