"""Running a claimed job: one module per job kind, dispatched by the kind
the claim carries.

- calibration (no parent): calib.pipeline on the uploaded files;
- calibration with a parent: a re-run of a stored calibration;
- stereo_error_model, selfcal: follow-up jobs of a stored stereo rig.

Shared pieces (progress, lease loss, inputs, artifacts, the error ladder)
are in worker.jobs.common.
"""
from __future__ import annotations

from store.blobs import BlobStore
from store.db import Conn
from store.jobs import Claim
from worker.jobs.calibration import run_calibration
from worker.jobs.common import LeaseLost, Outcome, ThrottledProgress
from worker.jobs.rerun import run_rerun
from worker.jobs.selfcal import run_selfcal
from worker.jobs.stereo_error_model import run_stereo_error_model

RUNNERS = {"stereo_error_model": run_stereo_error_model, "selfcal": run_selfcal}


def run_claimed_job(conn: Conn, blobs: BlobStore, claim: Claim,
                    progress_min_interval: float = 0.5, detect_threads: int | None = None) -> Outcome:
    """Execute ``claim`` to a terminal state; returns "succeeded", "failed"
    or "lost" (someone else owns the job now; nothing was written)."""
    progress = ThrottledProgress(conn, claim, progress_min_interval)
    if claim.kind == "calibration":
        run = run_rerun if claim.parent_id is not None else run_calibration
    else:
        run = RUNNERS[claim.kind]
    return run(conn, blobs, claim, progress, detect_threads)


__all__ = ["LeaseLost", "ThrottledProgress", "run_claimed_job"]
