"""The structure figures of a sweep report (phase features, bubbles, void maps,
diffusion checks), drawn next to :func:`ase_fluidbed.plots.make_figures`."""
from __future__ import annotations

import os
from pathlib import Path

CAPTIONS = {
    "phase_features": "Distributions of the phase features (Otsu cuts, η = "
                      "separability): log10(Ē/u∞²) over all points (the fixed cut), "
                      "log10 V_H, the distributor gap and log10(bubble flux) over the "
                      "fluidized points (reported, no vote)",
    "vh_lines": "V_H(St) on every u∞ line with the hinge fit that locates the "
                "channel–bubble transition St* (the classification of the fluidized "
                "points)",
    "bubble_distributions": "Tracked bubbles at u∞ = 0.3: area, rise velocity and height "
                            "climbed, seeds pooled",
    "void_maps_channeling": "Solid-fraction maps with the detected bubbles (red), channels "
                            "(blue) and distributor gap (green), a channeling point",
    "void_maps_bubbling": "Solid-fraction maps with the detected bubbles (red), channels "
                          "(blue) and distributor gap (green), a bubbling point",
    "epsilon_window": "ε of μ_e ∝ exp(ε/u∞) (eq. 13, St = 10) against the segment length "
                      "of the zero-frequency estimator, from D_x and from the paper's "
                      "D_x + D_z",
    "diffusion_checks": "D_x (segment-averaged ω = 0 estimator) against the EinsteinMSD "
                        "slope, their σ-distance, and D_x(T_s) against the segment length",
}


def structure_figures(results_dir, table, grid, *, agg=None, eps_scan=None, fmt="png",
                      dpi=110):
    """Draw the structure figures into ``results_dir/figures``.

    Parameters
    ----------
    results_dir : path
        Sweep folder (``points/<id>/series.npz``, trajectories where present).
    table : dict
        Per-run summary table with the grid's phases.
    grid : GridPhases
    agg : dict, optional
        The seed-aggregated table ``grid`` classified (for ``vh_lines``).
    eps_scan : dict, optional
        :func:`ase_fluidbed.report_sections.epsilon_window_scan` (for ``epsilon_window``).

    Returns
    -------
    dict of str -> dict
        As :func:`ase_fluidbed.plots.make_figures`.
    """
    from .plots import find_point
    from .plots_structure import (plot_bubble_distributions, plot_diffusion_checks,
                                  plot_epsilon_window, plot_phase_features, plot_vh_lines,
                                  plot_void_maps)

    rd = Path(results_dir)
    figdir = rd / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    out = {}

    def save(name, make, note=""):
        path = figdir / f"{name}.{fmt}"
        try:
            fig = make()
        except Exception as exc:  # noqa: BLE001 - one figure must not stop the report
            if path.exists():
                out[name] = {"path": os.path.relpath(path, rd), "caption": CAPTIONS[name],
                             "note": f"kept from an earlier report ({type(exc).__name__}: "
                                     f"{exc})"}
            else:
                out[name] = {"path": None, "caption": CAPTIONS[name],
                             "note": f"not drawn: {type(exc).__name__}: {exc}"}
            return
        fig.savefig(path, dpi=dpi)
        out[name] = {"path": os.path.relpath(path, rd), "caption": CAPTIONS[name],
                     "note": note}

    save("phase_features", lambda: plot_phase_features(grid))
    if agg is not None:
        save("vh_lines", lambda: plot_vh_lines(agg, grid))
    save("bubble_distributions", lambda: plot_bubble_distributions(rd / "points"))
    for name, phase, (u, st) in (("void_maps_channeling", "channeling", (0.3, 1.0)),
                                 ("void_maps_bubbling", "bubbling", (0.3, 10.0))):
        hit = find_point(table, u, st, phase, rd) or find_point(table, u, st, None, rd)
        if hit is None:
            save(name, _missing)
        else:
            p, uu, ss = hit
            save(name, lambda p=p, uu=uu, ss=ss: plot_void_maps(
                p, title=f"u∞ = {uu:g}, St = {ss:g}"), f"run used: u∞ = {uu:g}, St = {ss:g}")
    save("diffusion_checks", lambda: plot_diffusion_checks(table, rd / "points"))
    save("epsilon_window", lambda: plot_epsilon_window(eps_scan))
    return out


def _missing():
    raise FileNotFoundError("no trajectory of such a point in this folder")
