"""`calsvc demo` end to end: renders a known camera's chessboard images,
starts the embedded service (`calsvc serve` subprocess, real workers),
submits over HTTP, follows the job, and recovers the true intrinsics."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

CALSVC = Path(sys.executable).with_name("calsvc")


@pytest.mark.slow
def test_demo_with_embedded_service(tmp_path):
    data = tmp_path / "var"
    proc = subprocess.run(
        [str(CALSVC), "demo", "--data-dir", str(data), "--views", "8", "--imagersize", "800", "500",
         "--workers", "1", "--json", "--timeout", "240"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout)
    assert out["status"] == "succeeded"
    assert f"/reports/{out['id']}" in out["report_url"]
    true, rec = out["true"]["intrinsics"], out["recovered"]["intrinsics"]
    assert out["recovered"]["lensmodel"] == out["true"]["lensmodel"] == "LENSMODEL_OPENCV8"
    assert out["recovered"]["images_used"] == 8
    # 8 rendered views of a 9x6 board: focal lengths to 0.5 %, centre to 2 px
    for i in (0, 1):
        assert abs(rec[i] / true[i] - 1) < 0.005, (rec[:4], true[:4])
    for i in (2, 3):
        assert abs(rec[i] - true[i]) < 2.0, (rec[:4], true[:4])
    assert out["recovered"]["rms_px"] < 0.2
    # the report was fetched from the service and kept under the data dir
    report = Path(out["report_file"])
    assert report.parent == (data / "demo").resolve()
    html = report.read_text()
    assert "Calibration report" in html and html.count('alt="render-') == 8
    # the embedded service is gone: nothing listens on its port any more
    import httpx

    with pytest.raises(httpx.HTTPError):
        httpx.get(out["report_url"], timeout=2.0)


def test_demo_against_unreachable_url_fails_cleanly(tmp_path):
    proc = subprocess.run(
        [str(CALSVC), "demo", "--url", "http://127.0.0.1:9", "--views", "3", "--imagersize", "320", "200",
         "--wait", "1"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    assert proc.returncode == 1 and proc.stdout == ""
    assert "healthz not ready" in proc.stderr
