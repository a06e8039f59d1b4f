"""A calibration job: the uploaded images (or corners) through
calib.pipeline, then models, corners and report stored in one transaction."""
from __future__ import annotations

from calib.config import CalibrationConfig
from calib.pipeline import run_pipeline, run_pipeline_from_observations
from store.blobs import BlobStore
from store.db import Conn
from store.jobs import Claim, job_inputs
from store.results import complete_job
from worker.jobs.common import Outcome, ThrottledProgress, load_corners, load_images, run_to_terminal, store_artifacts
from worker.provenance import provenance


def run_calibration(conn: Conn, blobs: BlobStore, claim: Claim, progress: ThrottledProgress,
                    detect_threads: int | None = None) -> Outcome:
    def body():
        config = CalibrationConfig.model_validate(claim.config)
        inputs = job_inputs(conn, claim.job_id)
        images = load_images(blobs, inputs)
        progress("load", 1, 1)
        if claim.input_kind == "corners":
            result = run_pipeline_from_observations(config, load_corners(blobs, inputs, config), progress)
        else:
            result = run_pipeline(config, images, progress, workers=detect_threads)
        result.document["provenance"] = provenance(
            conn, claim, config, inputs, corners_source="uploaded" if claim.input_kind == "corners" else "detected")
        progress("report", 0, 1)
        result_set = store_artifacts(blobs, result, images)
        progress("report", 1, 1)
        return lambda: complete_job(conn, claim, result_set)

    return run_to_terminal(conn, claim, body)
