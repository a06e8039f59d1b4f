"""One real `calsvc serve` (uvicorn + 2 worker processes, temp data dir)
for the follow-up-job tests, started with tests/service's helpers; auth is
off here (API keys are tested in tests/service)."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from store.db import Conn, connect_data_dir

_SERVICE_CONFTEST = Path(__file__).resolve().parents[1] / "service" / "conftest.py"
_spec = importlib.util.spec_from_file_location("_calsvc_service_helpers", _SERVICE_CONFTEST)
helpers = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = helpers  # dataclasses look their module up there
_spec.loader.exec_module(helpers)

BOARD = helpers.BOARD
Server = helpers.Server
submit = helpers.submit
wait_done = helpers.wait_done
image_files = helpers.image_files
assert_error_shape = helpers.assert_error_shape


@pytest.fixture(scope="session")
def dserver(tmp_path_factory: pytest.TempPathFactory):
    srv = helpers.start_server(tmp_path_factory.mktemp("calsvc-followups") / "data",
                               env_extra={"CALSVC_AUTH": "off", "CALSVC_MAX_FILES": "60"})
    yield srv
    rc = helpers.stop_server(srv)
    assert rc == 0, srv.log.read_text()[-3000:]


def db(server: Server) -> Conn:
    conn = connect_data_dir(server.data_dir)
    return conn


def stereo_paths(datasets: Path, n: int) -> tuple[list[Path], list[Path]]:
    d = datasets / "opencv_samples_stereo_9x6"
    return sorted(d.glob("left*.jpg"))[:n], sorted(d.glob("right*.jpg"))[:n]
