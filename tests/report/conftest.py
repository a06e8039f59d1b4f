"""Fixtures for the report tests: one real mono calibration (the left views
of opencv_samples_stereo_9x6 through calib.pipeline.run_pipeline), shared
by the session."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.append(str(HERE))  # chromium_cdp helper

BOARD = "chessboard:9x6:0.025"


@pytest.fixture(scope="session")
def left_views(datasets: Path) -> list[Path]:
    files = sorted((datasets / "opencv_samples_stereo_9x6").glob("left*.jpg"))
    assert len(files) == 13
    return files


@pytest.fixture(scope="session")
def mono_result(left_views: list[Path]):
    """(PipelineResult, images dict keyed (0, name)) of the real pipeline."""
    from calib.config import CalibrationConfig
    from calib.pipeline import run_pipeline
    from calib.types import ImageInput

    inputs = [ImageInput(f.name, f.read_bytes()) for f in left_views]
    result = run_pipeline(CalibrationConfig(board=BOARD), [inputs])
    return result, {(0, i.name): i.data for i in inputs}


@pytest.fixture(scope="session")
def mono_report_html(mono_result) -> str:
    from report.render import render_report

    return render_report(*mono_result)


ZOOMED = ("left01.jpg", "left04.jpg")


@pytest.fixture(scope="session")
def foreign_result(left_views: list[Path]):
    """The foreign-views case through the real pipeline, OpenCV backend: the 13 left
    views with left01 and left04 replaced by copies zoomed 1.3x about
    (224, 192) px (what another camera's focal length and principal point
    look like), saved as zoom01.png / zoom04.png. Returns (PipelineResult,
    images dict keyed (0, name), the zoomed names)."""
    import cv2

    from calib.config import CalibrationConfig
    from calib.pipeline import run_pipeline
    from calib.testing.inject import zoomed
    from calib.types import ImageInput

    inputs, foreign = [], []
    for f in left_views:
        if f.name in ZOOMED:
            z = zoomed(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE), 1.3, (224.0, 192.0))
            name = f.name.replace("left", "zoom").replace(".jpg", ".png")
            inputs.append(ImageInput(name, cv2.imencode(".png", z)[1].tobytes()))
            foreign.append(name)
        else:
            inputs.append(ImageInput(f.name, f.read_bytes()))
    result = run_pipeline(CalibrationConfig(board=BOARD, backend="opencv"), [inputs])
    return result, {(0, i.name): i.data for i in inputs}, foreign
