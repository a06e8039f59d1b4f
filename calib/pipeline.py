"""The calibration pipeline: images (or corners) + config -> result document.

This is the single entry point the CLI (``calsvc calibrate``) and the worker
call, so both print/store the same document.

Result document (the public contract; add keys, never rename). Its types
are calib.result_document.ResultDocument, its schema docs/result_schema.md:

    {"schema_version": "MAJOR.MINOR",
     "cameras": [{"lensmodel": str, "intrinsics": [fx, fy, cx, cy, ...],
                  "imagersize": [w, h], "rms_px": float,
                  "per_image_rms_px": {name: float}, "outliers": int,
                  "images_used": [name], "images_rejected": [{"image", "reason"}],
                  "backend": "mrcal"|"opencv", "warnings": [str],
                  "exports": {format: {"exact": bool, "model": str, ...}}
                             (calib.io.exports.export_fidelity),
                  "solve_checks": [{"name", "value", "limit", "pass", "detail",
                                    "kind": "plausibility"}, ...,
                                   {"name": "reseed", "kind": "reseed", "value",
                                    "pass", "chosen", "reason", "attempts": [...]}]
                                  (calib.mono.reseed),
                  "lensmodel_choice": {...} (lensmodel "auto" only: calib.mono.lens_choice),
                  "quality": {...} (calib.quality.assess; "cross_validation"
                              when config.cross_validate: calib.quality.cross_validation)}],
     "stereo": {...} (stereo only), "subset": {...} (when searched),
     "config": {... effective config ...},
     "profile": {"name", "version"} | null (the acceptance profile the config was resolved from),
     "versions": {"mrcal", "opencv", "numpy", "calsvc"}}
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from calib.boards import BoardSpec
from calib.config import AUTO_LENSMODEL, OPENCV_FISHEYE, CalibrationConfig
from calib.errors import ConfigError, NoBoardFoundError, TooFewViewsError
from calib.mono import MIN_VIEWS, solve_mono
from calib.result_document import SCHEMA_VERSION
from calib.roi import check_roi_fits
from calib.types import CameraSolution, ImageInput, ProgressFn, ViewObservation, no_progress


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
    from calib.detect import detect_images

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
    result = run_pipeline_from_observations(config, observations, progress)
    if config.mode == "stereo":
        _add_rectified_preview(result, images)
    return result


def _check_degrees_of_freedom(config: CalibrationConfig, views: list[ViewObservation]) -> None:
    """ConfigError before mrcal is called when the usable views' corners
    cannot determine the lens model (calib.config.check_degrees_of_freedom)."""
    from calib.config import check_degrees_of_freedom

    usable = [v for v in views if v.usable and v.corners is not None]
    if len(usable) < MIN_VIEWS:
        return  # the too-few-views error says more
    corners = sum(int(np.isfinite(np.asarray(v.corners)[:, 0]).sum()) for v in usable) // len(usable)
    check_degrees_of_freedom(config, len(usable), corners)


def _add_rectified_preview(result: PipelineResult, images: list[list[ImageInput]]) -> None:
    """Rectify the stereo pair calib.stereo.rig chose for the report's preview
    (extras["rectified_preview"]: two grey uint8 (H, W) images)."""
    names = result.extras.get("preview_pair_names")
    if not names or "rectified_models" not in result.extras:
        return
    from calib.io.images import as_gray, decode_gray
    from calib.stereo.rig import rectified_preview

    grays = []
    for cam, name in enumerate(names):
        img = next((i for i in images[cam] if i.name == name), None)
        if img is None:
            return
        if img.pixels is not None:
            grays.append(as_gray(img.pixels, name))
        elif img.data is not None:
            grays.append(decode_gray(img.data, name))
        else:
            return
    result.extras["rectified_preview"] = rectified_preview(result.cameras, result.extras["rectified_models"], *grays)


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
    check_board_found(config, observations)
    for views_of_camera in observations:
        _check_degrees_of_freedom(config, views_of_camera)
    if config.mode == "stereo":
        return _run_stereo(config, observations, progress)

    board = config.board_spec
    views = observations[0]
    check_unique_names(views)
    usable = [v for v in views if v.usable]
    if len(usable) < MIN_VIEWS:  # before the imagersize: say why the images gave no views
        raise TooFewViewsError(too_few_message(views), {"rejected": rejected_list(views)})
    imagersize = resolve_imagersize(views, config.imagersize)
    check_roi_fits(config.roi, imagersize)  # before the solve: a polygon outside the image is a config error

    extras: dict[str, Any] = {}
    subset_doc = None
    if config.subset.method != "none":
        subset_doc, chosen, all_view_solves = _search_subset([usable], board, config, [imagersize], progress, extras)
        kept = [v for v in usable if v.name in chosen]
        # the search's seed was this very solve when it kept every view: do not solve twice
        reuse = all_view_solves[0] if all_view_solves and len(kept) == len(usable) else None
        usable = kept
    else:
        reuse = None
    progress("solve", 0, 1)
    solution = reuse or solve_mono(usable, board, config.lensmodel, config.backend, imagersize, seed=config.seed,
                                   reseed=config.reseed)
    if subset_doc is not None and was_reseeded(solution) and solution.lensmodel == _search_lensmodel(config):
        # the search scored the views with its own cold solve, which lands where
        # the first (implausible or ill-conditioned) solve did: search again
        # from the re-seeded solution
        every = [v for v in views if v.usable]
        subset_doc, chosen, _ = _search_subset([every], board, config, [imagersize], progress, extras,
                                               seeds=[solution])
        subset_doc["seeded_from"] = "the re-seeded solve (calib.mono.reseed)"
        again = [v for v in every if v.name in chosen]
        if [v.name for v in again] != [v.name for v in usable]:
            usable = again
            solution = solve_mono(usable, board, config.lensmodel, config.backend, imagersize, seed=config.seed,
                                  reseed=config.reseed)
    progress("solve", 1, 1)

    cam_doc = camera_document(solution, views)
    progress("quality", 0, 1)
    cam_doc["quality"], quality_extras = _assess(solution, usable, board, config)
    extras.update(quality_extras)
    progress("quality", 1, 1)
    document = {
        "schema_version": SCHEMA_VERSION,
        "cameras": [cam_doc],
        "config": config.model_dump(mode="json"),
        "profile": config.profile_ref(),
        "versions": _versions(),
    }
    if subset_doc is not None:
        document["subset"] = subset_doc
    return PipelineResult(document=document, cameras=[solution], observations=[views], extras=extras)


def camera_document(solution: CameraSolution, views: list[ViewObservation]) -> dict[str, Any]:
    """The per-camera part of the result document (module docstring)."""
    from calib.io.exports import export_fidelity, fidelity_warnings

    used = [v.name for v in views if v.name in solution.per_view_rms_px]
    rejected = rejected_list(views) + list(solution.extra.get("views_left_out", []))
    exports = export_fidelity(solution)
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
        "warnings": plausibility_warnings(solution) + fidelity_warnings(exports, solution.lensmodel),
        # per download format: whether it holds this lens model exactly, or the refit it holds
        "exports": exports,
        "solve_checks": solution.extra.get("solve_checks", []),
        **({"lensmodel_choice": solution.extra["lensmodel_choice"]} if "lensmodel_choice" in solution.extra else {}),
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
    msg += f" (rejected: {why})" if why else ""
    if reasons and set(reasons) == {"board not detected"}:
        msg += "; check the board string: chessboard:COLSxROWS:SQUARE counts inner corners"
    return msg


def check_board_found(config: CalibrationConfig, observations: list[list[ViewObservation]]) -> None:
    """Raise NoBoardFoundError when no image of some camera gave a usable
    view, before anything else can fail with a less telling message.

    detail: {"board": str, "rejected": [{"image", "reason"}] (mono) or
    [{"camera", "image", "reason"}] (stereo: every camera's rejected images,
    in camera then input order), "cameras": [{"camera", "images", "usable"}]}.
    """
    empty = [i for i, views in enumerate(observations) if views and not any(v.usable for v in views)]
    if not empty:
        return
    stereo = len(observations) > 1
    reasons = Counter(_reason_kind(v.reason or "no corners") for i in empty for v in observations[i])
    why = ", ".join(f"{k}: {n}" for k, n in reasons.items())
    where = " and ".join(f"camera {i}'s {len(observations[i])} image(s)" for i in empty) if stereo \
        else f"{len(observations[0])} image(s)"
    msg = f"no board {config.board} found in any of {where} (rejected: {why})"
    if "board not detected" in reasons:
        msg += ("; check the board string: chessboard:COLSxROWS:SQUARE counts inner corners, "
                "charuco:SXxSY:SQUARE_M:MARKER_M:DICT counts squares")
    rejected = [{**({"camera": i} if stereo else {}), **r} for i, views in enumerate(observations)
                for r in rejected_list(views)]
    cameras = [{"camera": i, "images": len(views), "usable": sum(v.usable for v in views)}
               for i, views in enumerate(observations)]
    raise NoBoardFoundError(msg, {"board": config.board, "rejected": rejected, "cameras": cameras})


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
    """Stereo rigs: subset search over pairs, calib.stereo.rig.calibrate_stereo
    (cameras, stereo document, extras), then quality per camera."""
    from calib.stereo.rig import calibrate_stereo

    board = config.board_spec
    obs0, obs1 = observations
    for icam, cam_views in enumerate(observations):
        if sum(v.usable for v in cam_views) < MIN_VIEWS:
            raise TooFewViewsError(f"camera {icam}: {too_few_message(cam_views)}",
                                   {"camera": icam, "rejected": rejected_list(cam_views)})
    subset_doc = None
    subset_extras: dict[str, Any] = {}
    sizes = [resolve_imagersize(o, config.imagersize) for o in observations]
    for size in sizes:
        check_roi_fits(config.roi, size)
    if config.subset.method != "none":
        subset_doc, chosen, _ = _search_subset(
            [list(obs0), list(obs1)], board, config, sizes, progress, subset_extras, paired=True
        )
        # a pair is kept or dropped together; views seen by one camera only
        # are not part of the paired search and stay in
        keep = [i for i, (a, b) in enumerate(zip(obs0, obs1, strict=False)) if a.name in chosen or not (a.usable and b.usable)]
        obs0, obs1 = [obs0[i] for i in keep], [obs1[i] for i in keep]
    progress("solve", 0, 1)
    cams, stereo_doc, extras = calibrate_stereo(config, obs0, obs1)
    progress("solve", 1, 1)
    extras = dict(extras)
    extras.update(subset_extras)
    cam_docs = [camera_document(c, views) for c, views in zip(cams, observations, strict=False)]
    progress("quality", 0, len(cams))
    per_cam_extras = []
    for i, (cam, views) in enumerate(zip(cams, (obs0, obs1), strict=False)):
        cam_docs[i]["quality"], qx = _assess(cam, [v for v in views if v.usable], board, config)
        per_cam_extras.append(qx)
        progress("quality", i + 1, len(cams))
    extras["cameras"] = per_cam_extras
    document = {
        "schema_version": SCHEMA_VERSION,
        "cameras": cam_docs,
        "stereo": stereo_doc,
        "config": config.model_dump(mode="json"),
        "profile": config.profile_ref(),
        "versions": _versions(),
    }
    if subset_doc is not None:
        document["subset"] = subset_doc
    return PipelineResult(document=document, cameras=list(cams), observations=observations, extras=extras)


def _search_subset(
    cams: list[list[ViewObservation]],
    board: BoardSpec,
    config: CalibrationConfig,
    imagersizes: list[tuple[int, int]],
    progress: ProgressFn,
    extras: dict[str, Any],
    *,
    paired: bool = False,
    seeds: list[CameraSolution] | None = None,
) -> tuple[dict[str, Any], set[str], list[CameraSolution] | None]:
    """Best-subset search (papers.md part B, calib.subset): the subset
    document and the chosen view names (camera 0's for stereo pairs). The
    search trace and per-view diagnosis go into ``extras``. Third: the
    all-view solves it made to seed itself (lens models without a cold
    start), else None."""
    from calib.subset.best_subset import search_subset
    from calib.subset.objective import has_cold_start

    lensmodel = _search_lensmodel(config)
    seeded_here = seeds is None and not has_cold_start(lensmodel, config.backend)
    if seeded_here:
        # no closed-form start for this model (splined, ...): seed the search with the
        # full solve of each camera on all its usable views (mrcal-calibrate-cameras' flow)
        seeds = [solve_mono([v for v in c if v.usable], board, lensmodel, config.backend, size,
                            seed=config.seed, reseed=config.reseed)
                 for c, size in zip(cams, imagersizes, strict=True)]
    res = search_subset(
        cams if paired else cams[0], board, lensmodel, imagersizes if paired else imagersizes[0],
        config.backend, config.subset, progress, seeds=list(seeds) if seeds else None,
    )
    extras["subset_trace"] = [(int(n), float(e)) for n, e in res.trace]
    if seeded_here:
        res.document["seeded_from"] = "the full solve on every usable view (this lens model has no cold start)"
    return res.document, set(res.chosen), seeds if seeded_here else None


def _search_lensmodel(config: CalibrationConfig) -> str:
    """The lens model the subset search scores views with: the configured
    one, except that a rational OpenCV model stands in for the OpenCV
    fisheye model and for "auto" (the final solve uses the real one)."""
    if config.lensmodel in (OPENCV_FISHEYE, AUTO_LENSMODEL):
        return "LENSMODEL_OPENCV8"
    return config.lensmodel


def was_reseeded(solution: CameraSolution) -> bool:
    """True when the kept solution is not the first solve's (calib.mono.reseed)."""
    reseed = next((c for c in solution.extra.get("solve_checks", []) if c.get("kind") == "reseed"), None)
    return bool(reseed and reseed.get("chosen", 0) != 0)


def _assess(
    solution: CameraSolution, views: list[ViewObservation], board: BoardSpec, config: CalibrationConfig
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Trust figures of one camera (papers.md part A, calib.quality)."""
    from calib.quality.assess import assess_camera

    doc, extras = assess_camera(solution, views, board, config)
    if config.cross_validate:
        from calib.quality.cross_validation import cross_validate

        def solve_half(half: list[ViewObservation]) -> CameraSolution:
            return solve_mono(half, board, solution.lensmodel, "mrcal", solution.imagersize, seed=config.seed,
                              reseed=config.reseed)

        doc["cross_validation"] = cross_validate(solution, views, solve_half, doc.get("working_distance_m"),
                                                 sigma_px=config.sigma_px, min_views=MIN_VIEWS)
    return doc, extras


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
    from calib.versions import versions

    return versions()
