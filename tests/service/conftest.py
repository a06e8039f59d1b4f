"""A real `calsvc serve` (the console script, uvicorn + worker processes) on
a free port and a temp data dir, shared by the service tests of a session
(started by tests/support/servers.py), and the in-process app for the
request-shape tests."""
from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from tests.support.http import BOARD, assert_error_shape, image_files, left_images, submit, wait_done
from tests.support.inprocess import app_client
from tests.support.servers import CALSVC, REPO, SERVICE_ENV, Server, create_key, start_server, stop_server

MAX_UPLOAD = int(SERVICE_ENV["CALSVC_MAX_UPLOAD_BYTES"])
MAX_FILE = int(SERVICE_ENV["CALSVC_MAX_FILE_BYTES"])
MAX_FILES = int(SERVICE_ENV["CALSVC_MAX_FILES"])

__all__ = ["BOARD", "CALSVC", "MAX_FILE", "MAX_FILES", "MAX_UPLOAD", "REPO", "Server", "assert_error_shape", "create_key",
           "image_files", "left_images", "start_server", "stop_server", "submit", "wait_done"]


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Server:
    srv = start_server(tmp_path_factory.mktemp("calsvc") / "data")
    yield srv
    rc = stop_server(srv)
    assert rc == 0, srv.log.read_text()[-3000:]


@pytest.fixture(scope="session")
def app(tmp_path_factory: pytest.TempPathFactory) -> TestClient:
    """The app in-process (no workers) with the same limits as ``server``
    and an admin key: for tests of request shapes only."""
    with app_client(tmp_path_factory.mktemp("calsvc-inprocess") / "data", max_upload_bytes=MAX_UPLOAD,
                    max_file_bytes=MAX_FILE, max_files=MAX_FILES) as client:
        yield client

