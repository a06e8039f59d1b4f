"""Per-image thumbnails with the detected corners and scaled residual vectors
drawn on them, encoded as small JPEG data URIs."""
from __future__ import annotations

import base64

import cv2
import numpy as np

THUMB_WIDTH_PX = 320
JPEG_QUALITY = 80

# BGR colours (match the report palette)
_CORNER = (80, 220, 60)
_RESIDUAL = (255, 90, 0)
_OUTLIER = (40, 40, 198)
_FIRST = (0, 140, 255)


def _decode_reduced(data: bytes, full_width: int | None) -> tuple[np.ndarray | None, int]:
    """Decode at 1/2, 1/4 or 1/8 resolution when that still gives at least
    THUMB_WIDTH_PX columns (libjpeg's DCT scaling: far faster for big
    station images). Returns (BGR uint8 (H, W, 3) or None, reduction)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    flags = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2,
             4: cv2.IMREAD_REDUCED_COLOR_4, 8: cv2.IMREAD_REDUCED_COLOR_8}
    red = 1
    if full_width:
        for r in (8, 4, 2):
            if full_width / r >= THUMB_WIDTH_PX:
                red = r
                break
    img = cv2.imdecode(buf, flags[red])
    if img is None and red != 1:
        img, red = cv2.imdecode(buf, cv2.IMREAD_COLOR), 1
    return img, red


def thumbnail(
    data: bytes | None,
    imagersize: tuple[int, int] | None,
    corners: np.ndarray | None,
    residuals: np.ndarray | None,
    outliers: np.ndarray | None,
    residual_scale: float,
) -> str | None:
    """A THUMB_WIDTH_PX-wide JPEG data URI of one image with its corners.

    data: the encoded image file; imagersize: (W, H) full-resolution px.
    corners: (N, 2) observed corners, full-res px (NaN rows: not seen).
    residuals: (N, 2) observed - projected, px; drawn from each corner,
    multiplied by ``residual_scale`` (in full-res px, then shrunk with the
    image). outliers: (N,) bool, drawn as red crosses.
    Returns None when the bytes cannot be decoded.
    """
    if not data:
        return None
    img, _ = _decode_reduced(data, imagersize[0] if imagersize else None)
    if img is None:
        return None
    full_w = imagersize[0] if imagersize else img.shape[1]
    s = THUMB_WIDTH_PX / float(full_w)
    out_h = max(1, round(img.shape[0] * THUMB_WIDTH_PX / img.shape[1]))
    img = cv2.resize(img, (THUMB_WIDTH_PX, out_h), interpolation=cv2.INTER_AREA)
    if corners is not None:
        _draw(img, corners * s, residuals, outliers, residual_scale * s)
    ok, enc = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        return None
    return "data:image/jpeg;base64," + base64.b64encode(enc.tobytes()).decode("ascii")


def _draw(img: np.ndarray, pts: np.ndarray, residuals: np.ndarray | None,
          outliers: np.ndarray | None, scale: float) -> None:
    shift = 4  # sub-pixel drawing: coordinates in 1/16 px
    f = 1 << shift
    seen = np.isfinite(pts[:, 0])
    for i in np.flatnonzero(seen):
        p = (int(round(pts[i, 0] * f)), int(round(pts[i, 1] * f)))
        bad = outliers is not None and bool(outliers[i])
        if bad:
            d = 3 * f
            cv2.line(img, (p[0] - d, p[1] - d), (p[0] + d, p[1] + d), _OUTLIER, 1, cv2.LINE_AA, shift)
            cv2.line(img, (p[0] - d, p[1] + d), (p[0] + d, p[1] - d), _OUTLIER, 1, cv2.LINE_AA, shift)
        else:
            cv2.circle(img, p, int(2.2 * f) if i == 0 else int(1.6 * f), _FIRST if i == 0 else _CORNER, -1,
                       cv2.LINE_AA, shift)
        if residuals is not None and np.all(np.isfinite(residuals[i])):
            q = (int(round((pts[i, 0] + residuals[i, 0] * scale) * f)),
                 int(round((pts[i, 1] + residuals[i, 1] * scale) * f)))
            if not bad:  # outlier residuals are off-scale: the cross says enough
                cv2.line(img, p, q, _RESIDUAL, 1, cv2.LINE_AA, shift)
