"""The pipeline runs subset search and quality assessment and puts their
contract keys into the result document (docs/result_schema.md)."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from calib.config import CalibrationConfig, SubsetConfig
from calib.detect import detect_images
from calib.pipeline import run_pipeline_from_observations
from calib.types import ImageInput

BOARD = "chessboard:9x6:0.025"


@pytest.fixture(scope="module")
def left_obs(datasets: Path):
    paths = sorted((datasets / "opencv_samples_stereo_9x6").glob("left*.jpg"))
    imgs = [ImageInput(p.name, p.read_bytes()) for p in paths]
    return detect_images(imgs, CalibrationConfig(board=BOARD).board_spec)


def _assert_quality_contract(q: dict) -> None:
    for k in ("mpe_px", "chi2", "reduced_chi2", "p_value", "sigma_px"):
        assert isinstance(q[k], float) and math.isfinite(q[k]), k
    assert isinstance(q["nu"], int) and q["nu"] > 0
    assert q["sigma_source"] in ("config", "estimated")
    for where in ("working_distance", "infinity"):
        u = q["uncertainty_px"][where]
        assert 0 < u["median"] <= u["p95"] <= u["max"]
    assert isinstance(q["verdict"]["pass"], bool)
    assert {g["name"] for g in q["verdict"]["gates"]} >= {"mpe_px"}
    assert q["verdict"]["pass"] == all(g["pass"] for g in q["verdict"]["gates"] if g["applicable"])


def test_mono_document_has_quality_and_subset(left_obs) -> None:
    cfg = CalibrationConfig(board=BOARD, sigma_px=0.2, gates={"mpe_px": 100.0},
                            subset=SubsetConfig(method="mcm+det", r=20, seed=3))
    res = run_pipeline_from_observations(cfg, [left_obs])
    cam = res.document["cameras"][0]
    q = cam["quality"]
    _assert_quality_contract(q)
    assert q["sigma_source"] == "config" and q["sigma_px"] == 0.2
    # chi2 with a configured sigma: sum(r^2)/sigma^2 over the inlier residual components
    assert q["reduced_chi2"] == pytest.approx((cam["rms_px"] / 0.2) ** 2 / 2, rel=0.1)
    s = res.document["subset"]
    assert s["method"] == "mcm+det" and s["evaluations"] > 20
    assert set(s["chosen"]) == set(cam["images_used"])
    assert s["e_chosen_px"] <= s["e_all_px"] * 1.01
    assert res.extras["subset_trace"] and "prediction_surface" in res.extras


def test_subset_none_uses_every_view(left_obs) -> None:
    res = run_pipeline_from_observations(CalibrationConfig(board=BOARD, subset=SubsetConfig(method="none")), [left_obs])
    assert "subset" not in res.document
    assert len(res.document["cameras"][0]["images_used"]) == sum(v.usable for v in left_obs)


def test_subset_search_is_on_by_default() -> None:
    assert CalibrationConfig(board=BOARD).subset.method == "mcm+det"


SPLINED = "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=8_Ny=6_fov_x_deg=80"


def test_subset_search_on_a_splined_model(left_obs) -> None:
    """A splined model has no closed-form start: the search is seeded with the full
    solve (it used to fail with "cold start ... needs a seed solution")."""
    cfg = CalibrationConfig(board=BOARD, lensmodel=SPLINED, subset=SubsetConfig(method="mcm+det", r=20, seed=3))
    res = run_pipeline_from_observations(cfg, [left_obs])
    cam = res.document["cameras"][0]
    s = res.document["subset"]
    assert cam["lensmodel"] == SPLINED and "no cold start" in s["seeded_from"]
    assert set(s["chosen"]) == set(cam["images_used"]) and len(s["chosen"]) >= 3
    assert s["e_chosen_px"] <= s["e_all_px"] * 1.01
    # the same images solve to about the OpenCV8 fit on this 640x480 set (0.15-0.2 px)
    assert 0.05 < cam["rms_px"] < 0.3
