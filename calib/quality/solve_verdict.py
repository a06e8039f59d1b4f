"""The plausibility checks' part of a camera's verdict.

A solve that fails a plausibility check (calib.mono.plausibility) is not an
uncertain calibration but a wrong one: the verdict fails with its own reason,
``implausible_solution``, next to (not instead of) the quality gates:

- a gate row ``{"name": "solve_checks", "value": number of failed checks,
  "threshold": 0, "pass", "applicable": true}``;
- ``verdict["reasons"]``: a list; a failed check adds
  ``{"code": "implausible_solution", "message", "checks": [names]}``.
"""
from __future__ import annotations

from typing import Any

IMPLAUSIBLE = "implausible_solution"


def failed_checks(solve_checks: list[dict[str, Any]] | None) -> list[str]:
    """Names of the failed plausibility checks in a solve_checks list."""
    return [c["name"] for c in solve_checks or [] if c.get("kind") == "plausibility" and not c.get("pass")]


def apply_solve_checks(verdict: dict[str, Any], solve_checks: list[dict[str, Any]] | None) -> dict[str, Any]:
    """Add the solve_checks gate row and reason to ``verdict`` (in place;
    returned). Without solve_checks (None) the verdict is left as it is."""
    if solve_checks is None:
        return verdict
    failed = failed_checks(solve_checks)
    verdict.setdefault("gates", []).append(
        {"name": "solve_checks", "value": float(len(failed)), "threshold": 0.0, "pass": not failed,
         "applicable": True}
    )
    reasons = verdict.setdefault("reasons", [])
    if failed:
        reasons.append({
            "code": IMPLAUSIBLE,
            "message": "implausible solution: the solve fits the corners but describes a camera that cannot "
                       f"exist (failed: {', '.join(failed)}); add views with the board tilted and in the image "
                       "corners, or check the board size",
            "checks": failed,
        })
        verdict["pass"] = False
    return verdict
