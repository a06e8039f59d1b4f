"""The calibration pipeline: images (or corners) + config -> result document.

This is the single entry point the CLI (``calsvc calibrate``) and the worker
call, so both print/store the same document.

Result document (the public contract; add keys, never rename):

    {"cameras": [{"lensmodel": str, "intrinsics": [fx, fy, cx, cy, ...],
                  "imagersize": [w, h], "rms_px": float,
                  "per_image_rms_px": {name: float}, "outliers": int,
                  "images_used": [name], "images_rejected": [{"image", "reason"}],
                  "backend": "mrcal"|"opencv", "warnings": [str],
                  "quality": {...} (issue 5)}],
     "stereo": {...} (stereo only), "subset": {...} (when searched),
     "config": {... effective config ...},
     "versions": {"mrcal", "opencv", "numpy", "calsvc"}}
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from .boards import BoardSpec
from .config import CalibrationConfig
from .errors import ConfigError, TooFewViewsError
from .types import CameraSolution, ImageInput, ProgressFn, ViewObservation, no_progress

MIN_VIEWS = 3


@dataclass
class PipelineResult:
    """Everything a job produced.

    document: the JSON-able result document (module docstring).
    cameras: one CameraSolution per camera (1 mono, 2 stereo).
    observations: per camera, one ViewObservation per input image, in input
                  order (unusable ones carry a reason).
    extras: data for the report that is not in the document (search traces,
            quality grids, rectified previews, ...), JSON-able or numpy.
    """

    document: dict[str, Any]
    cameras: list[CameraSolution]
    observations: list[list[ViewObservation]]
    extras: dict[str, Any] = field(default_factory=dict)


def run_pipeline(
    config: CalibrationConfig,
    images: list[list[ImageInput]],
    progress: ProgressFn = no_progress,
    *,
    workers: int | None = None,
) -> PipelineResult:
    """Detect, calibrate and assess.

    images: per camera a list of ImageInput (mono: [imgs]; stereo: [cam0, cam1],
            already paired index by index).
    workers: detection threads (default: the CPUs available).
    Raises calib.errors.CalibError subclasses for bad input (too few views...).
    """
    from .detect import detect_images

    board = config.board_spec
    n_cams = _n_cameras(config)
    if len(images) != n_cams:
        raise ConfigError(f"mode {config.mode!r} needs {n_cams} image list(s), got {len(images)}")
    # one "detect" count over all cameras' images (stereo: cam0 then cam1)
    total = sum(len(imgs) for imgs in images)
    observations = []
    offset = 0
    for imgs in images:
        def cam_progress(stage: str, done: int, _n: int, _off: int = offset) -> None:
            progress(stage, _off + done, total)

        observations.append(detect_images(imgs, board, cam_progress, workers=workers))
        offset += len(imgs)
    return run_pipeline_from_observations(config, observations, progress)


def run_pipeline_from_observations(
    config: CalibrationConfig,
    observations: list[list[ViewObservation]],
    progress: ProgressFn = no_progress,
) -> PipelineResult:
    """As run_pipeline, from corners already detected (corners.vnl input).

    observations: per camera, one ViewObservation per image (input order).
    Views without an imagersize (corners files) take config.imagersize.
    """
    n_cams = _n_cameras(config)
    if len(observations) != n_cams:
        raise ConfigError(f"mode {config.mode!r} needs {n_cams} observation list(s), got {len(observations)}")
    if config.mode == "stereo":
        return _run_stereo(config, observations, progress)

    board = config.board_spec
    views = observations[0]
    check_unique_names(views)
    imagersize = resolve_imagersize(views, config.imagersize)
    usable = [v for v in views if v.usable]
    if len(usable) < MIN_VIEWS:
        raise TooFewViewsError(too_few_message(views), {"rejected": rejected_list(views)})

    # HOOK(subset search, papers.md part B): when config.subset.method != "none",
    # choose the view subset here (calib.subset, wired by the lead) and pass
    # only the chosen views to solve_mono(); record its summary in
    # document["subset"] and its traces in extras.
    progress("solve", 0, 1)
    solution = solve_mono(usable, board, config.lensmodel, config.backend, imagersize, seed=config.seed)
    progress("solve", 1, 1)

    cam_doc = camera_document(solution, views)
    # HOOK(quality assessment, papers.md part A / issue 5): compute the
    # quality figures from `solution` (its model carries optimization_inputs)
    # and config.sigma_px / working_distance_m / gates here; store them in
    # cam_doc["quality"] and the maps in extras.
    document = {
        "cameras": [cam_doc],
        "config": config.model_dump(mode="json"),
        "versions": _versions(),
    }
    if config.subset.method != "none":
        # honest until the HOOK above is wired: the search was asked for, not run
        document["subset"] = {"method": config.subset.method, "status": "not run (not wired into the pipeline yet)"}
    return PipelineResult(document=document, cameras=[solution], observations=[views])


def solve_mono(
    views: list[ViewObservation],
    board: BoardSpec,
    lensmodel: str,
    backend: str,
    imagersize: tuple[int, int],
    *,
    seed: int = 0,
) -> CameraSolution:
    """Calibrate one camera from usable views with the chosen backend
    ("mrcal" | "opencv"). Raises ConfigError for an unknown backend."""
    if backend == "mrcal":
        from .mrcal_backend import calibrate_mrcal

        return calibrate_mrcal(views, board, lensmodel, imagersize, seed=seed)
    if backend == "opencv":
        from .opencv_backend import calibrate_opencv

        return calibrate_opencv(views, board, lensmodel, imagersize)
    raise ConfigError(f"unknown backend {backend!r}: expected 'mrcal' or 'opencv'")


def camera_document(solution: CameraSolution, views: list[ViewObservation]) -> dict[str, Any]:
    """The per-camera part of the result document (module docstring)."""
    used = [v.name for v in views if v.name in solution.per_view_rms_px]
    rejected = rejected_list(views)
    return {
        "lensmodel": solution.lensmodel,
        "intrinsics": [float(x) for x in solution.intrinsics],
        "imagersize": [int(solution.imagersize[0]), int(solution.imagersize[1])],
        "rms_px": _f(solution.rms_px),
        "per_image_rms_px": {n: _f(r) for n, r in solution.per_view_rms_px.items()},
        "outliers": solution.outliers,
        "images_used": used,
        "images_rejected": rejected,
        "backend": solution.backend,
        "warnings": plausibility_warnings(solution),
    }


def plausibility_warnings(solution: CameraSolution) -> list[str]:
    """Cheap red flags a person should see next to the numbers: a principal
    point far from the image centre or very unequal focal lengths usually
    mean the views do not constrain the intrinsics (too few / too frontal
    views), not a strange camera. Returns people-readable strings."""
    fx, fy, cx, cy = (float(v) for v in solution.intrinsics[:4])
    w, h = solution.imagersize
    out = []
    if abs(cx - (w - 1) / 2) > 0.2 * w or abs(cy - (h - 1) / 2) > 0.2 * h:
        out.append(
            f"principal point ({cx:.1f}, {cy:.1f}) is far from the image centre "
            f"({(w - 1) / 2:.1f}, {(h - 1) / 2:.1f}): the views may not constrain the "
            "intrinsics; add views with the board tilted and near the image corners"
        )
    if not (0.8 < fx / fy < 1.25):
        out.append(f"fx/fy = {fx / fy:.3f}: unusual pixel aspect; check the views and the board size")
    return out


def rejected_list(views: list[ViewObservation]) -> list[dict[str, str]]:
    """[{"image": name, "reason": why}] for the unusable views, input order."""
    return [{"image": v.name, "reason": v.reason or "no corners"} for v in views if not v.usable]


def too_few_message(views: list[ViewObservation]) -> str:
    """People-readable 'too few views' explanation with the rejection reasons."""
    usable = sum(v.usable for v in views)
    reasons = Counter(_reason_kind(v.reason or "no corners") for v in views if not v.usable)
    why = ", ".join(f"{k}: {n}" for k, n in reasons.items())
    msg = f"only {usable} usable view(s) of the board in {len(views)} image(s); at least {MIN_VIEWS} are needed"
    return msg + (f" (rejected: {why})" if why else "")


def check_unique_names(views: list[ViewObservation]) -> None:
    """Raise ConfigError if two views of one camera share a name (results
    are keyed by image name)."""
    dup = [n for n, k in Counter(v.name for v in views).items() if k > 1]
    if dup:
        raise ConfigError(f"duplicate image name(s) for one camera: {', '.join(sorted(dup)[:5])}", {"duplicates": dup})


def resolve_imagersize(views: list[ViewObservation], configured: tuple[int, int] | None) -> tuple[int, int]:
    """The imager (width, height): the usable views' size, else the configured
    one. Raises ConfigError if neither is known or they disagree."""
    sizes = Counter(v.imagersize for v in views if v.usable and v.imagersize is not None)
    if sizes:
        size = sizes.most_common(1)[0][0]
        if configured is not None and tuple(configured) != tuple(size):
            raise ConfigError(
                f"configured imagersize {configured[0]}x{configured[1]} differs from the images' {size[0]}x{size[1]}"
            )
        return (int(size[0]), int(size[1]))
    if configured is None:
        raise ConfigError("imagersize is needed when the input has corners but no images")
    return (int(configured[0]), int(configured[1]))


def _run_stereo(
    config: CalibrationConfig, observations: list[list[ViewObservation]], progress: ProgressFn
) -> PipelineResult:
    """Dispatch to calib.stereo.calibrate_stereo(config, obs0, obs1) ->
    (cameras [2 CameraSolution], stereo document, extras), written
    separately; ConfigError when it is not there."""
    try:
        from . import stereo
    except ImportError:
        stereo = None
    fn = getattr(stereo, "calibrate_stereo", None)
    if fn is None:
        raise ConfigError("stereo calibration is not available in this build (calib.stereo.calibrate_stereo missing)")
    progress("solve", 0, 1)
    cams, stereo_doc, extras = fn(config, observations[0], observations[1])
    progress("solve", 1, 1)
    document = {
        "cameras": [camera_document(c, views) for c, views in zip(cams, observations)],
        "stereo": stereo_doc,
        "config": config.model_dump(mode="json"),
        "versions": _versions(),
    }
    return PipelineResult(document=document, cameras=list(cams), observations=observations, extras=extras)


def _n_cameras(config: CalibrationConfig) -> int:
    return 2 if config.mode == "stereo" else 1


def _reason_kind(reason: str) -> str:
    for kind in ("unreadable image", "wrong image size"):
        if reason.startswith(kind):
            return kind
    return reason


def _f(x: float) -> float | None:
    """JSON-safe float (NaN -> None)."""
    x = float(x)
    return x if x == x and abs(x) != float("inf") else None


def _versions() -> dict[str, str]:
    from .versions import versions

    return versions()
