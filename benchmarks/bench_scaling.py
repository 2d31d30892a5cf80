"""Cost against size: seconds per step and how each part grows with N (issue: performance).

Scenes: the paper's planar bed (N = 266, 2N unknowns) and 3D beds of N = 266, 1000, 2000
and 4000 random spheres at volume fraction 0.3 in a cubic periodic cell, the lowest 4 %
fixed (a distributor).  For each, the parts of one time step are timed separately under
the thread policy the solver applies (:mod:`ase_fluidbed.threads`):

* ``far_field``: building ``M^inf`` (direct Ewald sum; the planar table for the paper bed);
* ``far_inverse``: ``(M^inf)^-1`` (LAPACK potrf + potri) -- with ``far_field_refresh`` both
  are paid once per refresh, not per step;
* ``lubrication``: pair search (cell list) and assembly of ``R_lub``;
* ``factor_solve``: Cholesky factorization of ``R_MM`` and the solve (``linear_solver="direct"``);
* ``cg_solve``: the warm-started CG of ``linear_solver="cg"`` after one step's motion
  (preconditioned with the factor of the previous step; iterations reported);
* ``collisions``: one step of the event-driven collision kernel (``U = V``, dt = 0.05).

Every time is also a ratio to one 798 x 798 Cholesky timed in the same run, and the
growth exponent between the two largest sizes is printed.  The dense direct path grows
like ``N^3`` in ``far_inverse`` and ``factor_solve``.  ``pme_matvec`` is the matrix-free
spectral Ewald product ``M^inf f`` (:mod:`ase_fluidbed.hydro.spectral_ewald`, ``O(N log N)``,
its error against the dense Ewald matrix reported); ``fast_matvec`` the fast product of
:mod:`ase_fluidbed.hydro.fast_ewald` (real-space pairs + NUFFT, 3D and planar, error
reported); with ``--matrix-free``, ``matrix_free_step`` is one full matrix-free solve of
the model (:class:`~ase_fluidbed.hydro.matrix_free.MatrixFreeSolver`, set-up included,
GMRES iterations reported) and ``step_matrix_free_s`` the step it makes with the
collisions: the smallest N where it beats ``step_direct_s`` is
``hydro.dense_limits.MATRIX_FREE_CROSSOVER`` (in unknowns).  For ``--pme-sizes`` only the
products and the matrix-free solves are timed (no dense matrix).

Whole steps (``--full-steps``, ``--planar-full-steps``; issue 17's targets): one
``EffectiveStokesDynamics`` step of the fast preset at u = 0.3, St = 10, dt 0.5 (far field,
lubrication, collisions, bookkeeping), each size in its own process on one thread (its
peak memory is reported), matrix-free and, up to ``--dense-max`` unknowns, the dense
``"mixed"`` path: where the two cross is ``MATRIX_FREE_CROSSOVER``.

Run: ``python benchmarks/bench_scaling.py [--sizes 266 1000 2000 4000] [--matrix-free]``
(on a quiet machine: ``--sizes 266 1000 2000 4000 --pme-sizes 8000 16000 --matrix-free``;
whole steps: ``--only-full-steps --full-steps 1000 2000 4000 10000 16000
--planar-full-steps 1024 2048 4096``).
Saves ``results/bench_scaling.json`` and ``results/bench_scaling.png``.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from _common import cholesky_unit, machine, median_time, save  # noqa: E402

from ase_fluidbed.collisions import advance_with_collisions  # noqa: E402
from ase_fluidbed.hydro import HydroSettings  # noqa: E402
from ase_fluidbed.hydro.iterative import cholesky_factor, preconditioned_cg  # noqa: E402
from ase_fluidbed.hydro.resistance import (_components, _linear_system, _mobility,  # noqa: E402
                                           _spd_inverse, far_field_resistance)
from ase_fluidbed.hydro.lubrication import lubrication_matrix  # noqa: E402
from ase_fluidbed.hydro.spectral_ewald import (SpectralEwaldMobility,  # noqa: E402
                                               far_field_terminal_velocities)

PARTS = ("far_field", "far_inverse", "lubrication", "factor_solve", "cg_solve", "collisions",
         "pme_matvec", "dense_matvec", "fast_matvec", "matrix_free_step")


def random_bed(n, phi=0.3, seed=0):
    """``n`` non-overlapping spheres at volume fraction ``phi`` in a cube; lowest 4 % fixed."""
    rng = np.random.default_rng(seed)
    box = (n * 4.0 / 3.0 * np.pi / phi) ** (1 / 3)
    cell = np.full(3, box)
    # random sequential addition with a cell list (O(N))
    nb = max(1, int(box / 2.0))
    h = box / nb
    grid = {}
    pos = []
    while len(pos) < n:
        p = rng.uniform(0, box, 3)
        c = tuple((p // h).astype(int) % nb)
        ok = True
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    for q in grid.get(((c[0] + dx) % nb, (c[1] + dy) % nb, (c[2] + dz) % nb), ()):
                        d = pos[q] - p
                        d -= cell * np.rint(d / cell)
                        if d @ d < 4.0 * 1.0001:
                            ok = False
                            break
        if ok:
            grid.setdefault(c, []).append(len(pos))
            pos.append(p)
    pos = np.array(pos)
    fixed = np.zeros(n, bool)
    fixed[np.argsort(pos[:, 2])[:max(1, n // 25)]] = True
    return pos, cell, fixed


def paper_scene():
    from ase_fluidbed.scenes import paper_bed
    from ase_fluidbed.spheres import fixed_mask

    atoms = paper_bed()
    return atoms.positions.copy(), np.diag(atoms.cell[:]).copy(), fixed_mask(atoms)


def time_matrix_free(pos, cell, fixed, comps, tol, t, out, dense=None):
    """The fast product (and its error against ``dense``) and one matrix-free solve."""
    from ase_fluidbed.hydro.fast_ewald import FastEwaldMobility
    from ase_fluidbed.hydro.matrix_free import MatrixFreeSolver

    op = FastEwaldMobility(cell, tol, components=comps, n=len(pos))
    op.bind(pos)
    f = np.random.default_rng(1).standard_normal((len(pos), len(comps)))
    t["fast_matvec"] = median_time(lambda: op.apply(f), 3)
    out["fast_matvec_modes"] = list(op.params.modes)
    if dense is not None:
        ref = (dense @ f.ravel()).reshape(f.shape)
        out["fast_matvec_error"] = float(np.abs(op.apply(f) - ref).max() / np.abs(ref).max())
    if out.get("with_matrix_free"):
        t0 = time.perf_counter()
        solver = MatrixFreeSolver(cell, components=comps, ewald_tol=tol, n=len(pos),
                                  solve_rtol=1e-6)
        _, info = solver.solve(pos, fixed, flow=0.3)
        t["matrix_free_step"] = time.perf_counter() - t0
        out["matrix_free_iterations"] = info["iterations"]


def time_parts(pos, cell, fixed, chol, tol=1e-6, repeat=3, matrix_free=False):
    from ase_fluidbed.threads import kernel_threads, limit_threads

    settings = HydroSettings(ewald_tol=tol)
    comps = _components(pos, "auto")
    n_unk = len(comps) * len(pos)
    out = dict(n=len(pos), unknowns=n_unk, planar=len(comps) == 2,
               threads=kernel_threads(n_unk), with_matrix_free=matrix_free)
    with limit_threads(kernel_threads(n_unk)):
        t = {}
        m = None

        def far():
            nonlocal m
            m = _mobility(pos, cell, tol, None, comps, settings)

        t["far_field"] = median_time(far, repeat, warmup=0 if len(pos) > 1500 else 1)
        t["far_inverse"] = median_time(lambda: _spd_inverse(m, "M"), repeat,
                                       warmup=0 if len(pos) > 1500 else 1)
        far_inv = far_field_resistance(pos, cell, settings, comps)
        t["lubrication"] = median_time(
            lambda: lubrication_matrix(pos, cell, components=comps, out=far_inv.copy()), repeat)
        system = _linear_system(pos, cell, fixed, settings, 0.3, -1.0, None, far_inv)

        def direct():
            f = cholesky_factor(system.r_mm)
            from scipy.linalg import lapack
            lapack.dpotrs(f, system.rhs)

        t["factor_solve"] = median_time(direct, repeat, warmup=0 if len(pos) > 1500 else 1)
        # one step of motion: the spheres move along their terminal velocities by dt = 0.05
        factor = cholesky_factor(system.r_mm)
        from scipy.linalg import lapack
        x0 = lapack.dpotrs(factor, system.rhs)[0]
        v = np.zeros_like(pos)
        mob = ~fixed
        rel = x0.reshape(-1, len(comps))
        v[np.ix_(np.flatnonzero(mob), comps)] = rel
        v[mob, 2] += 0.3
        res = advance_with_collisions(pos, v, v, fixed, cell, 0.05, 10.0)
        moved = res.positions
        sys2 = _linear_system(moved, cell, fixed, settings, 0.3, -1.0, None, far_inv)
        its = []

        def cg():
            x, k, ok = preconditioned_cg(sys2.r_mm, sys2.rhs, factor, x0=x0, rtol=1e-8,
                                         maxiter=200)
            its.append(k if ok else -k)

        t["cg_solve"] = median_time(cg, repeat, warmup=0)
        t["collisions"] = median_time(
            lambda: advance_with_collisions(pos, v, v, fixed, cell, 0.05, 10.0), repeat)
        if len(comps) == 3:
            op = SpectralEwaldMobility(cell, tol)
            f = np.random.default_rng(1).standard_normal(pos.shape)
            t["pme_matvec"] = median_time(lambda: op.matvec(pos, f), repeat)
            dense = (m @ f.ravel()).reshape(pos.shape)
            out["pme_matvec_error"] = float(np.abs(op.matvec(pos, f) - dense).max()
                                            / np.abs(dense).max())
            t["dense_matvec"] = median_time(lambda: m @ f.ravel(), repeat)
        time_matrix_free(pos, cell, fixed, comps, tol, t, out, dense=m)
    out["seconds"] = t
    out["per_cholesky"] = {k: s / chol for k, s in t.items()}
    out["cg_iterations"] = its[-1]
    out["step_direct_s"] = t["far_field"] + t["far_inverse"] + t["lubrication"] \
        + t["factor_solve"] + t["collisions"]
    if "matrix_free_step" in t:
        out["step_matrix_free_s"] = t["matrix_free_step"] + t["collisions"]
    return out


ONE_THREAD = {"ASE_FLUIDBED_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}


def full_step_atoms(n, planar):
    """The bed of a timed full step: 3D ``random_bed(n)`` (phi = 0.3, lowest 4 % fixed), or
    planar the paper's bed widened to ``n`` mobile spheres (``scenes.wide_paper_bed``,
    ``n / 256`` times as wide, unsettled: 4096 mobile + 160 fixed in (544, 2, 100))."""
    from ase_fluidbed.scenes import PAPER_N_MOBILE, wide_paper_bed
    from ase_fluidbed.spheres import make_spheres

    if planar:
        if n % PAPER_N_MOBILE:
            raise ValueError(f"planar full steps take multiples of {PAPER_N_MOBILE} mobile "
                             f"spheres, got {n}")
        return wide_paper_bed(n // PAPER_N_MOBILE, settled=False, cache=False)
    pos, cell, fixed = random_bed(n)
    return make_spheres(pos, cell, fixed=fixed, velocities=np.zeros_like(pos))


def time_full_steps(n, planar, linear_solver, steps=4, dt=0.5, stokes=10.0):
    """Seconds of whole time steps of ``EffectiveStokesDynamics`` (fast preset, u = 0.3).

    The first step pays the set-up (operator, pair lists, symbolic factorization) and two
    solves; the later ones one solve each (the refresh after the step) plus the collision
    step, as in a run.  Returns the first step, the median of the others and their parts.
    """
    import resource

    from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator

    from _common import cholesky_unit

    chol_before = cholesky_unit()
    atoms = full_step_atoms(n, planar)
    atoms.calc = StokesianCalculator(flow=0.3, preset="fast", linear_solver=linear_solver,
                                     matrix_free_above=None)
    dyn = EffectiveStokesDynamics(atoms, stokes=stokes, timestep=dt)
    walls, parts = [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        dyn.run(1)
        walls.append(time.perf_counter() - t0)
        parts.append({k: dyn.last_step[k] for k in ("seconds_hydro", "seconds_collisions",
                                                   "collisions")})
    later = parts[1:] or parts
    solver = atoms.calc.solver
    # the unit timed around the steps in this process: a shared machine's speed drifts
    # between processes, and a ratio is only as good as its unit's conditions
    chol = 0.5 * (chol_before + cholesky_unit())
    step = float(np.median(walls[1:] or walls))
    return dict(n=n, planar=planar, n_total=len(atoms), linear_solver=linear_solver, dt=dt,
                steps=steps, first_step_s=walls[0],
                step_s=step,
                hydro_s=float(np.median([p["seconds_hydro"] for p in later])),
                collisions_s=float(np.median([p["seconds_collisions"] for p in later])),
                collisions=int(sum(p["collisions"] for p in parts)),
                iterations_per_solve=(solver.cg_iterations / max(1, solver.solves)
                                      if linear_solver == "matrix_free" else None),
                max_rss_gib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20,
                cholesky_798_s=chol, step_per_cholesky=step / chol)


def full_step_row(n, planar, linear_solver, steps, timeout):
    """:func:`time_full_steps` in a fresh one-thread process (its peak memory is its own)."""
    import json
    import os
    import subprocess

    cmd = [sys.executable, __file__, "--one-full-step", str(n), str(int(planar)),
           linear_solver, str(steps)]
    try:
        out = subprocess.run(cmd, env={**os.environ, **ONE_THREAD}, capture_output=True,
                             text=True, timeout=timeout, check=True)
    except subprocess.TimeoutExpired:
        return dict(n=n, planar=planar, linear_solver=linear_solver,
                    error=f"over {timeout:g} s")
    except subprocess.CalledProcessError as exc:
        lines = (exc.stderr or "").strip().splitlines()
        return dict(n=n, planar=planar, linear_solver=linear_solver,
                    error=lines[-1] if lines else f"exit status {exc.returncode}")
    lines = out.stdout.strip().splitlines()
    try:
        return json.loads(lines[-1])
    except (IndexError, ValueError):
        return dict(n=n, planar=planar, linear_solver=linear_solver,
                    error=f"no result line in the child's output: {lines[-1:]}")


def full_steps_section(sizes, planar_sizes, dense_max, steps, timeout, chol, repeats=1):
    """Whole steps against N, matrix-free and (up to ``dense_max`` unknowns) dense.

    With ``repeats > 1`` every matrix-free size is timed in that many fresh processes
    (the dense ones once): its row is the run nearest the median (its seconds, parts and
    memory), with ``step_per_cholesky`` replaced by the median over the runs and every
    run's value in ``step_per_cholesky_runs``, from which :func:`growth_of` gives the
    exponent's spread.
    """
    from ase_fluidbed.scenes import PAPER_N_FIXED, PAPER_N_MOBILE

    rows = []
    for planar, ns in ((False, sizes), (True, planar_sizes)):
        for n in ns:
            nc = 2 if planar else 3
            # planar sizes count mobile spheres (the wide bed adds its fixed ones); 3D all
            n_total = n + (n // PAPER_N_MOBILE) * PAPER_N_FIXED if planar else n
            solvers = ["matrix_free"] + (["mixed"] if nc * n_total <= dense_max else [])
            for solver in solvers:
                runs = [full_step_row(n, planar, solver, steps, timeout)
                        for _ in range(repeats if solver == "matrix_free" else 1)]
                good = [r for r in runs if "error" not in r]
                if good:
                    ratios = [r["step_per_cholesky"] for r in good]
                    r = dict(min(good, key=lambda q: abs(q["step_per_cholesky"]
                                                         - float(np.median(ratios)))),
                             step_per_cholesky=float(np.median(ratios)),
                             step_per_cholesky_runs=ratios)
                else:
                    r = runs[0]
                rows.append(r)
                text = r.get("error") or (
                    f"step {r['step_s']:.3g} s = {r['step_per_cholesky']:.3g} Cholesky of "
                    f"{r['cholesky_798_s'] * 1e3:.2f} ms "
                    f"(hydro {r['hydro_s']:.3g}, collisions {r['collisions_s']:.3g}; first "
                    f"{r['first_step_s']:.3g} s), {r['max_rss_gib']:.2f} GiB"
                    + (f", {r['iterations_per_solve']:.1f} GMRES its/solve"
                       if r["iterations_per_solve"] is not None else "")
                    + (f"; runs {', '.join(f'{x:.0f}' for x in r['step_per_cholesky_runs'])}"
                       if len(r.get("step_per_cholesky_runs", ())) > 1 else ""))
                print(f"full step, {'planar' if planar else '3D'} N = {n}, {solver}: {text}",
                      flush=True)
    return dict(rows=rows, **growth_of(rows), parent_cholesky_798_s=chol, repeats=repeats)


def growth_of(rows):
    """Growth exponent of the 3D matrix-free step in Cholesky units (each child's own, so a
    drift of the machine between sizes does not enter), from N = 2000 (the issue's range)
    where measured, to the largest N; with repeated runs also its range over every pair of
    runs of the two sizes (``growth_exponent_range``) and the bootstrap standard error of
    the exponent of the medians (``growth_exponent_error``)."""
    mf = sorted((r for r in rows if r["linear_solver"] == "matrix_free" and not r["planar"]
                 and "error" not in r), key=lambda r: r["n"])
    if len(mf) < 2:
        return dict(growth_exponent=None, growth_range=None, growth_exponent_range=None,
                    growth_exponent_error=None)
    start = [r for r in mf if r["n"] >= 2000]
    a, b = (start[0] if len(start) >= 2 else mf[0]), mf[-1]
    span = np.log(b["n"] / a["n"])
    growth = float(np.log(b["step_per_cholesky"] / a["step_per_cholesky"]) / span)
    runs_a = a.get("step_per_cholesky_runs", [a["step_per_cholesky"]])
    runs_b = b.get("step_per_cholesky_runs", [b["step_per_cholesky"]])
    pairs = [np.log(y / x) / span for x in runs_a for y in runs_b]
    spread = [float(min(pairs)), float(max(pairs))]
    error = None
    if len(pairs) > 1:  # bootstrap of the two medians over each size's runs
        rng = np.random.default_rng(0)
        boot = [np.log(np.median(rng.choice(runs_b, len(runs_b)))
                       / np.median(rng.choice(runs_a, len(runs_a)))) / span
                for _ in range(2000)]
        error = float(np.std(boot))
    print(f"matrix-free full step grows like N^{growth:.2f} from N = {a['n']} to {b['n']}"
          + (f" (+- {error:.2f} bootstrap; runs pairwise {spread[0]:.2f} to {spread[1]:.2f})"
             if error is not None else ""))
    return dict(growth_exponent=growth, growth_range=[a["n"], b["n"]],
                growth_exponent_range=spread if len(pairs) > 1 else None,
                growth_exponent_error=error)


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--one-full-step":  # the child of full_step_row
        import json

        n, planar, solver, steps = sys.argv[2:6]
        print(json.dumps(time_full_steps(int(n), bool(int(planar)), solver, int(steps))))
        return
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[266, 1000, 2000, 4000])
    ap.add_argument("--pme-sizes", type=int, nargs="*", default=[8000, 16000],
                    help="sizes timed with the matrix-free far field only (no dense matrix)")
    ap.add_argument("--matrix-free", action="store_true",
                    help="also time one full matrix-free solve at every size")
    ap.add_argument("--full-steps", type=int, nargs="*", default=[],
                    help="3D sizes of whole time steps (one thread, own process each)")
    ap.add_argument("--planar-full-steps", type=int, nargs="*", default=[],
                    help="mobile spheres of planar wide beds timed the same way (x 256)")
    ap.add_argument("--dense-max", type=int, default=6000,
                    help="unknowns up to which the full steps are also timed densely")
    ap.add_argument("--steps", type=int, default=4, help="whole steps per size")
    ap.add_argument("--repeats", type=int, default=1,
                    help="fresh processes per matrix-free full-step size (median kept, the "
                         "growth exponent's spread over the runs reported)")
    ap.add_argument("--step-timeout", type=float, default=1200.0)
    ap.add_argument("--only-full-steps", action="store_true",
                    help="skip the parts and the products (keep their stored results)")
    ap.add_argument("--add", action="store_true",
                    help="with --only-full-steps: add these sizes to the stored full steps "
                         "(a size and solver timed again replaces its row)")
    args = ap.parse_args()
    chol = cholesky_unit()
    print(f"one 798x798 Cholesky: {chol * 1e3:.2f} ms (median)")
    full = None
    if args.full_steps or args.planar_full_steps:
        if args.repeats < 1:
            ap.error("--repeats must be at least 1")
        full = full_steps_section(args.full_steps, args.planar_full_steps, args.dense_max,
                                  args.steps, args.step_timeout, chol, args.repeats)
    if args.only_full_steps:
        import json

        if full is None:
            ap.error("--only-full-steps needs --full-steps or --planar-full-steps sizes")
        from _common import RESULTS

        path = RESULTS / "bench_scaling.json"
        payload = json.loads(path.read_text()) if path.exists() else {}
        if args.add and "full_steps" in payload:  # keep the stored rows of other sizes
            new = {(r["n"], r["planar"], r["linear_solver"]) for r in full["rows"]}
            kept = [r for r in payload["full_steps"]["rows"]
                    if (r["n"], r["planar"], r["linear_solver"]) not in new]
            rows = sorted(kept + full["rows"], key=lambda r: (r["planar"], r["n"]))
            full = dict(full, rows=rows, **growth_of(rows))
        payload["full_steps"] = dict(machine=machine(), cholesky_798_s=chol, **(full or {}))
        save("bench_scaling", payload)
        plot_full_steps(full)
        return
    rows = []
    scenes = [("paper bed (planar)", *paper_scene())]
    scenes += [(f"3D bed N = {n}", *random_bed(n)) for n in args.sizes]
    for name, pos, cell, fixed in scenes:
        t0 = time.perf_counter()
        r = time_parts(pos, cell, fixed, chol, repeat=1 if len(pos) > 1500 else 3,
                       matrix_free=args.matrix_free)
        r["name"] = name
        rows.append(r)
        parts = "  ".join(f"{k} {r['seconds'][k]:.3g}s ({r['per_cholesky'][k]:.3g})"
                          for k in PARTS if k in r["seconds"])
        print(f"{name}: {parts}; CG its {r['cg_iterations']}; full direct step "
              f"{r['step_direct_s']:.3g} s = {r['step_direct_s'] / chol:.3g} Cholesky "
              f"[{time.perf_counter() - t0:.0f} s]", flush=True)
    pme_rows = []
    for n in args.pme_sizes:
        pos, cell, fixed = random_bed(n)
        op = SpectralEwaldMobility(cell, 1e-6)
        f = np.random.default_rng(1).standard_normal(pos.shape)
        with __import__("ase_fluidbed.threads", fromlist=["x"]).limit_threads(2):
            tm = median_time(lambda: op.matvec(pos, f), 1)
            t0 = time.perf_counter()
            _, its = far_field_terminal_velocities(pos, cell, fixed, flow=0.3, operator=op)
            ts = time.perf_counter() - t0
        extra, tt = dict(with_matrix_free=args.matrix_free), {}
        time_matrix_free(pos, cell, fixed, (0, 1, 2), 1e-6, tt, extra)
        pme_rows.append(dict(n=n, grid=list(op.params.grid), pme_matvec_s=tm,
                             far_field_solve_s=ts, far_field_solve_iterations=its,
                             pme_matvec_per_cholesky=tm / chol, **extra,
                             **{k + "_s": v for k, v in tt.items()}))
        print(f"PME N = {n}: matvec {tm:.3g} s ({tm / chol:.3g} Cholesky), grid "
              f"{op.params.grid}; matrix-free far-field solve {ts:.3g} s ({its} CG its)",
              flush=True)
    three_d = [r for r in rows if not r["planar"]]
    growth = {}
    if len(three_d) >= 2:
        a, b = three_d[-2], three_d[-1]
        for k in PARTS:
            if k not in a["seconds"] or k not in b["seconds"]:
                continue
            growth[k] = float(np.log(b["seconds"][k] / a["seconds"][k]) / np.log(b["n"] / a["n"]))
        print("growth exponent between N = {} and {}: ".format(a["n"], b["n"])
              + ", ".join(f"{k} {v:.2f}" for k, v in growth.items()))
    payload = dict(machine=machine(), cholesky_798_s=chol, rows=rows, growth_exponents=growth,
                   pme_only=pme_rows)
    if full is not None:
        payload["full_steps"] = dict(machine=machine(), cholesky_798_s=chol, **full)
    save("bench_scaling", payload)
    plot(payload)
    if full is not None:
        plot_full_steps(full)


def plot(payload):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from _common import RESULTS

    chol = payload["cholesky_798_s"]
    rows = [r for r in payload["rows"] if not r["planar"]]
    fig, ax = plt.subplots(figsize=(6, 4.2))
    n = [r["n"] for r in rows]
    for k in PARTS:
        if all(k in r["per_cholesky"] for r in rows):
            ax.loglog(n, [r["per_cholesky"][k] for r in rows], "o-", label=k)
    pme = payload.get("pme_only", [])
    if pme:
        ax.loglog([r["n"] for r in pme], [r["pme_matvec_per_cholesky"] for r in pme], "s:",
                  color="C6", label="pme_matvec (matrix-free only)")
    ax.loglog(n, [r["step_direct_s"] / chol for r in rows], "k--", label="step (direct)")
    paper = [r for r in payload["rows"] if r["planar"]]
    if paper:
        ax.plot([paper[0]["n"]], [paper[0]["step_direct_s"] / chol], "k*", ms=10,
                label="paper bed step (planar)")
    ax.set_xlabel("N spheres (3D beds, φ = 0.3)")
    ax.set_ylabel("seconds / Cholesky(798)")
    ax.set_title("cost of the parts of one step against N")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(RESULTS / "bench_scaling.png", dpi=120)
    plt.close(fig)


#: issue 17's bounds on a whole step, in Cholesky(798) units: (3D or planar, N, bound)
STEP_TARGETS = ((False, 4000, 400.0), (False, 10000, 1500.0), (True, 4096, 150.0))


def plot_full_steps(full):
    """Whole steps against N (matrix-free and dense, 3D and planar) with the issue's bounds:
    ``results/bench_scaling_full_steps.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from _common import save_figure

    rows = [r for r in full["rows"] if "error" not in r]
    fig, ax = plt.subplots(figsize=(6, 4.2))
    styles = {("matrix_free", False): ("o-", "C0", "3D, matrix-free"),
              ("mixed", False): ("o--", "C0", "3D, dense"),
              ("matrix_free", True): ("s-", "C1", "planar, matrix-free"),
              ("mixed", True): ("s--", "C1", "planar, dense")}
    for (solver, planar), (fmt, color, label) in styles.items():
        sel = [r for r in rows if r["linear_solver"] == solver and r["planar"] == planar]
        if sel:  # the median and, where repeated, the fastest and slowest run
            med = np.array([r["step_per_cholesky"] for r in sel])
            runs = [r.get("step_per_cholesky_runs", [r["step_per_cholesky"]]) for r in sel]
            err = np.array([med - [min(q) for q in runs], [max(q) for q in runs] - med])
            ax.errorbar([r["n"] for r in sel], med, yerr=err, fmt=fmt, color=color,
                        label=label, capsize=2)
    for planar, n, bound in STEP_TARGETS:
        ax.plot([n], [bound], "v", color="C1" if planar else "C0", mfc="none", ms=9)
    ax.plot([], [], "kv", mfc="none", label="issue 17 bound")
    if full.get("growth_exponent") is not None:
        pm = (f" +- {full['growth_exponent_error']:.2f}"
              if full.get("growth_exponent_error") is not None else "")
        ax.set_title(f"one whole step (fast preset, dt 0.5); 3D matrix-free ~ "
                     f"N^{full['growth_exponent']:.2f}{pm} from {full['growth_range'][0]}",
                     fontsize=9)
    ax.set_xlabel("N mobile spheres (3D: phi 0.3; planar: wide paper bed)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_ylabel("seconds / Cholesky(798), one thread")
    ax.legend(fontsize=7)
    save_figure(fig, "bench_scaling_full_steps", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
