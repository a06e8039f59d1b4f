"""Checks of a job's options that need more than the config model itself:
known gate names, and whether the lens model can be determined from the
number of views submitted. Run at submit (and re-run), so that a job that
cannot succeed is a 422 and never queued (docs/hardening.md)."""
from __future__ import annotations

from calib.config import CalibrationConfig, check_degrees_of_freedom
from calib.errors import ConfigError
from calib.quality.gates import GATE_RULES
from service.errors import ApiError


def check_job_config(config: CalibrationConfig, n_views: int | None) -> None:
    """422 ``invalid_config`` for an unknown gate name, or for a lens model
    with more unknowns than ``n_views`` whole-board views give residuals
    (None: the number of views is not known yet)."""
    unknown = sorted(set(config.gates) - set(GATE_RULES))
    if unknown:
        raise ApiError(422, "invalid_config", f"config.gates: unknown quality gates {unknown}; known: "
                       f"{sorted(GATE_RULES)}", {"unknown": unknown, "known": sorted(GATE_RULES)})
    if n_views is None:
        return
    try:
        check_degrees_of_freedom(config, n_views)
    except ConfigError as e:
        raise ApiError(422, "invalid_config", f"config.lensmodel: {e.message}",
                       {"lensmodel": config.lensmodel, "views": n_views}) from None
