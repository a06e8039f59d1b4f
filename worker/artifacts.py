"""Turning a PipelineResult into stored files: model text per camera, the
corners as corners.vnl, the figures the report is rendered from on its
first request (or, when they cannot be packed, the HTML report itself; a
report that fails to render is recorded with its reason and never fails
the job)."""
from __future__ import annotations

import io
import logging
import math
from typing import Any

import numpy as np

from calib.pipeline import PipelineResult

log = logging.getLogger(__name__)


def model_text(model: Any, note: str | None = None) -> str:
    """The mrcal .cameramodel text of ``model`` (as ``model.write(file)``
    writes it, optimization inputs included when present)."""
    f = io.StringIO()
    model.write(f, note=note)
    return f.getvalue()


def corners_vnl_text(result: PipelineResult) -> str | None:
    """All cameras' observations as one corners.vnl text (mrcal's format:
    image names tell the cameras apart), or None without a board."""
    from calib.boards import parse_board
    from calib.io.corners_vnl import write_corners_vnl

    board = (result.document.get("config") or {}).get("board")
    if not board:
        return None
    views = [v for cam in result.observations for v in cam]
    return write_corners_vnl(views, parse_board(board))


def render_report_html(result: PipelineResult, images: dict[tuple[int, str], bytes]) -> tuple[str | None, str | None]:
    """(html, None) or (None, why not). Report failures never fail the job."""
    from report.render import render_report

    try:
        return render_report(result, images), None
    except Exception as e:  # the calibration is still good without its report
        log.exception("report rendering failed")
        return None, f"report rendering failed: {type(e).__name__}: {e}"


def report_inputs_bytes(result: PipelineResult) -> bytes | None:
    """The report's figures packed (report.inputs), or None when the result
    holds something the pack cannot (the caller renders the report now)."""
    from report.inputs import pack_report_inputs

    try:
        return pack_report_inputs(result)
    except TypeError:
        log.warning("report figures not packable; rendering the report in the job", exc_info=True)
        return None


def jsonable(doc: Any) -> Any:
    """``doc`` as plain JSON types: numpy scalars/arrays converted, tuples and
    sets to lists, and NaN/inf to None (strict JSON, as the API answers it)."""
    if isinstance(doc, dict):
        return {str(k): jsonable(v) for k, v in doc.items()}
    if isinstance(doc, (list, tuple, set)):
        return [jsonable(v) for v in doc]
    if isinstance(doc, np.ndarray):
        return jsonable(doc.tolist())
    if isinstance(doc, np.generic):
        return jsonable(doc.item())
    if isinstance(doc, float) and not math.isfinite(doc):
        return None
    if doc is None or isinstance(doc, (str, int, float, bool)):
        return doc
    raise TypeError(f"not JSON-serialisable: {type(doc).__name__}")
