"""mrcal's corners.vnl corner files (what mrgingham writes and
``mrcal-calibrate-cameras --corners-cache`` reads).

Format (a vnlog)::

    # filename x y level
    left01.jpg 244.12 93.85 0
    ...                               (one row per corner, canonical order)
    left05.jpg - - -                  (a view without a detection)

``level`` is the decimation level the corner was found at; mrcal turns it
into the weight 1/2^level, and '-' (or a negative level) means "corner not
seen" (x and y are then '-' too). Our corners are all refined at full
resolution, so seen corners have level 0. mrcal identifies an image by the
first whitespace-free token and a line starting with '#' is a comment, so a
name is written percent-encoded where it must be (whitespace, '#', '%',
non-ASCII: ``a b.jpg`` -> ``a%20b.jpg``, ``#00.jpg`` -> ``%2300.jpg``) and
decoded when read: every name round-trips, and two names never merge.

Note that mrcal-calibrate-cameras drops views with at most 2*min(cols, rows)
seen corners; :func:`read_corners_vnl` keeps them (the pipeline decides).
"""
from __future__ import annotations

import io
from pathlib import Path
from typing import IO
from urllib.parse import quote, unquote

import numpy as np

from calib.boards import BoardSpec
from calib.errors import CalibError
from calib.types import ViewObservation

HEADER = "# filename x y level"


class CornersFileError(CalibError, ValueError):
    code = "invalid_corners"


# printable ASCII that needs no escape in a corners.vnl name
_SAFE = "".join(ch for ch in map(chr, range(33, 127)) if ch not in "%#")


def vnl_name(name: str) -> str:
    """The image name as written in corners.vnl (percent-encoded where needed)."""
    return quote(name, safe=_SAFE) or "%00"


def from_vnl_name(token: str) -> str:
    """The image name a corners.vnl token stands for (inverse of vnl_name)."""
    return unquote(token) if "%" in token else token


def write_corners_vnl(views: list[ViewObservation], board: BoardSpec, out: str | Path | IO[str] | None = None) -> str:
    """Write views as corners.vnl.

    views: one per image; usable ones need corners (n_corners, 2) in the
           canonical order (NaN rows = not seen); others get "name - - -".
    out: a path or text stream to write to as well (optional).
    Returns the file's text.
    """
    lines = [HEADER]
    for v in views:
        name = vnl_name(v.name)
        if not v.usable:
            lines.append(f"{name} - - -")
            continue
        c = np.asarray(v.corners, dtype=np.float64)
        if c.shape != (board.n_corners, 2):
            raise CornersFileError(f"{v.name}: corners shape {c.shape}, expected ({board.n_corners}, 2)")
        for x, y in c:
            if np.isfinite(x) and np.isfinite(y):
                lines.append(f"{name} {x:.17g} {y:.17g} 0")
            else:
                lines.append(f"{name} - - -")
    text = "\n".join(lines) + "\n"
    if isinstance(out, (str, Path)):
        Path(out).write_text(text, encoding="ascii", errors="replace")
    elif out is not None:
        out.write(text)
    return text


def read_corners_vnl(
    source: str | Path | IO[str],
    board: BoardSpec,
    imagersize: tuple[int, int] | None = None,
    *,
    weight_column: str = "level",
) -> list[ViewObservation]:
    """Read a corners.vnl into ViewObservations, in file order.

    source: a path, a text stream, or the file's text itself (a str
            containing a newline).
    board: says how many corners a detected view has (rows per image).
    imagersize: (width, height) given to every view (the file has none).
    weight_column: "level" (mrgingham: '-' or < 0 = not seen) or "weight"
            ('-' or <= 0 = not seen), as mrcal-calibrate-cameras'
            --corners-cache-has-weights.
    Views with no seen corners get reason "board not detected".
    Raises CornersFileError for malformed files.
    """
    if isinstance(source, Path) or (isinstance(source, str) and "\n" not in source):
        text = Path(source).read_text(encoding="ascii", errors="replace")
    elif isinstance(source, str):
        text = source
    else:
        text = source.read()
    rows: dict[str, list[tuple[float, float]]] = {}
    order: list[str] = []
    for lineno, line in enumerate(io.StringIO(text), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        f = s.split()
        if len(f) not in (3, 4):
            raise CornersFileError(f"corners file line {lineno}: expected 'filename x y [level]', got {s!r}")
        name = from_vnl_name(f[0])
        if name not in rows:
            rows[name] = []
            order.append(name)
        rows[name].append(_parse_point(f[1:], lineno, weight_column))
    views = []
    for name in order:
        pts = rows[name]
        if len(pts) == 1 and not np.isfinite(pts[0][0]):
            views.append(ViewObservation(name, imagersize, None, "board not detected"))
            continue
        if len(pts) != board.n_corners:
            raise CornersFileError(
                f"corners file: {name} has {len(pts)} corner rows, board {board} has {board.n_corners}"
            )
        c = np.array(pts, dtype=np.float64)
        if not np.isfinite(c[:, 0]).any():
            views.append(ViewObservation(name, imagersize, None, "board not detected"))
        else:
            views.append(ViewObservation(name, imagersize, c, None, "corners.vnl"))
    return views


def _parse_point(f: list[str], lineno: int, weight_column: str) -> tuple[float, float]:
    nan = (float("nan"), float("nan"))
    if f[0] == "-" or f[1] == "-":
        return nan
    try:
        x, y = float(f[0]), float(f[1])
    except ValueError:
        raise CornersFileError(f"corners file line {lineno}: x, y must be numbers or '-'") from None
    if x < 0 or y < 0:
        return nan
    if len(f) == 3:
        if f[2] == "-":
            return nan
        try:
            w = float(f[2])
        except ValueError:
            raise CornersFileError(f"corners file line {lineno}: {weight_column} must be a number or '-'") from None
        if (weight_column == "weight" and w <= 0) or (weight_column == "level" and w < 0):
            return nan
    return (x, y)
