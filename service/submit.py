"""Turning a received upload into a queued job: validate the config and the
file set, check each image from its header (the worker decodes it), move the files into the blob
store and create the job with its inputs in ONE transaction. On any error
nothing becomes visible (no job row; the blob files already moved are
content-addressed and harmless, and unreferenced ones are collectable)."""
from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calib.config import CalibrationConfig
from calib.errors import ConfigError, ImageError
from calib.io.corners_vnl import CornersFileError, read_corners_vnl
from calib.io.image_header import probe_header
from calib.roi import check_roi_fits
from calib.stereo.pairing import UnpairedImagesError, pair_files
from service.api_error import ApiError
from service.job_checks import check_job_config
from service.job_config import config_object, resolve_config, validated_config
from service.upload import Upload, UploadedFile, fsync_file
from store.blobs import BlobStore
from store.db import Conn
from store.jobs import IdempotencyConflict, NewInput, NewJob, create_job

FILE_FIELDS = {"images", "cam0", "cam1", "corners"}
TEXT_FIELDS = {"config"}


@dataclass(frozen=True)
class Submitted:
    job_id: str
    created: bool


def parse_config(upload: Upload, conn: Conn | None = None,
                 default_profile: str | None = None) -> CalibrationConfig:
    """The upload's ``config`` resolved against its acceptance profile (or
    ``default_profile``, the key's) and validated (service.job_config); 422
    for bad JSON, a bad key or an unknown profile. Without ``conn`` a config
    naming a profile is refused (there is no profile table to read)."""
    explicit = config_object(upload.fields.get("config"))
    if conn is None:
        if explicit.get("profile") is not None:
            raise ApiError(422, "unknown_profile", "config.profile: no profile store here")
        return validated_config(explicit)
    return resolve_config(conn, explicit, default_profile)


def camera_file_lists(config: CalibrationConfig, upload: Upload) -> tuple[str, list[list[UploadedFile]]]:
    """(input kind, files per camera) for the config's mode; stereo lists are
    returned paired index by index. Raises ApiError 422 on a wrong file set."""
    images, cam0, cam1, corners = (upload.files_of(f) for f in ("images", "cam0", "cam1", "corners"))
    if corners:
        if images or cam0 or cam1 or len(corners) != 1:
            raise ApiError(422, "invalid_request", "send exactly one 'corners' file and no images with it")
        if config.imagersize is None:
            raise ApiError(422, "invalid_config", "corners input needs config.imagersize [width, height]")
        if config.mode != "mono":
            raise ApiError(422, "invalid_request", "corners input is supported for mono jobs only")
        return "corners", [corners]
    if config.mode == "mono":
        if cam0 or cam1:
            raise ApiError(422, "invalid_request", "mono jobs take files in 'images' (cam0/cam1 are for stereo)")
        if not images:
            raise ApiError(422, "invalid_request", "no images: send files in the 'images' field")
        return "images", [images]
    if images:
        raise ApiError(422, "invalid_request", "stereo jobs take files in 'cam0' and 'cam1', not 'images'")
    if not cam0 or not cam1:
        raise ApiError(422, "invalid_request", "stereo jobs need files in both 'cam0' and 'cam1'")
    try:
        pairs = pair_files([f.name for f in cam0], [f.name for f in cam1], config.pairing)
    except UnpairedImagesError as e:
        raise ApiError(422, e.code, e.message, e.detail) from None
    return "images", [[cam0[i] for i, _ in pairs], [cam1[j] for _, j in pairs]]


def check_images(cams: list[list[UploadedFile]], max_pixels: int | None = None) -> list[list[tuple[int, int]]]:
    """Check every image from its header (no decoding: the worker decodes);
    (width, height) per file. 422 naming the file for a non-image, truncated
    or corrupt header, not 8-bit, too small or over ``max_pixels`` (default:
    calib.io.images.MAX_PIXELS); 422 for mixed sizes in a camera."""
    sizes: list[list[tuple[int, int]]] = []
    for ci, files in enumerate(cams):
        cam_sizes = []
        for f in files:
            try:
                with open(f.tmp_path, "rb") as fh:
                    hdr = probe_header(fh, f.size, f.name, max_pixels)
            except ImageError as e:
                raise ApiError(422, "invalid_image", e.message, {"image": f.name, "camera": ci}) from None
            cam_sizes.append((hdr.width, hdr.height))
        distinct = sorted(set(cam_sizes))
        if len(distinct) > 1:
            by_size: dict[str, list[str]] = {}
            for f, (w, h) in zip(files, cam_sizes, strict=False):
                by_size.setdefault(f"{w}x{h}", []).append(f.name)
            raise ApiError(422, "mixed_image_sizes",
                           f"camera {ci}: images of {len(distinct)} different sizes "
                           f"({', '.join(by_size)}); all images of a camera must have one size",
                           {"camera": ci, "sizes": by_size})
        sizes.append(cam_sizes)
    return sizes


def check_roi_in_images(config: CalibrationConfig, sizes: list[list[tuple[int, int]]]) -> None:
    """422 ``invalid_config`` when the ROI (a polygon) reaches outside a
    camera's images (calib.quality.roi.check_roi_fits); before anything is stored."""
    for ci, cam_sizes in enumerate(sizes):
        if not cam_sizes:
            continue
        try:
            check_roi_fits(config.roi, cam_sizes[0])
        except ConfigError as e:
            raise ApiError(422, "invalid_config", f"config.roi: {e.message}",
                           {"camera": ci, **(e.detail if isinstance(e.detail, dict) else {})}) from None


def check_corners(f: UploadedFile, config: CalibrationConfig) -> int:
    """Parse an uploaded corners.vnl once; 422 naming the problem if
    malformed. Returns the number of views in it."""
    try:
        text = f.tmp_path.read_bytes().decode("ascii")
    except UnicodeDecodeError:
        raise ApiError(422, "invalid_corners", f"{f.name}: corners file is not ASCII text", {"file": f.name}) from None
    try:
        views = read_corners_vnl(io.StringIO(text), config.board_spec, config.imagersize)
    except CornersFileError as e:
        raise ApiError(422, "invalid_corners", f"{f.name}: {e.message}", {"file": f.name}) from None
    if not views:
        raise ApiError(422, "invalid_corners", f"{f.name}: no views in the corners file", {"file": f.name})
    return len(views)


def request_digest(config_text: str, kind: str, cams: list[list[UploadedFile]]) -> str:
    """What makes two submissions "the same request" for Idempotency-Key:
    the config text and the files' (camera, name, sha256), boundary-free."""
    h = hashlib.sha256(config_text.encode())
    for ci, files in enumerate(cams):
        for f in files:
            h.update(f"\n{kind}:{ci}:{f.name}:{f.sha256}".encode())
    return h.hexdigest()


def submit(conn: Conn, blobs: BlobStore, upload: Upload, *, max_attempts: int,
           idempotency_key: str | None = None, idempotency_scope: str = "",
           station: str | None = None, default_profile: str | None = None,
           max_pixels: int | None = None) -> Submitted:
    """Validate ``upload`` and create its job (blocking; run in a thread).
    ``default_profile``: the acceptance profile of a config that names none."""
    config = parse_config(upload, conn, default_profile)
    kind, cams = camera_file_lists(config, upload)
    for ci, files in enumerate(cams):
        seen: dict[str, int] = {}
        for f in files:
            seen[f.name] = seen.get(f.name, 0) + 1
        dup = sorted(n for n, k in seen.items() if k > 1)
        if dup:
            raise ApiError(422, "duplicate_names", f"camera {ci}: file name(s) {dup} given more than once; "
                           "every image of a camera needs its own name", {"camera": ci, "names": dup})
    if kind == "images":
        check_job_config(config, min(len(files) for files in cams))
        sizes = check_images(cams, max_pixels)
        check_roi_in_images(config, sizes)
    else:
        check_job_config(config, check_corners(cams[0][0], config))
        sizes = [[(None, None)]]
    inputs: list[NewInput] = []
    adopted: list[tuple[Path, str]] = []
    for ci, files in enumerate(cams):
        for idx, (f, (w, h)) in enumerate(zip(files, sizes[ci], strict=False)):
            if not f.synced:
                fsync_file(f.tmp_path)
            adopted.append((f.tmp_path, f.sha256))
            inputs.append(NewInput(camera=ci, idx=idx, kind="image" if kind == "images" else "corners",
                                   name=f.name, sha256=f.sha256, size_bytes=f.size, width=w, height=h))
    # a duplicate's temp file goes with the upload's temp dir, after the answer
    blobs.adopt_many(adopted, leave_duplicates=True)
    cfg: dict[str, Any] = config.model_dump(mode="json")
    job = NewJob(mode=config.mode, input_kind=kind, config=cfg, inputs=inputs,
                 station=station if station is not None else config.station,
                 camera_serials=list(config.camera_serials), max_attempts=max_attempts,
                 idempotency_scope=idempotency_scope, idempotency_key=idempotency_key,
                 request_sha256=request_digest(upload.fields["config"], kind, cams) if idempotency_key else None)
    try:
        job_id, created = create_job(conn, job)
    except IdempotencyConflict as e:
        raise ApiError(409, "idempotency_conflict",
                       "this Idempotency-Key was already used with a different request",
                       {"job_id": e.job_id}) from None
    return Submitted(job_id, created)
