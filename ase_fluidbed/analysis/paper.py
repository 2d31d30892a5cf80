"""What Ichiki & Hayakawa state, as numbers: the reference values every report and
verdict compares against (`../shared/ichiki-hayakawa-fluidized-beds.tex`; equation
numbers as in its source: eq. 6 the E-bar fit, eq. 13 mu_e, eq. 16 C4/C2^2, eq. 18
H-bar).  Kept apart from the fitting code so that a fit never sees the answer.
"""
from __future__ import annotations

#: Values the paper states; ``u_c`` and ``A_E`` are not given numerically.
PAPER = {
    "u_c": {"value": None, "error": None,
            "note": "not stated numerically; Fig. 1 draws the u_c line (independent of St)"},
    "A_E": {"value": None, "error": None,
            "note": "not stated numerically (eq. 6, depends on St; Fig. 5 at St = 10)"},
    "st_transition": {"value": 5.0, "error": None,
                      "note": "'transition is observed around St = 5' (Fig. 6, u_inf = 0.3)"},
    "epsilon": {"value": 0.113, "error": 0.017, "note": "Fig. 10, St = 10"},
    "epsilon_prime": {"value": 0.175, "error": 0.045, "note": "Fig. 12, St = 10"},
    "C_H": {"value": 3.087, "error": 0.055, "note": "Fig. 14, u_inf = 0.3, bubbling"},
    "D_H": {"value": 16.51, "error": 0.14, "note": "Fig. 14, u_inf = 0.3, bubbling"},
}
#: The paper's grid (Sec. III A: 0.05 <= u_inf <= 0.8, 0.1 <= St <= 100; the points of
#: Fig. 1).  A value the paper reads off a figure, such as the transition "around St = 5",
#: is known to the spacing of this grid.
PAPER_FLOWS = (0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.6, 0.8)
PAPER_STOKES = (0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)


def grid_sigma_ln(value, grid=PAPER_STOKES):
    """Resolution, in ``ln St``, of a value read at the grid point ``value``: the read-off
    lies between the geometric midpoints to its neighbours, uniform in ``ln St``, so
    ``sigma_ln = (ln St_next - ln St_prev) / 2 / sqrt(12)`` (one-sided at the grid's ends).
    None when ``value`` is not a grid point."""
    import math

    g = sorted(grid)
    k = next((i for i, v in enumerate(g) if math.isclose(v, value)), None)
    if k is None:
        return None
    lo = math.log(g[k - 1]) if k > 0 else math.log(g[k])
    hi = math.log(g[k + 1]) if k + 1 < len(g) else math.log(g[k])
    return (hi - lo) / 2.0 / math.sqrt(12.0)


#: The fitted quantities of ``fits.json``, in report order.
FIT_KEYS = ("u_c", "A_E", "st_transition", "epsilon", "epsilon_prime", "C_H", "D_H")
