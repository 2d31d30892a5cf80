"""SI units (ase_fluidbed.units.PhysicalSystem) and ``ase-fluidbed run --si``."""
import math
import warnings

import numpy as np
import pytest

from ase_fluidbed.cli import main, parse_si
from ase_fluidbed.units import PhysicalSystem


def glass_in_water(radius=20e-6):
    return PhysicalSystem(radius, 2500.0, 1000.0, 1.0e-3)


def test_stokes_settling_and_the_units_it_defines():
    s = glass_in_water()
    # Stokes' law: the buoyant weight balances 6 pi mu a U0
    weight = 4 / 3 * math.pi * s.radius ** 3 * (2500.0 - 1000.0) * 9.81
    assert s.force_unit == pytest.approx(weight, rel=1e-12)
    assert s.settling_velocity == pytest.approx(1.308e-3, rel=1e-3)   # 2 a^2 drho g / 9 mu
    assert s.time_unit == pytest.approx(s.radius / s.settling_velocity)
    assert s.particle_reynolds == pytest.approx(1000.0 * s.settling_velocity * 40e-6 / 1e-3)
    # St_0 = m U0 / (6 pi mu a^2) = (2/9) rho_p a U0 / mu ... written out
    assert s.bare_stokes == pytest.approx(2 / 9 * 2500.0 * s.radius * s.settling_velocity / 1e-3)
    assert s.flow(s.superficial_velocity(0.3)) == pytest.approx(0.3)
    assert s.effective_stokes(4.0) == pytest.approx(s.bare_stokes / 4.0)
    assert s.seconds(10.0) == pytest.approx(10.0 * s.time_unit)


@pytest.mark.parametrize("kw, word", [
    (dict(radius=-1e-5), "radius"), (dict(viscosity=0.0), "viscosity"),
    (dict(fluid_density=float("nan")), "fluid_density"), (dict(particle_density=900.0),
                                                          "must exceed")])
def test_bad_properties_say_which(kw, word):
    args = dict(radius=20e-6, particle_density=2500.0, fluid_density=1000.0, viscosity=1e-3)
    args.update(kw)
    with pytest.raises(ValueError, match=word):
        PhysicalSystem(**args)


def test_outside_stokes_flow_warns_in_words():
    with pytest.warns(RuntimeWarning, match="not Stokes flow"):
        PhysicalSystem(50e-6, 2500.0, 1.2, 1.8e-5)      # 100 um glass in air: Re_p ~ 40
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        glass_in_water()                                   # Re_p = 0.05: no warning


def test_mean_self_resistance_of_a_lone_sphere_is_one():
    from ase_fluidbed import StokesianCalculator
    from ase_fluidbed.spheres import make_spheres

    a = make_spheres([[0.0, 0, 0]], cell=None)
    a.calc = StokesianCalculator()
    assert a.calc.mean_self_resistance(a) == pytest.approx(1.0, abs=1e-12)
    b = make_spheres([[0.0, 0, 0], [2.5, 0, 0]], cell=None)
    b.calc = StokesianCalculator()
    assert b.calc.mean_self_resistance(b) > 1.0           # a neighbour adds resistance


def test_cli_run_with_si_prints_the_reduced_parameters(tmp_path, capsys):
    s = glass_in_water()
    u_sup = 0.3 * s.settling_velocity
    rc = main(["run", "--si", f"radius=20e-6,rho_p=2500,rho_f=1000,mu=1e-3,u_sup={u_sup!r}",
               "--stokes", "10", "--time", "5", "--write-every", "0.5", "--no-movie", "--out", str(tmp_path / "r")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "u_inf = 0.3 U0" in out and "a/U0 = " in out and "St_0/<R_c>" in out
    assert "s of the SI bed" in out
    assert parse_si("radius=1e-5,rho_p=2,rho_f=1,mu=1,u_sup=0")[1] == 0.0
    for bad, msg in (("radius=1e-5", "missing"), ("radius=x,rho_p=2,rho_f=1,mu=1,u_sup=0",
                                                  "must be a number"),
                     ("size=1,rho_p=2,rho_f=1,mu=1,u_sup=0", "expected key=value")):
        with pytest.raises(ValueError, match=msg):
            parse_si(bad)
    assert main(["run", "--si", "radius=1e-5,rho_p=1,rho_f=2,mu=1e-3,u_sup=0", "--out",
                 str(tmp_path / "bad")]) == 2
    assert "must exceed" in capsys.readouterr().err
