"""Records of runs on disk: JSON made safe, atomic writes, and the results table.

One place for what every writer of results needs (:mod:`ase_fluidbed.sweep`,
:mod:`ase_fluidbed.report`, :mod:`ase_fluidbed.analysis`):

* :func:`jsonable`: numpy scalars and arrays to Python, non-finite floats to ``None``
  (JSON has no NaN), paths to strings;
* :func:`atomic_write_text` / :func:`write_json_atomic`: a temporary file in the same
  folder, ``fsync``, then ``os.replace`` -- a reader never sees half a file, a crash
  leaves the old one;
* :func:`write_table` / :func:`read_table` / :func:`rows_to_table`: rows of summaries as
  CSV, nested dicts flattened to ``a.b`` columns, lists as JSON, numeric columns read back
  as float arrays (empty cells NaN).
"""
from __future__ import annotations

import csv
import io
import json
import math
import os

import numpy as np

#: Columns read back as text even when every cell looks like a number.
TEXT_COLUMNS = ("phase", "phase_run", "status", "window_method", "components", "error",
                "package_version")


def jsonable(obj):
    """``obj`` with every value JSON can hold: dicts (string keys), lists, str, int,
    float (finite; NaN and inf become None), bool, None; numpy scalars and arrays are
    converted, paths become strings, anything else its ``repr``."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    return repr(obj)


def write_json_atomic(path, obj, indent=1):
    """``json.dumps(jsonable(obj))`` to ``path`` atomically (:func:`atomic_write_text`)."""
    atomic_write_text(path, json.dumps(jsonable(obj), indent=indent, sort_keys=False) + "\n")


def _flatten(row, prefix=""):
    flat = {}
    for k, v in row.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            flat.update(_flatten(v, key + "."))
        elif isinstance(v, (list, tuple)):
            flat[key] = json.dumps(v)
        else:
            flat[key] = v
    return flat


def table_columns(rows, leading=()):
    """Column order: ``leading``, then the other keys sorted, then ``settings.*``."""
    keys = []
    for r in rows:
        for k in _flatten(r):
            if k not in keys:
                keys.append(k)
    core = list(leading)
    extra = sorted(k for k in keys if k not in core and not k.startswith("settings."))
    sett = sorted(k for k in keys if k.startswith("settings."))
    return core + extra + sett


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    if isinstance(v, (np.floating,)):
        return _cell(float(v))
    if isinstance(v, (np.integer,)):
        return str(int(v))
    return str(v)


def write_table(rows, path, leading=()):
    """Write summary rows to CSV atomically (tmp file + ``os.replace``).

    Parameters
    ----------
    rows : sequence of dict
        Summaries (nested dicts flattened to ``a.b`` columns, lists as JSON).
    path : str or os.PathLike
    leading : sequence of str
        Columns to put first (:func:`table_columns`).
    """
    rows = list(rows)
    cols = table_columns(rows, leading)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(cols)
    for r in rows:
        flat = _flatten(r)
        w.writerow([_cell(flat.get(c)) for c in cols])
    atomic_write_text(path, buf.getvalue())


def atomic_write_text(path, text):
    """Write ``text`` to ``path`` via a temporary file in the same folder + ``os.replace``."""
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    tmp = os.path.join(d, f".{os.path.basename(path)}.tmp-{os.getpid()}-{id(text):x}")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _convert(values):
    out = []
    numeric = True
    for v in values:
        if v == "":
            out.append(np.nan)
            continue
        try:
            out.append(float(v))
        except ValueError:
            numeric = False
            break
    if numeric:
        return np.array(out, float)
    return np.array([None if v == "" else v for v in values], dtype=object)


def read_table(path):
    """Read ``summary.csv`` into columns.

    Parameters
    ----------
    path : str or os.PathLike
        A CSV written by :func:`write_table`, or a results folder holding
        ``summary.csv``.

    Returns
    -------
    dict of str -> ndarray
        Numeric columns as float arrays (empty cells NaN), others as object arrays
        (empty cells None).
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, "summary.csv")
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows:
        return {}
    return _columns(rows[0], rows[1:])


def _columns(head, body):
    cols = {h: [r[i] if i < len(r) else "" for r in body] for i, h in enumerate(head)}
    return {h: np.array([None if x == "" else x for x in v], object) if h in TEXT_COLUMNS
            else _convert(v) for h, v in cols.items()}


def rows_to_table(rows, leading=()):
    """List of summary dicts -> columns (same conversion as :func:`read_table`)."""
    buf = io.StringIO()
    cols = table_columns(rows, leading)
    w = csv.writer(buf)
    w.writerow(cols)
    for r in rows:
        flat = _flatten(r)
        w.writerow([_cell(flat.get(c)) for c in cols])
    buf.seek(0)
    data = list(csv.reader(buf))
    return _columns(data[0], data[1:])


