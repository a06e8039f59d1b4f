"""Hostile job options are 422 at submit and no job is queued
(docs/hardening.md): lens models whose state is larger than the views can
determine or whose spline grid / field of view is absurd (these crashed
mrcal natively before), non-finite numbers anywhere, out-of-range seeds,
inverted ranges, unknown gates, and a re-run that claims another station.
The configs are the hostile-input corpus of this file."""
from __future__ import annotations

import json
import subprocess

import pytest

from calib.config import CalibrationConfig, check_degrees_of_freedom
from calib.errors import ConfigError
from tests.hardening.conftest import (
    BOARD,
    CALSVC,
    Server,
    assert_error_shape,
    image_files,
    left_images,
    submit,
    wait_done,
)

SPLINED = "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx={nx}_Ny={ny}_fov_x_deg={fov}"

# (case, config text with the board filled in, fragment of the message)
HOSTILE_CONFIGS = [
    ("spline_1000", {"lensmodel": SPLINED.format(nx=1000, ny=1000, fov=100)}, "knot grid"),
    ("spline_100", {"lensmodel": SPLINED.format(nx=100, ny=100, fov=100)}, "knot grid"),
    ("spline_dof", {"lensmodel": SPLINED.format(nx=40, ny=40, fov=100)}, "unknowns"),
    ("spline_fov", {"lensmodel": SPLINED.format(nx=16, ny=12, fov=2000)}, "fov_x_deg"),
    ("spline_order", {"lensmodel": "LENSMODEL_SPLINED_STEREOGRAPHIC_order=1_Nx=16_Ny=12_fov_x_deg=100"}, "order"),
    ("sigma_nan", '{"sigma_px": NaN}', "finite"),
    ("sigma_inf", '{"sigma_px": Infinity}', "finite"),
    ("sigma_1e309", '{"sigma_px": 1e309}', "finite"),
    ("gate_nan", '{"gates": {"mpe_px": NaN}}', "finite"),
    ("distance_neg_inf", '{"working_distance_m": -Infinity}', "finite"),
    ("seed_negative", {"subset": {"seed": -1}}, "greater than or equal"),
    ("seed_huge", {"seed": 2**64}, "less than or equal"),
    ("n_min_over_n_max", {"subset": {"n_min": 9, "n_max": 5}}, "n_min"),
    ("unknown_gate", {"gates": {"mpe_pixels": 0.5}}, "unknown quality gate"),
]


def _config_text(cfg) -> str:
    if isinstance(cfg, str):
        return '{"board": "' + BOARD + '", ' + cfg[1:]
    return json.dumps({"board": BOARD, **cfg})


@pytest.mark.parametrize("case,cfg,fragment", HOSTILE_CONFIGS, ids=[c[0] for c in HOSTILE_CONFIGS])
def test_hostile_config_is_422_at_submit(keyed_server: Server, datasets, case: str, cfg, fragment: str) -> None:
    files = image_files(left_images(datasets, 13))
    with keyed_server.client("a") as c:
        before = len(c.get("/api/v1/calibrations", params={"limit": 500}).json()["items"])
        r = c.post("/api/v1/calibrations", data={"config": _config_text(cfg)}, files=files)
        err = assert_error_shape(r, 422, "invalid_config")
        assert fragment in err["message"], err
        assert len(c.get("/api/v1/calibrations", params={"limit": 500}).json()["items"]) == before


def test_hostile_rerun_is_422(keyed_server: Server, datasets) -> None:
    with keyed_server.client("a") as c:
        r = submit(c, image_files(left_images(datasets, 5)), {"board": BOARD, "subset": {"method": "none"}})
        assert r.status_code == 202, r.text
        parent = wait_done(c, r.json()["id"])
        url = f"/api/v1/calibrations/{parent['id']}/rerun"
        for body, fragment in (('{"config": {"sigma_px": NaN}}', "finite"),
                               ('{"config": {"lensmodel": "' + SPLINED.format(nx=1000, ny=1000, fov=100) + '"}}',
                                "knot grid"),
                               ('{"config": {"lensmodel": "' + SPLINED.format(nx=30, ny=30, fov=100) + '"}}',
                                "unknowns"),
                               ('{"config": {"station": "station-B"}}', "station")):
            err = assert_error_shape(c.post(url, content=body, headers={"content-type": "application/json"}),
                                     422, "invalid_config")
            assert fragment in err["message"], (body, err)


def test_cli_refuses_the_absurd_spline_without_crashing(tmp_path, datasets) -> None:
    imgs = [str(p) for p in left_images(datasets, 13)]
    r = subprocess.run([str(CALSVC), "calibrate", "--board", BOARD, "--lensmodel",
                        SPLINED.format(nx=1000, ny=1000, fov=100), "--json", *imgs],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode not in (0, -11) and r.returncode > 0, (r.returncode, r.stderr[-2000:])
    assert "knot grid" in r.stderr, r.stderr[-2000:]


def test_degrees_of_freedom_bound() -> None:
    cfg = CalibrationConfig(board=BOARD, lensmodel=SPLINED.format(nx=16, ny=12, fov=100))  # 388 intrinsics
    check_degrees_of_freedom(cfg, 13)  # 13 x 54 x 2 = 1404 residuals > 388 + 78
    with pytest.raises(ConfigError, match="unknowns"):
        check_degrees_of_freedom(cfg, 13, corners_per_view=15)  # 390 residuals < 466 unknowns


def test_duplicate_file_names_are_422(keyed_server: Server, datasets) -> None:
    imgs = left_images(datasets, 4)
    files = image_files(imgs) + [("images", (imgs[0].name, imgs[1].read_bytes(), "image/jpeg"))]
    with keyed_server.client("a") as c:
        err = assert_error_shape(submit(c, files), 422, "duplicate_names")
    assert err["detail"]["names"] == [imgs[0].name]
