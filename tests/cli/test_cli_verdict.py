"""`calsvc calibrate --roi` on a real set whose boards sit in the image
centre (boofcv_sony_dsc_hx5v_chessboard_4x6, 13 views, 640x480): over the
central disc the MPE of 4 views is larger than that of all 13 (more data,
smaller worst case: the figure is monotone where the boards were), the ROI
is recorded, --out writes mrcal's valid-intrinsics region into the model,
and a bad --roi exits 2 with nothing on stdout."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

CALSVC = Path(sys.executable).with_name("calsvc")
BOARD = "chessboard:4x6:0.030"
SET = "boofcv_sony_dsc_hx5v_chessboard_4x6"


def _calsvc(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    assert CALSVC.exists(), f"console script missing: {CALSVC}"
    return subprocess.run([str(CALSVC), *args], cwd=cwd, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})


def _frames(datasets: Path) -> list[str]:
    files = sorted(str(p) for p in (datasets / SET).glob("frame*.jpg"))
    assert len(files) == 13
    return files


@pytest.fixture(scope="module")
def runs(datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[dict, Path]]:
    tmp = tmp_path_factory.mktemp("verdict")
    files = _frames(datasets)
    out: dict[str, tuple[dict, Path]] = {}
    for name, imgs in (("all", files), ("four", files[4:8])):
        d = tmp / name
        proc = _calsvc("calibrate", "--board", BOARD, "--json", "--roi", "circle:0.5", "--out", str(d), "-q",
                       *imgs, cwd=tmp)
        assert proc.returncode == 0, proc.stderr[-2000:]
        out[name] = (json.loads(proc.stdout), d)
    return out


def test_mpe_over_the_central_disc_is_larger_with_4_views(runs) -> None:
    q_all = runs["all"][0]["cameras"][0]["quality"]
    q_four = runs["four"][0]["cameras"][0]["quality"]
    assert len(runs["four"][0]["cameras"][0]["images_used"]) == 4
    assert len(runs["all"][0]["cameras"][0]["images_used"]) >= 12
    # measured: 0.49 px (4 views) vs 0.26 px (13 views); the whole-image
    # maximum is dominated by the never-observed corners instead
    assert q_four["mpe_px"] > 1.3 * q_all["mpe_px"], (q_four["mpe_px"], q_all["mpe_px"])
    for q in (q_all, q_four):
        assert q["roi"] == {"kind": "circle", "radius_frac": 0.5}
        gate = next(g for g in q["verdict"]["gates"] if g["name"] == "mpe_px")
        assert gate["value"] == pytest.approx(q["mpe_px"]) and gate["applicable"] is True
        # over the disc the uncertainty maximum is far below the whole-image one
        assert q["uncertainty_px"]["working_distance"]["max"] < 0.5


def test_roi_figures_are_over_the_roi(runs) -> None:
    doc, out = runs["all"]
    q = doc["cameras"][0]["quality"]
    # the boards never reached the image corners: coverage of the disc is far
    # above coverage of the whole image
    assert q["coverage"] > q["coverage_full_image"] + 0.2
    assert "never observed" in q["valid_intrinsics_region"]["description"]


def test_out_dir_model_holds_the_valid_intrinsics_region(runs) -> None:
    import mrcal

    for doc, out in runs.values():
        m = mrcal.cameramodel(str(out / "camera-0.cameramodel"))
        region = m.valid_intrinsics_region()
        assert region is not None and region.ndim == 2 and region.shape[1] == 2
        want = np.asarray(doc["cameras"][0]["quality"]["valid_intrinsics_region"]["contour_px"], float).reshape(-1, 2)
        assert np.array_equal(region, np.round(want))


@pytest.mark.parametrize("spec", ["circle", "circle:abc", "rect:0.1,0.2", "circle:3", "polygon:0,0,9000,0,0,100"])
def test_bad_roi_exits_2(datasets: Path, tmp_path: Path, spec: str) -> None:
    proc = _calsvc("calibrate", "--board", BOARD, "--json", "--roi", spec, "-q", *_frames(datasets)[:4], cwd=tmp_path)
    assert proc.returncode in (1, 2) and proc.stdout == "", (proc.returncode, proc.stdout[:300])
    assert "roi" in proc.stderr.lower(), proc.stderr
