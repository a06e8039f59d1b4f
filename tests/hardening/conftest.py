"""Hardening tests run real `calsvc` processes: `calsvc serve` on a
free port and temp data dir, keys made with `calsvc keys create`, workers as
`calsvc worker` processes where a test must kill them itself (all started by
tests/support/servers.py)."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.support import servers
from tests.support.http import TERMINAL, assert_error_shape, image_files, left_images, submit, wait_done
from tests.support.servers import CALSVC, REPO, Server, calsvc, create_key, stop_server

BOARD = "chessboard:9x6:0.025"
MAX_UPLOAD = 40 * 1024 * 1024
MAX_FILE = 12 * 1024 * 1024
MAX_FILES = 40

BASE_ENV = {"CALSVC_MAX_UPLOAD_BYTES": str(MAX_UPLOAD), "CALSVC_MAX_FILE_BYTES": str(MAX_FILE),
            "CALSVC_MAX_FILES": str(MAX_FILES), "CALSVC_LEASE_SECONDS": "3", "CALSVC_POLL_SECONDS": "0.1",
            "CALSVC_DETECT_THREADS": "1"}

__all__ = ["BASE_ENV", "BOARD", "CALSVC", "MAX_FILE", "MAX_FILES", "MAX_UPLOAD", "REPO", "TERMINAL", "Server",
           "assert_error_shape", "calsvc", "create_key", "image_files", "left_images", "standard_keys",
           "start_server", "stop_server", "submit", "wait_done"]


def start_server(data_dir: Path, *, workers: int = 1, env_extra: dict[str, str] | None = None,
                 keys: dict[str, str] | None = None, timeout: float = 180) -> Server:
    """`calsvc serve` with ``workers`` worker processes and the hardening
    limits. ``keys`` role -> token (made with :func:`create_key` beforehand)."""
    return servers.start_server(data_dir, workers=workers, env_extra=env_extra, keys=keys or {},
                                base_env=BASE_ENV, timeout=timeout)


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
