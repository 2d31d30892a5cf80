"""Command-line interface ``ase-fluidbed`` (thin layer: argument parsing and files).

Every knob is named in the paper's terms; units are reduced (:mod:`ase_fluidbed.units`):
lengths in sphere radii a, velocities in the single-sphere settling speed U0, times in a/U0.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def _add_model_arguments(p, point=True):
    from .presets import DEFAULT_PRESET, PRESETS

    if point:
        g = p.add_argument_group("model (paper eqs. 1-2)")
        g.add_argument("--flow", type=float, default=None,
                       help="fluid flow rate u_inf along +z [U0] (paper: 0.05 ... 0.8; "
                            "default 0.3)")
        g.add_argument("--stokes", type=float, default=None,
                       help="effective Stokes number St, the velocity relaxation time [a/U0] "
                            "(paper: 0.1 ... 100; default 10, with --si the bare St_0)")
        g.add_argument("--si", default=None, metavar="radius=..,rho_p=..,rho_f=..,mu=..,u_sup=..",
                       help="a bed in SI units: particle radius [m], particle and fluid "
                            "densities [kg/m^3], viscosity [Pa s], superficial velocity "
                            "[m/s] (optional g [m/s^2]); sets --flow = u_sup/U0, prints the "
                            "reduced parameters and the times in seconds")
    fast, paper = PRESETS["fast"], PRESETS["paper"]
    h = p.add_argument_group(
        "numerics (appendix A, B): a preset, each knob overriding it (default: the preset's)")
    h.add_argument("--preset", choices=sorted(PRESETS), default=DEFAULT_PRESET,
                   help="named numerics (ase_fluidbed.presets): 'fast' (default; dt 0.5, "
                        "second-order integrator, ~11x faster, long-time averages checked "
                        "against 'paper' in benchmarks/bench_throughput.py), 'paper' (the "
                        "paper's model solved strictly: M_inf every step, dt 0.05), "
                        "'reference' (tight)")
    h.add_argument("--ewald-tol", "--tol", dest="ewald_tol", type=float, default=None,
                   help="Ewald accuracy of the periodic far field M_inf (Beenakker 1986) "
                        f"[1/(6 pi mu a)]; fast {fast.knobs['ewald_tol']:g}, paper "
                        f"{paper.knobs['ewald_tol']:g} (--tol: accepted alias)")
    h.add_argument("--lub-cutoff", type=float, default=None,
                   help="centre distance [a] below which pairs get lubrication "
                        "R_lub = R_2B - (M_2B)^-1 (Jeffrey & Onishi 1984): part of the model "
                        "(the remainder decays like r^-4), 4 in every preset")
    h.add_argument("--min-gap", type=float, default=None,
                   help="smallest gap [a] in the two-body functions: the paper's "
                        "appendix B cut-off length; 1e-6 in every preset")
    h.add_argument("--no-lubrication", action="store_true",
                   help="far field only: R = (M_inf)^-1")
    h.add_argument("--far-field-refresh", type=float, default=None,
                   help="rebuild M_inf only after a sphere moved this far [a] (0 = every "
                        "step, the paper's model); 0 in the fast and paper presets")
    h.add_argument("--linear-solver", choices=("direct", "mixed", "cg", "matrix_free"),
                   default=None,
                   help="R_MM solve: a Cholesky factorization every step (direct; paper), a "
                        "single-precision one refined by conjugate gradients to --solve-rtol "
                        "(mixed; fast), conjugate gradients preconditioned with an earlier "
                        "factorization (cg), or no dense matrix at all: spectral Ewald "
                        "products and sparse lubrication in GMRES to --solve-rtol (matrix_free; "
                        "large 3D beds)")
    h.add_argument("--solve-rtol", "--cg-tol", dest="solve_rtol", type=float, default=None,
                   help="relative residual at which the conjugate gradients of "
                        "--linear-solver mixed or cg, or the GMRES of matrix_free, stop; "
                        f"fast {fast.knobs['solve_rtol']:g} (--cg-tol: accepted alias)")
    h.add_argument("--far-field-precision", choices=("double", "single"), default=None,
                   help="arithmetic of the far-field inversion (M_inf)^-1: single is ~2x "
                        "faster, velocity error ~3e-6 of max |V| on the paper's bed; fast "
                        "single, paper double")
    h.add_argument("--integrator", choices=("frozen", "linear"), default=None,
                   help="time integrator of eq. (1): V frozen over a step (first order; "
                        "paper) or linear in time from the last two solves (second order; "
                        "fast)")
    s = p.add_argument_group("scene")
    s.add_argument("--scene", default="paper_bed",
                   help="scene name; 'paper_bed' = 256 mobile + 10 fixed spheres, cell "
                        "(34, 2, 100), settled at u_inf = 0 (paper Sec. II); "
                        "'tall_paper_bed' = the same in a cell (34, 2, 200); "
                        "'wide_paper_bed_x2' (x4, x8) = 2 (4, 8) times as wide, with as "
                        "many spheres per width")
    if point:
        s.add_argument("--seed", type=int, default=0, help="seed of the initial bed (default 0)")


SI_KEYS = {"radius": "radius", "rho_p": "particle_density", "rho_f": "fluid_density",
           "mu": "viscosity", "g": "gravity"}


def parse_si(text):
    """``"radius=..,rho_p=..,rho_f=..,mu=..,u_sup=.."`` -> (PhysicalSystem, u_sup [m/s])."""
    from .units import PhysicalSystem

    values = {}
    for item in text.split(","):
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or key not in (*SI_KEYS, "u_sup"):
            raise ValueError(f"--si: expected key=value with keys {sorted((*SI_KEYS, 'u_sup'))}, "
                             f"got {item!r}")
        try:
            values[key] = float(value)
        except ValueError:
            raise ValueError(f"--si: {key} must be a number, got {value!r}") from None
    missing = {"radius", "rho_p", "rho_f", "mu", "u_sup"} - set(values)
    if missing:
        raise ValueError(f"--si: missing {sorted(missing)}")
    u_sup = values.pop("u_sup")
    if not u_sup >= 0:
        raise ValueError(f"--si: u_sup must be >= 0 [m/s], got {u_sup!r}")
    return PhysicalSystem(**{SI_KEYS[k]: v for k, v in values.items()}), u_sup


def _point(args):
    """``(flow, stokes, system)`` of the command line: reduced, or from ``--si``."""
    if args.si is None:
        return (0.3 if args.flow is None else args.flow,
                10.0 if args.stokes is None else args.stokes, None)
    if args.flow is not None:
        raise ValueError("give the flow either as --flow (reduced) or as u_sup in --si, not both")
    system, u_sup = parse_si(args.si)
    stokes = system.bare_stokes if args.stokes is None else args.stokes
    return system.flow(u_sup), stokes, system


def _print_si(system, flow, stokes, atoms=None):
    print(f"SI bed: a = {system.radius:g} m, rho_p = {system.particle_density:g}, rho_f = "
          f"{system.fluid_density:g} kg/m^3, mu = {system.viscosity:g} Pa s")
    print(f"  U0 = {system.settling_velocity:.4g} m/s, a/U0 = {system.time_unit:.4g} s, "
          f"6 pi mu a U0 = {system.force_unit:.4g} N, Re_p = {system.particle_reynolds:.3g}")
    print(f"  u_inf = {flow:.4g} U0 (superficial {system.superficial_velocity(flow):.4g} m/s), "
          f"bare St_0 = {system.bare_stokes:.4g}; this run: St = {stokes:.4g}")
    if atoms is not None:
        from .calculator import StokesianCalculator

        probe = atoms.copy()
        # the resistance matrix is the dense path's, at any size
        probe.calc = StokesianCalculator(flow=flow, preset="paper", matrix_free_above=None)
        r = probe.calc.mean_self_resistance(probe)
        print(f"  appendix eq. st-mean: <R_c> of the starting bed = {r:.4g}, St_0/<R_c> = "
              f"{system.effective_stokes(r):.3g} (set by the lubrication cut-off min_gap "
              "at the resting contacts; --stokes chooses the St of eq. (1))")


def _knobs(args):
    """The knobs given on the command line (None: the preset's)."""
    knobs = dict(ewald_tol=args.ewald_tol, lub_cutoff=args.lub_cutoff, min_gap=args.min_gap,
                 far_field_refresh=args.far_field_refresh, linear_solver=args.linear_solver,
                 solve_rtol=args.solve_rtol, far_field_precision=args.far_field_precision)
    knobs = {k: v for k, v in knobs.items() if v is not None}
    if args.no_lubrication:
        knobs["lubrication"] = False
    return knobs


def _resolved(args):
    """The preset of the command line with its overrides (a Preset) and the other knobs."""
    from .presets import CALCULATOR_KNOBS, resolve_preset

    knobs = _knobs(args)
    preset = resolve_preset(args.preset, timestep=getattr(args, "dt", None),
                            integrator=args.integrator,
                            **{k: knobs.pop(k) for k in CALCULATOR_KNOBS if k in knobs})
    return preset, knobs


def _steps(preset):
    """The time step of ``preset`` in words: one value, or its St rule."""
    if not preset.stokes_timesteps:
        return f"{preset.timestep:g}"
    return ", ".join(f"{dt:g} at St >= {st:g}" for st, dt in preset.stokes_timesteps)


def _cmd_sweep(args):
    from .sweep import (FULL_RUN, PAPER_FLOWS, PAPER_STOKES, QUICK_POINTS, QUICK_RUN,
                        full_grid_points, grid, run_sweep)

    run = dict(QUICK_RUN if args.grid == "quick" else FULL_RUN)
    for key in ("total_time", "sample_interval"):
        if getattr(args, key) is not None:
            run[key] = getattr(args, key)
    preset, extra = _resolved(args)
    # each point takes the preset's step at its St (a step given with --dt: at every St)
    run["dt"] = preset.timestep_at
    seeds = args.seeds or [0]
    if args.flows or args.stokes_values:
        points = grid(args.flows or PAPER_FLOWS, args.stokes_values or PAPER_STOKES, seeds)
    elif args.grid == "quick":
        points = [(u, st, sd) for u, st in QUICK_POINTS for sd in seeds]
    elif args.seeds:
        points = grid(PAPER_FLOWS, PAPER_STOKES, seeds)
    else:
        points = full_grid_points()
    knobs = {**preset.simulate_knobs(), **extra}
    if args.scene != "paper_bed":
        knobs["scene"] = args.scene
    simulate = None
    if args.out is None:
        args.out = "results/paper_quick" if args.grid == "quick" else "results/paper_full"
    print(f"{len(points)} points x {run['total_time']:g} a/U0 -> {args.out} (preset "
          f"{preset.name}, dt {_steps(preset)}, knobs {knobs})")
    res = run_sweep(None, None, out_dir=args.out, points=points, n_workers=args.workers,
                    simulate=simulate,
                    scheduler=args.scheduler, retries=args.retries, force=args.force,
                    knobs=knobs, summarize_kwargs={"msd": not args.no_msd}, **run)
    print(f"{res.computed} computed, {res.skipped} skipped, {res.failed} failed -> {res.table}")
    if args.report:
        from .report import write_report

        print(write_report(args.out))
    return 0 if res.failed == 0 else 1


def _cmd_analyse(args):
    from .analysis import summarize_run
    from .sweep import write_json_atomic

    s = summarize_run(args.trajectory, args.flow, args.stokes, msd=not args.no_msd,
                      window=None if args.window is None else tuple(args.window))
    out = Path(args.out) if args.out else Path(args.trajectory).with_name("summary.json")
    write_json_atomic(out, s)
    rows = [("E_mean", "E_err", "U0^2"), ("H_mean", "H_err", "a"), ("V_H", None, "a^2"),
            ("D_p", "D_p_err", "a U0"), ("mu_e", "mu_e_err", "1/a"),
            ("c4c2", "c4c2_err", ""), ("time_window", None, "a/U0")]
    print(f"u_inf = {args.flow:g}, St = {args.stokes:g}: phase {s.get('phase')}")
    for key, err, unit in rows:
        v = s.get(key)
        e = s.get(err) if err else None
        text = "n/a" if v is None else (f"{v:.5g}" + (f" +- {e:.2g}" if e is not None else ""))
        print(f"  {key:12s} {text} {unit}")
    print(f"summary: {out}")
    return 0


def _cmd_report(args):
    from .report import write_report

    numerics = args.numerics
    if numerics is None:
        default = Path("benchmarks") / "results" / "bench_throughput.json"
        numerics = default if default.exists() else None
    tall = args.tall_cell
    if tall is None:
        default = Path(args.results).parent / "tall_cell"
        tall = default if _same_run_settings(args.results, default) else None
    elif str(tall).lower() == "none":
        tall = None
    print(write_report(args.results, figures=not args.no_figures, numerics=numerics,
                       tall_cell=tall))
    return 0


def _same_run_settings(results, other, keys=("settings.run.knobs.preset",
                                              "settings.run.total_time")):
    """Whether sweep folder ``other`` exists and was run with the preset and run length of
    ``results`` (so that its points may stand beside them in a report)."""
    from .analysis import read_table

    paths = [Path(results) / "summary.csv", Path(other) / "summary.csv"]
    if not all(p.exists() for p in paths):
        return False
    a, b = (read_table(p) for p in paths)
    return all(k in a and k in b and {str(v) for v in a[k]} == {str(v) for v in b[k]}
               for k in keys)


def _announce_compile():
    """Say so when the numba kernels have not been compiled on this machine yet."""
    import os

    import ase_fluidbed

    root = os.environ.get("NUMBA_CACHE_DIR") or os.path.dirname(ase_fluidbed.__file__)
    if not any(Path(root).rglob("*.nbi")):
        print("compiling the numerical kernels (numba) once for this machine: ~50 s; later "
              "runs start at once", flush=True)


def _cmd_run(args):
    from .analysis import summarize_run
    from .io import h5md_frame_count, read_h5md, read_h5md_observables, write_extxyz
    from .movie import snapshots_figure, write_movie
    from .runner import RunInterrupted, simulate_point

    t_start = time.perf_counter()
    _announce_compile()

    preset, extra = _resolved(args)
    flow, stokes, system = _point(args)
    args.flow, args.stokes = flow, stokes
    if system is not None:
        from .scenes import get_scene

        _print_si(system, flow, stokes, get_scene(args.scene, seed=args.seed, progress=True))
    out = Path(args.out)
    dt = preset.timestep_at(args.stokes)
    print(f"preset {preset.name} (dt {dt:g} a/U0 at St = {args.stokes:g}, "
          f"{preset.integrator} integrator"
          + (f"; overrides: {', '.join(preset.overrides)}" if preset.overrides else "") + ")")
    try:
        res = simulate_point(args.flow, args.stokes, seed=args.seed, total_time=args.time,
                             dt=dt if "timestep" in preset.overrides else None,
                             sample_interval=args.write_every, out_dir=out,
                             scene=args.scene, checkpoint_interval=args.checkpoint_every,
                             resume=args.resume, progress=True, **preset.simulate_knobs(),
                             **extra)
    except RunInterrupted as exc:
        print(f"\ninterrupted: trajectory flushed, checkpoint {exc.checkpoint}; "
              f"continue with the same command plus --resume", file=sys.stderr)
        return 128 + int(exc.signum)
    traj = res["trajectory"]
    n_frames = h5md_frame_count(traj)
    xyz_every = max(1, int(round(args.extxyz_every / args.write_every)))
    frames = read_h5md(traj, index=slice(None, None, xyz_every))
    xyz = out / "trajectory.extxyz"
    write_extxyz(xyz, frames, times=[a.info.get("time") for a in frames])
    obs = read_h5md_observables(traj)
    data = np.column_stack([obs["time"], obs["E"], obs["H"]])
    np.savetxt(out / "observables.csv", data, delimiter=",", header="time,E,H", comments="")
    _plot_observables(data, out / "observables.png", args)
    t_end = float(data[-1, 0])
    try:
        summary = summarize_run(traj, args.flow, args.stokes, msd=False)
    except ValueError as exc:  # too short a run for window averages
        summary = None
        print(f"\nno averages: {exc}")
    t0 = summary["t_start"] if summary and summary["t_start"] is not None else 0.0
    snaps = snapshots_figure(traj, out / "snapshots.png",
                             np.linspace(t0 + 0.25 * (t_end - t0), t_end, 4),
                             title=f"u∞ = {args.flow:g}, St = {args.stokes:g}")
    movie = None
    if not args.no_movie:
        movie = write_movie(traj, out / "movie.mp4",
                            every=max(1, int(round(args.movie_every / args.write_every))),
                            title=f"u∞ = {args.flow:g}, St = {args.stokes:g}", shade=True,
                            progress=True)
    t_wall = time.perf_counter() - t_start
    steps = res["steps_this_call"]
    print()
    if steps:
        print(f"{steps} steps in {res['seconds']:.1f} s ({1e3 * res['seconds_per_step']:.1f} ms/step): "
              f"{steps * dt / res['seconds']:.3g} a/U0 per wall second")
    print(f"trajectory: {traj} (H5MD, {n_frames} frames: ase gui / ase.io.read / "
          f"MDAnalysis.Universe) and {xyz} (every {xyz_every} frames)")
    print(f"observables: {out / 'observables.csv'}, {out / 'observables.png'}; snapshots: {snaps}"
          + (f"; movie: {movie}" if movie else ""))
    print(f"look at it: ase-fluidbed view {out}\n")
    if summary is None:
        print(f"wall time {t_wall:.1f} s in all")
        return 0
    E, H, VH = summary["E_mean"], summary["H_mean"], summary["V_H"]
    window = f"[{summary['t_start']:g}, {summary['t_end']:g}] a/U0"
    print(f"u_inf = {args.flow:g}, St = {args.stokes:g} over the developed part {window} "
          f"({summary['window_method']}):")
    print(f"  E-bar = {E:.4g} +- {summary['E_err']:.2g} U0^2   H-bar = {H:.4g} +- "
          f"{summary['H_err']:.2g} a   V_H = {VH:.4g} +- {summary['V_H_err']:.2g} a^2")
    print(f"  phase: {summary['phase']} (from E-bar and V_H)   wall time {t_wall:.1f} s in all"
          + (f" ({system.seconds(t_end):.3g} s of the SI bed)" if system is not None else ""))
    return 0


def _plot_observables(data, path, args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax[0].plot(data[:, 0], data[:, 1])
    ax[0].set_ylabel("E(t) [U0²]")
    ax[1].plot(data[:, 0], data[:, 2])
    ax[1].set_ylabel("H(t) [a]")
    ax[1].set_xlabel("t [a/U0]")
    ax[0].set_title(f"{args.scene}: u∞ = {args.flow:g}, St = {args.stokes:g}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _cmd_velocities(args):
    from .calculator import StokesianCalculator
    from .scenes import get_scene
    from .spheres import fixed_mask

    for flag, value in (("--stokes", args.stokes), ("--integrator", args.integrator)):
        if value is not None:
            raise ValueError(f"{flag} does not enter the terminal velocities of eq. (2) "
                             "(they depend on positions and the flow only); drop it")
    atoms = get_scene(args.scene, seed=args.seed, progress=True)
    preset, extra = _resolved(args)
    args.flow, args.stokes, system = _point(args)
    if system is not None:
        _print_si(system, args.flow, args.stokes, atoms)
    atoms.calc = StokesianCalculator(flow=args.flow, preset=preset.name,
                                     **preset.calculator_knobs(), **extra)
    t0 = time.perf_counter()
    v = atoms.calc.get_terminal_velocities(atoms)
    dt = time.perf_counter() - t0
    mobile = ~fixed_mask(atoms)
    print(f"terminal velocities of {mobile.sum()} mobile spheres at u_inf = {args.flow:g} "
          f"(solve: {dt:.3f} s)")
    print(f"  mean V_z = {v[mobile, 2].mean():.6f} U0, max |V| = {np.abs(v[mobile]).max():.6f} U0")
    return 0


def view_command(run_dir, frames=None):
    """The ``ase gui`` command line that shows a run (argv list).

    Picks ``trajectory.h5md`` (read through the package's ASE I/O plugin) or else
    ``trajectory.extxyz`` in ``run_dir`` (or takes a trajectory file itself); a planar
    bed (all spheres at one y) is turned to show its x-z plane (``-R -90x``: ASE looks
    down z by default, which shows the planar bed edge-on).
    """
    from .io import read_h5md

    path = Path(run_dir)
    if path.is_dir():
        for name in ("trajectory.h5md", "trajectory.extxyz"):
            if (path / name).exists():
                path = path / name
                break
        else:
            raise FileNotFoundError(f"{run_dir} holds no trajectory.h5md or trajectory.extxyz "
                                    "(ase-fluidbed run writes both)")
    elif not path.exists():
        raise FileNotFoundError(f"no such run folder or trajectory: {run_dir}")
    if path.suffix == ".h5md":
        first = read_h5md(path, index=0)
    else:
        import ase.io

        first = ase.io.read(path, index=0)
    y = first.positions[:, 1]
    planar = bool(np.ptp(y) < 1e-9)
    argv = [sys.executable, "-m", "ase", "gui"]
    if planar:
        argv += ["-R", "-90x"]
    target = str(path) if frames is None else f"{path}@{frames}"
    return argv + [target]


def _cmd_view(args):
    import subprocess

    argv = view_command(args.run_dir, args.frames)
    print(" ".join(argv[1:]).replace("-m ase", "ase", 1))
    if args.print_only:
        return 0
    return subprocess.call(argv)


def _cmd_movie(args):
    from .movie import write_movie

    path = Path(args.run_dir)
    traj = path / "trajectory.h5md" if path.is_dir() else path
    if not traj.exists():
        raise FileNotFoundError(f"no trajectory.h5md in {args.run_dir}")
    out = Path(args.out) if args.out else traj.with_name("movie.mp4")
    written = write_movie(traj, out, every=args.every, fps=args.fps, shade=args.shade,
                          title=args.title or traj.parent.name, progress=True)
    print(f"movie: {written}")
    return 0


def _cmd_fluidization(args):
    import json

    from .analysis.fluidization import fluidization_point, minimum_fluidization, plot_fluidization

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    curve = []
    print(f"{'u_inf':>7} {'dP [6pi mu U0/a]':>18} {'distributor':>12} {'contact load':>13} "
          f"{'(eq. 1)':>9} {'E-bar':>9}")
    for u in sorted(args.flows):
        r = fluidization_point(u, args.stokes, total_time=args.time, t_start=args.t_start,
                               seed=args.seed, preset=args.preset)
        curve.append(r)
        print(f"{u:7.3f} {r['pressure_drop']:10.4f} +- {r['pressure_drop_err']:.1g} "
              f"{r['distributor_pressure']:12.4f} {r['contact_fraction']:13.3f} "
              f"{r['contact_fraction_eq1']:9.3f} {r['E_mean']:9.3g}", flush=True)
    mf = minimum_fluidization(curve)
    fig = plot_fluidization(curve, out / "fluidization.png", u_c=args.u_c)
    (out / "curve.json").write_text(json.dumps(dict(curve=curve, minimum_fluidization=mf,
                                                    weight_pressure=curve[0]["weight_pressure"]),
                                               indent=1, default=float))
    if mf["u_mf"] is not None:
        print(f"minimum fluidization u_mf = {mf['u_mf']:.4f} +- {mf['u_mf_err']:.1g} U0 "
              f"(packed-bed line through {len(mf['flows'])} points meets the weight "
              f"{curve[0]['weight_pressure']:.4g})")
    print(f"curve: {out / 'curve.json'}, figure: {fig}")
    return 0


def build_parser():
    p = argparse.ArgumentParser(
        prog="ase-fluidbed",
        description="Stokesian-dynamics fluidized beds after Ichiki & Hayakawa "
                    "(reduced units: a, U0, a/U0).")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="simulate one (u_inf, St) point and write its trajectory",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _add_model_arguments(r)
    r.add_argument("--time", type=float, default=600.0,
                   help="simulated time [a/U0] (the bubbling bed at (0.3, 10) develops in "
                        "~270 a/U0)")
    r.add_argument("--dt", type=float, default=None,
                   help="time step [a/U0] (default: the preset's; fast 0.5, paper 0.05)")
    r.add_argument("--write-every", type=float, default=1.0,
                   help="time between H5MD trajectory frames [a/U0]")
    r.add_argument("--extxyz-every", type=float, default=5.0,
                   help="time between the frames of the extended-XYZ copy [a/U0]")
    r.add_argument("--movie-every", type=float, default=2.0,
                   help="time between movie frames [a/U0]")
    r.add_argument("--no-movie", action="store_true", help="skip movie.mp4")
    r.add_argument("--checkpoint-every", type=float, default=20.0,
                   help="time between checkpoints [a/U0]")
    r.add_argument("--resume", action="store_true",
                   help="continue from OUT/checkpoint.npz (after Ctrl-C, SIGTERM or a crash)")
    r.add_argument("--out", default="runs/point", help="output folder")
    r.set_defaults(func=_cmd_run)
    w = sub.add_parser("sweep", help="run a grid of (u_inf, St, seed) points on Dask",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                       description="Each point writes its trajectory and summary atomically "
                                   "under OUT/points/; a rerun skips finished points, a failed "
                                   "or killed worker's point is retried; OUT/summary.csv is "
                                   "the results table.")
    _add_model_arguments(w, point=False)
    w.add_argument("--grid", choices=("quick", "full"), default="quick",
                   help="quick: 16 points on the lines of the paper's figures; full: the "
                        "paper's 8 x 9 grid")
    w.add_argument("--flows", type=float, nargs="+", default=None,
                   help="explicit u_inf values [U0] (with --stokes-values: their product)")
    w.add_argument("--stokes-values", type=float, nargs="+", default=None,
                   help="explicit St values")
    w.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="bed seeds (default: 0; the full grid: 0, 1, 2 on the lines of "
                        "the paper's figures and 0 elsewhere, sweep.full_grid_points)")
    w.add_argument("--total-time", type=float, default=None,
                   help="run length per point [a/U0] (quick 2000, full 4000, sweep.FULL_RUN)")
    w.add_argument("--dt", type=float, default=None,
                   help="time step [a/U0] (default: the preset's)")
    w.add_argument("--sample-interval", type=float, default=None,
                   help="time between stored frames [a/U0] (1.0)")
    w.add_argument("--workers", type=int, default=2, help="local Dask workers")
    w.add_argument("--scheduler", default=None,
                   help="Dask scheduler address (tcp://host:8786) of your cluster; 'sync' "
                        "runs in this process")
    w.add_argument("--retries", type=int, default=2, help="retries of a failed point")
    w.add_argument("--force", action="store_true", help="recompute finished points")
    w.add_argument("--no-msd", action="store_true", help="skip the EinsteinMSD cross-check")
    w.add_argument("--report", action="store_true", help="then write fits, figures, report")
    w.add_argument("--out", default=None,
                   help="sweep folder (default results/paper_quick or results/paper_full)")
    w.set_defaults(func=_cmd_sweep)
    a = sub.add_parser("analyse", aliases=["analyze"],
                       help="observables with errors of one trajectory (paper Sec. III)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    a.add_argument("trajectory", help="H5MD trajectory (ase-fluidbed run / sweep output)")
    a.add_argument("--flow", type=float, required=True, help="u_inf of the run [U0]")
    a.add_argument("--stokes", type=float, required=True, help="St of the run")
    a.add_argument("--window", type=float, nargs=2, default=None, metavar=("T0", "T1"),
                   help="explicit averaging window Delta T [a/U0] (default: after the "
                        "minimum that follows the first peak of E(t))")
    a.add_argument("--no-msd", action="store_true", help="skip the EinsteinMSD cross-check")
    a.add_argument("--out", default=None, help="summary JSON (default: next to the trajectory)")
    a.set_defaults(func=_cmd_analyse)
    rp = sub.add_parser("report", help="phases, fits, verdicts, figures and report.md of a "
                                       "sweep",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    rp.add_argument("results", nargs="?", default="results/paper_full",
                    help="sweep folder with summary.csv")
    rp.add_argument("--no-figures", action="store_true", help="fits and table only")
    rp.add_argument("--numerics", default=None,
                    help="bench_throughput.json to quote (lubrication range, fast vs paper "
                         "at the corners); default benchmarks/results/bench_throughput.json "
                         "when it exists")
    rp.add_argument("--tall-cell", default=None,
                    help="sweep folder of grid points run in a taller cell, compared and "
                         "refitted; 'none': leave out (default: tall_cell next to the "
                         "results folder, when it ran the same preset and run length)")
    rp.set_defaults(func=_cmd_report)
    vw = sub.add_parser("view", help="open a run in ase gui, looking at the bed's x-z plane",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    vw.add_argument("run_dir", nargs="?", default="runs/point",
                    help="run folder (ase-fluidbed run --out) or a trajectory file")
    vw.add_argument("--frames", default=None,
                    help="frames to open, ASE's slice syntax (e.g. -1, ::10)")
    vw.add_argument("--print-only", action="store_true",
                    help="print the ase gui command instead of starting it")
    vw.set_defaults(func=_cmd_view)
    mv = sub.add_parser("movie", help="render a run to movie.mp4 (GIF without ffmpeg)",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    mv.add_argument("run_dir", nargs="?", default="runs/point",
                    help="run folder (with trajectory.h5md) or an H5MD file")
    mv.add_argument("--out", default=None, help="output file (default RUN_DIR/movie.mp4)")
    mv.add_argument("--every", type=int, default=1, help="use every n-th frame")
    mv.add_argument("--fps", type=int, default=20, help="frames per second")
    mv.add_argument("--shade", action="store_true",
                    help="shade the coarse-grained solid fraction")
    mv.add_argument("--title", default=None, help="title (default: the run folder)")
    mv.set_defaults(func=_cmd_movie)
    fz = sub.add_parser("fluidization",
                        help="pressure drop and contact load against u_inf (short runs)",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    fz.add_argument("--flows", type=float, nargs="+",
                    default=[0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.15, 0.2, 0.3, 0.4],
                    help="u_inf values [U0]")
    fz.add_argument("--stokes", type=float, default=10.0, help="St")
    fz.add_argument("--time", type=float, default=200.0, help="run length per flow [a/U0]")
    fz.add_argument("--t-start", type=float, default=100.0, help="start of the averages [a/U0]")
    fz.add_argument("--seed", type=int, default=0, help="seed of the bed")
    fz.add_argument("--preset", default="fast", help="numerics preset")
    fz.add_argument("--u-c", type=float, default=None,
                    help="u_c of the E-bar fit (paper eq. 6) to draw for comparison")
    fz.add_argument("--out", default="runs/fluidization", help="output folder")
    fz.set_defaults(func=_cmd_fluidization)
    v = sub.add_parser("velocities", help="print terminal velocities of the scene (eq. 2)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _add_model_arguments(v)
    v.set_defaults(func=_cmd_velocities)
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
