"""The CLI-side path: raw images + mrcal models -> rectification -> JSON."""
from __future__ import annotations

import json

import cv2
import mrcal
import numpy as np

from calib.stereo_errors.shifts import warp_remap
from service import cli_stereo_errors


def _models(w: int, h: int, baseline: float = 0.2):
    intr = ("LENSMODEL_PINHOLE", np.array([300.0, 300.0, (w - 1) / 2, (h - 1) / 2]))
    m0 = mrcal.cameramodel(intrinsics=intr, imagersize=(w, h), rt_cam_ref=np.zeros(6))
    # camera 1 sits baseline m to the right of camera 0 (x_cam1 = x_ref - baseline)
    m1 = mrcal.cameramodel(intrinsics=intr, imagersize=(w, h), rt_cam_ref=np.array([0, 0, 0, -baseline, 0, 0.0]))
    return m0, m1


def test_cli_stereo_errors_json_on_raw_pair(texture_image, tmp_path, capsys):
    L = texture_image
    h, w = L.shape
    R = np.clip(np.round(warp_remap(L, 6.0, 0.15)), 0, 255).astype(np.uint8)  # uniform 0.15 px misalignment
    m0, m1 = _models(w, h)
    m0.write(str(tmp_path / "a.cameramodel"))
    m1.write(str(tmp_path / "b.cameramodel"))
    cv2.imwrite(str(tmp_path / "l.png"), L)
    cv2.imwrite(str(tmp_path / "r.png"), R)
    rc = cli_stereo_errors.main([
        "stereo-errors", "--model0", str(tmp_path / "a.cameramodel"), "--model1", str(tmp_path / "b.cameramodel"),
        "--pair", str(tmp_path / "l.png"), str(tmp_path / "r.png"), "--num-disparities", "24",
        "--camera-height-m", "1.2", "--pitch-deg", "5", "--options", '{"misalignment_refinements": 1}', "--json",
    ])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["rig"]["rectified_input"] is False
    assert abs(doc["rig"]["baseline_m"] - 0.2) < 1e-6
    assert len(doc["misalignment_field"]["coefficients"]) == 15
    # identical pinhole cameras: rectification ~ identity, so the field is the uniform 0.15 px
    assert abs(doc["misalignment_field"]["rms_px"] - 0.15) < 0.04
    assert doc["prewarp"]["ground_plane"]["camera_height_m"] == 1.2
    assert doc["predicted_range_error_m"]["map_depth"] == "ground plane per row"
    for k in ("foreshortening", "misalignment"):
        assert np.isfinite(doc["sensitivity"][k]["std"])


def test_cli_reports_unreadable_image(tmp_path, capsys):
    rc = cli_stereo_errors.main([
        "stereo-errors", "--rectified", "--focal-px", "300", "--baseline-m", "0.1",
        "--pair", str(tmp_path / "missing_l.png"), str(tmp_path / "missing_r.png"), "--json",
    ])
    assert rc == 2
    assert "cannot read image" in capsys.readouterr().err


def test_console_script_prints_the_contract(texture_image, tmp_path):
    """`calsvc stereo-errors ... --json` through the installed console script."""
    import subprocess
    import sys
    from pathlib import Path

    L = texture_image
    h, w = L.shape
    R = np.clip(np.round(warp_remap(L, 6.0, 0.1)), 0, 255).astype(np.uint8)
    m0, m1 = _models(w, h)
    m0.write(str(tmp_path / "a.cameramodel"))
    m1.write(str(tmp_path / "b.cameramodel"))
    cv2.imwrite(str(tmp_path / "l.png"), L)
    cv2.imwrite(str(tmp_path / "r.png"), R)
    calsvc = Path(sys.executable).parent / "calsvc"
    out = subprocess.run([str(calsvc), "stereo-errors", "--model0", str(tmp_path / "a.cameramodel"),
                          "--model1", str(tmp_path / "b.cameramodel"), "--pair", str(tmp_path / "l.png"),
                          str(tmp_path / "r.png"), "--num-disparities", "24", "--json"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    f = doc["misalignment_field"]
    assert len(f["coefficients"]) == 15 and all(np.isfinite(f["coefficients"]))
    assert abs(f["rms_px"] - 0.1) < 0.04
    for k in ("rms_px", "max_abs_px", "residual_rms_px"):
        assert np.isfinite(f[k])
    for k in ("foreshortening", "misalignment"):
        assert set(doc["sensitivity"][k]) >= {"mean", "std"}
    assert isinstance(doc["bias"], dict) and isinstance(doc["predicted_disparity_error_px"], dict)
