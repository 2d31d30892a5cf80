"""Throughput and statistical accuracy of the presets (issue 13: fast by default).

1. **Throughput.**  For each preset (and each knob setting of the accuracy runs), in
   the developed bubbling bed (the quick grid's (0.3, 10) point at t = 1000 a/U0,
   ``results/state_u0.3_St10_t1000.npz``) and in the settled bed at u_inf = 0.05
   (fixed phase, St = 10): simulated time per wall second on one core and the cost
   per step and per simulated a/U0 as ratios to a 798 x 798 LAPACK Cholesky.  The
   settings are timed *interleaved*, in chunks of ``--chunk-time`` a/U0 each preceded
   by its own Cholesky unit, so that a change of the shared machine's load cancels in
   the ratio; medians and quartiles over the chunks.  The one-time numba compilation of
   a fresh install is timed in a subprocess with an empty numba cache.
2. **Statistical accuracy.**  From the long runs of ``accuracy_runs.py`` (``results/
   accuracy/<setting>/*.json``): Ē, H̄, V_H, C4/C2² and D_x (EinsteinMSD slope along x)
   at (u_inf, St) = (0.3, 10), (0.3, 1), (0.15, 10), each from several seeds of
   1000 a/U0 after a 400 a/U0 start-up transient.  A value's error is the larger of
   the blocking error (``sqrt(sum sigma_i^2) / n`` over the seeds' in-run errors) and
   the seed scatter (``std / sqrt(n)``).  A setting passes against ``"paper"`` where
   every difference is within 3 combined sigma and the chi^2 of all differences is
   below the 95 % quantile of its chi^2 distribution, with sigma <= 3 % of the value
   for Ē and H̄ and <= 20 % for the others (otherwise: "run longer").
3. **The lubrication range** (``lub3``, ``lub5``, ``lub6``: the fast preset at 3, 5, 6 a
   against its own 4 a) measured the same way at (0.3, 10): part of the model, not a
   numerical knob (the two-body remainder decays like r^-4).
4. **Outside the three points:** the grid's corners (u_inf = 0.05, 0.8 with St = 0.1,
   100; issue 14's spot check) and St = 0.1 at u_inf = 0.3, for every setting run there
   (the fast preset's time step depends on St: ``Preset.timestep_at``).  A point where
   both settings leave the bed at rest (Ē < ``REST_E``) compares H̄ only; its Ē, V_H,
   C4/C2² and D_x are round-off and are listed outside chi^2.

Writes ``results/bench_throughput.{json,md,png}``.  Run:
``python benchmarks/bench_throughput.py [--rounds 6] [--accuracy-only]``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import RESULTS, cholesky_unit, machine, save, save_figure  # noqa: E402

from ase_fluidbed.analysis.statistics import resolved_from_zero  # noqa: E402

OBSERVABLES = (("E_mean", "E_err", "Ē", 0.03), ("H_mean", "H_err", "H̄", 0.03),
               ("V_H", "V_H_err", "V_H", 0.20), ("c4c2", "c4c2_err", "C4/C2²", 0.20),
               ("D_x", "D_x_err", "D_x", 0.20))
POINTS = ((0.3, 10.0), (0.3, 1.0), (0.15, 10.0))
# the corners of the paper's grid, where the issue-13 table did not look (issue 14's
# spot check of the fast preset against the paper preset)
CORNERS = ((0.05, 0.1), (0.05, 100.0), (0.8, 0.1), (0.8, 100.0))
# the bottom of the St range at the developed flow: where the fast preset's step rule
# (Preset.timestep_at) was checked below St = 1
LOW_STOKES = ((0.3, 0.1),)
# void statistics (analysis.voids): compared too, outside the pass criterion (no in-run
# error: the seed scatter is their error)
STRUCTURE = (("bubble_rate", "bubbles per a/U0"), ("rise_velocity", "rise velocity [U0]"),
             ("bubble_area", "bubble area [a²]"), ("bubbles_per_frame", "bubbles per frame"))
# a bed at rest (the fixed phase) has Ē and D_x of round-off, ~1e-8 U0^2 and a U0: there a
# relative difference says nothing, and C4/C2^2 is a ratio of round-off.  A point where
# both settings have Ē below this floor [U0^2] is compared as "at rest in both" (H̄ still
# compared; the others listed, outside chi^2).
REST_E = 1e-6
STATES = {"developed": dict(flow=0.3, stokes=10.0), "settled": dict(flow=0.05, stokes=10.0)}
ACCURACY = RESULTS / "accuracy"


# ------------------------------------------------------------------- throughput
def _setting(name, stokes):
    """``(knobs, dt, integrator)`` of a setting name of ``accuracy_runs.py`` at ``St``."""
    from accuracy_runs import resolve

    return resolve(name, stokes)


def _dynamics(name, state):
    from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
    from ase_fluidbed.scenes import paper_bed

    knobs, dt, integrator = _setting(name, STATES[state]["stokes"])
    atoms = paper_bed()
    if state == "developed":
        z = np.load(RESULTS / "state_u0.3_St10_t1000.npz")
        atoms.positions = z["positions"]
        atoms.set_velocities(z["velocities"])
    p = STATES[state]
    atoms.calc = StokesianCalculator(flow=p["flow"], **knobs)
    dyn = EffectiveStokesDynamics(atoms, timestep=dt, stokes=p["stokes"],
                                  integrator=integrator)
    dyn.run(3)  # compile and fill the caches
    return dyn


def throughput(names, state, rounds, chunk_time):
    """Interleaved chunk timing of every setting in ``names`` from one state."""
    dyns = {n: _dynamics(n, state) for n in names}
    rows = {n: dict(chunk_ratio=[], seconds_per_step=[]) for n in names}
    for r in range(rounds):
        for n, dyn in dyns.items():
            # the reference preset (dt 0.01) in chunks of a tenth of the time
            span = chunk_time / 10 if n == "reference" else chunk_time
            steps = max(1, int(round(span / dyn.dt)))
            unit = cholesky_unit()
            t = time.perf_counter()
            dyn.run(steps)
            el = (time.perf_counter() - t) / steps
            rows[n]["seconds_per_step"].append(el)
            rows[n]["chunk_ratio"].append(el / unit)
        print(f"  {state} round {r + 1}/{rounds}", flush=True)
    out = {}
    for n, dyn in dyns.items():
        ratio = np.array(rows[n]["chunk_ratio"])
        sps = np.array(rows[n]["seconds_per_step"])
        q = np.percentile(ratio, [25, 50, 75])
        out[n] = dict(dt=dyn.dt, integrator=dyn.integrator,
                      cholesky_per_step=float(q[1]), quartiles=[float(q[0]), float(q[2])],
                      cholesky_per_time=float(q[1] / dyn.dt),
                      seconds_per_step=float(np.median(sps)),
                      time_per_second=float(dyn.dt / np.median(sps)))
    return out


def compile_cost():
    """Wall time [s] of the first steps in a fresh process: empty numba cache, then warm."""
    code = ("import time; t = time.perf_counter()\n"
            "from ase_fluidbed import StokesianCalculator, EffectiveStokesDynamics\n"
            "from ase_fluidbed.scenes import paper_bed\n"
            "a = paper_bed(); a.calc = StokesianCalculator(flow=0.3)\n"
            "EffectiveStokesDynamics(a, stokes=10.0).run(5)\n"
            "print(time.perf_counter() - t)\n")
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold", "warm"):
            res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True, check=True)
            out[label] = float(res.stdout.strip().splitlines()[-1])
    return out


# ------------------------------------------------------------------- accuracy
def load_runs():
    """``{setting: {(flow, stokes): [summary, ...]}}`` from ``results/accuracy``."""
    out = {}
    for f in sorted(ACCURACY.glob("*/*.json")):
        rec = json.loads(f.read_text())
        c = rec["case"]
        s = dict(rec["summary"], seconds=rec["seconds"], total_time=c["total_time"],
                 t_start=c["t_start"])
        out.setdefault(c["setting"], {}).setdefault((c["flow"], c["stokes"]), []).append(s)
    return out


def point_value(summaries, key, err_key):
    """Mean over seeds and its error: max(blocking, seed scatter); see module docstring."""
    v = np.array([s[key] for s in summaries if s.get(key) is not None], float)
    e = np.array([s[err_key] for s in summaries if s.get(key) is not None], float)
    n = len(v)
    if n == 0:
        return dict(value=None, error=None, n=0)
    block = float(np.sqrt(np.sum(e ** 2)) / n)
    scatter = float(np.std(v, ddof=1) / np.sqrt(n)) if n > 1 else np.nan
    err = block if n < 2 else max(block, scatter)
    return dict(value=float(v.mean()), error=err, block_error=block,
                seed_error=None if n < 2 else scatter, n=n)


def compare(runs, setting, base="paper", points=POINTS):
    """Differences of ``setting`` against ``base`` at every point and observable."""
    from scipy import stats

    rows, z2 = [], []
    for pt in points:
        a, b = runs.get(setting, {}).get(pt), runs.get(base, {}).get(pt)
        if not a or not b:
            continue
        ea, eb = point_value(a, "E_mean", "E_err"), point_value(b, "E_mean", "E_err")
        rest = (ea["value"] is not None and eb["value"] is not None
                and max(ea["value"], eb["value"]) < REST_E)
        for key, err, label, rel in OBSERVABLES:
            va, vb = point_value(a, key, err), point_value(b, key, err)
            if va["value"] is None or vb["value"] is None:
                continue
            d = va["value"] - vb["value"]
            sd = float(np.hypot(va["error"], vb["error"]))
            z = d / sd if sd > 0 else np.inf
            if rest and key != "H_mean":
                rows.append(dict(flow=pt[0], stokes=pt[1], observable=label, key=key,
                                 value=va, base=vb, difference=d, relative=None, sigma=sd,
                                 z=z, precise=True, bound=rel, rest=True))
                continue
            z2.append(z * z)
            precise = (va["error"] <= rel * abs(va["value"])
                       and vb["error"] <= rel * abs(vb["value"]))
            rows.append(dict(flow=pt[0], stokes=pt[1], observable=label, key=key,
                             value=va, base=vb, difference=d, relative=d / vb["value"],
                             sigma=sd, z=z, precise=bool(precise), bound=rel))
    k = len(z2)
    chi2 = float(np.sum(z2)) if k else None
    out = dict(setting=setting, base=base, rows=rows, n=k, chi2=chi2,
               chi2_95=float(stats.chi2.ppf(0.95, k)) if k else None,
               chi2_range=[float(stats.chi2.ppf(0.025, k)), float(stats.chi2.ppf(0.975, k))]
               if k else None,
               p_value=float(stats.chi2.sf(chi2, k)) if k else None,
               max_abs_z=float(max((abs(r["z"]) for r in rows if not r.get("rest")),
                                   default=0.0)) if rows else None,
               all_precise=bool(rows) and all(r["precise"] for r in rows),
               seeds=min((min(r["value"]["n"], r["base"]["n"]) for r in rows), default=0))
    out["consistent"] = bool(k) and out["max_abs_z"] <= 3 and chi2 <= out["chi2_95"]
    out["passes"] = out["consistent"] and out["all_precise"] and \
        len({(r["flow"], r["stokes"]) for r in rows}) == len(points)
    return out


def structure(runs, setting, base="paper", points=POINTS):
    """Void statistics of ``setting`` and ``base`` per point: mean over seeds +- scatter."""
    rows = []
    for pt in points:
        a, b = runs.get(setting, {}).get(pt), runs.get(base, {}).get(pt)
        if not a or not b:
            continue
        for key, label in STRUCTURE:
            va = [s["voids"][key] for s in a if "voids" in s]
            vb = [s["voids"][key] for s in b if "voids" in s]
            if len(va) < 2 or len(vb) < 2:
                continue
            ma, mb = float(np.mean(va)), float(np.mean(vb))
            ea = float(np.std(va, ddof=1) / np.sqrt(len(va)))
            eb = float(np.std(vb, ddof=1) / np.sqrt(len(vb)))
            sd = float(np.hypot(ea, eb))
            rows.append(dict(flow=pt[0], stokes=pt[1], observable=label, value=ma, error=ea,
                             n=len(va), base=mb, base_error=eb, base_n=len(vb),
                             z=(ma - mb) / sd if sd > 0 else float("nan")))
    return rows


def accuracy(runs):
    settings = [s for s in runs if s != "paper" and not s.startswith("lub")]
    table = {s: compare(runs, s) for s in settings}
    lub = {s: compare(runs, s, base="fast", points=((0.3, 10.0),))
           for s in sorted(runs) if s.startswith("lub")}
    return table, lub


# ------------------------------------------------------------------- report
def _fmt(v):
    return "n/a" if v["value"] is None else f"{v['value']:.4g} ± {v['error']:.2g} ({v['n']})"


def markdown(result):
    lines = ["# Presets: throughput and statistical accuracy (`bench_throughput.py`)", ""]
    m = result.get("machine", {})
    if result.get("throughput"):
        lines += [f"Machine: {m.get('processor') or m.get('machine')}, {m.get('cpus')} CPUs, "
                  "one thread; Cholesky(798) unit timed before every chunk "
                  f"(median {1e3 * result.get('cholesky_s', np.nan):.2f} ms).", "",
                  "| setting | state | dt | a/U0 per s | Cholesky per step | "
                  "Cholesky per a/U0 |", "|---|---|---|---|---|---|"]
        for state, rows in result["throughput"].items():
            for n, r in rows.items():
                lines.append(f"| {n} | {state} | {r['dt']:g} | {r['time_per_second']:.1f} | "
                             f"{r['cholesky_per_step']:.2f} ({r['quartiles'][0]:.2f}–"
                             f"{r['quartiles'][1]:.2f}) | {r['cholesky_per_time']:.2f} |")
        cc = result.get("compile")
        if cc:
            lines += ["", f"First run of a fresh install (empty numba cache): {cc['cold']:.0f} s "
                      f"to the first steps; with the cache written: {cc['warm']:.1f} s."]
    for title, block in (("Accuracy against the paper preset", result["accuracy"]),
                         ("Lubrication range against the fast preset's 4 a",
                          result["lubrication"]),
                         ("The grid's corners: fast against paper (issue 14)",
                          result.get("corners") or {}),
                         ("St = 0.1 at u∞ = 0.3: time steps against paper",
                          result.get("low_stokes") or {})):
        lines += ["", f"## {title}", ""]
        for s, c in block.items():
            verdict = "passes" if c["passes"] else (
                "consistent, errors too large: run longer" if c["consistent"] else "differs")
            if c["n"]:
                lines += [f"### `{s}` — {verdict}", "",
                          f"chi² = {c['chi2']:.1f} for {c['n']} differences (95 % quantile "
                          f"{c['chi2_95']:.1f}, p = {c['p_value']:.2f}), largest |z| = "
                          f"{c['max_abs_z']:.1f}; seeds per value ≥ {c['seeds']}.", "",
                          f"| u∞, St | observable | {s} | {c['base']} | difference | z |",
                          "|---|---|---|---|---|---|"]
                for r in c["rows"]:
                    flag = "" if r["precise"] else " (σ above bound)"
                    b = r["base"] or {}
                    zero = not resolved_from_zero(b.get("value"), b.get("error"))
                    diff = ("at rest in both (not in χ²)" if r.get("rest")
                            else "— (base not resolved from 0 at 2σ)" if zero
                            else f"{100 * r['relative']:+.1f} %{flag}")
                    lines.append(f"| {r['flow']:g}, {r['stokes']:g} | {r['observable']} | "
                                 f"{_fmt(r['value'])} | {_fmt(r['base'])} | "
                                 f"{diff} | {r['z']:+.1f} |")
                lines.append("")
    for s, rows in (result.get("structure") or {}).items():
        if not rows:
            continue
        lines += ["", f"## Bubbles (analysis.voids): `{s}` against paper", "",
                  "Not part of the pass criterion (errors from the seed scatter alone).", "",
                  f"| u∞, St | observable | {s} | paper | z |", "|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r['flow']:g}, {r['stokes']:g} | {r['observable']} | "
                         f"{r['value']:.3g} ± {r['error']:.2g} ({r['n']}) | {r['base']:.3g} ± "
                         f"{r['base_error']:.2g} ({r['base_n']}) | {r['z']:+.1f} |")
    return "\n".join(lines) + "\n"


def figure(result):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    dev = (result.get("throughput") or {}).get("developed", {})
    for s, c in result["accuracy"].items():
        if not c["rows"] or s not in dev:
            continue
        worst = max(abs(r["relative"]) for r in c["rows"]
                    if r["key"] in ("E_mean", "H_mean") and not r.get("rest"))
        ax[0].errorbar(dev[s]["cholesky_per_time"], 100 * worst, fmt="o", label=s)
    if "paper" in dev:
        ax[0].axvline(dev["paper"]["cholesky_per_time"], color="k", ls=":", label="paper")
    ax[0].axvline(3, color="g", ls="--", lw=0.8, label="target 3")
    ax[0].set_xscale("log")
    ax[0].set_xlabel("Cholesky(798) per simulated a/U0 (developed bed)")
    ax[0].set_ylabel("largest |Δ| of Ē, H̄ against paper [%]")
    ax[0].legend(fontsize=7)
    keys = [o for o in OBSERVABLES]
    for s, c in result["lubrication"].items():
        r_lub = float(s[3:])
        for i, (key, _, label, _) in enumerate(keys):
            rows = [r for r in c["rows"] if r["key"] == key]
            if rows:
                r = rows[0]
                ax[1].errorbar(r_lub + 0.06 * (i - 2), 100 * r["relative"],
                               yerr=100 * r["sigma"] / abs(r["base"]["value"]), fmt="os^vD"[i],
                               color=f"C{i}", label=label if s == min(result["lubrication"])
                               else None)
    ax[1].axhline(0, color="k", lw=0.5)
    ax[1].set_xlabel("lubrication range [a] (fast preset; 4 = the paper's)")
    ax[1].set_ylabel("change against 4 a at (0.3, 10) [%]")
    ax[1].legend(fontsize=7)
    return save_figure(fig, "bench_throughput")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=6, help="chunks per setting and state")
    ap.add_argument("--chunk-time", type=float, default=10.0, help="simulated a/U0 a chunk")
    ap.add_argument("--accuracy-only", action="store_true",
                    help="redo table and figure from saved timings and the accuracy runs")
    ap.add_argument("--no-compile", action="store_true", help="skip the compile-cost runs")
    args = ap.parse_args(argv)
    runs = load_runs()
    path = RESULTS / "bench_throughput.json"
    old = json.loads(path.read_text()) if path.exists() else {}
    table, lub = accuracy(runs)
    corners = {s: compare(runs, s, points=CORNERS) for s in table}
    low = {s: compare(runs, s, points=LOW_STOKES) for s in table}
    result = dict(old, accuracy=table, lubrication=lub, corners=corners, low_stokes=low,
                  structure={s: structure(runs, s) for s in table})
    if not args.accuracy_only:
        names = ["fast", "paper", "reference"] + [s for s in table if s not in ("fast",)]
        result.update(machine=machine(), cholesky_s=cholesky_unit(), throughput={})
        for state in STATES:
            result["throughput"][state] = throughput(names, state, args.rounds,
                                                     args.chunk_time)
        if not args.no_compile:
            result["compile"] = compile_cost()
    save("bench_throughput", result)
    (RESULTS / "bench_throughput.md").write_text(markdown(result))
    figure(result)
    print(markdown(result))


if __name__ == "__main__":
    main()
