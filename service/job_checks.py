"""Checks of a job's options that need more than the config model itself:
whether the lens model can be determined from the number of views
submitted. Run at submit (and re-run), so that a job that
cannot succeed is a 422 and never queued (docs/hardening.md)."""
from __future__ import annotations

from calib.config import CalibrationConfig, check_degrees_of_freedom
from calib.errors import ConfigError
from service.api_error import ApiError


def check_job_config(config: CalibrationConfig, n_views: int | None) -> None:
    """422 ``invalid_config`` for a lens model with more unknowns than
    ``n_views`` whole-board views give residuals (None: the number of views
    is not known yet). Gate names are checked by the config model."""
    if n_views is None:
        return
    try:
        check_degrees_of_freedom(config, n_views)
    except ConfigError as e:
        raise ApiError(422, "invalid_config", f"config.lensmodel: {e.message}",
                       {"lensmodel": config.lensmodel, "views": n_views}) from None
