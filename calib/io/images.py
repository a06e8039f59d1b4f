"""Decoding uploaded image bytes into grey uint8 arrays, with clear errors.

Everything that is not an 8-bit (grey, colour or colour+alpha) image we can
decode completely is refused with :class:`calib.errors.ImageError`, whose
message names the image and says what is wrong (a person reads it in the
per-image table of the report or in the 4xx answer).
"""
from __future__ import annotations

import cv2
import numpy as np

from calib.errors import ImageError
from calib.io.image_header import (  # noqa: F401 - re-exported: the decoder's limits live with the header checks
    MIN_SIDE_PX,
    check_size,
    probe_header_bytes,
    set_max_pixels,
    sniff_format,
)


def decode_gray(data: bytes, name: str = "image") -> np.ndarray:
    """Decode encoded image bytes to a grey image.

    data: the file's bytes (JPEG, PNG, BMP, TIFF, WebP, PGM/PPM).
    Returns uint8 (H, W), C-contiguous.
    Raises ImageError: empty, not an image, truncated/corrupt, not 8-bit,
    too small (< MIN_SIDE_PX per side) or too large (over the process budget,
    calib.io.image_header.MAX_PIXELS).
    """
    # the header first: depth, size and the pixel budget before any pixel is
    # allocated; it also catches truncated files (libjpeg decodes a truncated
    # JPEG without failing, with grey bottom rows)
    fmt = probe_header_bytes(data, name).format
    buf = np.frombuffer(data, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ImageError(f"{name}: corrupt or undecodable {fmt.upper()} image", {"image": name})
    if img.dtype != np.uint8:
        bits = img.dtype.itemsize * 8
        raise ImageError(
            f"{name}: {bits}-bit {img.dtype} image; only 8-bit images are supported", {"image": name}
        )
    h, w = img.shape[:2]
    check_size(w, h, name)
    if img.ndim == 2:
        gray = img
    elif img.shape[2] == 1:
        gray = img[:, :, 0]
    elif img.shape[2] == 3:
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif img.shape[2] == 4:
        gray = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    else:
        raise ImageError(f"{name}: unsupported {img.shape[2]}-channel image", {"image": name})
    return np.ascontiguousarray(gray)


def probe_image(data: bytes, name: str = "image") -> tuple[int, int]:
    """Validate encoded image bytes as decode_gray does; return (width, height).
    For upload checks (non-image, corrupt, mixed sizes). Raises ImageError."""
    g = decode_gray(data, name)
    return int(g.shape[1]), int(g.shape[0])


def as_gray(pixels: np.ndarray, name: str = "image") -> np.ndarray:
    """Validate an already-decoded image: uint8 (H, W) or (H, W, 3) BGR.
    Returns uint8 (H, W)."""
    a = np.asarray(pixels)
    if a.dtype != np.uint8:
        raise ImageError(f"{name}: pixels must be uint8, got {a.dtype}", {"image": name})
    if a.ndim == 3 and a.shape[2] == 3:
        a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)
    if a.ndim != 2:
        raise ImageError(f"{name}: pixels must be (H, W) grey, got shape {a.shape}", {"image": name})
    check_size(a.shape[1], a.shape[0], name)
    return np.ascontiguousarray(a)
