"""Region of interest: the part of the image where a camera is used, over
which every maximum / percentile figure of the verdict is taken.

Kinds (the config key ``roi``; pixel coordinates have (0, 0) at the centre of
the top-left pixel, x right, y down):

- ``{"kind": "full"}``: the whole image;
- ``{"kind": "circle", "radius_frac": r}``: a disc about the image centre
  ((W-1)/2, (H-1)/2) of radius r * half-diagonal (half-diagonal =
  sqrt(W^2 + H^2) / 2); r = 1 reaches the image corners;
- ``{"kind": "rect", "xywh_frac": [x, y, w, h]}``: x, y, w, h as fractions of
  the image width / height; the rectangle spans pixels with
  x <= (qx + 0.5) / W <= x + w (same for y);
- ``{"kind": "polygon", "points_px": [[x, y], ...]}``: a simple polygon in
  pixels, every vertex inside the image (checked once the image size is
  known: ``check_roi_fits``).

``roi_mask`` is the pure function everything else uses: ROI + image size +
pixel points -> boolean mask.
"""
from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from calib.errors import ConfigError

Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
MAX_POLYGON_POINTS = 1000
# the smallest circle / rectangle side accepted (fraction): smaller regions
# hold no point of the evaluation grids
MIN_FRAC = 0.05


class RoiFull(BaseModel):
    """The whole image."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["full"] = "full"


class RoiCircle(BaseModel):
    """A disc about the image centre; radius = radius_frac * half-diagonal."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["circle"]
    radius_frac: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=MIN_FRAC, le=1.0)]


class RoiRect(BaseModel):
    """An axis-aligned rectangle [x, y, w, h] in fractions of the image size."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["rect"]
    xywh_frac: tuple[Finite, Finite, Finite, Finite]

    @field_validator("xywh_frac")
    @classmethod
    def _inside(cls, v: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        x, y, w, h = v
        if w < MIN_FRAC or h < MIN_FRAC:
            raise ValueError(f"rect width and height must be at least {MIN_FRAC} of the image, got {w}, {h}")
        eps = 1e-9
        if x < -eps or y < -eps or x + w > 1 + eps or y + h > 1 + eps:
            raise ValueError(f"rect {list(v)} reaches outside the image (x, y >= 0, x + w <= 1, y + h <= 1)")
        return v


class RoiPolygon(BaseModel):
    """A simple polygon, vertices in pixels (at least 3, non-zero area)."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["polygon"]
    points_px: Annotated[list[tuple[Finite, Finite]], Field(min_length=3, max_length=MAX_POLYGON_POINTS)]

    @model_validator(mode="after")
    def _area(self) -> RoiPolygon:
        p = np.asarray(self.points_px, float)
        x, y = p[:, 0], p[:, 1]
        area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
        if area < 1.0:
            raise ValueError("polygon encloses no area (fewer than 3 distinct, non-collinear points)")
        return self


Roi = Annotated[RoiFull | RoiCircle | RoiRect | RoiPolygon, Field(discriminator="kind")]


def roi_dict(roi: Any) -> dict[str, Any]:
    """A pydantic ROI model or a plain dict (a stored document's) -> plain dict;
    None means the whole image."""
    if roi is None:
        return {"kind": "full"}
    if isinstance(roi, BaseModel):
        return roi.model_dump(mode="json")
    return dict(roi)


def check_roi_fits(roi: Any, imagersize: tuple[int, int]) -> None:
    """Raise ConfigError when a polygon ROI has a vertex outside the image
    [-0.5, W - 0.5] x [-0.5, H - 0.5] (the other kinds always fit)."""
    d = roi_dict(roi)
    if d.get("kind") != "polygon":
        return
    w, h = imagersize
    p = np.asarray(d["points_px"], float).reshape(-1, 2)
    out = (p[:, 0] < -0.5) | (p[:, 0] > w - 0.5) | (p[:, 1] < -0.5) | (p[:, 1] > h - 0.5)
    if out.any():
        i = int(np.argmax(out))
        raise ConfigError(f"roi polygon point {i} {p[i].tolist()} is outside the {w}x{h} image",
                          {"point": i, "imagersize": [int(w), int(h)]})


def roi_mask(roi: Any, imagersize: tuple[int, int], q: np.ndarray) -> np.ndarray:
    """Boolean mask (...) of the pixel points q (..., 2) inside the ROI.

    roi: a model of this module, its dict, or None (full image);
    imagersize: (W, H) px. Points on the boundary count as inside."""
    d = roi_dict(roi)
    q = np.asarray(q, float)
    w, h = float(imagersize[0]), float(imagersize[1])
    kind = d.get("kind", "full")
    if kind == "full":
        return np.ones(q.shape[:-1], bool)
    if kind == "circle":
        c = np.array([(w - 1) / 2, (h - 1) / 2])
        r = float(d["radius_frac"]) * np.hypot(w, h) / 2
        return bool_arr(np.sum((q - c) ** 2, axis=-1) <= r * r * (1 + 1e-12))
    if kind == "rect":
        x, y, rw, rh = (float(v) for v in d["xywh_frac"])
        fx, fy = (q[..., 0] + 0.5) / w, (q[..., 1] + 0.5) / h
        eps = 1e-9
        return bool_arr((fx >= x - eps) & (fx <= x + rw + eps) & (fy >= y - eps) & (fy <= y + rh + eps))
    if kind == "polygon":
        return points_in_polygon(np.asarray(d["points_px"], float).reshape(-1, 2), q)
    raise ConfigError(f"unknown roi kind {kind!r}")


def bool_arr(a: Any) -> np.ndarray:
    return np.asarray(a, bool)


def points_in_polygon(poly: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(...) bool: q (..., 2) inside or on the polygon (K, 2) (even-odd rule)."""
    import cv2

    flat = q.reshape(-1, 2)
    contour = poly.astype(np.float32).reshape(-1, 1, 2)
    inside = np.array([cv2.pointPolygonTest(contour, (float(a), float(b)), False) >= 0 for a, b in flat], bool)
    return inside.reshape(q.shape[:-1])


def describe_roi(roi: Any) -> str:
    """The ROI in words, e.g. "a circle of 50 % of the half-diagonal about the image centre"."""
    d = roi_dict(roi)
    kind = d.get("kind", "full")
    if kind == "full":
        return "the whole image"
    if kind == "circle":
        return f"a circle of {100 * float(d['radius_frac']):.0f} % of the half-diagonal about the image centre"
    if kind == "rect":
        x, y, w, h = (100 * float(v) for v in d["xywh_frac"])
        return f"the rectangle from ({x:.0f} %, {y:.0f} %) of {w:.0f} % x {h:.0f} % of the image"
    return f"a polygon of {len(d['points_px'])} points"


def parse_roi_spelling(text: str) -> dict[str, Any]:
    """The CLI spelling -> the config dict: ``full``, ``circle:R``,
    ``rect:X,Y,W,H`` (fractions), ``polygon:x1,y1,x2,y2,...`` (px).
    Raises ConfigError (validation of the numbers is the config's)."""
    kind, _, rest = text.strip().partition(":")
    kind = kind.strip().lower()
    try:
        nums = [float(v) for v in rest.split(",")] if rest.strip() else []
    except ValueError:
        raise ConfigError(f"--roi {text!r}: {rest!r} is not a comma-separated list of numbers") from None
    if kind == "full" and not nums:
        return {"kind": "full"}
    if kind == "circle" and len(nums) == 1:
        return {"kind": "circle", "radius_frac": nums[0]}
    if kind == "rect" and len(nums) == 4:
        return {"kind": "rect", "xywh_frac": nums}
    if kind == "polygon" and len(nums) >= 6 and len(nums) % 2 == 0:
        return {"kind": "polygon", "points_px": [[nums[i], nums[i + 1]] for i in range(0, len(nums), 2)]}
    raise ConfigError(f"--roi {text!r}: expected full, circle:R, rect:X,Y,W,H or polygon:x1,y1,x2,y2,x3,y3,...")


def roi_outline_px(roi: Any, imagersize: tuple[int, int], n: int = 180) -> np.ndarray | None:
    """(K, 2) px closed outline of the ROI for drawing (a circle is clipped
    to the image); None for the whole image."""
    d = roi_dict(roi)
    w, h = float(imagersize[0]), float(imagersize[1])
    kind = d.get("kind", "full")
    if kind == "circle":
        c = np.array([(w - 1) / 2, (h - 1) / 2])
        r = float(d["radius_frac"]) * np.hypot(w, h) / 2
        a = np.linspace(0, 2 * np.pi, n)
        p = c + r * np.stack([np.cos(a), np.sin(a)], axis=-1)
        return np.stack([np.clip(p[:, 0], -0.5, w - 0.5), np.clip(p[:, 1], -0.5, h - 0.5)], axis=-1)
    if kind == "rect":
        x, y, rw, rh = (float(v) for v in d["xywh_frac"])
        x0, x1, y0, y1 = x * w - 0.5, (x + rw) * w - 0.5, y * h - 0.5, (y + rh) * h - 0.5
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])
    if kind == "polygon":
        p = np.asarray(d["points_px"], float).reshape(-1, 2)
        return np.vstack([p, p[:1]])
    return None
