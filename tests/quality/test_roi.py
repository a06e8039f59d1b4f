"""ROI masks (calib.quality.roi) and the config's validation of roi / gates."""
from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from calib.config import CalibrationConfig
from calib.errors import ConfigError
from calib.quality.roi import check_roi_fits, parse_roi_spelling, roi_mask

BOARD = "chessboard:4x6:0.030"
SIZE = (640, 480)


def _grid(w: int = 640, h: int = 480) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    return np.stack([gx, gy], axis=-1)


def test_full_covers_everything() -> None:
    assert roi_mask({"kind": "full"}, SIZE, _grid()).all()
    assert roi_mask(None, SIZE, _grid()).all()


def test_circle_area_matches_its_radius() -> None:
    m = roi_mask({"kind": "circle", "radius_frac": 0.5}, SIZE, _grid())
    r = 0.5 * np.hypot(*SIZE) / 2  # 200 px
    assert m.sum() == pytest.approx(np.pi * r * r, rel=0.01)
    assert m[239, 319] and m[240, 320]  # the centre
    assert not m[0, 0] and not m[479, 639]  # the corners
    # radius 1 reaches the corners (the half-diagonal)
    assert roi_mask({"kind": "circle", "radius_frac": 1.0}, SIZE, _grid()).mean() > 0.999


def test_rect_and_polygon_pixel_counts() -> None:
    m = roi_mask({"kind": "rect", "xywh_frac": [0.25, 0.25, 0.5, 0.5]}, SIZE, _grid())
    assert m.sum() == pytest.approx(0.25 * 640 * 480, rel=0.01)
    assert not m[:100].any() and m[200:280, 200:440].all()
    tri = {"kind": "polygon", "points_px": [[0, 0], [639, 0], [0, 479]]}
    m = roi_mask(tri, SIZE, _grid())
    assert m.sum() == pytest.approx(0.5 * 640 * 480, rel=0.01)
    assert m[10, 10] and not m[470, 630]


def test_polygon_outside_the_image_is_refused() -> None:
    roi = {"kind": "polygon", "points_px": [[10, 10], [700, 10], [10, 300]]}
    with pytest.raises(ConfigError, match="outside the 640x480 image"):
        check_roi_fits(roi, SIZE)
    check_roi_fits(roi, (800, 600))  # fits a larger image
    with pytest.raises(ValidationError, match="outside"):
        CalibrationConfig(board=BOARD, roi=roi, imagersize=SIZE)


@pytest.mark.parametrize("roi", [
    {"kind": "circle"},
    {"kind": "circle", "radius_frac": 0},
    {"kind": "circle", "radius_frac": 1.5},
    {"kind": "circle", "radius_frac": "0.5"},
    {"kind": "rect", "xywh_frac": [0.5, 0.5, 0.6, 0.2]},
    {"kind": "rect", "xywh_frac": [0.1, 0.1, 0.5]},
    {"kind": "polygon", "points_px": [[0, 0], [10, 10]]},
    {"kind": "polygon", "points_px": [[0, 0], [10, 10], [20, 20]]},
    {"kind": "ellipse"},
    {"kind": "full", "radius_frac": 0.5},
])
def test_malformed_roi_is_a_validation_error(roi: dict) -> None:
    with pytest.raises(ValidationError):
        CalibrationConfig(board=BOARD, roi=roi)


@pytest.mark.parametrize("gates", [{"mpe_px": "0.5"}, {"mpe_px": True}, {"mpe_px": None},
                                   {"no_such_gate": 1.0}, {"mpe_px": [0.5]}])
def test_wrong_gates_are_validation_errors(gates: dict) -> None:
    with pytest.raises(ValidationError):
        CalibrationConfig(board=BOARD, gates=gates)


def test_config_defaults_and_round_trip() -> None:
    c = CalibrationConfig(board=BOARD)
    # the default ROI is the central disc (README Decisions: chosen from bench/bench_verdict.py)
    assert c.model_dump(mode="json")["roi"] == {"kind": "circle", "radius_frac": 0.5} and c.confidence == 0.95
    c = CalibrationConfig(board=BOARD, roi={"kind": "circle", "radius_frac": 0.5}, gates={"mpe_px": 1},
                          sigma_px=0.3, working_distance_m=1.2, confidence=0.99)
    again = CalibrationConfig.model_validate_json(c.model_dump_json())
    assert again == c and again.gates == {"mpe_px": 1.0}


@pytest.mark.parametrize("text, want", [
    ("full", {"kind": "full"}),
    ("circle:0.5", {"kind": "circle", "radius_frac": 0.5}),
    ("rect:0.1,0.2,0.5,0.6", {"kind": "rect", "xywh_frac": [0.1, 0.2, 0.5, 0.6]}),
    ("polygon:0,0,100,0,0,100", {"kind": "polygon", "points_px": [[0, 0], [100, 0], [0, 100]]}),
])
def test_cli_spelling(text: str, want: dict) -> None:
    assert parse_roi_spelling(text) == want


@pytest.mark.parametrize("text", ["circle", "circle:a", "rect:0.1,0.2", "polygon:1,2,3,4", "blob:1"])
def test_cli_spelling_errors(text: str) -> None:
    with pytest.raises(ConfigError):
        parse_roi_spelling(text)
