"""HTTP helpers shared by the tests that talk to the service, whether a
real `calsvc serve` (httpx.Client) or the in-process TestClient (the same
interface): submitting a job, waiting for it, checking the error shape."""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import httpx

BOARD = "chessboard:9x6:0.025"
TERMINAL = ("succeeded", "failed", "cancelled")


def left_images(datasets: Path, n: int | None = None, start: int = 0) -> list[Path]:
    """The left views of opencv_samples_stereo_9x6 (13, sorted), ``n`` from ``start``."""
    paths = sorted((datasets / "opencv_samples_stereo_9x6").glob("left*.jpg"))
    return paths[start:start + n] if n else paths[start:]


def image_files(paths: list[Path], field: str = "images") -> list[tuple[str, tuple[str, bytes, str]]]:
    """Multipart file entries for ``paths`` in form field ``field``."""
    return [(field, (p.name, p.read_bytes(), "image/jpeg")) for p in paths]


def submit(client: Any, files: list, config: dict | None = None, **kw: Any) -> httpx.Response:
    """POST /api/v1/calibrations with ``config`` (default: the 9x6 board)."""
    cfg = config if config is not None else {"board": BOARD}
    return client.post("/api/v1/calibrations", data={"config": json.dumps(cfg)}, files=files, **kw)


def wait_done(client: Any, job_id: str, timeout: float = 180, interval: float = 0.2) -> dict:
    """Poll the job until it is terminal; its JSON."""
    deadline = time.monotonic() + timeout
    job: dict = {}
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/calibrations/{job_id}").json()
        if job["status"] in TERMINAL:
            return job
        time.sleep(interval)
    raise AssertionError(f"job {job_id} not finished after {timeout} s: {job}")


def assert_error_shape(r: httpx.Response, status: int, code: str | None = None) -> dict:
    """The single error shape: {"error": {"code": str, "message": str, "detail": any}}."""
    assert r.status_code == status, (r.status_code, r.text[:500])
    assert r.headers["content-type"].startswith("application/json"), r.headers
    body = r.json()
    assert set(body) == {"error"} and set(body["error"]) == {"code", "message", "detail"}, body
    assert isinstance(body["error"]["code"], str) and isinstance(body["error"]["message"], str), body
    assert body["error"]["message"], body
    if code is not None:
        assert body["error"]["code"] == code, body
    return body["error"]
