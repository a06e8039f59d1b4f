"""The self-contained HTML calibration report.

``render_report(result, images)`` turns a :class:`calib.pipeline.PipelineResult`
into one HTML page with every picture embedded as a data URI (no external
assets, no scripts: stations are often offline). Sections, in order:
summary (verdict first; then a warning card listing the views the subset
diagnosis flagged as not belonging with the others, and the views the search
left out, with thumbnails; per camera the key figures, the gates
and a "Trust" block (prediction surface with the MPE, projection
uncertainty at the working distance and at infinity, coverage map, next-view
guidance)), stereo and subset search (when the document holds them), per
camera (figures, maps, per-image table with dropped views marked), then any
extra sections (``render_section``) passed by the caller.

The sections are built in report/sections/ (summary, camera, trust, subset,
stereo; derived: the follow-up jobs' sections); this module composes them.
"""
from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Mapping, Sequence

from markupsafe import Markup

from calib.pipeline import PipelineResult
from report.sections.camera import camera_context, camera_extras
from report.sections.common import ENV, format_value, render_section
from report.sections.stereo import stereo_context
from report.sections.subset import subset_context
from report.sections.summary import flagged_views, flat_config, overall_verdict
from report.sections.trust import board_quad, cross_validation_text, grid_map, next_view_text, verdict_outlines
from report.thumbnails import THUMB_WIDTH_PX

__all__ = ["board_quad", "camera_extras", "cross_validation_text", "flagged_views", "format_value", "grid_map", "next_view_text",
           "render_report", "render_section", "verdict_outlines"]


def render_report(
    result: PipelineResult,
    images: Mapping[tuple[int, str], bytes],
    extra_sections: Sequence[str] = (),
    title: str | None = None,
) -> str:
    """The report page (str, UTF-8 HTML).

    images: (camera index, image name) -> encoded image bytes, for the
    thumbnails; a missing entry just shows no thumbnail.
    extra_sections: HTML from ``render_section`` appended after the built-in
    sections.
    """
    t0 = time.perf_counter()
    doc = result.document or {}
    cam_docs = list(doc.get("cameras") or [])
    config = doc.get("config") or {}
    cameras = [
        camera_context(i, cam_docs[i] if i < len(cam_docs) else {}, sol,
                       result.observations[i] if i < len(result.observations) else [],
                       images, config, camera_extras(result.extras, i, len(result.cameras)))
        for i, sol in enumerate(result.cameras)
    ]
    flagged = flagged_views(doc.get("subset"), cameras)
    ctx = {
        "title": title or "Calibration report",
        "overall": overall_verdict(cameras),
        "flagged": flagged,
        "cameras": cameras,
        "config": flat_config(config),
        "versions": doc.get("versions") or {},
        "subset": subset_context(doc.get("subset"), result.extras),
        "stereo": stereo_context(doc.get("stereo"), result.extras),
        "extra_sections": [Markup(s) for s in extra_sections],
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "thumb_width": THUMB_WIDTH_PX,
    }
    ctx["render_s"] = time.perf_counter() - t0
    return ENV.get_template("report.html").render(**ctx)
