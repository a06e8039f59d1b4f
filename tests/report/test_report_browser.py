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
