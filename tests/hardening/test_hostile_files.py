"""A corpus of hostile files, generated here, each answered with a clear 4xx
naming the file or (for a valid image without a board) a clear per-image
rejection in the result; plus the body / file / count limits (413) and file
names that try to be paths. The rest of the hostile-input corpus: configs
in test_config_hostile.py, wrong board strings and board-less images in
test_no_board.py, slow headers, empty file names and uploads cut by a
shutdown in test_connections.py."""
from __future__ import annotations

import io
import struct
import zlib

import cv2
import numpy as np
import pytest
from PIL import Image

from store.db import connect_data_dir
from tests.hardening.conftest import (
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


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def huge_declared_png(w: int = 100_000, h: int = 100_000) -> bytes:
    """A valid-looking PNG of a few hundred bytes whose header declares w x h
    pixels (10 Gpixel): a decompression bomb if decoded blindly."""
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    idat = zlib.compress(b"\x00" * 1000)
    return b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr) + _png_chunk(b"IDAT", idat) + _png_chunk(b"IEND", b"")


def deep_rgba_bomb(side: int = 9000) -> bytes:
    """A real, complete 16-bit RGBA PNG of side x side pixels (all zero):
    ~630 KB on disk, ~648 MB once decoded (8 bytes per pixel)."""
    ihdr = struct.pack(">IIBBBBB", side, side, 16, 6, 0, 0, 0)
    z = zlib.compressobj(9)
    row = b"\x00" * (1 + side * 8)
    idat = b"".join(z.compress(row) for _ in range(side)) + z.flush()
    return b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr) + _png_chunk(b"IDAT", idat) + _png_chunk(b"IEND", b"")


def tiff16() -> bytes:
    img = (np.arange(480 * 640, dtype=np.uint32).reshape(480, 640) % 65536).astype(np.uint16)
    ok, enc = cv2.imencode(".tiff", img)
    assert ok
    return enc.tobytes()


def png_of(arr: np.ndarray) -> bytes:
    ok, enc = cv2.imencode(".png", arr)
    assert ok
    return enc.tobytes()


_BOMB: list[bytes] = []


def _deep_bomb() -> bytes:
    if not _BOMB:
        _BOMB.append(deep_rgba_bomb())
    return _BOMB[0]


def _rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024


@pytest.fixture(scope="module")
def corpus(datasets) -> dict[str, tuple[str, bytes, str]]:
    """case -> (file name, bytes, expected message fragment)."""
    jpg = left_images(datasets, 1)[0].read_bytes()
    gray = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_GRAYSCALE)
    png = png_of(gray)
    return {
        "truncated_jpeg": ("trunc.jpg", jpg[: len(jpg) // 2], "truncated"),
        "truncated_png": ("trunc.png", png[: len(png) * 2 // 3], "corrupt"),
        "huge_declared_png": ("bomb.png", huge_declared_png(), "too large"),
        "deep_rgba_bomb": ("deep-bomb.png", _deep_bomb(), "16-bit"),
        "over_pixel_budget": ("budget.png", huge_declared_png(11_000, 10_000), "too large"),
        "zero_byte": ("empty.jpg", b"", "empty"),
        "text_as_jpg": ("notes.jpg", b"this is not an image\n" * 20, "not an image"),
        "tiff_16bit": ("deep.tiff", tiff16(), "16-bit"),
        "tiny_png": ("tiny.png", png_of(np.zeros((8, 8), np.uint8)), "small"),
        "garbage_after_magic": ("magic.png", b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 8, "corrupt"),
    }


CASES = ["truncated_jpeg", "truncated_png", "huge_declared_png", "deep_rgba_bomb", "over_pixel_budget",
          "zero_byte", "text_as_jpg", "tiff_16bit",
         "tiny_png", "garbage_after_magic"]


@pytest.mark.parametrize("case", CASES)
def test_hostile_file_is_a_clear_422(keyed_server: Server, datasets, corpus, case: str) -> None:
    name, data, fragment = corpus[case]
    files = image_files(left_images(datasets, 3)) + [("images", (name, data, "application/octet-stream"))]
    with keyed_server.client("a") as c:
        before = c.get("/api/v1/calibrations", params={"limit": 500}).json()["items"]
        err = assert_error_shape(submit(c, files), 422, "invalid_image")
        assert err["detail"]["image"] == name and name in err["message"], err
        assert fragment in err["message"].lower(), err
        after = c.get("/api/v1/calibrations", params={"limit": 500}).json()["items"]
    assert len(after) == len(before)  # nothing became a job


def test_mixed_sizes_named_per_size(keyed_server: Server, datasets) -> None:
    small = cv2.resize(cv2.imread(str(left_images(datasets, 1)[0]), cv2.IMREAD_GRAYSCALE), (320, 240))
    files = image_files(left_images(datasets, 3)) + [("images", ("small.png", png_of(small), "image/png"))]
    with keyed_server.client("a") as c:
        err = assert_error_shape(submit(c, files), 422, "mixed_image_sizes")
    assert err["detail"]["sizes"]["320x240"] == ["small.png"]
    assert len(err["detail"]["sizes"]["640x480"]) == 3


def test_board_less_image_is_a_per_image_rejection(keyed_server: Server, datasets) -> None:
    blank = png_of(np.full((480, 640), 128, np.uint8))
    files = image_files(left_images(datasets, 5)) + [("images", ("blank.png", blank, "image/png"))]
    with keyed_server.client("a") as c:
        r = submit(c, files)
        assert r.status_code == 202, r.text
        job = wait_done(c, r.json()["id"])
    assert job["status"] == "succeeded", job
    cam = job["result"]["cameras"][0]
    rejected = {x["image"]: x["reason"] for x in cam["images_rejected"]}
    assert set(rejected) == {"blank.png"} and rejected["blank.png"]
    assert len(cam["images_used"]) == 5


def test_file_names_are_never_paths(keyed_server: Server, datasets) -> None:
    jpg = left_images(datasets, 1)[0].read_bytes()
    names = ["../../../../etc/passwd.jpg", "..\\..\\windows\\system32\\x.jpg", "/abs/olute.jpg",
             "ctrl\x07\x1bname.jpg"]
    files = [("images", (n, jpg, "image/jpeg")) for n in names]
    with keyed_server.client("a") as c:
        r = submit(c, files)
        assert r.status_code == 202, r.text
        jid = r.json()["id"]
        c.post(f"/api/v1/calibrations/{jid}/cancel")
    conn = connect_data_dir(keyed_server.data_dir)
    try:
        stored = [row[0] for row in conn.execute("SELECT name FROM job_inputs WHERE job_id = ? ORDER BY idx", (jid,))]
    finally:
        conn.close()
    assert stored[:3] == ["passwd.jpg", "x.jpg", "olute.jpg"]
    assert stored[3].startswith("ctrl") and all(ch.isprintable() for ch in stored[3])
    assert not any(p.name in ("passwd.jpg", "x.jpg", "olute.jpg") for p in keyed_server.data_dir.rglob("*"))


def test_limits_answer_413(keyed_server: Server, datasets) -> None:
    jpg = left_images(datasets, 1)[0].read_bytes()
    with keyed_server.client("a") as c:
        err = assert_error_shape(submit(c, [("images", ("big.jpg", b"\xff" * (MAX_FILE + 1), "image/jpeg"))]),
                                 413, "file_too_large")
        assert err["detail"]["max_file_bytes"] == MAX_FILE
        err = assert_error_shape(submit(c, [("images", (f"{i}.jpg", jpg, "image/jpeg"))
                                            for i in range(MAX_FILES + 1)]), 413, "too_many_files")
        n = MAX_UPLOAD // (MAX_FILE - 1024) + 1
        chunk = b"\x00" * (MAX_FILE - 1024)
        err = assert_error_shape(submit(c, [("images", (f"{i}.jpg", chunk, "image/jpeg")) for i in range(n)]),
                                 413, "payload_too_large")
        assert err["detail"]["max_upload_bytes"] == MAX_UPLOAD
        # the config field itself is bounded and validated
        assert_error_shape(c.post("/api/v1/calibrations", data={"config": "{not json"},
                                  files=image_files(left_images(datasets, 3))), 422, "invalid_config")
        assert_error_shape(c.post("/api/v1/calibrations", content=b"x" * 100,
                                  headers={"content-type": "application/json"}), 415)


def test_pillow_sees_the_bomb_header() -> None:
    # the corpus PNG really declares 10 Gpixel (so the 422 above is the guard, not a parse failure)
    with pytest.raises(Image.DecompressionBombError, match="10000000000 pixels"):
        Image.open(io.BytesIO(huge_declared_png()))


def test_deep_bombs_in_parallel_keep_the_server_flat(keyed_server: Server, datasets) -> None:
    """Four 16-bit 9000x9000 RGBA PNGs at once (each ~648 MB if decoded): all
    422 from the header, and the API process grows by far less than one."""
    from concurrent.futures import ThreadPoolExecutor

    bomb = _deep_bomb()
    assert len(bomb) < 1_000_000
    before = _rss_mib(keyed_server.proc.pid)

    def one(i: int) -> int:
        with keyed_server.client("a") as c:
            return submit(c, image_files(left_images(datasets, 2)) + [
                ("images", (f"bomb{i}.png", bomb, "image/png"))]).status_code

    with ThreadPoolExecutor(4) as ex:
        codes = list(ex.map(one, range(4)))
    assert codes == [422] * 4
    assert _rss_mib(keyed_server.proc.pid) - before < 64
