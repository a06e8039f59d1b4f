"""The known quality gates (their sense: calib.quality.gates): name -> (figure key, comparison value-vs-threshold).
A leaf module (calib.config validates gate names with it; calib.quality.gates
evaluates them)."""
from __future__ import annotations

import operator
from collections.abc import Callable

# gate -> (key in the values dict, comparison value-vs-threshold)
GATE_RULES: dict[str, tuple[str, Callable[[float, float], bool]]] = {
    "mpe_px": ("mpe_px", operator.le),
    "alpha": ("p_value", operator.ge),
    "uncertainty_px_at_working_distance": ("uncertainty_max_working_distance", operator.le),
    "uncertainty_px_at_infinity": ("uncertainty_max_infinity", operator.le),
    "coverage": ("coverage", operator.ge),
    "valid_roi_fraction": ("valid_roi_fraction", operator.ge),
    "reduced_chi2_max": ("reduced_chi2", operator.le),
    "rms_px": ("rms_px", operator.le),
}
