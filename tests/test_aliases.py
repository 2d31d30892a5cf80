"""The alias machinery (ase_fluidbed.aliases): old knob names accepted, records normalised."""
import ast
import dataclasses
import pickle
from pathlib import Path

import pytest

import ase_fluidbed.aliases as aliases_module
from ase_fluidbed.aliases import (KNOB_ALIASES, AliasedMapping, accepts_aliases,
                                  dataclass_aliases, normalize_names, normalize_settings,
                                  rename_aliases)


def test_rename_replaces_old_names_and_refuses_both():
    out = rename_aliases({"tol": 1e-7, "cg_tol": 1e-9, "lub_cutoff": 4.0}, KNOB_ALIASES, "X")
    assert out == {"ewald_tol": 1e-7, "solve_rtol": 1e-9, "lub_cutoff": 4.0}
    given = {"tol": 1.0}
    rename_aliases(given, KNOB_ALIASES, "X")
    assert given == {"tol": 1.0}  # the caller's dict is not modified
    with pytest.raises(TypeError, match=r"Owner got both 'ewald_tol' and 'tol'"):
        rename_aliases({"tol": 1e-7, "ewald_tol": 1e-7}, KNOB_ALIASES, "Owner")


def test_normalize_never_raises_and_keeps_disagreeing_records_unequal():
    assert normalize_names({"tol": 1e-5, "pair_skin": 0.5}, KNOB_ALIASES) == {
        "ewald_tol": 1e-5, "pair_skin": 0.5}
    assert normalize_names({"tol": 1e-5, "ewald_tol": 1e-5}, KNOB_ALIASES) == {"ewald_tol": 1e-5}
    both = normalize_names({"tol": 1e-5, "ewald_tol": 1e-6}, KNOB_ALIASES)
    assert both == {"tol": 1e-5, "ewald_tol": 1e-6}  # never equal to a current setting
    rec = {"dt": 0.5, "knobs": {"cg_tol": 1e-6, "preset": "fast"}}
    assert normalize_settings(rec) == {"dt": 0.5, "knobs": {"solve_rtol": 1e-6, "preset": "fast"}}
    assert rec["knobs"] == {"cg_tol": 1e-6, "preset": "fast"}  # not modified
    assert normalize_settings(None) is None and normalize_settings({"a": 1}) == {"a": 1}


def test_accepts_aliases_decorator():
    @accepts_aliases({"tol": "ewald_tol"})
    def f(x, *, ewald_tol=1.0):
        return x, ewald_tol

    assert f(1, tol=3.0) == f(1, ewald_tol=3.0) == (1, 3.0)
    assert f(2) == (2, 1.0)
    with pytest.raises(TypeError, match="f got both"):
        f(1, tol=3.0, ewald_tol=3.0)
    assert f.__name__ == "f" and f.aliases == {"tol": "ewald_tol"}


def test_dataclass_aliases_construction_and_read_only_attribute():
    @dataclass_aliases({"old": "new"})
    @dataclasses.dataclass(frozen=True)
    class C:
        new: float = 1.0
        other: int = 0

    assert C(old=2.0) == C(new=2.0) and C(old=2.0).old == 2.0
    c = C(new=3.0, other=5)
    # replace passes every field: an old name arrives with the new one, and is refused
    # by name rather than silently dropped
    with pytest.raises(TypeError, match="replace takes only 'new'"):
        dataclasses.replace(c, old=4.0)
    assert dataclasses.replace(c, new=4.0) == C(new=4.0, other=5)
    assert dataclasses.replace(c, other=6) == C(new=3.0, other=6)
    with pytest.raises(TypeError, match="got both"):
        C(old=1.0, new=2.0)
    with pytest.raises(TypeError, match="got both"):
        dataclasses.replace(c, old=1.0, new=2.0)
    with pytest.raises(AttributeError):
        c.old = 1.0
    assert [f.name for f in dataclasses.fields(C)] == ["new", "other"]


def test_aliased_mapping_reads_old_keys_but_lists_new_ones():
    m = AliasedMapping({"ewald_tol": 1e-5, "pair_skin": 0.5}, KNOB_ALIASES)
    assert m["tol"] == m["ewald_tol"] == 1e-5 and m.get("tol") == 1e-5
    assert list(m) == ["ewald_tol", "pair_skin"] and dict(m) == {"ewald_tol": 1e-5,
                                                                 "pair_skin": 0.5}
    assert m == {"ewald_tol": 1e-5, "pair_skin": 0.5}
    with pytest.raises(KeyError):
        m["cg_tol"]  # an alias of a knob the mapping does not hold
    assert pickle.loads(pickle.dumps(m))["tol"] == 1e-5


def test_the_alias_module_is_a_leaf():
    tree = ast.parse(Path(aliases_module.__file__).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.level == 0 and not (node.module or "").startswith("ase_fluidbed")
        if isinstance(node, ast.Import):
            assert not any(a.name.startswith("ase_fluidbed") for a in node.names)
