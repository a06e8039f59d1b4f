"""Pass/fail verdict from configurable gates.

Gate names and their sense (value compared with threshold). Every figure that
is a maximum or a fraction over the image is taken over the ROI
(calib.quality.roi):

- ``mpe_px``: MPE (px) <= threshold
- ``alpha``: p-value C of the chi2 test >= threshold. Applicable only when the
  detector noise sigma is known (config ``sigma_px``): with sigma estimated
  from the residuals chi2 = nu by construction and C ~ 0.5 whatever the fit,
  so the row reads ``"applicable": false`` and counts neither way.
- ``uncertainty_px_at_working_distance``: max projection uncertainty (px) at
  the working distance <= threshold
- ``uncertainty_px_at_infinity``: same at infinity
- ``coverage``: fraction of the ROI's image cells holding corners >= threshold
- ``valid_roi_fraction``: fraction of the ROI inside mrcal's valid-intrinsics
  region >= threshold
- ``reduced_chi2_max``: reduced chi2 <= threshold (applicable only with a
  known sigma, as ``alpha``)
- ``rms_px``: RMS reprojection error (px) <= threshold

Rows: ``{"name", "value", "threshold", "pass", "applicable"}`` (+ ``"why"``
when not applicable). A gate whose value is unavailable (None or NaN, e.g.
no uncertainty for an OpenCV solve) is applicable and fails: an unverified
figure never passes. ``pass`` of a non-applicable row is None.
"""
from __future__ import annotations

import math
from typing import Any

from calib.errors import ConfigError
from calib.gate_rules import GATE_RULES

# chosen from bench/bench_verdict.py (README "Decisions"): with the default ROI
# (calib.config DEFAULT_ROI) the verdict passes captures truly within 1.5 px
# and fails those beyond; the chi2 gate counts only with a known sigma_px.
DEFAULT_GATES: dict[str, float] = {
    "mpe_px": 1.5,
    "alpha": 0.05,
}

__all__ = ["DEFAULT_GATES", "GATE_RULES", "NEEDS_KNOWN_SIGMA", "evaluate_gates"]

# gates that test the fit against a known noise level
NEEDS_KNOWN_SIGMA = {"alpha", "reduced_chi2_max"}
SIGMA_UNKNOWN_WHY = ("sigma_px (the detector noise) is not configured: sigma was estimated "
                     "from the residuals, so chi2 = nu by construction; set sigma_px to test the fit")


def _finite(v: Any) -> float | None:
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def evaluate_gates(values: dict[str, float | None], gates: dict[str, float] | None = None, *,
                   sigma_known: bool = True) -> dict[str, Any]:
    """{"pass": bool, "gates": [rows, module docstring]}.

    values: figures keyed as in GATE_RULES' first element; gates: name ->
    threshold (None or empty: DEFAULT_GATES); sigma_known: False makes the
    NEEDS_KNOWN_SIGMA gates not applicable. Unknown names raise ConfigError.
    The verdict passes when every applicable gate passes (and at least one is
    applicable)."""
    gates = dict(DEFAULT_GATES if not gates else gates)
    unknown = sorted(set(gates) - set(GATE_RULES))
    if unknown:
        raise ConfigError(f"unknown quality gates {unknown}; known: {sorted(GATE_RULES)}")
    rows: list[dict[str, Any]] = []
    for name, threshold in gates.items():
        key, ok = GATE_RULES[name]
        v = _finite(values.get(key))
        row: dict[str, Any] = {"name": name, "value": v, "threshold": float(threshold)}
        if name in NEEDS_KNOWN_SIGMA and not sigma_known:
            row.update({"pass": None, "applicable": False, "why": SIGMA_UNKNOWN_WHY})
        else:
            row.update({"pass": v is not None and bool(ok(v, float(threshold))), "applicable": True})
        rows.append(row)
    applicable = [r for r in rows if r["applicable"]]
    return {"pass": bool(applicable) and all(r["pass"] for r in applicable), "gates": rows}
