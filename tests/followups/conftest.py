"""One real `calsvc serve` (uvicorn + 2 worker processes, temp data dir)
for the follow-up-job tests, started by tests/support/servers.py; auth is
off here (API keys are tested in tests/service)."""
from __future__ import annotations

from pathlib import Path

import pytest

from store.db import Conn, connect_data_dir
from tests.support.http import BOARD, assert_error_shape, image_files, submit, wait_done
from tests.support.servers import Server, start_server, stop_server

__all__ = ["BOARD", "Server", "assert_error_shape", "db", "image_files", "stereo_paths", "submit", "wait_done"]


@pytest.fixture(scope="session")
def dserver(tmp_path_factory: pytest.TempPathFactory):
    srv = start_server(tmp_path_factory.mktemp("calsvc-followups") / "data",
                       env_extra={"CALSVC_AUTH": "off", "CALSVC_MAX_FILES": "60"})
    yield srv
    rc = stop_server(srv)
    assert rc == 0, srv.log.read_text()[-3000:]


def db(server: Server) -> Conn:
    conn = connect_data_dir(server.data_dir)
    return conn


def stereo_paths(datasets: Path, n: int) -> tuple[list[Path], list[Path]]:
    d = datasets / "opencv_samples_stereo_9x6"
    return sorted(d.glob("left*.jpg"))[:n], sorted(d.glob("right*.jpg"))[:n]
