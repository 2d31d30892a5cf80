"""The fast matrix-free Ewald product against the dense one (issue 17, item 1).

For 3D beds of ``bench_scaling.random_bed`` (volume fraction ``--phi``) and each NUFFT
backend of :mod:`ase_fluidbed.hydro.nufft` (finufft, ducc0, the own Gaussian gridding):

* the product ``M^inf f`` of :class:`~ase_fluidbed.hydro.fast_ewald.FastEwaldMobility` at
  the balanced splitting, split into its real-space and reciprocal parts, and its
  set-up (pair search + NUFFT points, once per configuration);
* the error against the direct Ewald sum (``hydro.mobility_matrix`` at ``tol=1e-12``,
  up to ``--dense-max``) and the dense product's time (``M @ f``) where it is built;
* with ``--scan``, the same product at each real-space cutoff of ``--r-cuts``: the
  measured optimum against the model's choice.  ``--calibrate`` fits, per backend, the
  cost of one Fourier mode relative to one real-space pair from the scanned products
  (:func:`calibrate`): ``fast_ewald.MODE_COST_PER_PAIR`` (``_PLANAR`` with ``--planar``).

All times are medians, also as ratios to a 798 x 798 Cholesky timed in the same run.
Planar beds (``--planar``): the paper's cell widened, ``(34 k, 2, 100)`` with the
spheres at one ``y``.

Run on a quiet machine::

    python benchmarks/bench_fast_ewald.py --sizes 1000 2000 4000 8000 16000 --scan --calibrate

writes ``results/bench_fast_ewald.json``.
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from _common import cholesky_unit, machine, median_time, save  # noqa: E402
from bench_scaling import random_bed  # noqa: E402

from ase_fluidbed.hydro.ewald import periodic_mobility  # noqa: E402
from ase_fluidbed.hydro.fast_ewald import FastEwaldMobility  # noqa: E402
from ase_fluidbed.hydro.nufft import available_backends  # noqa: E402


def planar_bed(n, seed=0, phi2d=0.4):
    """``n`` spheres at one ``y`` in a ``(Lx, 2, 100)`` cell at area fraction ``phi2d``."""
    rng = np.random.default_rng(seed)
    lz = 100.0
    lx = n * np.pi / (phi2d * lz)
    cell = np.array([lx, 2.0, lz])
    nb = max(1, int(lx / 2.0)), max(1, int(lz / 2.0))
    h = lx / nb[0], lz / nb[1]
    grid, pos = {}, []
    while len(pos) < n:
        p = np.array([rng.uniform(0, lx), 1.0, rng.uniform(0, lz)])
        c = int(p[0] // h[0]) % nb[0], int(p[2] // h[1]) % nb[1]
        ok = True
        for dx in (-1, 0, 1):
            for dz in (-1, 0, 1):
                for q in grid.get(((c[0] + dx) % nb[0], (c[1] + dz) % nb[1]), ()):
                    d = pos[q] - p
                    d -= cell * np.rint(d / cell)
                    ok &= bool(d @ d >= 4.0001)
        if ok:
            grid.setdefault(c, []).append(len(pos))
            pos.append(p)
    return np.array(pos), cell


def time_product(op, pos, f, repeat):
    """Median seconds of set-up, real-space part, reciprocal part and the whole product."""
    t_bind = median_time(lambda: op.bind(pos), max(1, repeat // 2), warmup=1)
    from ase_fluidbed.hydro.real_space import real_space_apply

    t_real = median_time(lambda: real_space_apply(op.pairs, f, op.components), repeat)
    t_rec = median_time(lambda: op._reciprocal(f, np.zeros_like(f)), repeat)
    t_all = median_time(lambda: op.apply(f), repeat)
    return dict(bind_s=t_bind, real_s=t_real, reciprocal_s=t_rec, product_s=t_all,
                pairs=int(op.pairs.ii.size), modes=list(op.params.modes),
                r_cut=op.params.r_cut, xi=op.params.xi, k_cut=op.params.k_cut)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 2000, 4000])
    ap.add_argument("--phi", type=float, default=0.3)
    ap.add_argument("--tol", type=float, default=1e-5)
    ap.add_argument("--backends", nargs="+", default=available_backends())
    ap.add_argument("--dense-max", type=int, default=4000)
    ap.add_argument("--planar", action="store_true", help="planar beds instead of 3D")
    ap.add_argument("--scan", action="store_true", help="time every r_cut of --r-cuts")
    ap.add_argument("--r-cuts", type=float, nargs="+", default=[4, 5, 6, 7, 8, 9, 10, 12])
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default="bench_fast_ewald")
    args = ap.parse_args()
    chol = cholesky_unit()
    print(f"one 798x798 Cholesky: {chol * 1e3:.2f} ms (median)")
    comps = (0, 2) if args.planar else (0, 1, 2)
    rows = []
    for n in args.sizes:
        if args.planar:
            pos, cell = planar_bed(n)
        else:
            pos, cell, _ = random_bed(n, phi=args.phi)
        f = np.random.default_rng(1).standard_normal((n, len(comps)))
        row = dict(n=n, cell=list(cell), backends={})
        dense = None
        if n <= args.dense_max:
            m = periodic_mobility(pos, cell, tol=1e-12, components=comps)
            dense = (m @ f.ravel()).reshape(f.shape)
            row["dense_product_s"] = median_time(lambda: m @ f.ravel(), args.repeat)
            del m
        for b in args.backends:
            op = FastEwaldMobility(cell, args.tol, components=comps, backend=b, n=n)
            res = time_product(op, pos, f, args.repeat)
            if dense is not None:
                res["error"] = float(np.abs(op.apply(f) - dense).max() / np.abs(dense).max())
            if args.scan:
                res["scan"] = []
                for rc in args.r_cuts:
                    o2 = FastEwaldMobility(cell, args.tol, components=comps, backend=b, n=n,
                                           r_cut=rc)
                    res["scan"].append(time_product(o2, pos, f, args.repeat))
            row["backends"][b] = res
            print(f"N = {n} {b}: product {res['product_s'] * 1e3:.1f} ms (real "
                  f"{res['real_s'] * 1e3:.1f}, reciprocal {res['reciprocal_s'] * 1e3:.1f}, "
                  f"set-up {res['bind_s'] * 1e3:.1f}) r_cut {res['r_cut']:.2f} modes "
                  f"{res['modes']} error {res.get('error', float('nan')):.2e}"
                  + (f"; dense product {row['dense_product_s'] * 1e3:.1f} ms"
                     if "dense_product_s" in row else ""), flush=True)
            if args.scan:
                best = min(res["scan"], key=lambda r: r["product_s"])
                print(f"    fastest scanned r_cut {best['r_cut']:.2f}: "
                      f"{best['product_s'] * 1e3:.1f} ms", flush=True)
        rows.append(row)
    payload = dict(machine=machine(), cholesky_798_s=chol, tol=args.tol, phi=args.phi,
                   planar=args.planar, rows=rows)
    if args.calibrate:
        payload["mode_cost_per_pair"] = calibrate(rows)
        name = "MODE_COST_PER_PAIR" + ("_PLANAR" if args.planar else "")
        print(f"{name} measured:",
              {b: round(v["ratio"], 2) for b, v in payload["mode_cost_per_pair"].items()})
    save(args.out, payload)


def calibrate(rows):
    """Cost of a mode (x log2 modes / 20, as in the model) over the cost of a pair.

    Every scanned product of a backend gives its reciprocal time ``t_k = s N + c_k X``
    (spreading ``~ N``, independent of ``r_cut``; transforms ``X = (d - 1) K log2 K / 20``
    for ``K`` modes in ``d`` dimensions) and its real-space time ``t_r = c_p P`` for ``P``
    pair entries.  ``s`` and ``c_k`` are fitted by least squares in relative error (each
    row divided by its ``t_k``), ``c_p`` is the median per entry; the ratio ``c_k / c_p`` is
    ``fast_ewald.MODE_COST_PER_PAIR`` (``_PLANAR`` for planar beds).  Returns, per backend,
    the ratio and the fitted costs [s].
    """
    out = {}
    for b in rows[0]["backends"]:
        design, per_pair = [], []
        for row in rows:
            for r in row["backends"][b].get("scan", [row["backends"][b]]):
                n_modes = float(np.prod(r["modes"]))
                x = (len(r["modes"]) - 1) * n_modes * math.log2(max(n_modes, 2)) / 20.0
                design.append([row["n"] / r["reciprocal_s"], x / r["reciprocal_s"]])
                per_pair.append(r["real_s"] / max(r["pairs"], 1))
        (spread, per_mode), *_ = np.linalg.lstsq(np.array(design), np.ones(len(design)),
                                                 rcond=None)
        pair = float(np.median(per_pair))
        out[b] = dict(ratio=float(per_mode / pair), spread_per_sphere_s=float(spread),
                      mode_s=float(per_mode), pair_s=pair)
    return out


if __name__ == "__main__":
    main()
