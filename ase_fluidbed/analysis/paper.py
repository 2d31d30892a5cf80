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
#: The fitted quantities of ``fits.json``, in report order.
FIT_KEYS = ("u_c", "A_E", "st_transition", "epsilon", "epsilon_prime", "C_H", "D_H")
