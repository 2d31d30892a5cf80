"""``benchmarks/finite_size.py``'s table: observables per sphere across cell widths.

The bubble counts are extensive in the width (a bed twice as wide holds twice the
bubbles), V_H of the mean height falls like 1 / L_x for independent columns; the table
must put both per 256 spheres, and combine seeds as ``aggregate_points`` does.
"""
import json
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import finite_size  # noqa: E402

from ase_fluidbed.analysis import write_table  # noqa: E402


def _point(root, width, seed, *, e, vh, rate, area):
    pdir = finite_size.point_dir(width, root)
    name = f"u0.3_St10_seed{seed}"
    (pdir / "points" / name).mkdir(parents=True, exist_ok=True)
    row = dict(flow=0.3, stokes=10.0, seed=seed, status="ok", phase="bubbling",
               E_mean=e, E_err=0.001, H_mean=25.0, H_err=0.1, V_H=vh, V_H_err=0.01,
               D_x=0.3, D_x_err=0.01, time_window=1600.0, t_start=400.0, t_end=2000.0)
    summ = {**row, "void_bubble_rate": rate, "void_bubbles_per_frame": 2.0 * width,
            "void_bubble_area": area, "void_rise_velocity": 0.4, "void_lifetime": 30.0}
    (pdir / "points" / name / "summary.json").write_text(json.dumps(summ))
    return row


def test_rows_are_per_sphere_and_seeds_combine(tmp_path):
    rows1 = [_point(tmp_path, 1, s, e=0.20 + 0.01 * s, vh=0.40, rate=0.08 + 0.04 * s,
                    area=20.0) for s in (0, 1)]
    write_table(rows1, finite_size.point_dir(1, tmp_path) / "summary.csv")
    rows2 = [_point(tmp_path, 2, 0, e=0.21, vh=0.20, rate=0.20, area=22.0)]
    write_table(rows2, finite_size.point_dir(2, tmp_path) / "summary.csv")

    r1 = finite_size.width_row(1, 4, tmp_path)
    r2 = finite_size.width_row(2, 4, tmp_path)
    assert (r1["L_x"], r1["n_mobile"], r1["n_seeds"]) == (34.0, 256, 2)
    assert (r2["L_x"], r2["n_mobile"], r2["n_seeds"]) == (68.0, 512, 1)
    # the seed scatter (0.01 / sqrt 2 ... std 0.00707 / sqrt 2 = 0.005) beats the blocking
    # errors combined (0.001 * sqrt 2 / 2 = 0.0007)
    assert r1["E_mean"] == pytest.approx(0.205)
    assert r1["E_err"] == pytest.approx(0.005)
    # V_H halves with the width for independent columns: per sphere it is the same
    assert r2["V_H"] == pytest.approx(0.20) and r2["V_H_scaled"] == pytest.approx(0.40)
    # twice the bubbles in twice the width: the same rate per 256 spheres; areas are not
    # extensive and are not divided
    assert r2["bubble_rate"] == pytest.approx(r1["bubble_rate"]) == pytest.approx(0.10)
    assert r2["bubbles_per_frame"] == pytest.approx(2.0)
    assert r2["bubble_area"] == pytest.approx(22.0)
    # without trajectories the bubble errors are the seed scatter, std / sqrt(n) with
    # ddof 1 (0.0283 / sqrt 2 = 0.02); one seed: none
    assert r1["bubble_rate_err"] == pytest.approx(0.02) and r2["bubble_rate_err"] is None

    table = finite_size.markdown([r1, r2])
    line = next(x for x in table.splitlines() if x.startswith("| 68 |") and "%" in x)
    dz = (0.21 - 0.205) / math.hypot(0.005, 0.001)
    assert f"{100 * 0.005 / 0.205:+.1f} %, {dz:+.1f} σ" in line
