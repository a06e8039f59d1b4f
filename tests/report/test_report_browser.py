"""The report in Debian's headless Chromium: no console errors, nothing
fetched but the file itself and its data URIs, every <img> decoded by the
browser, and a full-page screenshot kept in the artifacts dir.

Needs `chromium` (Debian: apt-get install -y chromium); the test fails, not
skips, without it so CI cannot pass it silently.
"""
from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

pytestmark = pytest.mark.browser


def _inspect(path: Path):
    from chromium_cdp import chromium_binary, inspect_page, report_url

    if chromium_binary() is None:
        pytest.fail("headless Chromium is needed: apt-get install -y chromium")
    return inspect_page(report_url(path))


def test_report_in_headless_chromium(mono_report_html, tmp_path, artifacts_dir):
    path = tmp_path / "report.html"
    path.write_text(mono_report_html, encoding="utf-8")
    seen = _inspect(path)
    n_img = len(re.findall(r"<img\b", mono_report_html))
    assert seen.title == "Calibration report"
    assert len(seen.images) == n_img >= 17  # 13 thumbnails + figures
    broken = [i for i in seen.images if not (i["complete"] and i["width"] > 0 and i["height"] > 0)]
    assert not broken, broken
    assert seen.console_errors == []
    assert seen.requests[0] == path.resolve().as_uri()
    assert all(u.startswith("data:") for u in seen.requests[1:]), [u[:60] for u in seen.requests]
    shot = Image.open(io.BytesIO(seen.screenshot_png))
    (artifacts_dir / "report-mono-opencv_samples_left.png").write_bytes(seen.screenshot_png)
    assert shot.size[0] == 1280 and shot.size[1] == min(seen.page_height, 16000) > 2000
    grey = np.asarray(shot.convert("L"), dtype=float)
    assert grey.std() > 20  # a rendered page, not a blank one


def test_browser_check_catches_broken_and_external_resources(tmp_path):
    """The checks above can fail: a page with a corrupt image, a script
    error and an external URL is reported as such."""
    bad = tmp_path / "bad.html"
    bad.write_text('<!DOCTYPE html><html><head><title>bad</title></head><body>'
                   '<img src="data:image/png;base64,iVBORw0KGgoAAAAN">'
                   '<img src="http://127.0.0.1:9/x.png">'
                   '<script>undefined_function()</script></body></html>')
    seen = _inspect(bad)
    assert [i["complete"] and i["width"] > 0 for i in seen.images] == [False, False]
    assert any("undefined_function" in e for e in seen.console_errors)
    assert any(u.startswith("http://127.0.0.1:9/") for u in seen.requests)


NO_NUMBER = re.compile(r"\b(nan|NaN|None|inf)\b")


def test_no_nan_or_none_on_the_rendered_page(mono_result, tmp_path):
    """What a person reads in Chromium holds no "nan" / "None", even when the
    document carries NaN or null figures (a next-view block without a current
    MPE, a gate whose figure is unavailable); the chi2 gate without sigma_px
    reads "not applicable" with the reason."""
    import copy
    import dataclasses

    from report.render import render_report

    result, images = mono_result
    doc = copy.deepcopy(result.document)
    q = doc["cameras"][0]["quality"]
    q["next_view"].update(current_mpe_px=float("nan"), mpe_reduction_px=float("nan"))
    q["s_px"] = float("nan")
    q["verdict"]["gates"].append({"name": "uncertainty_px_at_infinity", "value": None, "threshold": 0.3,
                                  "pass": False, "applicable": True})
    html = render_report(dataclasses.replace(result, document=doc), images)
    path = tmp_path / "report.html"
    path.write_text(html, encoding="utf-8")
    seen = _inspect(path)
    assert seen.console_errors == []
    assert len(seen.text) > 2000 and "Camera 0" in seen.text
    bad = [seen.text[max(0, m.start() - 60): m.end() + 20] for m in NO_NUMBER.finditer(seen.text)]
    assert not bad, bad
    assert "not applicable" in seen.text and "sigma_px" in seen.text
    assert "could not be computed" in seen.text  # the null-valued gate says why it fails
    assert "Next view:" in seen.text and "Region of interest: a circle of 50 % of the half-diagonal" in seen.text


def test_mpe_after_it_plot_has_every_region(mono_result):
    """The next-view map labels every 3 x 3 region with a finite predicted MPE."""
    cands = mono_result[0].extras["next_view_candidates"]
    cells = {tuple(c["cell"]) for c in cands}
    assert len(cells) == 9
    assert all(np.isfinite(c["predicted_mpe_px"]) and c["predicted_mpe_px"] > 0 for c in cands)
    nv = mono_result[0].document["cameras"][0]["quality"]["next_view"]
    for k in ("current_mpe_px", "predicted_mpe_px", "mpe_reduction_px"):
        assert isinstance(nv[k], float) and np.isfinite(nv[k]), (k, nv[k])
    assert nv["predicted_mpe_px"] <= nv["current_mpe_px"]
