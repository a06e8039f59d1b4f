"""The job configuration: one pydantic model shared by the CLI, the API and
the worker (validation lives here so every entry point agrees)."""
from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from calib.boards import BoardSpec, parse_board
from calib.errors import BoardSpecError
from calib.gate_rules import GATE_RULES
from calib.roi import Roi, RoiFull, check_roi_fits

# a number given as a JSON number (not a string, not a boolean), finite
FiniteFloat = Annotated[float, Field(strict=True, allow_inf_nan=False)]

DEFAULT_LENSMODEL = "LENSMODEL_OPENCV8"
# OpenCV's fisheye model (Kannala-Brandt, 4 coefficients): mrcal has no such
# lens model, so it is only available with backend="opencv" (calib/opencv_fisheye.py).
OPENCV_FISHEYE = "OPENCV_FISHEYE"
# the lens model chosen from the data by cross-validation (calib/mono/lens_choice.py)
AUTO_LENSMODEL = "auto"
# config.profile: an acceptance profile's name, optionally pinned to a version
# ("line3" | "line3@2"); the service resolves it to name@version before a job runs
PROFILE_REF = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}(@[1-9][0-9]{0,8})?$")


class SubsetConfig(BaseModel):
    """Best-image-subset search (papers.md part B)."""

    model_config = ConfigDict(extra="forbid")
    method: Literal["none", "mcm", "mcm+det", "exhaustive", "auto"] = "mcm+det"
    r: int = Field(250, ge=1, le=100_000)
    n_min: int | None = Field(None, ge=2)
    n_max: int | None = Field(None, ge=2)
    seed: int = 0
    objective: Literal["mean", "median", "trimmed_mean", "robust"] = "robust"


class CalibrationConfig(BaseModel):
    """Everything a calibration job needs besides its images."""

    model_config = ConfigDict(extra="forbid")
    mode: Literal["mono", "stereo"] = "mono"
    board: str
    lensmodel: str = DEFAULT_LENSMODEL
    backend: Literal["mrcal", "opencv"] = "mrcal"
    station: str | None = Field(None, max_length=200)
    camera_serials: list[str] = Field(default_factory=list, max_length=2)
    # on by default: views that do not belong are found and dropped (issues 4, 7)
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
    roi: Roi = Field(default_factory=RoiFull)
    confidence: FiniteFloat = Field(0.95, gt=0.5, lt=1.0)
    # corners-only input (no images): the imager size (width, height)
    imagersize: tuple[int, int] | None = None
    seed: int = 0
    # re-seed a solve that fails a plausibility check or is ill-conditioned
    # (calib.mono.reseed); False = the plain solve, its checks still reported
    reseed: bool = True
    # stereo: pair cam0/cam1 files by view number ("name") or by upload order
    # ("order", only when asked for); calib.stereo.pairing
    pairing: Literal["name", "order"] = "name"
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
        except RuntimeError:  # mrcal's answer to a name it does not know
            raise ValueError(f"unknown lens model {v!r}") from None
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


__all__ = ["AUTO_LENSMODEL", "CalibrationConfig", "SubsetConfig", "BoardSpecError", "DEFAULT_LENSMODEL",
           "OPENCV_FISHEYE"]
