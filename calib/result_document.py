"""The result document as types: what ``calsvc calibrate --json`` prints and
``GET /api/v1/calibrations/{id}`` answers in ``result`` (docs/result_schema.md;
the JSON schema generated from these models is docs/result_schema.json).

Versioned by ``schema_version`` ("MAJOR.MINOR"): MINOR grows when keys are
added, MAJOR when a key is renamed, removed or changes meaning. Every model
is open (``extra="allow"``): keys a newer minor version adds pass through
untouched, so a reader of version 1.x ignores what it does not know.

Units are in the key names: ``_px`` pixels, ``_m`` metres, ``_deg`` degrees.
"""
from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

SCHEMA_VERSION = "1.0"

# ints stay ints and floats floats (a smart union): the document validated
# and dumped again is the document
Number = int | float


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow", populate_by_name=True)


class RejectedImage(_Open):
    image: str = Field(description="the input image's name")
    reason: str = Field(description="why it was not used (not detected, wrong size, left out by the solve, ...)")


class ExportFidelity(_Open):
    """Whether a download format holds the calibrated lens model exactly."""

    exact: bool
    model: str = Field(description="the model the file holds (e.g. rational_polynomial, pinhole-radtan)")
    converted_from: str | None = Field(None, description="the calibrated model, when the file holds a refit")
    fit_rms_px: Number | None = Field(None, description="RMS of the refit over the image, px")
    fit_max_px: Number | None = Field(None, description="largest refit error over the image, px")


class SolveCheck(_Open):
    """One plausibility check of a solve, or the re-seeding record (docs/solve_checks.md)."""

    name: str
    kind: str = Field(description='"plausibility" or "reseed"')
    passed: bool | None = Field(None, alias="pass")
    value: Any = None
    limit: Any = None
    detail: Any = None


class Verdict(_Open):
    """Pass/fail of the acceptance gates (config.gates)."""

    passed: bool = Field(alias="pass")
    gates: list[dict[str, Any]] = Field(default_factory=list, description="each gate: name, value, limit, pass")
    reasons: list[str] = Field(default_factory=list)


class Quality(_Open):
    """How far the camera can be trusted (calib.quality)."""

    mpe_px: Number | None = Field(None, description="mean projection error predicted over the image, px")
    reduced_chi2: Number | None = None
    p_value: Number | None = None
    sigma_px: Number | None = Field(None, description="corner noise used, px")
    sigma_source: str | None = None
    uncertainty_available: bool | None = None
    uncertainty_px: dict[str, Any] | None = Field(None, description="projection uncertainty statistics, px")
    verdict: Verdict | None = None
    coverage: Number | None = Field(None, description="fraction of the image covered by observed corners")
    working_distance_m: Number | None = None
    next_view: dict[str, Any] | None = Field(None, description="the view that would help most, when one fits")
    notes: list[str] = Field(default_factory=list)


class CameraResult(_Open):
    """One calibrated camera."""

    lensmodel: str = Field(description="mrcal lens model name (or OPENCV_FISHEYE)")
    intrinsics: list[Number] = Field(description="fx, fy, cx, cy (px), then the distortion parameters in mrcal order")
    imagersize: list[int] = Field(description="[width, height] px", min_length=2, max_length=2)
    rms_px: Number | None = Field(description="RMS reprojection error over the inlier corners, px")
    per_image_rms_px: dict[str, Number | None] = Field(default_factory=dict)
    outliers: int = Field(0, description="corners the solver rejected")
    images_used: list[str] = Field(default_factory=list)
    images_rejected: list[RejectedImage] = Field(default_factory=list)
    backend: str = Field(description='"mrcal" or "opencv"')
    warnings: list[str] = Field(default_factory=list)
    exports: dict[str, ExportFidelity] = Field(default_factory=dict, description="per download format")
    solve_checks: list[SolveCheck] = Field(default_factory=list)
    lensmodel_choice: dict[str, Any] | None = Field(None, description='lensmodel "auto" only: how it was chosen')
    quality: Quality | None = None


class StereoResult(_Open):
    """The rig (stereo mode): camera 1's pose in camera 0's frame."""

    rt_cam1_cam0: list[Number] = Field(description="rotation vector (rad) then translation (m), 6 numbers",
                                       min_length=6, max_length=6)
    baseline_m: Number
    rms_px: Number | None = Field(None, description="RMS reprojection error of the joint solve, px")
    rotation_deg: list[Number] | None = None
    rotation_angle_deg: Number | None = None
    rig_check: dict[str, Any] | None = Field(None, description="per pair: does its relative pose agree with the rig's")
    pairs: dict[str, Any] | None = None
    rectification: dict[str, Any] | None = None
    backend: str | None = None
    lensmodel: str | None = None


class SubsetResult(_Open):
    """The best-subset search (config.subset)."""

    method: str
    chosen: list[Any] = Field(default_factory=list, description="the views kept")
    dropped: list[Any] = Field(default_factory=list, description="the views left out")
    diagnosis: list[dict[str, Any]] = Field(default_factory=list, description="per view: error, leave-one-out, flag")
    seeded_from: str | None = Field(None, description="what the search started from when not its own cold solve")


class ResultDocument(_Open):
    """The whole result of a calibration (mono: one camera; stereo: two and ``stereo``)."""

    schema_version: str = Field(SCHEMA_VERSION, pattern=r"^\d+\.\d+$",
                                description="MAJOR.MINOR of this schema (docs/result_schema.md)")
    cameras: list[CameraResult]
    stereo: StereoResult | None = None
    subset: SubsetResult | None = None
    config: dict[str, Any] = Field(description="the effective job configuration (defaults filled in)")
    versions: dict[str, str] = Field(description="mrcal, opencv, numpy and calsvc versions that made the result")
    provenance: dict[str, Any] | None = Field(None, description="inputs digest, seeds, job id and attempt")


def validate_document(doc: dict[str, Any]) -> ResultDocument:
    """``doc`` checked against the schema (pydantic.ValidationError if not)."""
    return ResultDocument.model_validate(doc)


def result_json_schema() -> dict[str, Any]:
    """The JSON schema of the document (docs/result_schema.json)."""
    return ResultDocument.model_json_schema(by_alias=True)




if __name__ == "__main__":  # python -m calib.result_document > docs/result_schema.json
    import json
    import sys

    json.dump(result_json_schema(), sys.stdout, indent=1, sort_keys=True)
    sys.stdout.write("\n")
