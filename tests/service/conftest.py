"""A real `calsvc serve` (the console script, uvicorn + worker processes) on
a free port and a temp data dir, shared by the service tests of a session."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

REPO = Path(__file__).resolve().parents[2]
CALSVC = REPO / ".venv" / "bin" / "calsvc"
MAX_UPLOAD = 30 * 1024 * 1024
MAX_FILE = 12 * 1024 * 1024
MAX_FILES = 60
BOARD = "chessboard:9x6:0.025"


@dataclass
class Server:
    url: str
    data_dir: Path
    proc: subprocess.Popen
    log: Path
    token: str | None = None  # an admin API key made with `calsvc keys create` (auth is on)

    def client(self, **kw) -> httpx.Client:
        """A client sending the admin key (pass ``headers=`` to send another or none)."""
        if self.token and "headers" not in kw:
            kw["headers"] = {"Authorization": f"Bearer {self.token}"}
        return httpx.Client(base_url=self.url, timeout=60, **kw)


def create_key(data_dir: Path, scope: str = "admin", station: str | None = None) -> str:
    """`calsvc keys create`; returns the token (the last line it prints)."""
    cmd = [str(CALSVC), "keys", "create", "--data-dir", str(data_dir), "--scope", scope]
    if station is not None:
        cmd += ["--station", station]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=60, cwd=data_dir.parent)
    return out.stdout.strip().splitlines()[-1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(data_dir: Path, workers: int = 2, env_extra: dict[str, str] | None = None,
                 timeout: float = 180) -> Server:
    port = free_port()
    data_dir.mkdir(parents=True, exist_ok=True)
    token = create_key(data_dir)
    log = data_dir.parent / f"server-{port}.log"
    env = {**os.environ, "CALSVC_MAX_UPLOAD_BYTES": str(MAX_UPLOAD), "CALSVC_LEASE_SECONDS": "5",
           "CALSVC_MAX_FILE_BYTES": str(MAX_FILE), "CALSVC_MAX_FILES": str(MAX_FILES),
           "CALSVC_POLL_SECONDS": "0.2", **(env_extra or {})}
    with open(log, "wb") as out:
        proc = subprocess.Popen([str(CALSVC), "serve", "--data-dir", str(data_dir), "--host", "127.0.0.1",
                                 "--port", str(port), "--workers", str(workers)],
                                stdout=out, stderr=subprocess.STDOUT, env=env,
                                cwd=data_dir.parent)  # not the checkout: only installed packages import
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"calsvc serve exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
        try:
            if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                return Server(url, data_dir, proc, log, token)
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    proc.kill()
    raise RuntimeError(f"calsvc serve not healthy after {timeout} s:\n{log.read_text()[-3000:]}")


def stop_server(server: Server) -> int:
    server.proc.terminate()
    try:
        return server.proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        server.proc.kill()
        return server.proc.wait()


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Server:
    srv = start_server(tmp_path_factory.mktemp("calsvc") / "data")
    yield srv
    rc = stop_server(srv)
    assert rc == 0, srv.log.read_text()[-3000:]


def left_images(datasets: Path, n: int | None = None) -> list[Path]:
    paths = sorted((datasets / "opencv_samples_stereo_9x6").glob("left*.jpg"))
    return paths[:n] if n else paths


def image_files(paths: list[Path], field: str = "images") -> list[tuple[str, tuple[str, bytes, str]]]:
    return [(field, (p.name, p.read_bytes(), "image/jpeg")) for p in paths]


def submit(client: httpx.Client, files: list, config: dict | None = None, **kw) -> httpx.Response:
    cfg = config if config is not None else {"board": BOARD}
    return client.post("/api/v1/calibrations", data={"config": json.dumps(cfg)}, files=files, **kw)


def wait_done(client: httpx.Client, job_id: str, timeout: float = 180) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/calibrations/{job_id}").json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.3)
    raise AssertionError(f"job {job_id} not finished after {timeout} s: {job}")


def assert_error_shape(r: httpx.Response, status: int, code: str | None = None) -> dict:
    """The single error shape: {"error": {"code": str, "message": str, "detail": any}}."""
    assert r.status_code == status, (r.status_code, r.text[:500])
    assert r.headers["content-type"].startswith("application/json")
    body = r.json()
    assert set(body) == {"error"} and set(body["error"]) == {"code", "message", "detail"}, body
    assert isinstance(body["error"]["code"], str) and isinstance(body["error"]["message"], str)
    assert body["error"]["message"]
    if code is not None:
        assert body["error"]["code"] == code, body
    return body["error"]
