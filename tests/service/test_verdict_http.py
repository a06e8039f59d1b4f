"""The verdict's config over HTTP (docs/verdict.md): a bad ROI or gate is a
422 in the one error shape with nothing stored; a good one is used, recorded
in the result and the downloaded .cameramodel carries mrcal's
valid-intrinsics region."""
from __future__ import annotations

import io
from pathlib import Path

import pytest

from store.db import connect_data_dir
from tests.service.conftest import BOARD, Server, assert_error_shape, image_files, left_images, submit, wait_done


def _counts(server: Server) -> dict[str, int]:
    conn = connect_data_dir(server.data_dir)
    try:
        return {t: conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]
                for t in ("jobs", "job_inputs", "results", "result_models", "blobs")}
    finally:
        conn.close()


@pytest.mark.parametrize("extra, needle", [
    ({"roi": {"kind": "circle"}}, "radius_frac"),
    ({"roi": {"kind": "circle", "radius_frac": 2.0}}, "radius_frac"),
    ({"roi": {"kind": "blob"}}, "roi"),
    ({"roi": {"kind": "rect", "xywh_frac": [0.5, 0.5, 0.8, 0.2]}}, "outside the image"),
    ({"roi": "circle:0.5"}, "roi"),
    ({"roi": {"kind": "polygon", "points_px": [[10, 10], [900, 10], [10, 300]]}}, "outside the 640x480 image"),
    ({"gates": {"mpe_px": "0.5"}}, "gates.mpe_px"),
    ({"gates": {"mpe_px": True}}, "gates.mpe_px"),
    ({"gates": {"no_such_gate": 1.0}}, "no_such_gate"),
    ({"sigma_px": "0.2"}, "sigma_px"),
    ({"confidence": 1.5}, "confidence"),
])
def test_bad_verdict_config_is_422_and_stores_nothing(server: Server, datasets: Path, extra: dict,
                                                      needle: str) -> None:
    before = _counts(server)
    with server.client() as c:
        err = assert_error_shape(submit(c, image_files(left_images(datasets, 3)), {"board": BOARD, **extra}),
                                 422, "invalid_config")
    assert needle in err["message"] or needle in str(err["detail"]), err
    assert _counts(server) == before  # no job, no inputs, no blobs


def test_rerun_with_a_polygon_outside_the_parent_images_is_422(server: Server, datasets: Path) -> None:
    with server.client() as c:
        r = submit(c, image_files(left_images(datasets, 4)), {"board": BOARD, "subset": {"method": "none"}})
        parent = wait_done(c, r.json()["id"])
        assert parent["status"] == "succeeded", parent
        before = _counts(server)
        bad = {"roi": {"kind": "polygon", "points_px": [[10, 10], [630, 10], [10, 490]]}}  # 640x480 images
        err = assert_error_shape(c.post(f"/api/v1/calibrations/{parent['id']}/rerun", json={"config": bad}),
                                 422, "invalid_config")
        assert "outside the 640x480 image" in err["message"]
        assert _counts(server) == before
        ok = {"roi": {"kind": "polygon", "points_px": [[10, 10], [630, 10], [10, 470]]}}
        r = c.post(f"/api/v1/calibrations/{parent['id']}/rerun", json={"config": ok})
        assert r.status_code == 202, r.text


def test_roi_used_recorded_and_region_in_the_downloaded_model(server: Server, datasets: Path) -> None:
    import mrcal

    roi = {"kind": "circle", "radius_frac": 0.6}
    cfg = {"board": BOARD, "roi": roi, "gates": {"mpe_px": 1.0, "alpha": 0.05, "valid_roi_fraction": 0.5}}
    with server.client() as c:
        r = submit(c, image_files(left_images(datasets)), cfg)
        assert r.status_code == 202, r.text
        job = wait_done(c, r.json()["id"])
        assert job["status"] == "succeeded", job
        text = c.get(f"/api/v1/calibrations/{job['id']}/model/0").text
        html = c.get(f"/reports/{job['id']}").text
    q = job["result"]["cameras"][0]["quality"]
    assert q["roi"] == roi and job["result"]["config"]["roi"] == roi
    rows = {g["name"]: g for g in q["verdict"]["gates"]}
    assert all({"name", "value", "threshold", "pass", "applicable"} <= set(g) for g in rows.values())
    assert rows["alpha"]["applicable"] is False and rows["alpha"]["pass"] is None  # no sigma_px
    assert rows["mpe_px"]["value"] == pytest.approx(q["mpe_px"])
    region = mrcal.cameramodel(io.StringIO(text)).valid_intrinsics_region()
    assert region is not None and region.ndim == 2 and region.shape[1] == 2
    assert region.tolist() == [[int(round(v)) for v in p] for p in q["valid_intrinsics_region"]["contour_px"]]
    frac = q["valid_intrinsics_region"]["valid_roi_fraction"]
    assert 0.0 <= frac <= 1.0 and rows["valid_roi_fraction"]["value"] == pytest.approx(frac)
    assert q["valid_intrinsics_region"]["description"] in html.replace("&#39;", "'")
