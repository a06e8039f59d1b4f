"""The job stores the report's figures (report.inputs) and the report is
rendered from them on the first request: the page rendered from the
unpacked figures must be the page rendered from the live PipelineResult
(real mono and stereo calibrations of opencv_samples_stereo_9x6)."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

BOARD = "chessboard:9x6:0.025"
_VOLATILE = (re.compile(r"generated [0-9: -]+UTC"), re.compile(r"Rendered in [0-9.]+ s"))


def _stable(html: str) -> str:
    for pat in _VOLATILE:
        html = pat.sub("", html)
    return html


def _roundtrip_equal(result, images) -> None:
    from report.inputs import pack_report_inputs, unpack_report_inputs
    from report.render import render_report

    packed = pack_report_inputs(result)
    back = unpack_report_inputs(packed)
    assert back.document == result.document
    for a, b in zip(back.cameras, result.cameras, strict=True):
        np.testing.assert_array_equal(a.intrinsics, b.intrinsics)
        assert a.residuals.keys() == b.residuals.keys()
        assert a.model.intrinsics()[0] == b.model.intrinsics()[0]
        np.testing.assert_allclose(a.model.intrinsics()[1], b.model.intrinsics()[1], rtol=0, atol=1e-9)
    assert _stable(render_report(back, images)) == _stable(render_report(result, images))


def test_mono_report_from_packed_figures_is_the_same_page(mono_result) -> None:
    _roundtrip_equal(*mono_result)


def test_stereo_report_from_packed_figures_is_the_same_page(datasets: Path) -> None:
    from calib.config import CalibrationConfig
    from calib.pipeline import run_pipeline
    from calib.types import ImageInput

    d = datasets / "opencv_samples_stereo_9x6"
    cams = [[ImageInput(p.name, p.read_bytes()) for p in sorted(d.glob(f"{side}*.jpg"))[:8]]
            for side in ("left", "right")]
    result = run_pipeline(CalibrationConfig(board=BOARD, mode="stereo", subset={"method": "none"}), cams)
    assert "rectified_models" in result.extras
    images = {(c, i.name): i.data for c, cam in enumerate(cams) for i in cam}
    _roundtrip_equal(result, images)


def test_unpacking_refuses_another_format(mono_result) -> None:
    import io
    import json

    from report.inputs import pack_report_inputs, unpack_report_inputs

    with np.load(io.BytesIO(pack_report_inputs(mono_result[0]))) as z:
        members = {k: z[k] for k in z.files}
    tree = json.loads(members["tree"].tobytes())
    tree["format"] = 999
    members["tree"] = np.frombuffer(json.dumps(tree).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **members)
    with pytest.raises(ValueError, match="format 999"):
        unpack_report_inputs(buf.getvalue())
