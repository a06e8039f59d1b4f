"""Running jobs derived from a stored calibration (dispatched here from
worker.runner by job kind):

- re-run (kind 'calibration' with a parent): the parent's stored corners
  are re-solved with the merged config, no detection unless the board
  changed; the report compares both (config diff, results side by side,
  mrcal.projection_diff map per camera);
- 'stereo_error_model': calib.stereo_errors.model.build_error_model with
  the parent's two models on uploaded scene pairs (else the parent's own
  calibration pairs); the document is stored linked to the calibration and
  its section is added to the calibration's report;
- 'selfcal': calib.selfcal.rig.selfcal_rig; the updated extrinsics make a
  new calibration version of the rig (new model files, the parent's kept).
"""
from __future__ import annotations

import io
import logging
import sqlite3
import traceback
from typing import Any

import numpy as np

from calib.boards import BoardSpec
from calib.config import CalibrationConfig
from calib.corners_vnl import vnl_name
from calib.errors import CalibError, ConfigError
from calib.imageio import decode_gray
from calib.pipeline import run_pipeline, run_pipeline_from_observations
from calib.selfcal.rig import DEFAULT_OPTIONS as SELFCAL_OPTIONS
from calib.selfcal.rig import rectify_rig, selfcal_rig
from calib.stereo_errors.model import build_error_model
from calib.types import ViewObservation
from store.blobs import BlobStore
from store.derived import DerivedCompletion, DerivedInfo, complete_derived_job, derived_info, job_kind
from store.jobs import Claim, JobInput, fail_job, get_job, job_inputs
from store.results import ResultSet, StoredResult, get_result

from report.sections_derived import (config_changes, projection_diff_map, rerun_link_section, rerun_section,
                                     selfcal_section, standalone_page, stereo_errors_section)

from .artifacts import jsonable, model_text
from .provenance import provenance

log = logging.getLogger(__name__)

# error model without uploaded pairs: at most this many of the calibration's own pairs
# (evenly spread; the cost grows faster than linearly: 1 pair ~5 s, 2 ~7 s, 4 ~17 s)
MAX_FALLBACK_PAIRS = 2


class DerivedInputError(CalibError):
    """The parent or the derived job's inputs cannot be used."""

    code = "invalid_input"


def is_derived(conn: sqlite3.Connection, claim: Claim) -> bool:
    """True for jobs this module runs (any kind but a parent-less calibration)."""
    kp = job_kind(conn, claim.job_id)
    return kp is not None and (kp[0] != "calibration" or kp[1] is not None)


def run_derived_job(conn: sqlite3.Connection, blobs: BlobStore, claim: Claim, progress_min_interval: float = 0.5,
                    detect_threads: int | None = None) -> str:
    """Execute a derived job to a terminal state; "succeeded" | "failed" | "lost"."""
    from .runner import LeaseLost, ThrottledProgress

    progress = ThrottledProgress(conn, claim, progress_min_interval)
    try:
        info = derived_info(conn, claim.job_id)
        if info is None:
            raise DerivedInputError(f"job {claim.job_id} has no derived-job row")
        if info.kind == "calibration":
            result, extra = _run_rerun(conn, blobs, claim, info, progress, detect_threads)
            return "succeeded" if complete_derived_job(conn, claim, result, extra) else "lost"
        run = {"stereo_error_model": _run_error_model, "selfcal": _run_selfcal}.get(info.kind)
        if run is None:
            raise DerivedInputError(f"unknown job kind {info.kind!r}")
        try:
            result, extra = run(conn, blobs, claim, info, progress)
        except CalibError:
            raise
        except ValueError as e:  # build_error_model / selfcal_rig refuse bad options or too little data so
            raise DerivedInputError(str(e)) from e
    except LeaseLost:
        return "lost"
    except CalibError as e:
        return "failed" if fail_job(conn, claim, e.code, e.message, e.detail) else "lost"
    except Exception as e:
        log.error("job %s: unexpected error\n%s", claim.job_id, traceback.format_exc())
        return "failed" if fail_job(conn, claim, "internal_error", f"{type(e).__name__}: {e}") else "lost"
    return "succeeded" if complete_derived_job(conn, claim, result, extra) else "lost"


# ------------------------------------------------------------------ helpers
def _parent(conn: sqlite3.Connection, parent_id: str) -> tuple[Any, StoredResult | None]:
    parent = get_job(conn, parent_id)
    if parent is None:
        raise DerivedInputError(f"parent calibration {parent_id!r} no longer exists")
    return parent, get_result(conn, parent_id) if parent.status == "succeeded" else None


def _models(blobs: BlobStore, result: StoredResult | None, parent_id: str) -> list[Any]:
    import mrcal

    if result is None or not result.models:
        raise DerivedInputError(f"calibration {parent_id!r} has no models")
    return [mrcal.cameramodel(io.StringIO(blobs.read_bytes(result.models[c]).decode()))
            for c in sorted(result.models)]


def _image_pairs(blobs: BlobStore, inputs: list[JobInput], limit: int | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Grey (left, right) pairs from image inputs of cameras 0 and 1, paired by index."""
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


def _put_text(blobs: BlobStore, sizes: dict[str, int], text: str) -> str:
    data = text.encode()
    sha = blobs.put_bytes(data)
    sizes[sha] = len(data)
    return sha


# ------------------------------------------------------------------ re-run
def observations_from_corners(text: str, board: BoardSpec, inputs: list[JobInput]) -> list[list[ViewObservation]]:
    """Split a job's stored corners.vnl (all cameras, written camera after
    camera in input order) back into per-camera observations.

    inputs: the job's image inputs (their names, order and sizes). A view is
    n_corners rows of its name, or one '- - -' row (not detected). Names are
    unique within a camera, so a run of rows with one name holds at most two
    views (the last of a camera and the first of the next); a run of
    n_corners + 1 rows is split where the lone '- - -' row must be. Views
    whose image size differs from their camera's majority get the detector's
    "wrong image size" reason again. Raises ValueError when the file does not
    match the inputs or cannot be split unambiguously (then the caller
    detects again).
    """
    from calib.detect import mark_wrong_sizes

    rows: list[tuple[str, float, float]] = []
    for line in io.StringIO(text):
        f = line.split()
        if not f or f[0].startswith("#"):
            continue
        x = float("nan") if f[1] == "-" else float(f[1])
        y = float("nan") if f[2] == "-" else float(f[2])
        if len(f) > 3 and f[3] == "-":
            x = y = float("nan")
        rows.append((f[0], x, y))
    n = board.n_corners
    expected = sorted(inputs, key=lambda i: (i.camera, i.idx))
    lengths: list[int] = []  # rows per expected view
    pos = e = 0
    while e < len(expected):
        name = vnl_name(expected[e].name)
        k = 2 if e + 1 < len(expected) and vnl_name(expected[e + 1].name) == name else 1
        run = 0
        while pos + run < len(rows) and rows[pos + run][0] == name:
            run += 1
        if k == 1 and run in (1, n):
            split = [run]
        elif k == 2 and run in (2, 2 * n):
            split = [run // 2, run // 2]
        elif k == 2 and run == n + 1:
            lone_first = not np.isfinite(rows[pos][1]) and np.isfinite(rows[pos + n][1])
            lone_last = np.isfinite(rows[pos][1]) and not np.isfinite(rows[pos + n][1])
            if lone_first == lone_last:
                raise ValueError(f"stored corners of {name!r} cannot be split between the cameras")
            split = [1, n] if lone_first else [n, 1]
        else:
            raise ValueError(f"stored corners do not match input {expected[e].name!r} of camera "
                             f"{expected[e].camera} ({run} row(s))")
        lengths += split
        pos += run
        e += k
    if pos != len(rows):
        raise ValueError(f"stored corners have {len(rows) - pos} row(s) beyond the inputs")
    out: dict[int, list[ViewObservation]] = {}
    pos = 0
    for inp, m in zip(expected, lengths):
        size = (inp.width, inp.height) if inp.width and inp.height else None
        c = np.array([(x, y) for _, x, y in rows[pos:pos + m]], dtype=np.float64)
        pos += m
        if m == n and np.isfinite(c[:, 0]).any():
            view = ViewObservation(inp.name, size, c, None, "stored corners")
        else:
            view = ViewObservation(inp.name, size, None, "board not detected")
        out.setdefault(inp.camera, []).append(view)
    return [mark_wrong_sizes(out[cam]) for cam in sorted(out)]


def _run_rerun(conn: sqlite3.Connection, blobs: BlobStore, claim: Claim, info: DerivedInfo, progress: Any,
               detect_threads: int | None) -> tuple[ResultSet, DerivedCompletion]:

    from .runner import _load_corners, _load_images, store_artifacts

    config = CalibrationConfig.model_validate(claim.config)
    parent, presult = _parent(conn, info.parent_id)
    inputs = job_inputs(conn, claim.job_id)
    images = _load_images(blobs, inputs)
    progress("load", 1, 1)
    board_changed = parent.config.get("board") != config.board
    source = "detected"
    observations = None
    if claim.input_kind == "corners":
        observations, source = _load_corners(blobs, inputs, config), "uploaded"
    elif not board_changed and presult is not None and presult.corners_sha256 is not None:
        try:
            observations = observations_from_corners(blobs.read_bytes(presult.corners_sha256).decode("ascii"),
                                                     config.board_spec, [i for i in inputs if i.kind == "image"])
            source = f"parent:{parent.id}"
        except ValueError as e:
            log.warning("job %s: parent corners unusable (%s); detecting again", claim.job_id, e)
    if observations is not None:
        result = run_pipeline_from_observations(config, observations, progress)
    else:
        result = run_pipeline(config, images, progress, workers=detect_threads)
    changes = config_changes(parent.config, config.model_dump(mode="json"))
    diff_maps: list[Any] = []
    diff_doc: list[dict[str, Any]] = []
    if presult is not None:
        parent_models = _models(blobs, presult, parent.id)
        for i, cam in enumerate(result.cameras):
            m = None
            if i < len(parent_models) and tuple(parent_models[i].imagersize()) == tuple(cam.model.imagersize()):
                try:
                    m = projection_diff_map(parent_models[i], cam.model)
                except Exception as e:  # the comparison is extra: never fail the re-run for it
                    log.warning("projection_diff camera %d failed: %s", i, e)
            diff_maps.append(m)
            diff_doc.append({"camera": i, **(m.stats() if m is not None else {})})
    result.document["rerun"] = {"parent_id": parent.id, "config_changes": jsonable(changes),
                                "corners_source": source, "projection_diff_px": diff_doc}
    result.document["provenance"] = provenance(conn, claim, config, inputs, parent_id=parent.id,
                                               corners_source=source, options=info.options)
    progress("report", 0, 1)
    rs = store_artifacts(blobs, result, images)
    if presult is not None:
        rs.sections.append(("rerun-comparison", rerun_section(parent.id, presult.document, result.document,
                                                              changes, diff_maps, source)))
    progress("report", 1, 1)
    link = rerun_link_section(claim.job_id, changes, result.document)
    return rs, DerivedCompletion(parent_sections=[(f"rerun-{claim.job_id}", link, 400)])


# ------------------------------------------------------- stereo error model
def _run_error_model(conn: sqlite3.Connection, blobs: BlobStore, claim: Claim, info: DerivedInfo,
                     progress: Any) -> tuple[ResultSet, DerivedCompletion]:
    """build_error_model with the parent's models; the document is stored
    linked to the parent, its section goes into the parent's report."""
    parent, presult = _parent(conn, info.parent_id)
    models = _models(blobs, presult, parent.id)
    if len(models) != 2:
        raise DerivedInputError(f"calibration {parent.id!r} is not a stereo rig")
    inputs = job_inputs(conn, claim.job_id)
    if info.input_source == "uploaded_pairs":
        pairs = _image_pairs(blobs, inputs)
    else:
        pairs = _image_pairs(blobs, job_inputs(conn, parent.id), MAX_FALLBACK_PAIRS)
    if not pairs:
        raise DerivedInputError("no scene pairs (and the calibration has no stored image pairs)")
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
                   models={}, blob_sizes=sizes, report_sha256=_put_text(blobs, sizes, page))
    return rs, DerivedCompletion(error_model=(parent.id, doc), parent_sections=[("stereo-errors", section, 200)])


# ------------------------------------------------------- stereo self-calibration
def updated_model1(model0: Any, model1: Any, rt_cam1_cam0: np.ndarray) -> Any:
    """Camera 1's model with its extrinsics replaced: rt_cam1_ref =
    rt_cam1_cam0 o rt_cam0_ref (camera 0 is unchanged). Intrinsics are
    kept; the optimization inputs are dropped (they describe the original
    solve, not this rig)."""
    import mrcal

    rt_cam1_ref = mrcal.compose_rt(np.asarray(rt_cam1_cam0, float), model0.extrinsics_rt_fromref())
    return mrcal.cameramodel(intrinsics=model1.intrinsics(), imagersize=model1.imagersize(), rt_cam_ref=rt_cam1_ref)


def _run_selfcal(conn: sqlite3.Connection, blobs: BlobStore, claim: Claim, info: DerivedInfo,
                 progress: Any) -> tuple[ResultSet, DerivedCompletion]:
    """selfcal_rig on the parent's models; camera 1's updated model and
    camera 0's unchanged one are the job's result models: the next version."""
    parent, presult = _parent(conn, info.parent_id)
    models = _models(blobs, presult, parent.id)
    if len(models) != 2:
        raise DerivedInputError(f"calibration {parent.id!r} is not a stereo rig")
    unknown = set(info.options) - set(SELFCAL_OPTIONS)
    if unknown:
        raise ConfigError(f"unknown selfcal options: {sorted(unknown)}", {"unknown": sorted(unknown)})
    inputs = job_inputs(conn, claim.job_id)
    if info.correspondences is not None:
        data: Any = np.asarray(info.correspondences, dtype=float).reshape(-1, 4)
    else:
        data = _image_pairs(blobs, inputs)
        if not data:
            raise DerivedInputError("selfcal needs correspondences or left/right image pairs")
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
                  1: _put_text(blobs, sizes, model_text(new1, note=f"selfcal job {claim.job_id} of {parent.id}"))}
    sizes.setdefault(presult.models[0], blobs.path(presult.models[0]).stat().st_size)
    config = CalibrationConfig.model_validate(claim.config)
    prov = provenance(conn, claim, config, inputs, kind="selfcal", parent_id=parent.id, options=info.options,
                      extra={"correspondences": len(info.correspondences) if info.correspondences else None,
                             "parent_models_sha256": [presult.models[c] for c in sorted(presult.models)]})
    cams = [dict(c) for c in (presult.document.get("cameras") or [])]
    stereo = dict(presult.document.get("stereo") or {})
    from calib.stereo import stereo_summary

    stereo.update(stereo_summary(np.asarray(doc["rt_cam1_cam0_after"])))
    stereo["updated_by"] = {"selfcal_job": claim.job_id, "parent_id": parent.id,
                            "note": "extrinsics re-estimated; the other figures are the parent's"}
    section = selfcal_section(doc, claim.job_id, parent.id)
    page = standalone_page(f"Stereo self-calibration of {parent.id}", [section])
    document = {"selfcal": doc, "cameras": cams, "stereo": stereo, "calibration_id": parent.id,
                "provenance": prov}
    rs = ResultSet(document=document, models=model_shas, blob_sizes=sizes, report_sha256=_put_text(blobs, sizes, page))
    return rs, DerivedCompletion(new_version_of=parent.id, version_reason="selfcal",
                                 parent_sections=[(f"selfcal-{claim.job_id}", section, 300)])
