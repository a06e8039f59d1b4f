"""The HTML report of a real mono calibration (opencv_samples_stereo_9x6,
left views, through calib.pipeline): self-contained, every image present,
summary first, per-image figures matching the result document."""
from __future__ import annotations

import base64
import copy
import io
import re
from html.parser import HTMLParser

import numpy as np
from PIL import Image

BOARD = "chessboard:9x6:0.025"


class _Collect(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.ids: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if a.get("id"):
            self.ids.append(a["id"])


def _parse(html: str) -> _Collect:
    p = _Collect()
    p.feed(html)
    return p


def _decode_data_uri(uri: str) -> Image.Image:
    m = re.fullmatch(r"data:image/(png|jpeg);base64,([A-Za-z0-9+/=]+)", uri)
    assert m, uri[:60]
    im = Image.open(io.BytesIO(base64.b64decode(m[2])))
    im.load()  # full decode: raises on a truncated/corrupt image
    return im


def test_every_image_is_an_embedded_thumbnail(mono_result, mono_report_html):
    result, images = mono_result
    page = _parse(mono_report_html)
    imgs = [a for t, a in page.tags if t == "img"]
    by_alt = {a.get("alt"): a["src"] for a in imgs}
    for (_, name) in images:
        assert name in by_alt, f"no thumbnail for {name}"
        thumb = _decode_data_uri(by_alt[name])
        assert thumb.format == "JPEG" and thumb.size[0] == 320
    # every picture in the page decodes (thumbnails + figures)
    for a in imgs:
        _decode_data_uri(a["src"])
    assert len(imgs) >= len(images) + 4  # + histogram, per-image bars, vector field, maps


def test_no_external_resources(mono_report_html):
    page = _parse(mono_report_html)
    for tag, a in page.tags:
        for attr in ("src", "href", "srcset", "poster", "data"):
            v = a.get(attr)
            if v is None:
                continue
            assert v.startswith("data:") or v.startswith("#"), f"<{tag} {attr}={v[:80]!r}>"
            assert "http://" not in v and "https://" not in v
    assert not any(t in ("script", "link", "iframe", "object", "embed") for t, _ in page.tags)
    css = "".join(re.findall(r"<style>(.*?)</style>", mono_report_html, re.S))
    assert "url(" not in css and "@import" not in css


def test_summary_first_with_the_documents_numbers(mono_result, mono_report_html):
    result, _ = mono_result
    cam = result.document["cameras"][0]
    html = mono_report_html
    page = _parse(html)
    sections = [i for i in page.ids if i in ("summary", "camera-0", "images-0")]
    assert sections == ["summary", "camera-0", "images-0"]
    summary = html[html.index('id="summary"'):html.index('id="camera-0"')]
    verdict = cam["quality"]["verdict"]  # default gates apply when none are configured
    assert ("PASS" if verdict["pass"] else "FAIL") in summary
    for g in verdict["gates"]:
        assert g["name"] in summary
    assert cam["lensmodel"] in summary
    fx, fy, cx, cy = cam["intrinsics"][:4]
    assert f"{fx:.3f}, {fy:.3f} px" in summary and f"{cx:.3f}, {cy:.3f} px" in summary
    assert f"{cam['rms_px']:.4g} px" in summary
    assert f"{len(cam['images_used'])} / 13" in summary
    for k, v in result.document["versions"].items():
        assert f"<code>{v}</code>" in summary, k
    # the mrcal model has optimization inputs: both uncertainty maps are drawn, in the summary's Trust block
    assert "worst-direction standard deviation" in summary
    assert 'alt="projection uncertainty working distance"' in summary
    assert 'alt="projection uncertainty infinity"' in summary


def test_per_image_table_lists_rms_and_reasons(mono_result, mono_report_html):
    result, images = mono_result
    cam = result.document["cameras"][0]
    html = mono_report_html
    table = html[html.index('<table class="images">'):]
    table = table[:table.index("</table>")]
    rows = re.findall(r"<tr class=\"[^\"]*\">(.*?)</tr>", table, re.S)
    assert len(rows) == len(images)
    for (_, name), row in zip(images, rows, strict=False):
        assert f"<code>{name}</code>" in row
        rms = cam["per_image_rms_px"].get(name)
        if rms is not None:
            assert f"{rms:.4g}" in row


def test_opencv_backend_says_why_there_is_no_uncertainty_map(left_views):
    from calib.config import CalibrationConfig
    from calib.pipeline import run_pipeline
    from calib.types import ImageInput
    from report.render import render_report

    inputs = [ImageInput(f.name, f.read_bytes()) for f in left_views[:6]]
    result = run_pipeline(CalibrationConfig(board=BOARD, backend="opencv"), [inputs])
    html = render_report(result, {(0, i.name): i.data for i in inputs})
    assert "No projection-uncertainty map" in html and "(backend opencv)" in html
    assert 'alt="projection uncertainty map"' not in html
    assert 'alt="distortion map"' in html  # the departure-from-pinhole map is drawn for every model


def test_rejected_image_shows_why(left_views, tmp_path):
    from calib.config import CalibrationConfig
    from calib.pipeline import run_pipeline
    from calib.types import ImageInput
    from report.render import render_report

    blank = Image.new("L", (640, 480), 128)
    buf = io.BytesIO()
    blank.save(buf, format="PNG")
    inputs = [ImageInput(f.name, f.read_bytes()) for f in left_views[:4]] + [ImageInput("blank.png", buf.getvalue())]
    result = run_pipeline(CalibrationConfig(board=BOARD), [inputs])
    reason = {r["image"]: r["reason"] for r in result.document["cameras"][0]["images_rejected"]}["blank.png"]
    html = render_report(result, {(0, i.name): i.data for i in inputs})
    row = re.search(r"<tr class=\"rejected\">(.*?)</tr>", html, re.S)
    assert row and "blank.png" in row[1] and reason in row[1]
    assert 'alt="blank.png"' in html  # the undetected image still gets its thumbnail


def test_verdict_subset_and_stereo_sections_appear_when_present(mono_result):
    """The optional sections render from the documented keys (docs/result_schema.md
    add them to the document; their values here are inputs to the
    renderer) and tolerate partial content."""
    from calib.pipeline import PipelineResult
    from report.render import render_report, render_section

    result, images = mono_result
    doc = copy.deepcopy(result.document)
    names = doc["cameras"][0]["images_used"]
    doc["cameras"][0]["quality"] = {
        "mpe_px": 0.61, "chi2": 1500.0, "nu": 1300,
        "uncertainty_px": {"working_distance": {"max": 1.2, "p95": 0.8, "median": 0.3}},
        "verdict": {"pass": False, "gates": [{"name": "mpe_px", "value": 0.61, "threshold": 0.5, "pass": False}]},
    }
    doc["subset"] = {"method": "mcm+det", "chosen": names[:-2],
                     "dropped": [{"image": names[-1], "reason": "raises e", "own_rms_px": 0.9}, {"image": names[-2]}],
                     "e_all_px": 0.42, "e_chosen_px": 0.17, "evaluations": 300}
    doc["stereo"] = {"rt_cam1_cam0": [0.01, -0.02, 0.005, -0.1, 0.001, 0.002], "baseline_m": 0.10002, "rms_px": 0.2}
    extras = {"subset_trace": [[1, 0.5], [10, 0.3], [120, 0.17]]}
    doc["config"]["station"] = "<script>alert(1)</script>"  # user text is escaped
    section = render_section("Self-calibration", "<p>drift <b>0.1 px</b></p>")
    html = render_report(PipelineResult(doc, result.cameras, result.observations, extras), images,
                         extra_sections=[section])
    summary = html[html.index('id="summary"'):html.index('id="stereo"')]
    assert "FAIL" in summary and "mpe_px" in summary and "0.61" in summary
    assert 'alt="subset search trace"' in html and 'alt="e all vs e chosen"' in html
    assert names[-1] in html[html.index('id="subset"'):]
    assert "0.9" in html[html.index('id="subset"'):]
    assert 'alt="stereo rig top view"' in html and "100.020 mm" in html
    assert "<h2>Self-calibration</h2>" in html and "<b>0.1 px</b>" in html
    assert "<script>" not in html and "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    # a passing verdict on every camera reads PASS
    doc["cameras"][0]["quality"]["verdict"]["pass"] = True
    html = render_report(PipelineResult(doc, result.cameras, result.observations, {}), images)
    assert '<span class="verdict pass">PASS</span>' in html
    # partial / empty optional keys do not break the page
    doc["subset"], doc["stereo"] = {}, {"baseline_m": 0.1}
    html = render_report(PipelineResult(doc, result.cameras, result.observations, {"subset_trace": "junk"}), images)
    assert 'id="subset"' in html and 'alt="subset search trace"' not in html


def test_thumbnail_draws_corners_and_scaled_residuals(left_views):
    from report.thumbnails import thumbnail

    data = left_views[0].read_bytes()
    corners = np.array([[100.0, 100.0], [300.0, 200.0]])
    plain = _decode_data_uri(thumbnail(data, (640, 480), None, None, None, 1.0))
    drawn = _decode_data_uri(thumbnail(data, (640, 480), corners, np.array([[1.0, 0.0], [0.0, 1.0]]),
                                       np.array([False, False]), 40.0))
    a = np.asarray(plain.convert("RGB"), dtype=float)
    b = np.asarray(drawn.convert("RGB"), dtype=float)
    diff = np.abs(a - b).sum(axis=2) > 60
    # corner (100, 100) -> thumb (50, 50); its residual (1, 0) x40 px -> 20 thumb px to the right
    assert diff[48:53, 48:53].any()
    assert diff[48:53, 62:70].any()
    assert not diff[48:53, 75:90].any()
    assert not diff[150:200, 250:300].any()  # away from both corners: untouched


def test_quality_figures_from_calib_quality(mono_result):
    """With calib.quality's assessment (docs/verdict.md) in the document and its
    grids in extras, the summary shows its verdict and MPE and the map is
    drawn from its grid (not recomputed)."""
    from calib.config import CalibrationConfig
    from calib.pipeline import PipelineResult
    from calib.quality.assess import assess_camera
    from report.render import render_report

    result, images = mono_result
    cfg = CalibrationConfig(board=BOARD, gates={"mpe_px": 1000.0})
    quality, extras = assess_camera(result.cameras[0], result.observations[0], cfg.board_spec, cfg)
    doc = copy.deepcopy(result.document)
    doc["cameras"][0]["quality"] = quality
    html = render_report(PipelineResult(doc, result.cameras, result.observations, extras), images)
    summary = html[html.index('id="summary"'):html.index('id="camera-0"')]
    assert quality["verdict"]["pass"] is True and '<span class="verdict pass">PASS</span>' in html
    assert f"{quality['mpe_px']:.3g} px" in summary and "max prediction error (MPE)" in summary
    # the maps come from calib.quality's grids: their captions carry the document's statistics
    trust = summary[summary.index('id="trust-0"'):]
    for key in ("working_distance", "infinity"):
        st = quality["uncertainty_px"][key]
        assert f"Max {st['max']:.3g} px, 95th pct {st['p95']:.3g} px, median {st['median']:.3g} px" in trust, key
    assert f"sigma {quality['sigma_px']:.3g} px, {quality['sigma_source']}" in trust
