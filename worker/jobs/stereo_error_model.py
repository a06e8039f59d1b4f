"""A stereo error model job: calib.stereo_errors.model.build_error_model
with the parent rig's two models on uploaded scene pairs (else the parent's
own calibration pairs); the document is stored linked to the calibration
and its section is added to the calibration's report."""
from __future__ import annotations

from typing import Any

from calib.config import CalibrationConfig
from calib.stereo_errors.model import build_error_model
from report.sections.derived import standalone_page, stereo_errors_section
from store.blobs import BlobStore
from store.db import Conn
from store.followups import FollowupCompletion, FollowupInfo, complete_followup_job
from store.jobs import Claim, job_inputs
from store.results import ResultSet
from worker.artifacts import jsonable
from worker.jobs.common import (
    JobInputError,
    Outcome,
    ThrottledProgress,
    image_pairs,
    parent_models,
    parent_of,
    put_text,
    require_followup,
    run_to_terminal,
)
from worker.provenance import provenance

# error model without uploaded pairs: at most this many of the calibration's own pairs
# (evenly spread; the cost grows faster than linearly: 1 pair ~5 s, 2 ~7 s, 4 ~17 s)
MAX_FALLBACK_PAIRS = 2


def run_stereo_error_model(conn: Conn, blobs: BlobStore, claim: Claim, progress: ThrottledProgress,
                           detect_threads: int | None = None) -> Outcome:
    def body():
        try:
            rs, extra = _error_model(conn, blobs, claim, require_followup(conn, claim), progress)
        except ValueError as e:  # build_error_model refuses bad options or too little data so
            raise JobInputError(str(e)) from e
        return lambda: complete_followup_job(conn, claim, rs, extra)

    return run_to_terminal(conn, claim, body)


def _error_model(conn: Conn, blobs: BlobStore, claim: Claim, info: FollowupInfo,
                     progress: Any) -> tuple[ResultSet, FollowupCompletion]:
    """build_error_model with the parent's models; the document is stored
    linked to the parent, its section goes into the parent's report."""
    parent, presult = parent_of(conn, info.parent_id)
    models = parent_models(blobs, presult, parent.id)
    assert presult is not None  # parent_models raised otherwise
    if len(models) != 2:
        raise JobInputError(f"calibration {parent.id!r} is not a stereo rig")
    inputs = job_inputs(conn, claim.job_id)
    if info.input_source == "uploaded_pairs":
        pairs = image_pairs(blobs, inputs)
    else:
        pairs = image_pairs(blobs, job_inputs(conn, parent.id), MAX_FALLBACK_PAIRS)
    if not pairs:
        raise JobInputError("no scene pairs (and the calibration has no stored image pairs)")
    progress("load", 1, 1)
    progress("error_model", 0, 1)
    doc, maps = build_error_model(models[0], models[1], pairs, info.options or None)
    doc = jsonable(doc)
    progress("error_model", 1, 1)
    config = CalibrationConfig.model_validate(claim.config)
    prov = provenance(conn, claim, config, inputs, kind="stereo_error_model", parent_id=parent.id,
                      options=info.options,
                      extra={"pairs_source": "uploaded" if info.input_source == "uploaded_pairs"
                             else f"calibration images of {parent.id} (at most {MAX_FALLBACK_PAIRS})",
                             "models_sha256": [presult.models[c] for c in sorted(presult.models)]})
    section = stereo_errors_section(doc, maps, claim.job_id)
    sizes: dict[str, int] = {}
    page = standalone_page(f"Stereo error model of calibration {parent.id}", [section])
    rs = ResultSet(document={"stereo_error_model": doc, "calibration_id": parent.id, "provenance": prov},
                   models={}, blob_sizes=sizes, report_sha256=put_text(blobs, sizes, page))
    return rs, FollowupCompletion(error_model=(parent.id, doc), parent_sections=[("stereo-errors", section, 200)])
