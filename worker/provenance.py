"""What reproduces a result: the ``provenance`` key every job's result
document gets (issue 9): input digests, the full effective config, the
seeds, the numerical components' versions, where the corners came from and
how many images went through the corner detector in this attempt (read back
from the job's own progress rows, i.e. measured, not assumed)."""
from __future__ import annotations

import hashlib
import platform
import sqlite3
from typing import Any

from calib.config import CalibrationConfig
from calib.versions import versions
from store.jobs import Claim, JobInput, progress_history


def detector_calls(conn: sqlite3.Connection, claim: Claim) -> int:
    """Images the corner detector finished in this attempt of the job: the
    largest ``done`` of its "detect" progress rows (the detector reports
    every image; the throttle always writes a stage's end)."""
    rows = [r for r in progress_history(conn, claim.job_id) if r["attempt"] == claim.attempt and r["stage"] == "detect"]
    return max((int(r["done"]) for r in rows), default=0)


def inputs_digest(inputs: list[JobInput]) -> str:
    """One sha256 over the ordered (camera, idx, kind, sha256) of the inputs."""
    h = hashlib.sha256()
    for i in inputs:
        h.update(f"{i.camera}:{i.idx}:{i.kind}:{i.sha256}\n".encode())
    return h.hexdigest()


def provenance(conn: sqlite3.Connection, claim: Claim, config: CalibrationConfig, inputs: list[JobInput], *,
               kind: str = "calibration", parent_id: str | None = None, corners_source: str | None = None,
               options: dict[str, Any] | None = None, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The provenance document of a job's result.

    corners_source: "detected" | "uploaded" | "parent:<job id>" (None for
    jobs without corners). options: kind-specific options (error model,
    selfcal), recorded as given; their "seed" (and bias.seed) are listed
    under seeds too.
    """
    seeds: dict[str, Any] = {"config.seed": config.seed, "config.subset.seed": config.subset.seed}
    for k, v in (options or {}).items():
        if k == "seed":
            seeds["options.seed"] = v
        elif isinstance(v, dict) and "seed" in v:
            seeds[f"options.{k}.seed"] = v["seed"]
    doc: dict[str, Any] = {
        "kind": kind,
        "job_id": claim.job_id,
        "attempt": claim.attempt,
        "parent_id": parent_id,
        "inputs": [{"camera": i.camera, "idx": i.idx, "kind": i.kind, "name": i.name, "sha256": i.sha256,
                    "size_bytes": i.size_bytes} for i in inputs],
        "inputs_sha256": inputs_digest(inputs),
        "config": config.model_dump(mode="json"),
        "seeds": seeds,
        "versions": {**versions(), "python": platform.python_version()},
        "corners_source": corners_source,
        "detector_calls": detector_calls(conn, claim),
    }
    if options is not None:
        doc["options"] = options
    if extra:
        doc.update(extra)
    return doc
