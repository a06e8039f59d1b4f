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
