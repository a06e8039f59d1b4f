"""Creating follow-up jobs from a stored calibration (blocking; run in a
thread): re-run with a partial config merged over the parent's, stereo
error model, stereo self-calibration. Everything is checked here so that a
bad request answers 4xx at once instead of a failed job later."""
from __future__ import annotations

import csv
import io
import json
from typing import Any

import numpy as np

from calib.stereo.pairing import UnpairedImagesError, pair_files
from service.api_error import ApiError
from service.job_checks import check_job_config
from service.job_config import apply_profile, validated_config
from service.submit import check_images, check_roi_in_images
from service.upload import Upload, UploadedFile, fsync_file
from store.blobs import BlobStore
from store.db import Conn
from store.followups import NewFollowupJob, create_followup_job, job_kind
from store.jobs import JobRecord, NewInput, job_inputs
from store.results import get_result

# selfcal correspondence tables larger than this are refused (413-like 422)
MAX_CORRESPONDENCES = 200_000
PAIR_FIELDS = {"left", "right"}


def _require_finished(parent: JobRecord, *, succeeded: bool) -> None:
    if parent.status in ("queued", "running") or (succeeded and parent.status != "succeeded"):
        raise ApiError(409, "not_ready", f"calibration {parent.id!r} is {parent.status}; "
                       + ("it must have succeeded" if succeeded else "wait until it has finished"),
                       {"status": parent.status})


def _require_kind(conn: Conn, parent: JobRecord, kinds: tuple[str, ...], what: str) -> None:
    kind = (job_kind(conn, parent.id) or ("calibration", None))[0]
    if kind not in kinds:
        raise ApiError(422, "not_a_calibration", f"job {parent.id!r} is a {kind} job; {what} needs a "
                       f"{' or '.join(kinds)} job", {"kind": kind})


def require_stereo_rig(conn: Conn, parent: JobRecord) -> None:
    """422 ``not_a_calibration`` unless a calibration (or a selfcal version of
    one); 422 ``not_stereo`` for a mono calibration; 409 ``not_ready`` until
    it succeeded."""
    _require_kind(conn, parent, ("calibration", "selfcal"), "this")
    if parent.mode != "stereo":
        raise ApiError(422, "not_stereo", f"calibration {parent.id!r} is a mono calibration; "
                       "stereo error models and self-calibration need a stereo rig", {"mode": parent.mode})
    _require_finished(parent, succeeded=True)
    result = get_result(conn, parent.id)
    if result is None or sorted(result.models) != [0, 1]:
        raise ApiError(409, "not_ready", f"calibration {parent.id!r} has no stored rig models")


def submit_rerun(conn: Conn, parent: JobRecord, change: dict[str, Any], *, max_attempts: int) -> str:
    """A re-run of ``parent`` with ``change`` merged over its config (its
    acceptance profile stays the parent's pinned version unless ``change``
    names one: service.job_config.apply_profile); it reuses the parent's
    stored files (no upload) and, unless the board changed, its corners.
    Returns the new job id."""
    _require_kind(conn, parent, ("calibration",), "a re-run")
    _require_finished(parent, succeeded=False)
    if not isinstance(change, dict):
        raise ApiError(422, "invalid_config", "config must be a JSON object (the keys to change)")
    if "station" in change and change["station"] != parent.station:
        raise ApiError(422, "invalid_config", "a re-run cannot change config.station (the job stays the "
                       f"parent's, station {parent.station!r})", {"station": parent.station})
    # the parent's config is resolved already (its profile pinned): a change naming
    # a profile puts that profile's keys over it, the change's own keys over those
    config = validated_config(apply_profile(conn, parent.config, change))
    inputs_of = job_inputs(conn, parent.id)
    per_camera = [sum(1 for i in inputs_of if i.camera == c) for c in {i.camera for i in inputs_of}]
    check_job_config(config, min(per_camera) if per_camera and parent.input_kind == "images" else None)
    if config.mode != parent.mode:
        raise ApiError(422, "invalid_config", f"a re-run cannot change the mode ({parent.mode} -> {config.mode})")
    if parent.input_kind == "corners" and config.board != parent.config.get("board"):
        raise ApiError(422, "invalid_config", "the parent was submitted as corners: its board cannot change "
                       "(there are no images to detect a different board in)")
    inputs = [NewInput(camera=i.camera, idx=i.idx, kind=i.kind, name=i.name, sha256=i.sha256,
                       size_bytes=i.size_bytes, width=i.width, height=i.height) for i in inputs_of]
    sizes = [[(int(i.width), int(i.height))] for i in inputs if i.width and i.height]
    check_roi_in_images(config, sizes)  # a polygon ROI outside the parent's images: 422, nothing created
    return create_followup_job(conn, NewFollowupJob(
        kind="calibration", parent_id=parent.id, mode=parent.mode, input_kind=parent.input_kind,
        config=config.model_dump(mode="json"), inputs=inputs, options={"config_change": change},
        station=parent.station, camera_serials=list(parent.camera_serials), max_attempts=max_attempts))


def parse_options(upload: Upload, allowed: set[str], what: str) -> dict[str, Any]:
    """The optional ``options`` JSON object field; 422 for bad JSON or unknown keys."""
    text = upload.fields.get("options")
    if text is None or not text.strip():
        return {}
    try:
        opts = json.loads(text)
    except json.JSONDecodeError as e:
        raise ApiError(422, "invalid_options", f"options is not JSON: {e}") from None
    if not isinstance(opts, dict):
        raise ApiError(422, "invalid_options", "options must be a JSON object")
    unknown = sorted(set(opts) - allowed)
    if unknown:
        raise ApiError(422, "invalid_options", f"unknown {what} option(s): {', '.join(unknown)}",
                       {"unknown": unknown, "allowed": sorted(allowed)})
    return opts


def uploaded_pairs(blobs: BlobStore, upload: Upload) -> list[NewInput]:
    """``left``/``right`` files as inputs (camera 0 = left, 1 = right), paired
    by name (else order), each decoded once; [] when none were sent."""
    left, right = upload.files_of("left"), upload.files_of("right")
    if not left and not right:
        return []
    try:
        pairs = pair_files([f.name for f in left], [f.name for f in right])
    except UnpairedImagesError as e:
        detail = dict(e.detail) if isinstance(e.detail, dict) else {}
        detail.update(left=len(left), right=len(right))
        raise ApiError(422, e.code, e.message.replace("cam0", "left").replace("cam1", "right"), detail) from None
    cams: list[list[UploadedFile]] = [[left[i] for i, _ in pairs], [right[j] for _, j in pairs]]
    sizes = check_images(cams)
    if sizes[0][0] != sizes[1][0]:
        raise ApiError(422, "mixed_image_sizes", f"left images are {sizes[0][0][0]}x{sizes[0][0][1]} but right "
                       f"images {sizes[1][0][0]}x{sizes[1][0][1]}; a pair must have one size")
    out = []
    for ci, files in enumerate(cams):
        for idx, (f, (w, h)) in enumerate(zip(files, sizes[ci], strict=False)):
            fsync_file(f.tmp_path)
            blobs.adopt(f.tmp_path, f.sha256)
            out.append(NewInput(ci, idx, "image", f.name, f.sha256, f.size, w, h))
    return out


def submit_error_model(conn: Conn, blobs: BlobStore, parent: JobRecord, upload: Upload, *,
                       max_attempts: int) -> str:
    from calib.stereo_errors.model import DEFAULT_OPTIONS

    require_stereo_rig(conn, parent)
    options = parse_options(upload, set(DEFAULT_OPTIONS), "stereo-error-model")
    inputs = uploaded_pairs(blobs, upload)
    if not inputs and not any(i.kind == "image" for i in job_inputs(conn, parent.id)):
        raise ApiError(422, "invalid_request", "send scene pairs in 'left' and 'right' (the calibration has no "
                       "stored images to fall back to)")
    return create_followup_job(conn, NewFollowupJob(
        kind="stereo_error_model", parent_id=parent.id, mode=parent.mode, input_kind="images",
        config=parent.config, inputs=inputs, options=options,
        input_source="uploaded_pairs" if inputs else "parent", station=parent.station,
        camera_serials=list(parent.camera_serials), max_attempts=max_attempts))


def parse_correspondences(data: bytes, name: str) -> list[list[float]]:
    """A u_l,v_l,u_r,v_r table: CSV (comma, semicolon, tab or spaces), an
    optional header row, '#' comments. Returns (N, 4) px as nested lists;
    422 naming the line for anything else."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ApiError(422, "invalid_correspondences", f"{name}: not UTF-8 text") from None
    rows: list[list[float]] = []
    for lineno, line in enumerate(io.StringIO(text), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = next(csv.reader([s.replace(";", ",").replace("\t", ",")])) if "," in s or ";" in s or "\t" in s \
            else s.split()
        fields = [f.strip() for f in fields if f.strip()]
        try:
            vals = [float(f) for f in fields]
        except ValueError:
            if not rows and not any(_is_number(f) for f in fields):
                continue  # a header row (u_l,v_l,u_r,v_r)
            raise ApiError(422, "invalid_correspondences", f"{name} line {lineno}: expected 4 numbers "
                           f"u_l,v_l,u_r,v_r, got {s[:80]!r}", {"line": lineno}) from None
        if len(vals) != 4 or not all(np.isfinite(vals)):
            raise ApiError(422, "invalid_correspondences", f"{name} line {lineno}: expected 4 finite numbers "
                           f"u_l,v_l,u_r,v_r, got {len(vals)} value(s)", {"line": lineno})
        rows.append(vals)
        if len(rows) > MAX_CORRESPONDENCES:
            raise ApiError(422, "invalid_correspondences", f"{name}: more than {MAX_CORRESPONDENCES} rows")
    if len(rows) < 4:
        raise ApiError(422, "invalid_correspondences", f"{name}: {len(rows)} correspondence(s); at least 4 needed")
    return rows


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def submit_selfcal(conn: Conn, blobs: BlobStore, parent: JobRecord, upload: Upload, *,
                   max_attempts: int) -> str:
    from calib.selfcal.rig import DEFAULT_OPTIONS

    require_stereo_rig(conn, parent)
    options = parse_options(upload, set(DEFAULT_OPTIONS), "selfcal")
    tables = upload.files_of("correspondences")
    pairs_sent = bool(upload.files_of("left") or upload.files_of("right"))
    if len(tables) > 1 or (tables and pairs_sent):
        raise ApiError(422, "invalid_request", "send one 'correspondences' table, or 'left'/'right' pairs, not both")
    if not tables and not pairs_sent:
        raise ApiError(422, "invalid_request", "send a 'correspondences' table (u_l,v_l,u_r,v_r) or "
                       "'left'/'right' image pairs")
    if options.get("coords", "rectified") not in ("rectified", "raw"):
        raise ApiError(422, "invalid_options", "options.coords must be 'rectified' or 'raw'")
    corr = parse_correspondences(tables[0].tmp_path.read_bytes(), tables[0].name) if tables else None
    inputs = [] if tables else uploaded_pairs(blobs, upload)
    return create_followup_job(conn, NewFollowupJob(
        kind="selfcal", parent_id=parent.id, mode=parent.mode, input_kind="corners" if tables else "images",
        config=parent.config, inputs=inputs, options=options, correspondences=corr,
        input_source="correspondences" if tables else "uploaded_pairs", station=parent.station,
        camera_serials=list(parent.camera_serials), max_attempts=max_attempts))
