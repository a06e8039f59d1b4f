"""Real `calsvc` processes for tests: `calsvc serve` (uvicorn + worker
processes) on a free port and a temp data dir, keys made with `calsvc keys
create`, and the `calsvc` command itself. Started through
:mod:`service.serve_process`, the code `calsvc demo` and the benchmarks use."""
from __future__ import annotations

import os
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import httpx

from service import serve_process

REPO = Path(__file__).resolve().parents[2]
CALSVC = REPO / ".venv" / "bin" / "calsvc"

# small limits and short leases/polls so tests run fast (the settings table in README)
SERVICE_ENV = {"CALSVC_MAX_UPLOAD_BYTES": str(30 * 1024 * 1024), "CALSVC_MAX_FILE_BYTES": str(12 * 1024 * 1024),
               "CALSVC_MAX_FILES": "60", "CALSVC_LEASE_SECONDS": "5", "CALSVC_POLL_SECONDS": "0.2"}


@dataclass
class Server:
    """A running `calsvc serve`. ``keys``: role -> token ("admin" always)."""

    url: str
    data_dir: Path
    proc: subprocess.Popen
    log: Path
    keys: dict[str, str] = field(default_factory=dict)

    @property
    def token(self) -> str | None:
        """The admin key (auth is on unless the server was started with CALSVC_AUTH=off)."""
        return self.keys.get("admin")

    def client(self, role: str | None = "admin", **kw) -> httpx.Client:
        """An httpx client sending the key of ``role`` (None: no key). Passing
        ``headers=`` without a role sends those headers only (``{}``: no key)."""
        if "headers" in kw and role == "admin":
            role = None
        headers = kw.pop("headers", {})
        if role is not None and role in self.keys:
            headers = {"Authorization": f"Bearer {self.keys[role]}", **headers}
        elif role is not None and role != "admin":
            raise KeyError(f"no key for role {role!r}")
        return httpx.Client(base_url=self.url, timeout=kw.pop("timeout", 60), headers=headers, **kw)


def calsvc(*args: str, cwd: Path, env: dict[str, str] | None = None, check: bool = True,
           timeout: float = 120) -> subprocess.CompletedProcess:
    """Run `calsvc ARGS` (the console script of the checkout's venv)."""
    return subprocess.run([str(CALSVC), *args], capture_output=True, text=True, timeout=timeout, cwd=cwd,
                          env={**os.environ, **(env or {})}, check=check)


def create_key(data_dir: Path, scope: str = "admin", station: str | None = None) -> str:
    """A key's token, made in this process by the function `calsvc keys
    create` runs (a CLI process per key cost ~0.5 s of CPU; the CLI itself
    is tested in tests/hardening/test_auth.py and tests/service/test_profiles.py)."""
    from service.cli_keys import create_key_token

    data_dir.mkdir(parents=True, exist_ok=True)
    return create_key_token(data_dir, station, scope)


def start_server(data_dir: Path, *, workers: int = 2, env_extra: dict[str, str] | None = None,
                 keys: dict[str, str] | None = None, base_env: dict[str, str] | None = None,
                 timeout: float = 180) -> Server:
    """`calsvc serve --workers N` on a free port, healthy. ``keys`` role ->
    token made beforehand (default: one admin key made here); ``base_env``
    the CALSVC_* defaults (default SERVICE_ENV), ``env_extra`` on top. The
    server runs in the data dir's parent, not the checkout, so only
    installed packages import."""
    data_dir.mkdir(parents=True, exist_ok=True)
    keys = dict(keys) if keys is not None else {"admin": create_key(data_dir)}
    port = serve_process.free_port()
    log = data_dir.parent / f"server-{port}.log"
    env = {**os.environ, **(SERVICE_ENV if base_env is None else base_env), **(env_extra or {})}
    try:
        sp = serve_process.start_serve(data_dir, port=port, workers=workers, env=env, log=log, cwd=data_dir.parent,
                                       timeout_s=timeout)
    except serve_process.ServeNotReady as e:
        raise RuntimeError(str(e)) from None
    return Server(sp.url, data_dir, sp.proc, log, keys)


def stop_server(server: Server) -> int:
    """SIGTERM (SIGKILL after 30 s); the exit status (0: a clean stop)."""
    return serve_process.stop_process(server.proc, 30.0)
