"""io.records: JSON sanitizing, atomic writes and the table round trip."""
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from ase_fluidbed.io.records import (atomic_write_text, jsonable, read_table, rows_to_table,
                                     write_json_atomic, write_table)


def test_jsonable_converts_numpy_and_drops_non_finite():
    obj = {1: np.float32(0.5), "a": np.arange(3), "b": [np.nan, np.inf, 2.0],
           "p": Path("x") / "y", "n": np.int64(7), "t": (True, None), "o": object}
    out = jsonable(obj)
    assert out == {"1": 0.5, "a": [0, 1, 2], "b": [None, None, 2.0],
                   "p": os.path.join("x", "y"), "n": 7, "t": [True, None],
                   "o": repr(object)}
    json.dumps(out, allow_nan=False)          # strict JSON


def test_atomic_write_leaves_the_old_file_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "f.json"
    write_json_atomic(path, {"v": 1})
    assert json.loads(path.read_text()) == {"v": 1}

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write_text(path, "half")
    assert json.loads(path.read_text()) == {"v": 1}


def test_table_round_trip_with_leading_columns(tmp_path):
    rows = [{"flow": 0.3, "z": "a", "phase": "1", "settings": {"run": {"dt": 0.5}},
             "lst": [1, 2]},
            {"flow": 0.4, "z": "b", "extra": math.nan}]
    write_table(rows, tmp_path / "t.csv", leading=("phase", "flow"))
    head = (tmp_path / "t.csv").read_text().splitlines()[0].split(",")
    assert head[:2] == ["phase", "flow"] and head[-1] == "settings.run.dt"
    t = read_table(tmp_path / "t.csv")
    np.testing.assert_array_equal(t["flow"], [0.3, 0.4])
    assert t["phase"][0] == "1" and t["phase"][1] is None   # text column stays text
    assert np.isnan(t["extra"]).all() and np.isnan(t["settings.run.dt"][1])
    assert t["lst"][0] == "[1, 2]"
    same = rows_to_table(rows, leading=("phase", "flow"))
    assert list(same) == list(t)
