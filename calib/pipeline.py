"""The calibration pipeline: images (or corners) + config -> result document.

This is the single entry point the CLI (``calsvc calibrate``) and the worker
call, so both print/store the same document.

Result document (the public contract; add keys, never rename):

    {"cameras": [{"lensmodel": str, "intrinsics": [fx, fy, cx, cy, ...],
                  "imagersize": [w, h], "rms_px": float,
                  "per_image_rms_px": {name: float}, "outliers": int,
                  "images_used": [name], "images_rejected": [{"image", "reason"}],
                  "backend": "mrcal"|"opencv", "quality": {...} (issue 5)}],
     "stereo": {...} (stereo only), "subset": {...} (when searched),
     "config": {... effective config ...},
     "versions": {"mrcal", "opencv", "numpy", "calsvc"}}
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .config import CalibrationConfig
from .types import CameraSolution, ImageInput, ProgressFn, ViewObservation, no_progress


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
) -> PipelineResult:
    """Detect, calibrate and assess.

    images: per camera a list of ImageInput (mono: [imgs]; stereo: [cam0, cam1],
            already paired index by index).
    Raises calib.errors.CalibError subclasses for bad input (too few views...).
    """
    raise NotImplementedError("filled in by the calib-core work")


def run_pipeline_from_observations(
    config: CalibrationConfig,
    observations: list[list[ViewObservation]],
    progress: ProgressFn = no_progress,
) -> PipelineResult:
    """As run_pipeline, from corners already detected (corners.vnl input)."""
    raise NotImplementedError("filled in by the calib-core work")
