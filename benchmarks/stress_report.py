"""Stress report: hard numerical cases, fuzzing, crashes survived and a soak, as one table.

Runs the cases of ``tests/stress/cases.py`` through the public ASE layer and writes
``benchmarks/results/stress_report.json`` (every record) and ``stress_report.md``
(the summary table: cases tried, passed, worst overlap, worst condition number of the
resistance matrix, steps run, crashes survived).

    python benchmarks/stress_report.py                      # quick: fast cases, 1 signal
    python benchmarks/stress_report.py --size full --soak-steps 2000 --fuzz-examples 200
    python benchmarks/stress_report.py --soak-steps 100000  # the issue's soak (~40 min)

Units are reduced (lengths in a, times in a/U0).  A failing case does not stop the
report; its reason is in the table.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from stress import cases as C  # noqa: E402

RESULTS = Path(__file__).parent / "results"


def run_cases(size, steps_scale):
    out = []
    for case in C.all_cases():
        if size == "quick" and not case.fast:
            continue
        steps = max(1, int(round(case.steps * steps_scale)))
        rec = C.run_case(case, steps=steps)
        rec["known_bug"] = case.known_bug
        out.append(rec)
        flag = "ok " if rec["passed"] else "FAIL"
        print(f"  {flag} {rec['name']:28s} steps={rec['steps']:4d} overlap={rec['worst_overlap']:.2e} "
              f"kappa={rec['kappa']:.3e} {rec['seconds']:.1f}s "
              f"{rec['failure'] or rec['error'] or ''}", flush=True)
    return out


def run_fuzz(examples):
    """Run the kernel properties of ``tests/stress/test_stress.py`` with ``examples`` each."""
    from hypothesis import HealthCheck, given, settings

    from stress import test_stress as T

    props = [
        ("no_overlap_left", (T.configurations(max_n=10),), T.check_no_overlap_left),
        ("no_event_cap", (T.configurations(max_n=10),), T.check_no_event_cap),
        ("ballistic_energy_momentum", (T.configurations(stokes=math.inf, max_n=10),),
         T.check_ballistic_conservation),
        ("momentum_bookkeeping", (T.configurations(fixed=False, max_n=10),),
         T.check_momentum_bookkeeping),
        ("periodic_images", (T.configurations(), T.shift_data), T.check_periodic_images_consistent),
        ("permutation", (T.configurations(), T.st.integers(0, 1000)), T.check_permutation_equivariant),
        ("find_overlaps_brute_force", (T.loose_configurations(), T.lattice_k),
         lambda pc, k: T.check_find_overlaps(*pc, k)),
        ("relax_overlaps", (T.loose_configurations(),), lambda pc: T.check_relax_overlaps(*pc)),
    ]
    def make(check, count):
        def wrapped(args):
            count[0] += 1
            check(*args)
        return wrapped

    out = []
    for name, strategies, check in props:
        count = [0]
        wrapped = make(check, count)
        test = settings(max_examples=examples, deadline=None, derandomize=True, database=None,
                        suppress_health_check=list(HealthCheck))(
            given(T.st.tuples(*strategies))(wrapped))
        t0 = time.perf_counter()
        err = None
        try:
            test()
        except Exception as exc:  # the falsifying example is in the message
            notes = "\n".join(getattr(exc, "__notes__", []))
            err = f"{type(exc).__name__}: {str(exc)[:3000]}\n{notes[:3000]}"
        out.append(dict(name=name, examples=count[0], passed=err is None, error=err,
                        seconds=time.perf_counter() - t0))
        print(f"  {'ok ' if err is None else 'FAIL'} fuzz {name:28s} examples={count[0]:4d} "
              f"{(err or '')[:120]}", flush=True)
    return out


def run_crashes(signals, total_time):
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, sig in enumerate(signals):
            rec = C.cli_crash_and_resume(sig, Path(tmp) / f"run{k}", total_time=total_time)
            out.append(rec)
            print(f"  {'ok ' if rec['ok'] else 'FAIL'} {rec['kind']:8s} rc={rec.get('rc_signal')} "
                  f"checkpoint t={rec.get('checkpoint_time')} resume rc={rec.get('rc_resume')} "
                  f"frames {rec.get('frames_final')}/{rec.get('frames_expected')} "
                  f"{rec.get('error') or ''}", flush=True)
        rec = C.nan_stop_record(Path(tmp) / "nan")
        out.append(rec)
        print(f"  {'ok ' if rec['ok'] else 'FAIL'} NaN      {rec.get('message') or rec.get('error')}",
              flush=True)
    return out


def _fmt(x, spec=".2e"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return format(x, spec)


def markdown(report):
    cases, fuzz, crashes, soak = (report["cases"], report["fuzz"], report["crashes"],
                                  report["soak"])
    L = ["# Stress report", "",
         f"{report['date']}, {report['machine']}; size `{report['size']}`, steps ×"
         f"{report['steps_scale']:g}; documented overlap tolerance {C.DOC_OVERLAP_TOL:g} a; "
         f"condition-number limit κ ≤ tol/ε = {C.KAPPA_LIMIT:.2e}.", "",
         "## Summary", "",
         "| group | cases tried | passed | worst overlap [a] | worst κ(R) | steps run |",
         "|---|---:|---:|---:|---:|---:|"]
    groups = sorted({c["group"] for c in cases}, key=[c["group"] for c in cases].index)
    for g in groups + ["all cases"]:
        cs = cases if g == "all cases" else [c for c in cases if c["group"] == g]
        kap = [c["kappa"] for c in cs if math.isfinite(c["kappa"])]
        L.append(f"| {g} | {len(cs)} | {sum(c['passed'] for c in cs)} | "
                 f"{_fmt(max(c['worst_overlap'] for c in cs))} | "
                 f"{_fmt(max(kap) if kap else None)} | {sum(c['steps'] for c in cs)} |")
    if fuzz:
        L.append(f"| fuzz (hypothesis) | {len(fuzz)} properties, "
                 f"{sum(f['examples'] for f in fuzz)} examples | {sum(f['passed'] for f in fuzz)} "
                 f"| – | – | – |")
    sig = [c for c in crashes if c["kind"] != "nan"]
    L.append(f"| crashes (CLI signal + --resume) | {len(sig)} | {sum(c['ok'] for c in sig)} "
             f"survived | – | – | – |")
    nan = [c for c in crashes if c["kind"] == "nan"]
    L.append(f"| NaN stops (step, spheres, checkpoint) | {len(nan)} | {sum(c['ok'] for c in nan)} "
             f"| – | – | – |")
    if soak:
        L.append(f"| soak (paper bed) | 1 | {int(soak['error'] is None)} | "
                 f"{_fmt(soak['worst_overlap'])} | – | {soak['steps']} |")
    L += ["", "## Cases", "",
          "| case | group | N | u∞ | St | dt/St | steps | passed | worst overlap [a] | κ(R) | "
          "κ(R_MM) | collisions | capped steps | s | why not |",
          "|---|---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---|"]
    for c in cases:
        why = c["failure"] or c["error"] or ""
        if not c["passed"] and c.get("known_bug"):
            why = f"{why[:160]} — known: {c['known_bug'][:90]}…"
        L.append(f"| {c['name']} | {c['group']} | {c['n_spheres']} | {c['flow']:g} | "
                 f"{c['stokes']:g} | {_fmt(c['dt_over_St'], '.3g')} | {c['steps']} | "
                 f"{'yes' if c['passed'] else '**no**'} | {_fmt(c['worst_overlap'])} | "
                 f"{_fmt(c['kappa'])} | {_fmt(c['kappa_mm'])} | {c['collisions']} | "
                 f"{c['capped_steps']} | {c['seconds']:.1f} | {why[:300]} |")
    if fuzz:
        L += ["", "## Fuzzing (hypothesis, derandomized)", "",
              "| property | examples run (incl. shrinking) | passed | falsifying example (abridged) |",
              "|---|---:|---|---|"]
        for f in fuzz:
            err = f["error"] or ""
            head = err.split("\n")[0] + " " + " ".join(
                ln.strip() for ln in err.split("\n") if ln.startswith("Max absolute"))
            k = err.find("Falsifying example")
            example = " ".join(err[k:].split()) if k >= 0 else ""
            text = (head + " " + example).replace("|", "\\|")
            L.append(f"| {f['name']} | {f['examples']} | {'yes' if f['passed'] else '**no**'} | "
                     f"{text[:900]} |")
    L += ["", "## Crashes", "",
          "| kind | exit status | checkpoint t | frames after crash | resume exit | resumed from | "
          "final frames | survived |", "|---|---:|---:|---:|---:|---:|---:|---|"]
    for c in crashes:
        if c["kind"] == "nan":
            L.append(f"| NaN injected at step 3 | FloatingPointError | step "
                     f"{c.get('nan_checkpoint_step')} (nan_checkpoint.npz) | {c.get('frames')} "
                     f"(all finite: {c.get('frames_finite')}) | – | – | – | "
                     f"{'yes' if c['ok'] else '**no**'} |")
        else:
            L.append(f"| {c['kind']} | {c.get('rc_signal')} | {c.get('checkpoint_time')} | "
                     f"{c.get('frames_after_signal')} | {c.get('rc_resume')} | "
                     f"{c.get('resumed_from')} | {c.get('frames_final')}/{c.get('frames_expected')} "
                     f"| {'yes' if c['ok'] else '**no** ' + str(c.get('error') or '')} |")
    if soak:
        m = soak["momentum"]
        L += ["", f"## Soak: paper bed, u∞ = {soak['flow']:g}, St = {soak['stokes']:g}, "
              f"dt = {soak['dt']:g}, {soak['steps']} steps, knobs {soak.get('knobs', {})}", "",
              "| quantity | value |", "|---|---|",
              f"| error | {soak['error']} |",
              f"| wall time | {soak['seconds']:.0f} s |",
              f"| s/step by decile (median) | {', '.join(f'{x * 1e3:.1f}' for x in soak['seconds_per_step'])} ms |",
              f"| cost ratio last/first decile | {soak['cost_ratio']:.2f} |",
              f"| worst overlap per quarter [a] | {', '.join(_fmt(x) for x in soak['worst_overlap_quarters'])} |",
              f"| steps with end-of-step projection per quarter | {soak['projected_steps_quarters']} |",
              f"| capped steps | {soak['capped_steps']} |",
              f"| collisions | {soak['collisions']} |",
              f"| momentum: steps checked (no mobile–fixed exchange) | {m['steps_checked']} of {soak['steps']} |",
              f"| momentum: largest per-step residual / scale | {m['max_relative_residual']:.2e} |",
              f"| momentum: accumulated residual (checked steps) | {', '.join(f'{x:.2e}' for x in m['accumulated_residual'])} |",
              f"| distributor impulse (other steps) | {', '.join(f'{x:.3g}' for x in m['distributor_impulse'])} |",
              f"| mean P_x per quarter | {', '.join(f'{x:.3g}' for x in soak['Px_mean_quarters'])} |",
              f"| E per quarter [U0²] | {', '.join(f'{x:.4g}' for x in soak['E_quarters'])} |",
              f"| H per quarter [a] | {', '.join(f'{x:.4g}' for x in soak['H_quarters'])} |"]
    return "\n".join(L) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--size", choices=("quick", "full"), default="quick",
                   help="quick: the default-test subset of cases; full: every case")
    p.add_argument("--steps-scale", type=float, default=1.0, help="multiply every case's steps")
    p.add_argument("--fuzz-examples", type=int, default=50,
                   help="hypothesis examples per kernel property (0: no fuzzing)")
    p.add_argument("--signals", default="TERM",
                   help="comma list of CLI crashes to survive: TERM, INT, KILL ('' for none)")
    p.add_argument("--crash-time", type=float, default=4.0,
                   help="simulated time [a/U0] of each crashed CLI run (paper bed, dt 0.05)")
    p.add_argument("--soak-steps", type=int, default=0, help="steps of the paper-bed soak (0: none)")
    p.add_argument("--soak-refresh", type=float, default=0.05,
                   help="far_field_refresh [a] of the soak (default: the sweeps' recommended "
                        "setting; 0: the paper's model)")
    p.add_argument("--out", default=str(RESULTS), help="folder of stress_report.{json,md}")
    args = p.parse_args(argv)

    from _common import machine

    t0 = time.perf_counter()
    print("stress cases:")
    cases = run_cases(args.size, args.steps_scale)
    fuzz = []
    if args.fuzz_examples > 0:
        print("fuzzing:")
        fuzz = run_fuzz(args.fuzz_examples)
    sigs = [getattr(signal, "SIG" + s.strip().upper()) for s in args.signals.split(",") if s.strip()]
    print("crashes:")
    crashes = run_crashes(sigs, args.crash_time)
    soak = None
    if args.soak_steps > 0:
        print(f"soak ({args.soak_steps} steps):")
        soak = C.soak(args.soak_steps, progress=sys.stderr.isatty(),
                      knobs=dict(far_field_refresh=args.soak_refresh))
        print(f"  error={soak['error']} worst overlap={soak['worst_overlap']:.2e} "
              f"cost ratio={soak['cost_ratio']:.2f} momentum={soak['momentum']}")
    m = machine()
    report = dict(date=time.strftime("%Y-%m-%d %H:%M"),
                  machine=f"{m['machine']} python {m['python']}", size=args.size,
                  steps_scale=args.steps_scale, seconds=time.perf_counter() - t0,
                  doc_overlap_tol=C.DOC_OVERLAP_TOL, kappa_limit=C.KAPPA_LIMIT,
                  cases=cases, fuzz=fuzz, crashes=crashes, soak=soak)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "stress_report.json").write_text(json.dumps(_clean(report), indent=2, default=_json))
    (out / "stress_report.md").write_text(markdown(report))
    print(f"wrote {out / 'stress_report.json'} and {out / 'stress_report.md'} "
          f"({report['seconds']:.0f} s)")
    return 0


def _clean(x):
    """Strict JSON: non-finite floats become null."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def _json(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


if __name__ == "__main__":
    sys.exit(main())
