"""The fluidization curve: pressure drop and contact load against the flow rate.

The first plot drawn of a bed.  For each ``u_inf`` a short run of the paper's bed gives,
time-averaged over its developed part (blocking errors,
:func:`~ase_fluidbed.analysis.statistics.block_average`):

* the **pressure drop** ``Delta P`` [6 pi mu U0 / a]: the hydrodynamic force along z on
  all spheres per unit cross-section ``Lx Ly`` of the cell (in Stokes flow through a
  periodic cell the pressure drop balances the drag on all the particles).  On a mobile
  sphere the hydrodynamic force is ``R_MM (V - U) - F_g`` at its velocity ``U``, on a
  fixed one ``-[R_FM (U_M - u) + R_FF (0 - u)]``
  (:meth:`~ase_fluidbed.hydro.resistance.HydroSolution.forces_at`); the distributor's own
  part (the fixed spheres) is given apart;
* the **contact load**: the fraction of the mobile spheres' weight that contacts carry,
  from the force balance of the mobile spheres — weight less the Stokesian force on
  them, ``-sum_M [R_MM (V - U)]_z / N_M`` (mobile-mobile contacts cancel; what is left
  is the distributor's push).  At rest with no flow it is 1 (Stokes forces vanish at
  rest: the held contacts carry the bed), in a packed bed ``1 - drag / weight``.  The
  estimate from eq. (1) integrated over each step
  (``EffectiveStokesDynamics.last_step["contact_force"]``, unit-resistance units, with a
  chord error per collision) is reported too, as ``contact_fraction_eq1``.

In a packed bed held at rest the pressure drop grows linearly with the flow (Darcy);
once it reaches the bed's weight per area, ``N_M / (Lx Ly)``, the bed fluidizes and the
pressure drop stays at that weight (plus the distributor's drag).  Eq. (1) relaxes each
sphere to ``V`` with one time ``St`` instead of through ``R``, so in the moving bed the
Stokesian forces at the model's velocities need not balance the weight on average: a
pressure drop above the weight there (a negative force-balance contact load) measures
that approximation of the paper's appendix.  :func:`minimum_fluidization` locates
``u_mf`` where the packed-bed line meets the weight, to compare with ``u_c`` of the fit
of Ē (paper eq. 6).
"""
from __future__ import annotations

import numpy as np

from .statistics import block_average


def fluidization_point(flow, stokes=10.0, *, total_time=200.0, t_start=100.0,
                       sample_interval=1.0, seed=0, preset="fast", atoms=None):
    """Pressure drop and contact load of one run (module docstring).

    Parameters
    ----------
    flow : float
        ``u_inf`` [U0].
    stokes : float
        ``St``.
    total_time, t_start : float
        Run length and start of the averages [a/U0].
    sample_interval : float
        Time between force samples [a/U0] (a dense product each).
    seed : int
        Seed of ``paper_bed`` (ignored with ``atoms``).
    preset : str
        Numerics preset (:mod:`ase_fluidbed.presets`).
    atoms : ase.Atoms, optional
        Starting bed instead of ``paper_bed(seed)``.

    Returns
    -------
    dict
        ``flow``, ``stokes``, ``pressure_drop`` and ``pressure_drop_err`` [6 pi mu U0/a],
        ``distributor_pressure`` (the fixed spheres' part) and its error,
        ``weight_pressure`` (``N_M / (Lx Ly)``), ``contact_fraction`` (force balance) and
        its error, ``contact_fraction_eq1`` (eq. (1) estimate) and its error, ``E_mean``,
        ``n_mobile``, ``area``.
    """
    from .. import EffectiveStokesDynamics, StokesianCalculator
    from ..scenes import paper_bed
    from ..spheres import fixed_mask, periodic_lengths
    from .observables import kinetic_energy

    if not 0 <= t_start < total_time:
        raise ValueError(f"need 0 <= t_start < total_time, got {t_start!r}, {total_time!r}")
    atoms = paper_bed(seed) if atoms is None else atoms.copy()
    # the pressure drop is a force: the dense path at every size (the matrix-free one
    # gives terminal velocities only)
    atoms.calc = StokesianCalculator(flow=float(flow), preset=preset, matrix_free_above=None)
    dyn = EffectiveStokesDynamics(atoms, stokes=float(stokes))
    fixed = fixed_mask(atoms)
    mob = ~fixed
    lx, ly, _ = periodic_lengths(atoms)
    area = lx * ly
    every = max(1, int(round(sample_interval / dyn.dt)))
    n_steps = int(round(total_time / dyn.dt))
    first = int(round(t_start / dyn.dt))
    total, dist, contact, balance, energy = [], [], [], [], []
    for k in range(n_steps):
        dyn.run(1)
        if k + 1 <= first:
            continue
        contact.append(dyn.last_step["contact_force"][2])
        if (k + 1) % every == 0:
            f = atoms.get_forces(apply_constraint=False)
            hydro_mobile = f[mob, 2].sum() + mob.sum()   # R_MM (V - U) - F_g, F_g = -1
            total.append((hydro_mobile + f[fixed, 2].sum()) / area)
            balance.append(-f[mob, 2].sum())             # weight less the Stokes force
            dist.append(f[fixed, 2].sum() / area)
            energy.append(kinetic_energy(atoms.get_velocities(), mob))
    n_mobile = int(mob.sum())
    p, d = block_average(np.array(total)), block_average(np.array(dist))
    c = block_average(np.array(balance) / n_mobile)
    c1 = block_average(np.array(contact) / n_mobile)
    return dict(flow=float(flow), stokes=float(stokes), pressure_drop=p.mean,
                pressure_drop_err=p.error, distributor_pressure=d.mean,
                distributor_pressure_err=d.error, weight_pressure=n_mobile / area,
                contact_fraction=c.mean, contact_fraction_err=c.error,
                contact_fraction_eq1=c1.mean, contact_fraction_eq1_err=c1.error,
                E_mean=float(np.mean(energy)), n_mobile=n_mobile, area=area,
                total_time=float(total_time), t_start=float(t_start), preset=preset,
                seed=int(seed))


def minimum_fluidization(curve):
    """``u_mf`` where the packed-bed branch of ``Delta P(u)`` reaches the bed's weight.

    The packed branch is the points below 80 % of the weight pressure (net of the
    distributor's part), fitted by a line through the origin (Darcy: no flow, no
    pressure drop); ``u_mf`` is where that line meets the weight.

    Parameters
    ----------
    curve : list of dict
        :func:`fluidization_point` results.

    Returns
    -------
    dict
        ``u_mf`` and its error (from the slope's least-squares error), ``slope``, the
        ``flows`` used; ``u_mf`` is None with fewer than one packed point.
    """
    rows = sorted(curve, key=lambda r: r["flow"])
    w = rows[0]["weight_pressure"]
    bed = [(r["flow"], r["pressure_drop"] - r["distributor_pressure"],
            max(r["pressure_drop_err"], 1e-12)) for r in rows]
    packed = [(u, p, e) for u, p, e in bed if 0 < p < 0.8 * w and u > 0]
    if not packed:
        return dict(u_mf=None, u_mf_err=None, slope=None, flows=[])
    u, p, e = (np.array(x, float) for x in zip(*packed))
    wt = 1 / e ** 2
    slope = float(np.sum(wt * u * p) / np.sum(wt * u * u))
    slope_err = float(1 / np.sqrt(np.sum(wt * u * u)))
    u_mf = w / slope
    return dict(u_mf=u_mf, u_mf_err=u_mf * slope_err / slope, slope=slope,
                flows=u.tolist())


def plot_fluidization(curve, path, u_c=None):
    """Figure: Delta P and the contact load against u_inf, with u_mf (and u_c)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(curve, key=lambda r: r["flow"])
    u = np.array([r["flow"] for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].errorbar(u, [r["pressure_drop"] for r in rows], [r["pressure_drop_err"] for r in rows],
                   fmt="o-", label="ΔP (all spheres)")
    ax[0].errorbar(u, [r["distributor_pressure"] for r in rows],
                   [r["distributor_pressure_err"] for r in rows], fmt="s--",
                   label="distributor's part")
    ax[0].axhline(rows[0]["weight_pressure"], color="k", ls=":", label="weight / area")
    mf = minimum_fluidization(rows)
    if mf["u_mf"] is not None:
        ax[0].axvline(mf["u_mf"], color="C3", label=f"u_mf = {mf['u_mf']:.3f}")
    if u_c is not None:
        ax[0].axvline(u_c, color="C2", ls="--", label=f"u_c (Ē fit) = {u_c:.3f}")
    ax[0].set_xlabel("u∞ [U0]")
    ax[0].set_ylabel("ΔP [6πμU0/a]")
    ax[0].legend(fontsize=7)
    ax[1].errorbar(u, [r["contact_fraction"] for r in rows],
                   [r["contact_fraction_err"] for r in rows], fmt="o-",
                   label="force balance: 1 - Stokes force / weight")
    ax[1].errorbar(u, [r["contact_fraction_eq1"] for r in rows],
                   [r["contact_fraction_eq1_err"] for r in rows], fmt="s--",
                   label="eq. (1) contact force")
    ax[1].set_xlabel("u∞ [U0]")
    ax[1].set_ylabel("weight fraction carried by contacts")
    ax[1].legend(fontsize=7)
    ax[1].axhline(0, color="k", lw=0.5)
    fig.suptitle(f"fluidization curve, St = {rows[0]['stokes']:g} ({rows[0]['preset']} preset)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
