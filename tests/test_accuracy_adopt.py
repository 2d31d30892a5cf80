"""``benchmarks/accuracy_runs.py --adopt``: a stored case serves every setting name that
resolves to the same simulation, and a case whose setting changed meaning is relabelled."""
import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
accuracy_runs = pytest.importorskip("accuracy_runs")


def _write(root, name, stokes, seed=0):
    knobs, dt, integrator = accuracy_runs.resolve(name, stokes)
    case = dict(setting=name, knobs=knobs, dt=dt, integrator=integrator, flow=0.3,
                stokes=stokes, seed=seed, total_time=1400.0, t_start=400.0,
                sample_interval=0.5)
    f = root / accuracy_runs.folder(name) / f"{accuracy_runs.case_name(0.3, stokes, seed)}.json"
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(json.dumps(dict(case=case, summary={"E_mean": stokes}, seconds=1.0)))
    return f


def test_adopt_relabels_stale_cases_and_copies_identical_ones(tmp_path, monkeypatch):
    monkeypatch.setattr(accuracy_runs, "OUT_ROOT", tmp_path)
    # a "fast" case of St = 1 run when the preset's step there was 0.5
    stale = _write(tmp_path, "fast:timestep=0.5", 1.0)
    old = json.loads(stale.read_text())
    old["case"]["setting"] = "fast"
    (tmp_path / "fast").mkdir()
    (tmp_path / "fast" / stale.name).write_text(json.dumps(old))
    stale.unlink()
    _write(tmp_path, "fast:timestep=0.35", 1.0)      # the preset's step at St = 1 today
    _write(tmp_path, "fast:timestep=0.25", 1.0)      # another simulation: not adopted
    _write(tmp_path, "fast:timestep=0.5", 100.0)     # the preset's step at St = 100
    copies = accuracy_runs.adopt("fast")
    moved = json.loads((tmp_path / "fast+timestep=0.5" / stale.name).read_text())
    assert moved["case"]["setting"] == "fast:timestep=0.5" and moved["case"]["dt"] == 0.5
    got = {json.loads(f.read_text())["copied_from"] for f in copies}
    assert got == {"fast:timestep=0.35", "fast:timestep=0.5"}
    st1 = json.loads((tmp_path / "fast" / stale.name).read_text())
    assert st1["case"]["setting"] == "fast" and st1["case"]["dt"] == 0.35
    assert accuracy_runs.adopt("fast") == []          # idempotent
