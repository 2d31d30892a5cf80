"""Reduced units used everywhere in :mod:`ase_fluidbed` (Ichiki & Hayakawa, Sec. II).

The one place where the unit convention is written down.

=============  =====================================  =========================
quantity       unit                                   value of the unit
=============  =====================================  =========================
length         sphere radius ``a``                    1
velocity       single-sphere settling speed ``U0``    1 (``U0 = m g~ / 6 pi mu a``)
time           ``a / U0``                             1
force          ``6 pi mu a U0``                       1 (gravity is ``-1`` along z)
resistance     ``6 pi mu a``                          1 (isolated sphere: ``R = I``)
mobility       ``1 / (6 pi mu a)``                    1 (isolated sphere: ``M = I``)
mass           sphere mass ``m``                      1
=============  =====================================  =========================

With these units the effective Stokes number ``St`` of eq. (1) is the velocity
relaxation time, and ASE's ``Atoms`` positions, velocities (``momenta / mass``) and
``forces`` are all read in these reduced units: ASE's own unit system (Å, eV, fs)
is *not* used.  Loggers of this package therefore print reduced time, never ps.
"""

RADIUS = 1.0
"""Sphere radius ``a`` (the length unit)."""

CONTACT_DISTANCE = 2.0 * RADIUS
"""Centre–centre distance of two touching spheres."""

MASS = 1.0
"""Sphere mass (reduced)."""

GRAVITY = (0.0, 0.0, -1.0)
"""Gravity force on a mobile sphere, in units of ``6 pi mu a U0``."""


# --------------------------------------------------------------------------- SI units
import math as _math  # noqa: E402
import warnings as _warnings  # noqa: E402
from dataclasses import dataclass as _dataclass  # noqa: E402

#: Particle Reynolds number above which Stokes flow (the model's premise) fails.
STOKES_FLOW_RE_LIMIT = 0.5


@_dataclass(frozen=True)
class PhysicalSystem:
    """A fluidized bed in SI units and the reduced units it maps onto.

    Parameters
    ----------
    radius : float
        Particle radius ``a`` [m].
    particle_density, fluid_density : float
        ``rho_p``, ``rho_f`` [kg/m^3]; ``rho_p > rho_f`` (the particles settle).
    viscosity : float
        Dynamic viscosity ``mu`` of the fluid [Pa s].
    gravity : float
        ``g`` [m/s^2] (default 9.81).

    Raises
    ------
    ValueError
        A non-positive or non-finite property, or ``rho_p <= rho_f``.

    Warns
    -----
    RuntimeWarning
        When the particle Reynolds number ``rho_f U0 2a / mu`` exceeds
        :data:`STOKES_FLOW_RE_LIMIT`: the model's Stokesian hydrodynamics no longer holds.

    Examples
    --------
    Glass beads of 20 um radius in water (Re_p = 0.05):

    >>> s = PhysicalSystem(20e-6, 2500.0, 1000.0, 1e-3)
    >>> round(s.settling_velocity * 1e3, 3)      # U0 [mm/s]
    1.308
    >>> round(s.flow(0.4e-3), 3)                 # u_inf of a 0.4 mm/s superficial flow
    0.306
    """

    radius: float
    particle_density: float
    fluid_density: float
    viscosity: float
    gravity: float = 9.81

    def __post_init__(self):
        for name in ("radius", "particle_density", "fluid_density", "viscosity", "gravity"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and _math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number (SI), got {v!r}")
        if self.particle_density <= self.fluid_density:
            raise ValueError(
                f"particle_density ({self.particle_density:g} kg/m^3) must exceed "
                f"fluid_density ({self.fluid_density:g} kg/m^3): lighter particles rise, "
                "there is no bed to fluidize")
        re = self.particle_reynolds
        if re > STOKES_FLOW_RE_LIMIT:
            _warnings.warn(
                f"particle Reynolds number rho_f U0 2a / mu = {re:.3g} > "
                f"{STOKES_FLOW_RE_LIMIT}: the flow around a settling particle is not Stokes "
                "flow (inertia of the fluid matters: wakes, a drag above Stokes' law), so "
                "the model's Stokesian hydrodynamics and its U0 do not describe these "
                "particles; results are those of Stokes-flow particles with the same "
                "reduced parameters", RuntimeWarning, stacklevel=3)

    @property
    def mass(self):
        """Particle mass ``m = 4/3 pi a^3 rho_p`` [kg]."""
        return 4.0 / 3.0 * _math.pi * self.radius ** 3 * self.particle_density

    @property
    def settling_velocity(self):
        """Stokes settling speed ``U0 = 2 a^2 (rho_p - rho_f) g / (9 mu)`` [m/s] (the
        velocity unit: the buoyant weight balances the drag ``6 pi mu a U0``)."""
        return (2.0 * self.radius ** 2 * (self.particle_density - self.fluid_density)
                * self.gravity / (9.0 * self.viscosity))

    @property
    def time_unit(self):
        """``a / U0`` [s]."""
        return self.radius / self.settling_velocity

    @property
    def force_unit(self):
        """``6 pi mu a U0`` [N] (equals the buoyant weight)."""
        return 6.0 * _math.pi * self.viscosity * self.radius * self.settling_velocity

    @property
    def bare_stokes(self):
        """``St_0 = m U0 / (6 pi mu a^2)`` (paper appendix A, below eq. A1)."""
        return self.mass * self.settling_velocity / (
            6.0 * _math.pi * self.viscosity * self.radius ** 2)

    @property
    def particle_reynolds(self):
        """``Re_p = rho_f U0 2a / mu`` of a settling particle."""
        return self.fluid_density * self.settling_velocity * 2.0 * self.radius / self.viscosity

    def flow(self, superficial_velocity):
        """Reduced flow rate ``u_inf`` of a superficial velocity [m/s]."""
        return float(superficial_velocity) / self.settling_velocity

    def superficial_velocity(self, u_inf):
        """Superficial velocity [m/s] of the reduced flow rate ``u_inf``."""
        return float(u_inf) * self.settling_velocity

    def effective_stokes(self, mean_self_resistance):
        """``St = St_0 / <R_c>`` (paper appendix, eq. ``st-mean``): the bare Stokes number
        over the mean self-resistance of the mobile spheres [6 pi mu a] of a bed
        (:meth:`ase_fluidbed.StokesianCalculator.mean_self_resistance`)."""
        r = float(mean_self_resistance)
        if not r > 0:
            raise ValueError(f"mean self-resistance must be positive, got {r!r}")
        return self.bare_stokes / r

    def seconds(self, reduced_time):
        """A reduced time [a/U0] in seconds."""
        return float(reduced_time) * self.time_unit
