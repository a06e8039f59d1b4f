"""A stereo self-calibration job: calib.selfcal.rig.selfcal_rig on the parent
rig's models; the updated extrinsics make the rig's next calibration version
(camera 1's new model file, camera 0's unchanged one; the parent's are kept)."""
from __future__ import annotations

from typing import Any

import numpy as np

from calib.config import CalibrationConfig
from calib.errors import ConfigError
from calib.selfcal.rig import DEFAULT_OPTIONS as SELFCAL_OPTIONS
from calib.selfcal.rig import rectify_rig, selfcal_rig
from calib.stereo.rig import stereo_summary
from report.sections.derived import selfcal_section, standalone_page
from store.blobs import BlobStore
from store.db import Conn
from store.followups import FollowupCompletion, FollowupInfo, complete_followup_job
from store.jobs import Claim, job_inputs
from store.results import ResultSet
from worker.artifacts import jsonable, model_text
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


def run_selfcal(conn: Conn, blobs: BlobStore, claim: Claim, progress: ThrottledProgress,
                detect_threads: int | None = None) -> Outcome:
    def body():
        try:
            rs, extra = _selfcal(conn, blobs, claim, require_followup(conn, claim), progress)
        except ValueError as e:  # selfcal_rig refuses bad options or too little data so
            raise JobInputError(str(e)) from e
        return lambda: complete_followup_job(conn, claim, rs, extra)

    return run_to_terminal(conn, claim, body)


def updated_model1(model0: Any, model1: Any, rt_cam1_cam0: np.ndarray) -> Any:
    """Camera 1's model with its extrinsics replaced: rt_cam1_ref =
    rt_cam1_cam0 o rt_cam0_ref (camera 0 is unchanged). Intrinsics are
    kept; the optimization inputs are dropped (they describe the original
    solve, not this rig)."""
    import mrcal

    rt_cam1_ref = mrcal.compose_rt(np.asarray(rt_cam1_cam0, float), model0.extrinsics_rt_fromref())
    return mrcal.cameramodel(intrinsics=model1.intrinsics(), imagersize=model1.imagersize(), rt_cam_ref=rt_cam1_ref)


def _selfcal(conn: Conn, blobs: BlobStore, claim: Claim, info: FollowupInfo,
                 progress: Any) -> tuple[ResultSet, FollowupCompletion]:
    """selfcal_rig on the parent's models; camera 1's updated model and
    camera 0's unchanged one are the job's result models: the next version."""
    parent, presult = parent_of(conn, info.parent_id)
    models = parent_models(blobs, presult, parent.id)
    assert presult is not None  # parent_models raised otherwise
    if len(models) != 2:
        raise JobInputError(f"calibration {parent.id!r} is not a stereo rig")
    unknown = set(info.options) - set(SELFCAL_OPTIONS)
    if unknown:
        raise ConfigError(f"unknown selfcal options: {sorted(unknown)}", {"unknown": sorted(unknown)})
    inputs = job_inputs(conn, claim.job_id)
    if info.correspondences is not None:
        data: Any = np.asarray(info.correspondences, dtype=float).reshape(-1, 4)
    else:
        data = image_pairs(blobs, inputs)
        if not data:
            raise JobInputError("selfcal needs correspondences or left/right image pairs")
    progress("load", 1, 1)
    progress("selfcal", 0, 1)
    doc, rt_after = selfcal_rig(models[0], models[1], data, info.options or None)
    opt = {**SELFCAL_OPTIONS, **info.options}
    doc["rectified_imagersize"] = list(rectify_rig(models[0], models[1], opt["az_fov_deg"],
                                                   opt["el_fov_deg"]).geometry.imagersize)
    doc = jsonable(doc)
    progress("selfcal", 1, 1)
    new1 = updated_model1(models[0], models[1], rt_after)
    sizes: dict[str, int] = {}
    model_shas = {0: presult.models[0],  # camera 0 is unchanged: the same file
                  1: put_text(blobs, sizes, model_text(new1, note=f"selfcal job {claim.job_id} of {parent.id}"))}
    sizes.setdefault(presult.models[0], blobs.path(presult.models[0]).stat().st_size)
    config = CalibrationConfig.model_validate(claim.config)
    prov = provenance(conn, claim, config, inputs, kind="selfcal", parent_id=parent.id, options=info.options,
                      extra={"correspondences": len(info.correspondences) if info.correspondences else None,
                             "parent_models_sha256": [presult.models[c] for c in sorted(presult.models)]})
    cams = [dict(c) for c in (presult.document.get("cameras") or [])]
    stereo = dict(presult.document.get("stereo") or {})
    stereo.update(stereo_summary(np.asarray(doc["rt_cam1_cam0_after"])))
    stereo["updated_by"] = {"selfcal_job": claim.job_id, "parent_id": parent.id,
                            "note": "extrinsics re-estimated; the other figures are the parent's"}
    section = selfcal_section(doc, claim.job_id, parent.id)
    page = standalone_page(f"Stereo self-calibration of {parent.id}", [section])
    document = {"selfcal": doc, "cameras": cams, "stereo": stereo, "calibration_id": parent.id,
                "provenance": prov}
    rs = ResultSet(document=document, models=model_shas, blob_sizes=sizes, report_sha256=put_text(blobs, sizes, page))
    return rs, FollowupCompletion(new_version_of=parent.id, version_reason="selfcal",
                                 parent_sections=[(f"selfcal-{claim.job_id}", section, 300)])
