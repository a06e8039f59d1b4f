"""The ``provenance`` key of a job's result document (calib.provenance),
with what only the database knows: the job id and attempt, and how many
images went through the corner detector in this attempt (read back from the
job's own progress rows, i.e. measured, not assumed)."""
from __future__ import annotations

from typing import Any

from calib.config import CalibrationConfig
from calib.provenance import build_provenance, inputs_digest
from store.db import Conn
from store.jobs import Claim, JobInput, progress_history

__all__ = ["detector_calls", "inputs_digest", "provenance"]


def detector_calls(conn: Conn, claim: Claim) -> int:
    """Images the corner detector finished in this attempt of the job: the
    largest ``done`` of its "detect" progress rows (the detector reports
    every image; the throttle always writes a stage's end)."""
    rows = [r for r in progress_history(conn, claim.job_id) if r["attempt"] == claim.attempt and r["stage"] == "detect"]
    return max((int(r["done"]) for r in rows), default=0)


def provenance(conn: Conn, claim: Claim, config: CalibrationConfig, inputs: list[JobInput], *,
               kind: str = "calibration", parent_id: str | None = None, corners_source: str | None = None,
               options: dict[str, Any] | None = None, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The provenance document of a job's result (calib.provenance.build_provenance)."""
    return build_provenance(config, inputs, job_id=claim.job_id, attempt=claim.attempt,
                            detector_calls=detector_calls(conn, claim), kind=kind, parent_id=parent_id,
                            corners_source=corners_source, options=options, extra=extra)
