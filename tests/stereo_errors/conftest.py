"""Fixtures: a real, textured image (wood grain + ChArUco board) cropped small
so the stereo-error tests stay fast."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

IMAGE = "opencv_charuco_tutorial_5x7/img_00.jpg"


@pytest.fixture(scope="session")
def texture_image(datasets: Path) -> np.ndarray:
    """uint8 (240, 320): the lower-right quarter of img_00 (wood grain and board)."""
    img = cv2.imread(str(datasets / IMAGE), cv2.IMREAD_GRAYSCALE)
    assert img is not None, f"cannot read {IMAGE}"
    return np.ascontiguousarray(img[240:480, 320:640])
