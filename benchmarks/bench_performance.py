"""Speed against error for every approximation knob, and cost against size (issue: performance).

For each knob — Ewald accuracy ``tol``, lubrication range ``lub_cutoff``, minimum gap
``min_gap``, time step ``dt`` and the far-field refresh distance — measures

(a) the error it causes in the terminal velocities of a fixed configuration of the
    paper's bed (max |dV| / max |V_ref| over mobile spheres; every other knob at its
    reference value, so the error is the knob's own), and the cost of the solve;
(b) the observables E-bar, H-bar and V_H of a short run at (u, St) = (0.3, 10) started
    from the same fluidized state, with the knob varied from the *default* setting (what
    a user runs), against a run at the tight reference setting, and the cost per
    simulated time unit.

Every time is also given as a ratio to one 798 x 798 LAPACK Cholesky timed in the same
run.  The cost of every setting is measured twice: in the run of (b), shortly after the
flow is switched on, when the bed is still expanding and the spheres move slowly, and in
the *developed* bubbling bed (the quick grid's (0.3, 10) point at t = 1000 a/U0,
``results/state_u0.3_St10_t1000.npz``), where a long run spends its time: there the
spheres move faster and reused far fields are rebuilt several times as often.  The
recommendation weighs the developed-bed cost.  Short runs are chaotic: after the decorrelation time two settings differ by
trajectory divergence as well as by their systematic error, so (b) reports the
difference of time averages together with the reference run's own block-error of those
averages (a difference below that error is not resolved).

Saves ``results/bench_performance.json``, ``results/bench_performance_*.png`` and prints a
table of recommended settings.  Run: ``python benchmarks/bench_performance.py [--quick]``.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from _common import RESULTS, cholesky_unit, machine, median_time, save, save_figure  # noqa: E402

from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator  # noqa: E402
from ase_fluidbed.analysis.observables import kinetic_energy, mean_height  # noqa: E402
from ase_fluidbed.hydro import HydroSettings, TerminalVelocitySolver  # noqa: E402
from ase_fluidbed.presets import PRESETS  # noqa: E402
from ase_fluidbed.scenes import paper_bed  # noqa: E402
from ase_fluidbed.spheres import fixed_mask  # noqa: E402

FLOW, STOKES = 0.3, 10.0
REFERENCE = dict(tol=1e-8, lub_cutoff=6.0, min_gap=1e-6, far_field_refresh=0.0)
REFERENCE_DT = 0.01
# the paper preset (ase_fluidbed.presets): the package's defaults before presets existed
DEFAULT = {k: PRESETS["paper"].knobs[k] for k in ("tol", "lub_cutoff", "min_gap",
                                                  "far_field_refresh")}
DEFAULT_DT = PRESETS["paper"].timestep
# The runs of (b) vary one knob at a time from this base: the defaults with the far field
# reused (refresh 0.1 a) and the lubrication range of 5 a.  From the defaults themselves
# (M^inf rebuilt every step, ~60 % of a step) the cost differences of the other knobs
# drown in the rebuild; and the default range of 4 a alone moves E-bar by 1.1 % over a
# 20 a/U0 run (0.8 % over 8), which would leave no error budget for any other knob.
BASE = dict(DEFAULT, far_field_refresh=0.1, lub_cutoff=5.0)
SWEEPS = {
    "tol": [1e-3, 1e-4, 1e-5, 1e-6, 1e-7],
    "lub_cutoff": [2.5, 3.0, 3.5, 4.0, 5.0],
    "min_gap": [1e-2, 1e-3, 1e-4, 1e-5],
    "far_field_refresh": [0.0, 0.02, 0.05, 0.1, 0.2, 0.5],
    "dt": [0.2, 0.1, 0.05, 0.025],
    # arithmetic of the far-field inversion (M^inf)^-1
    "far_field_precision": ["double", "single"],
    # R_MM solve: double factorization each step; single factorization refined by CG
    # (cg_tol 1e-8); CG preconditioned with an earlier factor (cg_tol 1e-8)
    "linear_solver": ["direct", "mixed", "cg"],
    # linear_solver="mixed" at this residual tolerance (single-precision factor of this
    # step's R_MM, warm-started from the last solution)
    "cg_tol": [1e-4, 1e-6, 1e-8, 1e-10],
}
STRING_KNOBS = ("far_field_precision", "linear_solver")
# timing of the recommended setting: chunks of this many steps, each with its own
# Cholesky unit, so that load changes on a shared machine cancel in the ratio
CHUNK_STEPS = 20
# the recommendation: observables within OBS_TOL of the reference and the terminal
# velocities of a fixed configuration within VEL_TOL (relative to max |V|)
OBS_TOL = 0.01
VEL_TOL = 0.02
# the developed bed, where the cost of a setting is also measured (chunks of CHUNK_STEPS)
DEVELOPED_STATE = RESULTS / "state_u0.3_St10_t1000.npz"
DEVELOPED_CHUNKS = 6
# the solver knobs interact with the others (a single-precision factor needs more CG
# iterations at a smaller min_gap, the far-field precision matters more the more often it
# is rebuilt): a second pass re-chooses them at the first pass's combination
SECOND_PASS = ("linear_solver", "far_field_precision")
# settings whose cost is within this fraction of the cheapest count as equally cheap
# (timings on a shared machine move by ~5-10 %): the most accurate of them is taken
COST_TIE = 0.05


def _on_paper(knobs):
    """Calculator arguments: ``knobs`` on top of the ``"paper"`` preset (the package's
    defaults when these knob scans were designed; the frozen-V integrator with it),
    unless ``knobs`` name a preset of their own (``bench_developed_bed`` times presets)."""
    return {"preset": "paper", **knobs}


def fluidized_state(t_spin=20.0):
    """The paper's bed after ``t_spin`` time units at (0.3, 10) from rest (default knobs)."""
    atoms = paper_bed()
    atoms.calc = StokesianCalculator(flow=FLOW, **_on_paper(DEFAULT))
    dyn = EffectiveStokesDynamics(atoms, timestep=DEFAULT_DT, stokes=STOKES)
    dyn.run(int(round(t_spin / DEFAULT_DT)))
    atoms.calc = None
    return atoms


def velocity_error(atoms, knobs, ref_v, chol):
    pos = atoms.positions
    cell = np.diag(atoms.cell[:]).copy()
    fixed = fixed_mask(atoms)
    hk = {k: v for k, v in knobs.items()
          if k not in ("far_field_refresh", "cg_tol", "linear_solver")}
    st = HydroSettings(**hk)
    refresh = knobs.get("far_field_refresh", 0.0)
    solver_kind = knobs.get("linear_solver", "mixed" if knobs.get("cg_tol") else "direct")
    cg_tol = knobs.get("cg_tol", 1e-8) if solver_kind != "direct" else None
    solver = TerminalVelocitySolver(st, refresh=refresh, linear_solver=solver_kind,
                                    cg_tol=cg_tol or 1e-8)
    if cg_tol:
        # preconditioner and start from the state one default step earlier
        back = pos - DEFAULT_DT * atoms.get_velocities()
        back[fixed] = pos[fixed]
        solver.solve(back, cell, fixed, flow=FLOW, check=False)
        first_x, first_factor = solver._last_x, solver._factor
    if refresh > 0:
        # far field built where the spheres were a displacement `refresh` ago (worst case:
        # every sphere moved the full refresh distance along its own velocity direction;
        # 0.999 of it, so that the solve below still reuses that far field)
        u = atoms.get_velocities()
        speed = np.linalg.norm(u, axis=1, keepdims=True)
        back = pos - 0.999 * refresh * np.divide(u, speed, out=np.zeros_like(u),
                                                 where=speed > 0)
        back[fixed] = pos[fixed]
        # displaced copies may touch: this is a probe of M at stale positions, not a state
        solver.solve(back, cell, fixed, flow=FLOW, check=False)
    its0 = solver.cg_iterations
    v = solver.solve(pos, cell, fixed, flow=FLOW).terminal_velocities
    extra = dict(cg_iterations=solver.cg_iterations - its0) if cg_tol else {}
    mob = ~fixed
    err = float(np.abs(v[mob] - ref_v[mob]).max() / np.abs(ref_v[mob]).max())
    if cg_tol:
        def again():
            solver._last_x = first_x
            solver._factor = first_factor
            solver.solve(pos, cell, fixed, flow=FLOW)

        t = median_time(again, 5)
    elif refresh > 0:
        t = median_time(lambda: solver.solve(pos, cell, fixed, flow=FLOW), 5)
    else:
        t = median_time(lambda: TerminalVelocitySolver(st).solve(pos, cell, fixed, flow=FLOW), 3)
    return err, t, t / chol, extra


def short_run(state, knobs, dt, t_run, chunk=None):
    """Run ``t_run`` from ``state``; with ``chunk``, also time every ``chunk`` steps
    against a Cholesky unit timed just before them (``chunk_per_cholesky``)."""
    atoms = state.copy()
    atoms.calc = StokesianCalculator(flow=FLOW, **_on_paper(knobs))
    dyn = EffectiveStokesDynamics(atoms, timestep=dt, stokes=STOKES)
    mobile = ~fixed_mask(atoms)
    sample = max(1, int(round(0.1 / dt)))
    e, h = [], []

    def rec():
        e.append(kinetic_energy(atoms.get_velocities(), mobile))
        h.append(mean_height(atoms.positions, mobile))

    dyn.attach(rec, interval=sample)
    n_steps = int(round(t_run / dt))
    ratios = []
    wall = 0.0
    if chunk:
        done = 0
        while done < n_steps:
            k = min(chunk, n_steps - done)
            unit = cholesky_unit(repeat=5)
            t0 = time.perf_counter()
            dyn.run(k)
            t = time.perf_counter() - t0
            wall += t
            ratios.append(t / k / unit)
            done += k
    else:
        t0 = time.perf_counter()
        dyn.run(n_steps)
        wall = time.perf_counter() - t0
    e, h = np.array(e), np.array(h)
    return dict(E_mean=float(e.mean()), H_mean=float(h.mean()), V_H=float(h.var()),
                seconds_per_time_unit=wall / t_run, seconds_per_step=wall / (t_run / dt),
                builds=atoms.calc.solver.builds, solves=atoms.calc.solver.solves,
                factorizations=atoms.calc.solver.factorizations,
                cg_iterations=atoms.calc.solver.cg_iterations,
                E_series=e.tolist(), H_series=h.tolist(), chunk_per_cholesky=ratios)


def developed_costs(settings, rounds=DEVELOPED_CHUNKS):
    """Cost per step of each ``(knobs, dt)`` of ``settings`` in the developed bed.

    All settings start from the same state and are timed *interleaved*: each round runs
    one chunk of ``CHUNK_STEPS`` steps of every setting, each chunk against a Cholesky
    unit timed just before it, so that a change of the machine's load between settings
    cancels.  Returns one dict per setting (``None`` each when the state file is missing).
    """
    if not DEVELOPED_STATE.exists():
        return [None] * len(settings)
    z = np.load(DEVELOPED_STATE)
    dyns = []
    for knobs, dt in settings:
        atoms = paper_bed()
        atoms.positions = z["positions"]
        atoms.set_velocities(z["velocities"])
        atoms.calc = StokesianCalculator(flow=float(z["flow"]), **_on_paper(knobs))
        dyn = EffectiveStokesDynamics(atoms, timestep=dt, stokes=float(z["stokes"]))
        dyn.run(5)  # compile and fill the caches
        dyns.append((dyn, atoms))
    ratios = [[] for _ in settings]
    times = [[] for _ in settings]
    for _ in range(rounds):
        for k, (dyn, _) in enumerate(dyns):
            unit = cholesky_unit(repeat=5)
            t0 = time.perf_counter()
            dyn.run(CHUNK_STEPS)
            t = (time.perf_counter() - t0) / CHUNK_STEPS
            times[k].append(t)
            ratios[k].append(t / unit)
    out = []
    for (knobs, dt), (_, atoms), r, t in zip(settings, dyns, ratios, times):
        sol = atoms.calc.solver
        out.append(dict(step_per_cholesky=float(np.median(r)),
                        quartiles=[float(np.percentile(r, 25)), float(np.percentile(r, 75))],
                        seconds_per_step=float(np.median(t)),
                        time_units_per_wall_second=float(dt / np.median(t)),
                        builds=sol.builds, solves=sol.solves, chunks=rounds,
                        chunk_steps=CHUNK_STEPS))
    return out


def knob_setting(choice):
    """``(knobs, dt)`` of the knob values ``choice`` applied to ``BASE``."""
    knobs = dict(BASE)
    dt = DEFAULT_DT
    for k, v in choice.items():
        if v is None or k == "cg_tol":  # cg_tol applies to the iterative solvers only
            continue
        if k == "dt":
            dt = v
        else:
            knobs[k] = v
    if knobs.get("linear_solver", "direct") != "direct" and choice.get("cg_tol") is not None:
        knobs["cg_tol"] = choice["cg_tol"]
    return knobs, dt


def _fmt(value):
    return value if isinstance(value, str) else f"{value:g}"


def block_error(x, n_blocks=5):
    b = np.array_split(np.asarray(x), n_blocks)
    m = np.array([v.mean() for v in b])
    return float(m.std(ddof=1) / np.sqrt(n_blocks))


def rel(a, b):
    return abs(a - b) / abs(b) if b else float("inf")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="shorter runs, fewer settings")
    ap.add_argument("--run-time", type=float, default=20.0)
    ap.add_argument("--combinations-only", action="store_true",
                    help="keep the knob rows of results/bench_performance.json and redo only "
                         "the choice and the combination runs (with a new reference run)")
    args = ap.parse_args()
    t_run = 8.0 if args.quick else args.run_time
    rounds = 6 if args.quick else 2 * DEVELOPED_CHUNKS
    t_spin = 10.0 if args.quick else 20.0
    if args.combinations_only:
        import json

        payload = json.loads((RESULTS / "bench_performance.json").read_text())
        t_run = payload["run_time"]
        t_spin = payload.get("state_time", 10.0 if t_run < 20 else 20.0)
        rounds = 6 if t_run < 20 else 2 * DEVELOPED_CHUNKS
        state = fluidized_state(t_spin)
        print(f"reference run over {t_run} a/U0 from the state at t = {t_spin} ...")
        ref_run = short_run(state, REFERENCE, REFERENCE_DT, t_run)
        choose_and_combine(payload, state, ref_run, t_run, rounds)
        return
    chol = cholesky_unit()
    print(f"one 798x798 Cholesky: {chol * 1e3:.2f} ms (median)")
    state = fluidized_state(t_spin)
    pos = state.positions
    cell = np.diag(state.cell[:]).copy()
    fixed = fixed_mask(state)
    ref_hk = {k: v for k, v in REFERENCE.items() if k != "far_field_refresh"}
    ref_v = TerminalVelocitySolver(HydroSettings(**dict(ref_hk, far_field="ewald"))).solve(
        pos, cell, fixed, flow=FLOW).terminal_velocities
    print(f"\nreference run (knobs {REFERENCE}, dt {REFERENCE_DT}) over {t_run} a/U0 ...")
    ref_run = short_run(state, REFERENCE, REFERENCE_DT, t_run)
    ref_err = {k: block_error(ref_run[s]) if k != "V_H" else float("nan")
               for k, s in (("E_mean", "E_series"), ("H_mean", "H_series"), ("V_H", None))}
    payload = dict(machine=machine(), cholesky_798_s=chol, flow=FLOW, stokes=STOKES,
                   run_time=t_run, state_time=t_spin, reference=dict(knobs=REFERENCE, dt=REFERENCE_DT,
                                                  **{k: v for k, v in ref_run.items()
                                                     if not k.endswith("series")},
                                                  block_errors=ref_err),
                   default=dict(knobs=DEFAULT, dt=DEFAULT_DT), base=dict(knobs=BASE, dt=DEFAULT_DT),
                   knobs={})
    for knob, values in SWEEPS.items():
        if args.quick and knob not in STRING_KNOBS:
            # every other value, but always the default, the base and the sweeps' setting
            keep = {DEFAULT.get(knob), BASE.get(knob), DEFAULT_DT if knob == "dt" else None,
                    0.05 if knob == "far_field_refresh" else None}
            values = [v for k, v in enumerate(values) if k % 2 == 0 or v in keep]
        rows = []
        print(f"\nknob {knob}:")
        for val in values:
            knobs = dict(BASE)
            dt = DEFAULT_DT
            if knob == "dt":
                dt = val
            elif knob != "cg_tol":
                knobs[knob] = val
            # (a) isolates the knob: every other knob at its reference value
            probe = dict(REFERENCE, **{knob: val})
            if knob == "cg_tol":
                knobs.update(linear_solver="mixed", cg_tol=val)
                probe.update(linear_solver="mixed")
            verr, vt, vt_ratio, extra = velocity_error(state, probe, ref_v, chol) \
                if knob != "dt" else (float("nan"), float("nan"), float("nan"), {})
            run = short_run(state, knobs, dt, t_run, chunk=CHUNK_STEPS)
            step_chol = float(np.median(run["chunk_per_cholesky"]))
            row = dict(value=val, velocity_error=verr, solve_seconds=vt, solve_per_cholesky=vt_ratio,
                       seconds_per_time_unit=run["seconds_per_time_unit"],
                       seconds_per_step=run["seconds_per_step"],
                       step_per_cholesky=step_chol,
                       time_unit_per_cholesky=step_chol / dt,
                       builds=run["builds"], solves=run["solves"], knobs=knobs, dt=dt,
                       E_rel=rel(run["E_mean"], ref_run["E_mean"]),
                       H_rel=rel(run["H_mean"], ref_run["H_mean"]),
                       V_H_rel=rel(run["V_H"], ref_run["V_H"]),
                       E_mean=run["E_mean"], H_mean=run["H_mean"], V_H=run["V_H"],
                       factorizations=run["factorizations"], cg_iterations=run["cg_iterations"],
                       **{"probe_" + k: v for k, v in extra.items()})
            rows.append(row)
            print(f"  {knob}={_fmt(val):<8s} dV/V {verr:9.2e}  step {row['seconds_per_step'] * 1e3:7.2f} ms "
                  f"({row['step_per_cholesky']:5.2f} Chol)  "
                  f"{row['seconds_per_time_unit']:6.2f} s/time"
                  f"  dE {row['E_rel']:7.2%} dH {row['H_rel']:7.2%} dV_H {row['V_H_rel']:7.2%}")
        # the same settings in the developed bed, interleaved
        for row, dev in zip(rows, developed_costs([(r["knobs"], r["dt"]) for r in rows],
                                                  rounds=rounds)):
            row["developed"] = dev
            row["developed_time_unit_per_cholesky"] = (dev["step_per_cholesky"] / row["dt"]
                                                       if dev else None)
            if dev:
                print(f"  {knob}={_fmt(row['value']):<8s} developed bed: "
                      f"{dev['step_per_cholesky']:5.2f} Chol/step (quartiles "
                      f"{dev['quartiles'][0]:.2f}-{dev['quartiles'][1]:.2f}), far field built "
                      f"{dev['builds']} times in {dev['solves']} solves")
        payload["knobs"][knob] = rows
    choose_and_combine(payload, state, ref_run, t_run, rounds)


def choose_and_combine(payload, state, ref_run, t_run, rounds):
    """Pick the recommended and fastest settings from the knob rows and time them together.

    Also times the recommended knobs at the default time step when the recommendation
    changed it (the issue's target is a cost per *step*; the choice is per simulated time).
    Saves the JSON, the table and the figure.
    """
    # recommended: per knob, among the settings with every observable within OBS_TOL and
    # dV/V below VEL_TOL, the cheapest per simulated time (in Cholesky units, chunk
    # medians; in the developed bed when it was measured, which is where long runs spend
    # their time); settings within COST_TIE of it tie and the most accurate of them is
    # taken.  "fastest": the cheapest of them, ties or not (what the measured costs favour).
    rec, fast = {}, {}

    def cost(r):
        dev = r.get("developed_time_unit_per_cholesky")
        return r["time_unit_per_cholesky"] if dev is None else dev

    for knob, rows in payload["knobs"].items():
        ok = [r for r in rows if max(r["E_rel"], r["H_rel"], r["V_H_rel"]) < OBS_TOL
              and (np.isnan(r["velocity_error"]) or r["velocity_error"] < VEL_TOL)]
        if not ok:
            rec[knob] = fast[knob] = None
            continue
        cheapest = min(ok, key=cost)
        tied = [r for r in ok if cost(r) <= (1 + COST_TIE) * cost(cheapest)]
        best = min(tied, key=lambda r: (0.0 if np.isnan(r["velocity_error"])
                                        else r["velocity_error"], cost(r)))
        rec[knob] = best["value"]
        fast[knob] = cheapest["value"]
    payload["first_pass"] = dict(recommended=dict(rec), fastest=dict(fast))
    payload.pop("second_pass", None)
    for choice in (rec, fast):
        second_pass(payload, choice, cost, rounds)
    payload["recommended"] = rec
    payload["fastest"] = fast
    choices = {"recommended": rec, "fastest": fast}
    if rec.get("dt") not in (None, DEFAULT_DT):
        choices["recommended_default_dt"] = dict(rec, dt=DEFAULT_DT)
    else:
        payload.pop("recommended_default_dt", None)
        payload.pop("recommended_default_dt_run", None)
    combos = {label: knob_setting(choice) for label, choice in choices.items()}
    developed = dict(zip(combos, developed_costs(list(combos.values()),
                                                 rounds=3 * DEVELOPED_CHUNKS)))
    for label, choice in choices.items():
        payload[label] = choice
        payload[label + "_run"] = combination_run(state, choice, ref_run, t_run)
        payload[label + "_run"]["developed"] = developed[label]
        r = payload[label + "_run"]
        q = r["step_per_cholesky_quartiles"]
        print(f"\n{label} {r['knobs']}, dt {r['dt']}: {r['seconds_per_step'] * 1e3:.2f} ms/step; "
              f"per chunk of {CHUNK_STEPS} steps {r['step_per_cholesky']:.2f} Cholesky(798) "
              f"(median, quartiles {q[0]:.2f}-{q[1]:.2f}); {r['time_units_per_wall_second']:.3f} "
              f"a/U0 per wall second; dE {r['E_rel']:.2%} dH {r['H_rel']:.2%} "
              f"dV_H {r['V_H_rel']:.2%}")
        d = r.get("developed")
        if d:
            print(f"  in the developed bed: {d['seconds_per_step'] * 1e3:.2f} ms/step = "
                  f"{d['step_per_cholesky']:.2f} Cholesky(798) (quartiles {d['quartiles'][0]:.2f}-"
                  f"{d['quartiles'][1]:.2f}); far field built {d['builds']} times in "
                  f"{d['solves']} solves; {d['time_units_per_wall_second']:.2f} a/U0 per s")
    save("bench_performance", payload)
    write_table(payload)
    plot(payload)


def second_pass(payload, choice, cost, rounds):
    """Re-choose the ``SECOND_PASS`` knobs of ``choice`` at ``choice`` (in place).

    Each knob's values that passed the error bounds of the first pass are timed
    interleaved in the developed bed with every other knob as in ``choice``; the cheapest
    wins unless the current value is within ``COST_TIE`` of it.
    """
    for knob in SECOND_PASS:
        rows = payload["knobs"].get(knob, [])
        ok = [r["value"] for r in rows if max(r["E_rel"], r["H_rel"], r["V_H_rel"]) < OBS_TOL
              and (np.isnan(r["velocity_error"]) or r["velocity_error"] < VEL_TOL)]
        if len(ok) < 2 or choice.get(knob) is None:
            continue
        trials = [dict(choice, **{knob: v}) for v in ok]
        devs = developed_costs([knob_setting(c) for c in trials], rounds=rounds)
        if devs[0] is None:
            return
        costs = {v: d["step_per_cholesky"] for v, d in zip(ok, devs)}
        best = min(costs, key=costs.get)
        if costs.get(choice[knob], np.inf) > (1 + COST_TIE) * costs[best]:
            print(f"second pass: {knob} {choice[knob]} -> {best} at the chosen setting "
                  f"({costs.get(choice[knob], np.inf):.2f} -> {costs[best]:.2f} Cholesky/step)")
            choice[knob] = best
        payload.setdefault("second_pass", []).append(
            dict(knob=knob, at=dict(choice), developed_step_per_cholesky=costs))


def combination_run(state, choice, ref_run, t_run):
    """Run the knob values ``choice`` together (from ``BASE``), timed in chunks."""
    knobs, dt = knob_setting(choice)
    combo = short_run(state, knobs, dt, t_run, chunk=CHUNK_STEPS)
    ratios = np.array(combo["chunk_per_cholesky"])
    return dict(
        knobs=knobs, dt=dt, seconds_per_step=combo["seconds_per_step"],
        step_per_cholesky=float(np.median(ratios)),
        step_per_cholesky_quartiles=[float(np.percentile(ratios, 25)),
                                     float(np.percentile(ratios, 75))],
        chunks=len(ratios), chunk_steps=CHUNK_STEPS,
        time_units_per_wall_second=1.0 / combo["seconds_per_time_unit"],
        builds=combo["builds"], factorizations=combo["factorizations"],
        cg_iterations=combo["cg_iterations"], solves=combo["solves"],
        E_rel=rel(combo["E_mean"], ref_run["E_mean"]), H_rel=rel(combo["H_mean"], ref_run["H_mean"]),
        V_H_rel=rel(combo["V_H"], ref_run["V_H"]))


def write_table(payload):
    """``results/bench_performance.md``: every knob's rows and the recommended setting."""
    chol = payload["cholesky_798_s"]
    lines = ["# Speed against error of every knob (paper bed, u = 0.3, St = 10)", "",
             f"One 798x798 Cholesky in this run: {chol * 1e3:.2f} ms. Reference: knobs "
             f"{payload['reference']['knobs']}, dt {payload['reference']['dt']}; runs of "
             f"{payload['run_time']:g} a/U0 from the same fluidized state, one knob varied "
             f"from the base {payload.get('base', {}).get('knobs')} at a time. dV/V: max |dV| "
             "/ max |V| of a fixed configuration with only this knob changed from the "
             "reference; step / Cholesky: median over chunks of "
             f"{CHUNK_STEPS} steps, each against a Cholesky timed just before it, in the run "
             "(shortly after the flow is switched on) and in the developed bubbling bed (from "
             "t = 1000 a/U0 of the quick grid's (0.3, 10) point); dE, dH, dV_H: relative "
             "differences of the run averages.", "",
             "| knob | value | dV/V | step / Cholesky | a/U0 per s | developed bed: step / "
             "Cholesky | a/U0 per s | dE | dH | dV_H |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for knob, rows in payload["knobs"].items():
        for r in rows:
            d = r.get("developed") or {}
            dev = (f"{d['step_per_cholesky']:.2f} | {d['time_units_per_wall_second']:.2f}"
                   if d else "- | -")
            lines.append(f"| {knob} | {_fmt(r['value'])} | {r['velocity_error']:.2e} | "
                         f"{r['step_per_cholesky']:.2f} | {1 / r['seconds_per_time_unit']:.2f} | "
                         f"{dev} | {r['E_rel']:.2%} | {r['H_rel']:.2%} | {r['V_H_rel']:.2%} |")
    for label, what in (("recommended", f"per knob the cheapest setting with observables "
                                         f"within {OBS_TOL:.0%} and dV/V < {VEL_TOL:g}, cost "
                                         "per simulated time in the developed bed, costs "
                                         f"within {COST_TIE:.0%} counting as equal and going "
                                         "to the more accurate; then "
                                         f"{' and '.join(SECOND_PASS)} re-chosen at that "
                                         "combination"),
                        ("fastest", "per knob the cheapest setting within the same error "
                                    "bounds, ties or not"),
                        ("recommended_default_dt", f"the recommended knobs at the default "
                                                   f"time step {DEFAULT_DT}")):
        r = payload.get(label + "_run")
        if r is None:
            continue
        q = r.get("step_per_cholesky_quartiles", [float("nan")] * 2)
        lines += ["", f"**{label.capitalize().replace('_', ' ')}** ({what}): knobs {r['knobs']}, dt {r['dt']}: "
                  f"{r['seconds_per_step'] * 1e3:.2f} ms/step; {r['step_per_cholesky']:.2f} "
                  f"Cholesky(798) per step (median over {r.get('chunks', 1)} chunks of "
                  f"{r.get('chunk_steps', '-')} steps, each against a Cholesky timed just before "
                  f"it; quartiles {q[0]:.2f}-{q[1]:.2f}), {r['time_units_per_wall_second']:.2f} "
                  f"a/U0 per wall second on one core; dE {r['E_rel']:.2%}, dH {r['H_rel']:.2%}, "
                  f"dV_H {r['V_H_rel']:.2%}."]
        d = r.get("developed")
        if d:
            lines[-1] += (f" In the developed bed: {d['seconds_per_step'] * 1e3:.2f} ms/step, "
                          f"{d['step_per_cholesky']:.2f} Cholesky(798) per step (median over "
                          f"{d['chunks']} chunks, quartiles {d['quartiles'][0]:.2f}-"
                          f"{d['quartiles'][1]:.2f}; far field built {d['builds']} times in "
                          f"{d['solves']} solves), {d['time_units_per_wall_second']:.2f} a/U0 per "
                          "wall second.")
    lines.append("")
    (RESULTS / "bench_performance.md").write_text("\n".join(lines))


def plot(payload):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    knobs = list(payload["knobs"])
    fig, axes = plt.subplots(2, len(knobs), figsize=(3.3 * len(knobs), 6.5))
    for c, knob in enumerate(knobs):
        rows = payload["knobs"][knob]
        cost = [r["step_per_cholesky"] for r in rows]
        if knob != "dt":
            ax = axes[0, c]
            ax.loglog([max(r["velocity_error"], 1e-16) for r in rows],
                      [r["solve_per_cholesky"] for r in rows], "o-")
            for r in rows:
                ax.annotate(_fmt(r["value"]), (max(r["velocity_error"], 1e-16),
                                               r["solve_per_cholesky"]), fontsize=7)
            ax.set_xlabel("max |ΔV| / max |V|")
            ax.set_ylabel("solve / Cholesky(798)")
        else:
            axes[0, c].axis("off")
        ax = axes[1, c]
        for key, m in (("E_rel", "o-"), ("H_rel", "s-"), ("V_H_rel", "^-")):
            ax.loglog([max(r[key], 1e-6) for r in rows], cost, m, label=key.replace("_rel", ""))
        dev = [(r.get("developed") or {}).get("step_per_cholesky", np.nan) for r in rows]
        ax.loglog([max(r["E_rel"], 1e-6) for r in rows], dev, "o--", mfc="none", color="C0",
                  label="E (cost in the developed bed)")
        for r in rows:
            ax.annotate(_fmt(r["value"]), (max(r["E_rel"], 1e-6), r["step_per_cholesky"]),
                        fontsize=7)
        ax.axvline(0.01, color="k", ls=":", lw=0.8)
        ax.set_xlabel("relative change of the observable")
        ax.set_ylabel("step / Cholesky(798)")
        ax.set_title(knob)
        ax.legend(fontsize=7)
    fig.suptitle(f"paper bed at (u, St) = ({payload['flow']}, {payload['stokes']}): speed vs error")
    save_figure(fig, "bench_performance")


if __name__ == "__main__":
    main()
