"""The fluidization curve (ase_fluidbed.analysis.fluidization) on a small bed."""
import numpy as np
import pytest

from ase_fluidbed.analysis.fluidization import fluidization_point, minimum_fluidization
from ase_fluidbed.scenes import bed


@pytest.fixture(scope="module")
def small():
    return bed(24, 4, (12.0, 2.0, 40.0), planar=True, seed=0)


def test_resting_bed_pressure_drop_is_darcy_and_contacts_carry_the_rest(small):
    # a packed bed at rest: the pressure drop is the drag on the held bed, linear in the
    # flow (Stokes flow is linear); the contacts carry the weight less that drag
    lo = fluidization_point(0.01, 10.0, total_time=10.0, t_start=5.0, atoms=small)
    hi = fluidization_point(0.02, 10.0, total_time=10.0, t_start=5.0, atoms=small)
    w = lo["weight_pressure"]
    assert lo["pressure_drop"] > 0 and lo["pressure_drop"] < w
    assert hi["pressure_drop"] / lo["pressure_drop"] == pytest.approx(2.0, rel=1e-3)
    for r in (lo, hi):
        bed = r["pressure_drop"] - r["distributor_pressure"]
        assert r["contact_fraction"] == pytest.approx(1 - bed / w, abs=1e-6)
    zero = fluidization_point(0.0, 10.0, total_time=4.0, t_start=2.0, atoms=small)
    assert zero["contact_fraction"] == pytest.approx(1.0, abs=1e-3)   # no flow: all of it
    assert lo["weight_pressure"] == pytest.approx(24 / (12.0 * 2.0))


def test_fluidized_bed_pressure_drop_is_its_weight(small):
    # above minimum fluidization the fluid carries the bed: Delta P = weight / area plus
    # the distributor's own drag, the mean force on the mobile spheres being zero
    r = fluidization_point(0.5, 1.0, total_time=120.0, t_start=60.0, atoms=small)
    bed_part = r["pressure_drop"] - r["distributor_pressure"]
    assert bed_part == pytest.approx(r["weight_pressure"], rel=0.1)
    assert r["E_mean"] > 1e-3


def test_minimum_fluidization_from_a_darcy_line():
    w = 4.0
    curve = [dict(flow=u, stokes=10.0, pressure_drop=min(20.0 * u, w) + 0.5 * u,
                  pressure_drop_err=0.01, distributor_pressure=0.5 * u, weight_pressure=w,
                  preset="fast") for u in (0.05, 0.1, 0.15, 0.3, 0.4)]
    mf = minimum_fluidization(curve)
    assert mf["u_mf"] == pytest.approx(0.2, rel=1e-9) and mf["flows"] == [0.05, 0.1, 0.15]
    assert minimum_fluidization(curve[3:])["u_mf"] is None


def test_cli_writes_curve_figure_and_u_mf(tmp_path, capsys):
    import json

    from ase_fluidbed.cli import main

    out = tmp_path / "fz"
    assert main(["fluidization", "--flows", "0.02", "0.04", "--time", "3", "--t-start", "1",
                 "--out", str(out)]) == 0
    d = json.loads((out / "curve.json").read_text())
    assert [r["flow"] for r in d["curve"]] == [0.02, 0.04]
    assert d["minimum_fluidization"]["u_mf"] > 0.04      # both points are packed
    assert (out / "fluidization.png").stat().st_size > 0
    assert "minimum fluidization u_mf" in capsys.readouterr().out
