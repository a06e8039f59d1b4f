"""What every job kind shares: the lease-loss signal, the throttled progress
callback, loading a job's inputs from the blob store, storing text
artifacts, and the one error ladder that turns a job body's outcome into a
terminal state."""
from __future__ import annotations

import io
import logging
import time
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np

from calib.config import CalibrationConfig
from calib.errors import CalibError
from calib.io.images import decode_gray
from calib.pipeline import PipelineResult
from calib.types import ImageInput, ViewObservation
from store.blobs import BlobStore
from store.db import Conn, OperationalError
from store.followups import FollowupInfo, followup_info
from store.jobs import Claim, JobInput, JobRecord, fail_job, get_job, set_progress
from store.results import ResultSet, StoredResult, get_result
from worker.artifacts import corners_vnl_text, jsonable, model_text, render_report_html, report_inputs_bytes

log = logging.getLogger(__name__)

# "succeeded" | "failed" | "lost" (someone else owns the job now; nothing was written)
Outcome = str


class LeaseLost(Exception):
    """The job is no longer ours (lease expired and re-queued, or cancelled)."""


class JobInputError(CalibError):
    """A follow-up job's parent or inputs cannot be used."""

    code = "invalid_input"


class ThrottledProgress:
    """The pipeline's ``progress(stage, done, total)``: writes a progress row
    on every stage change, at the end of a stage, and otherwise at most every
    ``min_interval`` seconds. Raises LeaseLost when the job was taken away."""

    def __init__(self, conn: Conn, claim: Claim, min_interval: float) -> None:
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


def run_to_terminal(conn: Conn, claim: Claim, body: Callable[[], Callable[[], bool]]) -> Outcome:
    """The one error ladder. ``body()`` does the work and returns the commit
    step (a callable writing the results in one transaction, False when the
    claim no longer owns the job). CalibError -> failed with its code;
    ValueError from the computation -> failed ``invalid_input``; anything
    else -> ``internal_error`` with the traceback logged; LeaseLost -> lost;
    a database OperationalError is raised to the worker (docs/postgresql.md)."""
    try:
        commit = body()
    except LeaseLost:
        return "lost"
    except OperationalError:
        # the database went away (an outage, a terminated connection): not the job's failure, and it
        # could not be recorded anyway; the worker retries the job once the database answers again
        raise
    except CalibError as e:
        return "failed" if fail_job(conn, claim, e.code, e.message, e.detail) else "lost"
    except Exception as e:  # noqa: BLE001 - any other failure is ours: recorded as internal_error
        log.error("job %s: unexpected error\n%s", claim.job_id, traceback.format_exc())
        return "failed" if fail_job(conn, claim, "internal_error", f"{type(e).__name__}: {e}") else "lost"
    return "succeeded" if commit() else "lost"


def load_images(blobs: BlobStore, inputs: list[JobInput]) -> list[list[ImageInput]]:
    """Per camera (in camera order), the job's image inputs with their bytes."""
    per_cam: dict[int, list[ImageInput]] = {}
    for inp in inputs:
        if inp.kind == "image":
            per_cam.setdefault(inp.camera, []).append(ImageInput(name=inp.name, data=blobs.read_bytes(inp.sha256)))
    return [per_cam[c] for c in sorted(per_cam)]


def load_corners(blobs: BlobStore, inputs: list[JobInput], config: CalibrationConfig) -> list[list[ViewObservation]]:
    """The uploaded corners.vnl as observations (mono: one camera)."""
    from calib.io.corners_vnl import read_corners_vnl

    corner_inputs = [i for i in inputs if i.kind == "corners"]
    text = blobs.read_bytes(corner_inputs[0].sha256).decode("ascii", errors="replace")
    # a text stream, never the str: read_corners_vnl treats a one-line str as a path
    return [read_corners_vnl(io.StringIO(text), config.board_spec, config.imagersize)]


def image_pairs(blobs: BlobStore, inputs: list[JobInput], limit: int | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Grey (left, right) uint8 pairs from image inputs of cameras 0 and 1,
    paired by index; at most ``limit`` pairs, evenly spread."""
    cams: dict[int, list[JobInput]] = {}
    for i in inputs:
        if i.kind == "image":
            cams.setdefault(i.camera, []).append(i)
    left, right = cams.get(0, []), cams.get(1, [])
    n = min(len(left), len(right))
    idx = list(range(n))
    if limit is not None and n > limit:
        idx = [int(round(k)) for k in np.linspace(0, n - 1, limit)]
    return [(decode_gray(blobs.read_bytes(left[k].sha256), left[k].name),
             decode_gray(blobs.read_bytes(right[k].sha256), right[k].name)) for k in idx]


def put_text(blobs: BlobStore, sizes: dict[str, int], text: str) -> str:
    """Store ``text`` as a blob; records its size in ``sizes``; its sha256."""
    data = text.encode()
    sha = blobs.put_bytes(data)
    sizes[sha] = len(data)
    return sha


def store_artifacts(blobs: BlobStore, result: PipelineResult, images: list[list[ImageInput]]) -> ResultSet:
    """Write the model files, corners and the report's figures of a
    calibration as blobs (idempotent: content-addressed) and return the
    ResultSet that records them. The HTML report is rendered on its first
    request from those figures and the job's input images (report.inputs);
    only figures that cannot be packed make the job render it now."""
    sizes: dict[str, int] = {}
    models = {i: put_text(blobs, sizes, model_text(cam.model)) for i, cam in enumerate(result.cameras)}
    corners = corners_vnl_text(result)
    packed = report_inputs_bytes(result)
    html, report_error, inputs_sha = None, None, None
    if packed is not None:
        inputs_sha = blobs.put_bytes(packed)
        sizes[inputs_sha] = len(packed)
    else:
        image_bytes = {(ci, im.name): im.data for ci, cam in enumerate(images) for im in cam if im.data}
        html, report_error = render_report_html(result, image_bytes)
    return ResultSet(document=jsonable(result.document), models=models, blob_sizes=sizes,
                     report_sha256=put_text(blobs, sizes, html) if html is not None else None,
                     report_error=report_error, report_inputs_sha256=inputs_sha,
                     corners_sha256=put_text(blobs, sizes, corners) if corners is not None else None)


def parent_of(conn: Conn, parent_id: str) -> tuple[JobRecord, StoredResult | None]:
    """The parent job of a follow-up and its result (None unless succeeded)."""
    parent = get_job(conn, parent_id)
    if parent is None:
        raise JobInputError(f"parent calibration {parent_id!r} no longer exists")
    return parent, get_result(conn, parent_id) if parent.status == "succeeded" else None


def parent_models(blobs: BlobStore, result: StoredResult | None, parent_id: str) -> list[Any]:
    """The parent's mrcal.cameramodel per camera."""
    import mrcal

    if result is None or not result.models:
        raise JobInputError(f"calibration {parent_id!r} has no models")
    return [mrcal.cameramodel(io.StringIO(blobs.read_bytes(result.models[c]).decode()))
            for c in sorted(result.models)]


def require_followup(conn: Conn, claim: Claim) -> FollowupInfo:
    """The follow-up row (options, payload) of a claimed follow-up job."""
    info = followup_info(conn, claim.job_id)
    if info is None:
        raise JobInputError(f"job {claim.job_id} has no follow-up-job row")
    return info
