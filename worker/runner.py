"""Run one claimed job: load its inputs, call the calib pipeline with a
throttled progress callback, and store the outcome (results in one
transaction, or a failure with a stable code)."""
from __future__ import annotations

import io
import logging
import sqlite3
import time
import traceback
from typing import Any

from calib.config import CalibrationConfig
from calib.errors import CalibError
from calib.pipeline import PipelineResult, run_pipeline, run_pipeline_from_observations
from calib.types import ImageInput
from store.blobs import BlobStore
from store.jobs import Claim, fail_job, job_inputs, set_progress
from store.results import ResultSet, complete_job

from .artifacts import corners_vnl_text, jsonable, model_text, render_report_html
from .derived import is_derived, run_derived_job  # re-runs, error models, selfcal (by job kind)
from .provenance import provenance

log = logging.getLogger(__name__)


class LeaseLost(Exception):
    """The job is no longer ours (lease expired and re-queued, or cancelled)."""


class ThrottledProgress:
    """The pipeline's ``progress(stage, done, total)``: writes a progress row
    on every stage change, at the end of a stage, and otherwise at most every
    ``min_interval`` seconds. Raises LeaseLost when the job was taken away."""

    def __init__(self, conn: sqlite3.Connection, claim: Claim, min_interval: float) -> None:
        self.conn, self.claim, self.min_interval = conn, claim, min_interval
        self._last_stage: str | None = None
        self._last_t = 0.0

    def __call__(self, stage: str, done: int, total: int) -> None:
        now = time.monotonic()
        if stage == self._last_stage and done < total and now - self._last_t < self.min_interval:
            return
        self._last_stage, self._last_t = stage, now
        if not set_progress(self.conn, self.claim, stage, int(done), int(total)):
            raise LeaseLost(self.claim.job_id)


def run_claimed_job(conn: sqlite3.Connection, blobs: BlobStore, claim: Claim,
                    progress_min_interval: float = 0.5, detect_threads: int | None = None) -> str:
    """Execute ``claim`` to a terminal state; returns "succeeded", "failed"
    or "lost" (someone else owns the job now; nothing was written)."""
    if is_derived(conn, claim):
        return run_derived_job(conn, blobs, claim, progress_min_interval, detect_threads)
    progress = ThrottledProgress(conn, claim, progress_min_interval)
    try:
        config = CalibrationConfig.model_validate(claim.config)
        inputs = job_inputs(conn, claim.job_id)
        images = _load_images(blobs, inputs)
        progress("load", 1, 1)
        if claim.input_kind == "corners":
            observations = _load_corners(blobs, inputs, config)
            result = run_pipeline_from_observations(config, observations, progress)
        else:
            result = _run_images(config, images, progress, detect_threads)
        result.document["provenance"] = provenance(
            conn, claim, config, inputs, corners_source="uploaded" if claim.input_kind == "corners" else "detected")
        progress("report", 0, 1)
        result_set = store_artifacts(blobs, result, images)
        progress("report", 1, 1)
    except LeaseLost:
        return "lost"
    except CalibError as e:
        ok = fail_job(conn, claim, e.code, e.message, e.detail)
        return "failed" if ok else "lost"
    except Exception as e:
        log.error("job %s: unexpected error\n%s", claim.job_id, traceback.format_exc())
        ok = fail_job(conn, claim, "internal_error", f"{type(e).__name__}: {e}")
        return "failed" if ok else "lost"
    return "succeeded" if complete_job(conn, claim, result_set) else "lost"


def store_artifacts(blobs: BlobStore, result: PipelineResult,
                    images: list[list[ImageInput]]) -> ResultSet:
    """Write the model files, corners and report as blobs (idempotent:
    content-addressed) and return the ResultSet that records them."""
    sizes: dict[str, int] = {}

    def put(text: str) -> str:
        data = text.encode()
        sha = blobs.put_bytes(data)
        sizes[sha] = len(data)
        return sha

    models = {i: put(model_text(cam.model)) for i, cam in enumerate(result.cameras)}
    corners = corners_vnl_text(result)
    image_bytes = {(ci, im.name): im.data for ci, cam in enumerate(images) for im in cam if im.data}
    html, report_error = render_report_html(result, image_bytes)
    return ResultSet(document=jsonable(result.document), models=models, blob_sizes=sizes,
                     report_sha256=put(html) if html is not None else None, report_error=report_error,
                     corners_sha256=put(corners) if corners is not None else None)


def _run_images(config: CalibrationConfig, images: list[list[ImageInput]], progress: ThrottledProgress,
                detect_threads: int | None) -> PipelineResult:
    return run_pipeline(config, images, progress, workers=detect_threads)


def _load_images(blobs: BlobStore, inputs: list[Any]) -> list[list[ImageInput]]:
    per_cam: dict[int, list[ImageInput]] = {}
    for inp in inputs:
        if inp.kind == "image":
            per_cam.setdefault(inp.camera, []).append(ImageInput(name=inp.name, data=blobs.read_bytes(inp.sha256)))
    return [per_cam[c] for c in sorted(per_cam)]


def _load_corners(blobs: BlobStore, inputs: list[Any], config: CalibrationConfig) -> list[list[Any]]:
    """The uploaded corners.vnl as observations (mono: one camera)."""
    from calib.corners_vnl import read_corners_vnl

    corner_inputs = [i for i in inputs if i.kind == "corners"]
    text = blobs.read_bytes(corner_inputs[0].sha256).decode("ascii", errors="replace")
    # a text stream, never the str: read_corners_vnl treats a one-line str as a path
    return [read_corners_vnl(io.StringIO(text), config.board_spec, config.imagersize)]
