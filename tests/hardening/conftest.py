"""Hardening tests (issue 8) run real `calsvc` processes: `calsvc serve` on a
free port and temp data dir, keys made with `calsvc keys create`, workers as
`calsvc worker` processes where a test must kill them itself."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

REPO = Path(__file__).resolve().parents[2]
CALSVC = REPO / ".venv" / "bin" / "calsvc"
BOARD = "chessboard:9x6:0.025"
MAX_UPLOAD = 40 * 1024 * 1024
MAX_FILE = 12 * 1024 * 1024
MAX_FILES = 40
TERMINAL = ("succeeded", "failed", "cancelled")

BASE_ENV = {"CALSVC_MAX_UPLOAD_BYTES": str(MAX_UPLOAD), "CALSVC_MAX_FILE_BYTES": str(MAX_FILE),
            "CALSVC_MAX_FILES": str(MAX_FILES), "CALSVC_LEASE_SECONDS": "3", "CALSVC_POLL_SECONDS": "0.1",
            "CALSVC_DETECT_THREADS": "1"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def calsvc(*args: str, cwd: Path, env: dict[str, str] | None = None, check: bool = True,
           timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(CALSVC), *args], capture_output=True, text=True, timeout=timeout, cwd=cwd,
                          env={**os.environ, **(env or {})}, check=check)


def create_key(data_dir: Path, scope: str, station: str | None = None) -> str:
    """`calsvc keys create`; the token is the last line of its output."""
    data_dir.mkdir(parents=True, exist_ok=True)
    args = ["keys", "create", "--data-dir", str(data_dir), "--scope", scope]
    if station is not None:
        args += ["--station", station]
    return calsvc(*args, cwd=data_dir.parent).stdout.strip().splitlines()[-1]


@dataclass
class Server:
    url: str
    data_dir: Path
    proc: subprocess.Popen
    log: Path
    keys: dict[str, str] = field(default_factory=dict)  # role -> token

    def client(self, role: str | None = "admin", **kw) -> httpx.Client:
        """A client sending the key of ``role`` (None: no key)."""
        headers = kw.pop("headers", {})
        if role is not None:
            headers = {"Authorization": f"Bearer {self.keys[role]}", **headers}
        return httpx.Client(base_url=self.url, timeout=kw.pop("timeout", 60), headers=headers, **kw)


def start_server(data_dir: Path, *, workers: int = 1, env_extra: dict[str, str] | None = None,
                 keys: dict[str, str] | None = None, timeout: float = 180) -> Server:
    """`calsvc serve` with ``workers`` worker processes. ``keys`` role -> token
    (made with :func:`create_key` beforehand)."""
    data_dir.mkdir(parents=True, exist_ok=True)
    port = free_port()
    log = data_dir.parent / f"server-{port}.log"
    env = {**os.environ, **BASE_ENV, **(env_extra or {})}
    with open(log, "ab") as out:
        proc = subprocess.Popen([str(CALSVC), "serve", "--data-dir", str(data_dir), "--host", "127.0.0.1",
                                 "--port", str(port), "--workers", str(workers)],
                                stdout=out, stderr=subprocess.STDOUT, env=env, cwd=data_dir.parent)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"calsvc serve exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
        try:
            if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                return Server(url, data_dir, proc, log, dict(keys or {}))
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise RuntimeError(f"calsvc serve not healthy after {timeout} s:\n{log.read_text()[-3000:]}")


def stop_server(server: Server) -> int:
    if server.proc.poll() is not None:
        return server.proc.returncode
    server.proc.terminate()
    try:
        return server.proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        server.proc.kill()
        return server.proc.wait()


def standard_keys(data_dir: Path) -> dict[str, str]:
    """The roles the auth tests use: admin (made by `calsvc keys create`);
    stations A and B (submit+read); A read-only; A submit-only (made with
    store.keys directly: the same code, without a process start each)."""
    from store import open_data_dir
    from store.keys import create_key as store_create_key

    keys = {"admin": create_key(data_dir, "admin")}
    conn, _ = open_data_dir(data_dir)
    try:
        for role, scope, station in (("a", "submit,read", "station-A"), ("b", "submit,read", "station-B"),
                                     ("a_read", "read", "station-A"), ("a_submit", "submit", "station-A")):
            keys[role] = store_create_key(conn, station=station, scopes=scope)[1]
    finally:
        conn.close()
    return keys


@pytest.fixture(scope="session")
def keyed_server(tmp_path_factory: pytest.TempPathFactory) -> Server:
    """One server for the auth, isolation, idempotency and hostile-file tests."""
    data = tmp_path_factory.mktemp("hardening") / "data"
    srv = start_server(data, workers=1, keys=standard_keys(data))
    yield srv
    assert stop_server(srv) == 0, srv.log.read_text()[-3000:]


def left_images(datasets: Path, n: int | None = None, start: int = 0) -> list[Path]:
    paths = sorted((datasets / "opencv_samples_stereo_9x6").glob("left*.jpg"))
    return paths[start:start + n] if n else paths[start:]


def image_files(paths: list[Path], field_name: str = "images") -> list:
    return [(field_name, (p.name, p.read_bytes(), "image/jpeg")) for p in paths]


def submit(client: httpx.Client, files: list, config: dict | None = None, **kw) -> httpx.Response:
    cfg = config if config is not None else {"board": BOARD}
    return client.post("/api/v1/calibrations", data={"config": json.dumps(cfg)}, files=files, **kw)


def wait_done(client: httpx.Client, job_id: str, timeout: float = 180) -> dict:
    deadline = time.monotonic() + timeout
    job: dict = {}
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/calibrations/{job_id}").json()
        if job["status"] in TERMINAL:
            return job
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} not finished after {timeout} s: {job}")


def assert_error_shape(r: httpx.Response, status: int, code: str | None = None) -> dict:
    """The single error shape: {"error": {"code": str, "message": str, "detail": any}}."""
    assert r.status_code == status, (r.status_code, r.text[:500])
    assert r.headers["content-type"].startswith("application/json"), r.headers
    body = r.json()
    assert set(body) == {"error"} and set(body["error"]) == {"code", "message", "detail"}, body
    assert isinstance(body["error"]["code"], str) and body["error"]["message"], body
    if code is not None:
        assert body["error"]["code"] == code, body
    return body["error"]
