"""Each bad input gets a clear answer in the single error shape, and
nothing already stored is touched."""
from __future__ import annotations

import hashlib
import struct
import zlib
from pathlib import Path

import cv2
import pytest

from store.db import connect_data_dir
from tests.service.conftest import (
    BOARD,
    MAX_FILE,
    MAX_FILES,
    MAX_UPLOAD,
    Server,
    assert_error_shape,
    image_files,
    left_images,
    submit,
    wait_done,
)


def _counts(server: Server) -> dict[str, int]:
    conn = connect_data_dir(server.data_dir)
    try:
        return {t: conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]
                for t in ("jobs", "job_inputs", "results", "result_models", "blobs")}
    finally:
        conn.close()


@pytest.fixture(scope="module")
def previous_job(server: Server, datasets: Path) -> dict:
    """A finished job whose stored data must survive every bad request."""
    with server.client() as c:
        r = submit(c, image_files(left_images(datasets, 4)), {"board": BOARD, "station": "prev"})
        job = wait_done(c, r.json()["id"])
        assert job["status"] == "succeeded", job
        model = c.get(f"/api/v1/calibrations/{job['id']}/model/0").content
    return {"job": job, "model_sha": hashlib.sha256(model).hexdigest()}


def _assert_untouched(server: Server, previous_job: dict) -> None:
    with server.client() as c:
        job = c.get(f"/api/v1/calibrations/{previous_job['job']['id']}").json()
        model = c.get(f"/api/v1/calibrations/{job['id']}/model/0").content
    assert job == previous_job["job"]
    assert hashlib.sha256(model).hexdigest() == previous_job["model_sha"]


def _bad_request(server: Server, previous_job: dict, files, config=None, status=422, code=None) -> dict:
    before = _counts(server)
    with server.client() as c:
        err = assert_error_shape(submit(c, files, config), status, code)
    assert _counts(server) == before  # no job, no inputs, no rows of any kind
    _assert_untouched(server, previous_job)
    return err


def test_non_image(server: Server, previous_job: dict, datasets: Path) -> None:
    files = image_files(left_images(datasets, 3)) + [("images", ("notes.jpg", b"just some text\n", "image/jpeg"))]
    err = _bad_request(server, previous_job, files, code="invalid_image")
    assert "notes.jpg" in err["message"] and err["detail"]["image"] == "notes.jpg"


def test_corrupt_jpeg(server: Server, previous_job: dict, datasets: Path) -> None:
    data = left_images(datasets, 1)[0].read_bytes()
    files = image_files(left_images(datasets, 3)) + [("images", ("cut.jpg", data[: len(data) // 2], "image/jpeg"))]
    err = _bad_request(server, previous_job, files, code="invalid_image")
    assert "cut.jpg" in err["message"]


def _png_header_only(width: int, height: int) -> bytes:
    """A PNG that declares width x height but holds almost no data."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64))
            + chunk(b"IEND", b""))


@pytest.mark.parametrize("side", [12_000, 30_000])  # over our 100 Mpixel limit; over Pillow's bomb guard
def test_declared_huge_png_refused_before_decoding(server: Server, previous_job: dict, datasets: Path,
                                                   side: int) -> None:
    files = image_files(left_images(datasets, 3)) + [("images", ("bomb.png", _png_header_only(side, side), "image/png"))]
    err = _bad_request(server, previous_job, files, code="invalid_image")
    assert "bomb.png" in err["message"] and "too large" in err["message"]


def test_mixed_sizes(server: Server, previous_job: dict, datasets: Path) -> None:
    img = cv2.imread(str(left_images(datasets, 1)[0]))
    ok, small = cv2.imencode(".png", cv2.resize(img, (320, 240)))
    files = image_files(left_images(datasets, 3)) + [("images", ("small.png", small.tobytes(), "image/png"))]
    err = _bad_request(server, previous_job, files, code="mixed_image_sizes")
    assert err["detail"]["sizes"]["320x240"] == ["small.png"] and len(err["detail"]["sizes"]["640x480"]) == 3


def test_unknown_board(server: Server, previous_job: dict, datasets: Path) -> None:
    err = _bad_request(server, previous_job, image_files(left_images(datasets, 3)),
                       {"board": "hexagon:9x6:0.025"}, code="invalid_config")
    assert "board" in err["message"]


def test_bad_config_json(server: Server, previous_job: dict, datasets: Path) -> None:
    before = _counts(server)
    with server.client() as c:
        r = c.post("/api/v1/calibrations", data={"config": "{not json"}, files=image_files(left_images(datasets, 1)))
    assert_error_shape(r, 422, "invalid_config")
    assert _counts(server) == before


def test_no_images(server: Server, previous_job: dict) -> None:
    with server.client() as c:
        r = c.post("/api/v1/calibrations", data={"config": f'{{"board": "{BOARD}"}}'},
                   files=[("other", ("x.bin", b"x", "application/octet-stream"))])
    assert_error_shape(r, 422, "invalid_request")


def test_too_few_views_fails_the_job(server: Server, previous_job: dict, datasets: Path) -> None:
    with server.client() as c:
        r = submit(c, image_files(left_images(datasets, 2)))
        assert r.status_code == 202
        job = wait_done(c, r.json()["id"])
        assert job["status"] == "failed" and job["result"] is None
        assert job["error"]["code"] == "too_few_views"
        assert "Traceback" not in job["error"]["message"] and "3" in job["error"]["message"]
        assert_error_shape(c.get(f"/api/v1/calibrations/{job['id']}/model/0"), 409, "not_ready")
        assert_error_shape(c.get(f"/reports/{job['id']}"), 404, "report_unavailable")
    _assert_untouched(server, previous_job)


def test_over_size_limit_413(server: Server, previous_job: dict) -> None:
    big = b"\xff\xd8\xff" + bytes(MAX_UPLOAD)  # just over the limit
    err = _bad_request(server, previous_job, [("images", ("big.jpg", big, "image/jpeg"))], status=413,
                       code="payload_too_large")
    assert err["detail"]["max_upload_bytes"] == MAX_UPLOAD
    leftovers = list((server.data_dir / "tmp" / "uploads").glob("*"))
    assert leftovers == []  # the partial upload's temp files are gone


def test_per_file_limit_and_file_count(server: Server, previous_job: dict) -> None:
    err = _bad_request(server, previous_job, [("images", ("huge.jpg", b"\xff\xd8\xff" + bytes(MAX_FILE), "image/jpeg"))],
                       status=413, code="file_too_large")
    assert err["detail"]["file"] == "huge.jpg"
    many = [("images", (f"{i}.jpg", b"x", "image/jpeg")) for i in range(MAX_FILES + 1)]
    _bad_request(server, previous_job, many, status=413, code="too_many_files")


def test_over_size_limit_chunked_413(server: Server, previous_job: dict) -> None:
    """Without a Content-Length the limit is enforced while streaming."""
    head = (b"--b\r\nContent-Disposition: form-data; name=\"config\"\r\n\r\n{\"board\": \"" + BOARD.encode()
            + b"\"}\r\n")
    part = b"--b\r\nContent-Disposition: form-data; name=\"images\"; filename=\"a%d.jpg\"\r\n\r\n"
    per_file_mb = MAX_FILE // (1 << 20) - 2  # each file under the per-file limit, all together over the total

    def gen():
        yield head
        for i in range(MAX_UPLOAD // (per_file_mb << 20) + 1):
            yield part % i
            for _ in range(per_file_mb):
                yield bytes(1 << 20)
            yield b"\r\n"
        yield b"--b--\r\n"

    before = _counts(server)
    with server.client() as c:
        r = c.post("/api/v1/calibrations", content=gen(),
                   headers={"content-type": "multipart/form-data; boundary=b"})
    assert_error_shape(r, 413, "payload_too_large")
    assert _counts(server) == before
    _assert_untouched(server, previous_job)


def test_unknown_id_404(server: Server) -> None:
    with server.client() as c:
        for path in ("/api/v1/calibrations/deadbeef", "/api/v1/calibrations/deadbeef/model/0", "/reports/deadbeef"):
            assert_error_shape(c.get(path), 404, "not_found")
