"""The job configuration: one pydantic model shared by the CLI, the API and
the worker (validation lives here so every entry point agrees)."""
from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from calib.boards import BoardSpec, parse_board
from calib.errors import BoardSpecError
from calib.gate_rules import GATE_RULES
from calib.roi import Roi, RoiCircle, check_roi_fits

# a number given as a JSON number (not a string, not a boolean), finite
FiniteFloat = Annotated[float, Field(strict=True, allow_inf_nan=False)]

DEFAULT_LENSMODEL = "LENSMODEL_OPENCV8"
# the default region of interest: the central disc of half the half-diagonal,
# chosen from bench/bench_verdict.py (README "Decisions")
DEFAULT_ROI_RADIUS_FRAC = 0.5
# OpenCV's fisheye model (Kannala-Brandt, 4 coefficients): mrcal has no such
# lens model, so it is only available with backend="opencv" (calib/opencv_fisheye.py).
OPENCV_FISHEYE = "OPENCV_FISHEYE"
# the lens model chosen from the data by cross-validation (calib/mono/lens_choice.py)
AUTO_LENSMODEL = "auto"
# config.profile: an acceptance profile's name, optionally pinned to a version
# ("line3" | "line3@2"); the service resolves it to name@version before a job runs
PROFILE_REF = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}(@[1-9][0-9]{0,8})?$")

# Limits of a splined lens model (docs/hardening.md): a grid past these is
# not a camera model any data here can fix, and a large one exhausts memory
# inside mrcal (a native crash, not an error).
SPLINE_ORDERS = (2, 3)
SPLINE_KNOTS = (4, 64)  # Nx and Ny, each
SPLINE_FOV_DEG = (10.0, 270.0)
MAX_SEED = 2**32 - 1


class SubsetConfig(BaseModel):
    """Best-image-subset search (papers.md part B)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    method: Literal["none", "mcm", "mcm+det", "exhaustive", "auto"] = "mcm+det"
    r: int = Field(250, ge=1, le=5_000)  # bounds one job's CPU (docs/hardening.md)
    n_min: int | None = Field(None, ge=2)
    n_max: int | None = Field(None, ge=2)
    seed: int = Field(0, ge=0, le=MAX_SEED)
    objective: Literal["mean", "median", "trimmed_mean", "robust"] = "robust"

    @model_validator(mode="after")
    def _n_range(self) -> SubsetConfig:
        if self.n_min is not None and self.n_max is not None and self.n_min > self.n_max:
            raise ValueError(f"subset.n_min ({self.n_min}) is larger than subset.n_max ({self.n_max})")
        return self


class CalibrationConfig(BaseModel):
    """Everything a calibration job needs besides its images."""

    # NaN / Infinity / 1e309 anywhere are refused (never stored as null)
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    mode: Literal["mono", "stereo"] = "mono"
    board: str
    lensmodel: str = DEFAULT_LENSMODEL
    backend: Literal["mrcal", "opencv"] = "mrcal"
    station: str | None = Field(None, max_length=200)
    camera_serials: list[str] = Field(default_factory=list, max_length=2)
    # on by default: views that do not belong are found and dropped (docs/subset_search.md)
    subset: SubsetConfig = Field(default_factory=SubsetConfig)
    # quality (papers.md part A; docs/verdict.md): the station's detector noise
    # (px, 1 sigma; None = unknown: the chi2 gate is then not applicable), the
    # working distance (m; None = the median board distance), pass/fail gates
    # (name -> threshold, calib.quality.gates; empty = the defaults), the region
    # of interest every max/percentile figure is taken over (calib.quality.roi)
    # and the level of the prediction band the MPE is the half-width of
    sigma_px: FiniteFloat | None = Field(None, gt=0)
    working_distance_m: FiniteFloat | None = Field(None, gt=0)
    gates: dict[str, FiniteFloat] = Field(default_factory=dict, max_length=64)
    roi: Roi = Field(default_factory=lambda: RoiCircle(kind="circle", radius_frac=DEFAULT_ROI_RADIUS_FRAC))
    confidence: FiniteFloat = Field(0.95, gt=0.5, lt=1.0)
    # corners-only input (no images): the imager size (width, height)
    imagersize: tuple[int, int] | None = None
    seed: int = Field(0, ge=0, le=MAX_SEED)
    # run-time limit of this job (s); the service's CALSVC_MAX_RUN_SECONDS caps it
    max_run_seconds: float | None = Field(None, gt=0)
    # re-seed a solve that fails a plausibility check or is ill-conditioned
    # (calib.mono.reseed); False = the plain solve, its checks still reported
    reseed: bool = True
    # stereo: pair cam0/cam1 files by view number ("name") or by upload order
    # ("order", only when asked for); calib.stereo.pairing
    pairing: Literal["name", "order"] = "name"
    # calibrate two interleaved halves of the views and compare them
    # (calib.quality.cross_validation -> cameras[i].quality.cross_validation)
    cross_validate: bool = False
    # the acceptance profile whose keys this config was resolved from (explicit keys win)
    profile: str | None = None

    @field_validator("profile")
    @classmethod
    def _profile_ref_ok(cls, v: str | None) -> str | None:
        if v is not None and not PROFILE_REF.match(v):
            raise ValueError(f"invalid profile reference {v!r}: expected 'name' or 'name@version' "
                             "(letters, digits, '.', '_', '-')")
        return v

    @field_validator("board")
    @classmethod
    def _board_ok(cls, v: str) -> str:
        parse_board(v)  # raises BoardSpecError (a ValueError) -> validation error
        return v

    @field_validator("lensmodel")
    @classmethod
    def _lensmodel_ok(cls, v: str) -> str:
        if v in (OPENCV_FISHEYE, AUTO_LENSMODEL):  # cv2.fisheye (OpenCV backend only); chosen from the data
            return v
        import mrcal

        try:
            mrcal.lensmodel_num_params(v)
            meta = mrcal.lensmodel_metadata_and_config(v)
        except RuntimeError:  # mrcal's answer to a name it does not know
            raise ValueError(f"unknown lens model {v!r}") from None
        if "Nx" in meta:
            _check_spline(meta)
        return v

    @field_validator("gates")
    @classmethod
    def _gates_known(cls, v: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(v) - set(GATE_RULES))
        if unknown:
            raise ValueError(f"unknown quality gate(s) {unknown}; known: {sorted(GATE_RULES)}")
        return v

    @model_validator(mode="after")
    def _roi_fits(self) -> CalibrationConfig:
        if self.imagersize is not None:
            check_roi_fits(self.roi, self.imagersize)  # ConfigError is a ValueError -> validation error
        return self

    @model_validator(mode="after")
    def _fisheye_needs_opencv(self) -> CalibrationConfig:
        if self.lensmodel == OPENCV_FISHEYE and self.backend != "opencv":
            raise ValueError(
                "lensmodel OPENCV_FISHEYE needs backend 'opencv'; with mrcal use "
                "LENSMODEL_OPENCV8 or LENSMODEL_SPLINED_STEREOGRAPHIC_*"
            )
        return self

    @property
    def board_spec(self) -> BoardSpec:
        return parse_board(self.board)

    def profile_ref(self) -> dict[str, Any] | None:
        """``{"name": str, "version": int | None}`` of ``profile`` (version None
        when not pinned), or None without a profile: the result's ``profile``."""
        if self.profile is None:
            return None
        name, _, version = self.profile.partition("@")
        return {"name": name, "version": int(version) if version else None}


def _check_spline(meta: dict) -> None:
    order, nx, ny, fov = meta["order"], meta["Nx"], meta["Ny"], meta["fov_x_deg"]
    if order not in SPLINE_ORDERS:
        raise ValueError(f"splined lens model: order={order}; supported: {list(SPLINE_ORDERS)}")
    lo, hi = SPLINE_KNOTS
    if not (lo <= nx <= hi and lo <= ny <= hi):
        raise ValueError(f"splined lens model: a {nx}x{ny} knot grid; Nx and Ny must be within [{lo}, {hi}]")
    flo, fhi = SPLINE_FOV_DEG
    if not flo <= fov <= fhi:
        raise ValueError(f"splined lens model: fov_x_deg={fov}; it must be within [{flo:g}, {fhi:g}] degrees")


def lensmodel_intrinsics(lensmodel: str) -> int:
    """Intrinsic parameters of ``lensmodel`` (mrcal's count; OPENCV_FISHEYE:
    4 + 4; auto: the largest candidate, calib.mono.lens_choice)."""
    if lensmodel == OPENCV_FISHEYE:
        return 8
    import mrcal

    if lensmodel == AUTO_LENSMODEL:
        return mrcal.lensmodel_num_params("LENSMODEL_OPENCV8")
    return int(mrcal.lensmodel_num_params(lensmodel))


def check_degrees_of_freedom(config: CalibrationConfig, n_views: int, corners_per_view: int | None = None) -> None:
    """Raise ConfigError when ``n_views`` board views (of ``corners_per_view``
    corners each; default: the whole board) cannot determine the lens model
    and the board poses: residuals 2 x corners per view, unknowns the
    intrinsics plus 6 per view. Checked at submit (an upper bound: every
    image seeing the whole board) and again after detection, before mrcal
    is called: an under-determined solve is an error, never a crash."""
    from calib.errors import ConfigError

    corners = corners_per_view if corners_per_view is not None else config.board_spec.cols * config.board_spec.rows
    unknowns = lensmodel_intrinsics(config.lensmodel) + 6 * n_views
    residuals = 2 * corners * n_views
    if residuals <= unknowns:
        raise ConfigError(
            f"lens model {config.lensmodel} has {lensmodel_intrinsics(config.lensmodel)} parameters: {n_views} "
            f"view(s) of {corners} corners give {residuals} residuals for {unknowns} unknowns; use a smaller "
            "model or more images")


__all__ = ["AUTO_LENSMODEL", "CalibrationConfig", "check_degrees_of_freedom", "lensmodel_intrinsics",
           "SubsetConfig", "BoardSpecError", "DEFAULT_LENSMODEL",
           "OPENCV_FISHEYE"]
