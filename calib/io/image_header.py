"""What an image file declares in its header, read without decoding it.

The API checks uploads with this (format, size, bit depth, channels, a
pixel budget, and the end marker of JPEG/PNG files that a truncated upload
lacks); the worker decodes the pixels later. Reading a header costs a few
kilobytes of I/O whatever the image size, so a decompression bomb (a small
file declaring a huge or deep image) is refused before anything allocates
its pixels. docs/hardening.md lists what is checked where.
"""
from __future__ import annotations

import io
import struct
import warnings
import zlib
from dataclasses import dataclass
from typing import BinaryIO

import PIL.Image

from calib.errors import ImageError

# An image smaller than this cannot hold a usable calibration board.
MIN_SIDE_PX = 32
# 100 Mpixel: well above any station camera, well below what exhausts memory.
MAX_PIXELS = 100_000_000

_MAGIC = {
    b"\xff\xd8\xff": "jpeg",
    b"\x89PNG\r\n\x1a\n": "png",
    b"BM": "bmp",
    b"II*\x00": "tiff",
    b"MM\x00*": "tiff",
    b"RIFF": "webp",
    b"P5": "pgm",
    b"P6": "ppm",
}


def sniff_format(data: bytes) -> str | None:
    """The image format named by the leading magic bytes, or None."""
    for magic, fmt in _MAGIC.items():
        if data.startswith(magic):
            if fmt == "webp" and data[8:12] != b"WEBP":
                continue
            return fmt
    return None


def set_max_pixels(n: int) -> None:
    """Set the process-wide pixel budget of :func:`decode_gray` (the worker
    sets it from ``CALSVC_MAX_DECODED_PIXELS``)."""
    global MAX_PIXELS
    MAX_PIXELS = int(n)


def check_size(width: int, height: int, name: str = "image", max_pixels: int | None = None) -> None:
    """Raise ImageError if a width x height image is too small or larger
    than ``max_pixels`` (default: the process budget MAX_PIXELS)."""
    limit = MAX_PIXELS if max_pixels is None else max_pixels
    if width < MIN_SIDE_PX or height < MIN_SIDE_PX:
        raise ImageError(
            f"{name}: image {width}x{height} is too small (minimum {MIN_SIDE_PX} px per side)",
            {"image": name},
        )
    if width * height > limit:
        raise ImageError(
            f"{name}: image {width}x{height} is too large (maximum {limit / 1e6:g} Mpixel)",
            {"image": name},
        )



# How much of the file end is searched for the JPEG end-of-image marker
# (some cameras append a few bytes of padding after it).
TAIL_BYTES = 4096
_PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"
# Pillow modes of 8-bit samples (grey, palette, colour, with alpha); the
# decoder turns all of them into 8-bit grey.
_EIGHT_BIT_MODES = {"1", "L", "P", "LA", "PA", "La", "RGB", "RGBA", "RGBX", "RGBa", "CMYK", "YCbCr"}
_DEEP_MODES = {"I;16": 16, "I;16B": 16, "I;16L": 16, "I;16N": 16, "I": 32, "F": 32}


@dataclass(frozen=True)
class ImageHeader:
    """format: "jpeg" | "png" | ...; width, height in px; bits per sample;
    channels per pixel."""

    format: str
    width: int
    height: int
    bits: int
    channels: int


def probe_header_bytes(data: bytes, name: str = "image", max_pixels: int | None = None) -> ImageHeader:
    """:func:`probe_header` of an image held in memory."""
    return probe_header(io.BytesIO(data), len(data), name, max_pixels)


def warm_up() -> None:
    """Import Pillow's common format plugins now (it does so at the first
    image it opens, ~0.15 s): a server calls this at start so its first
    upload does not pay for it."""
    PIL.Image.preinit()


def probe_header(f: BinaryIO, size: int, name: str = "image", max_pixels: int | None = None) -> ImageHeader:
    """Check an encoded image from its header (no pixel is decoded).

    f: a seekable binary file of ``size`` bytes, positioned anywhere.
    Raises ImageError (the same messages as calib.io.images.decode_gray):
    empty, not an image, truncated (JPEG without end-of-image marker, PNG
    without IEND), corrupt header, not 8-bit, too small, or over
    ``max_pixels`` (width x height; default: the process budget MAX_PIXELS).
    """
    if size == 0:
        raise ImageError(f"{name}: empty file", {"image": name})
    f.seek(0)
    head = f.read(64)
    fmt = sniff_format(head)
    if fmt is None:
        raise ImageError(f"{name}: not an image (unrecognised file format)", {"image": name})
    f.seek(max(0, size - TAIL_BYTES))
    tail = f.read(TAIL_BYTES)
    if fmt == "jpeg" and b"\xff\xd9" not in tail:
        raise ImageError(f"{name}: corrupt JPEG (truncated, no end-of-image marker)", {"image": name})
    if fmt == "png":
        hdr = _png_header(head, name)
        if not tail.endswith(_PNG_IEND):
            raise ImageError(f"{name}: corrupt PNG image (truncated, no IEND chunk)", {"image": name})
    else:
        hdr = _pillow_header(f, fmt, name)
    if hdr.bits != 8:
        raise ImageError(f"{name}: {hdr.bits}-bit image; only 8-bit images are supported", {"image": name})
    check_size(hdr.width, hdr.height, name, max_pixels)
    return hdr


def _png_header(head: bytes, name: str) -> ImageHeader:
    """The IHDR chunk (always first, 13 bytes, CRC-checked)."""
    if len(head) < 33 or head[12:16] != b"IHDR" or struct.unpack(">I", head[8:12])[0] != 13:
        raise ImageError(f"{name}: corrupt PNG image (no valid IHDR header)", {"image": name})
    (crc,) = struct.unpack(">I", head[29:33])
    if zlib.crc32(head[12:29]) & 0xFFFFFFFF != crc:
        raise ImageError(f"{name}: corrupt PNG image (IHDR checksum mismatch)", {"image": name})
    w, h, depth, ctype = struct.unpack(">IIBB", head[16:26])
    channels = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}.get(ctype)
    if channels is None or depth not in (1, 2, 4, 8, 16):
        raise ImageError(f"{name}: corrupt PNG image (colour type {ctype}, bit depth {depth})", {"image": name})
    # 1/2/4-bit grey and palette images decode to 8-bit samples
    return ImageHeader("png", w, h, 16 if depth == 16 else 8, channels)


def _pillow_header(f: BinaryIO, fmt: str, name: str) -> ImageHeader:
    f.seek(0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PIL.Image.DecompressionBombWarning)
            with PIL.Image.open(f) as im:
                w, h = im.size
                mode = im.mode
    except PIL.Image.DecompressionBombError:
        raise ImageError(f"{name}: image too large (declared size over {PIL.Image.MAX_IMAGE_PIXELS} "
                         "pixels)", {"image": name}) from None
    except Exception:  # noqa: BLE001 - whatever Pillow cannot parse is a corrupt header
        raise ImageError(f"{name}: corrupt or undecodable {fmt.upper()} image", {"image": name}) from None
    if mode in _DEEP_MODES:
        return ImageHeader(fmt, w, h, _DEEP_MODES[mode], 1)
    if mode not in _EIGHT_BIT_MODES:
        raise ImageError(f"{name}: unsupported {fmt.upper()} pixel format {mode!r}", {"image": name})
    return ImageHeader(fmt, w, h, 8, PIL.Image.getmodebands(mode) if mode != "P" else 1)
