"""schemathesis against our own OpenAPI document (a bounded run; the longer
one is bench/bench_fuzz.py): no 5xx anywhere, every error in the single
shape. Runs with an admin key (so requests get past authentication) and
with no key (every answer but /healthz must be the 401 shape)."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.hardening.conftest import create_key, image_files, left_images, start_server, stop_server, submit, wait_done
from tests.hardening.fuzz import check_answer, fuzz_api

MAX_EXAMPLES = 12


@pytest.fixture(scope="module")
def fuzz_server(tmp_path_factory: pytest.TempPathFactory, datasets: Path):
    data = tmp_path_factory.mktemp("fuzz") / "data"
    token = create_key(data, "admin")
    srv = start_server(data, workers=1, keys={"admin": token})
    with srv.client("admin") as c:
        jid = submit(c, image_files(left_images(datasets, 4))).json()["id"]
        assert wait_done(c, jid)["status"] == "succeeded"
    yield srv, jid
    assert stop_server(srv) == 0, srv.log.read_text()[-3000:]


@pytest.mark.slow
def test_fuzz_with_key(fuzz_server) -> None:
    srv, jid = fuzz_server
    auth = {"Authorization": f"Bearer {srv.keys['admin']}"}
    rep = fuzz_api(srv.url, auth, max_examples=MAX_EXAMPLES, seed=1)
    # again on a real, finished job so the success paths are exercised too
    rep2 = fuzz_api(srv.url, auth, max_examples=MAX_EXAMPLES // 2, seed=2, path_parameters={"job_id": jid},
                    modes=("positive",))
    print(f"\nfuzz: {rep.requests + rep2.requests} requests, statuses {dict(rep.by_status + rep2.by_status)}")
    failures = rep.failures + rep2.failures
    assert not failures, "\n".join(failures[:20])
    assert rep.requests + rep2.requests >= 100
    assert rep2.by_status[200] > 0 and any(400 <= s < 500 for s in rep.by_status)
    assert not any(s >= 500 for s in rep.by_status | rep2.by_status)


def test_fuzz_without_key_is_all_401(fuzz_server) -> None:
    srv, _ = fuzz_server
    rep = fuzz_api(srv.url, {}, max_examples=4, seed=3, modes=("positive",))
    assert not rep.failures, "\n".join(rep.failures[:20])
    # /healthz and the static capture operator page (no data; its own requests are keyed) are open
    non_health = sum(n for op, n in rep.by_operation.items() if not op.endswith(("/healthz", "/capture")))
    assert rep.by_status[401] == non_health > 0, rep.by_status


def test_check_answer_rejects_bad_shapes() -> None:
    assert check_answer(500, "application/json", b'{"error": {}}', "x")
    assert check_answer(404, "text/html", b"<h1>no</h1>", "x")
    assert check_answer(422, "application/json", b'{"detail": []}', "x")
    assert check_answer(401, "application/json", b'{"error": {"code": "c", "message": "", "detail": null}}', "x")
    assert check_answer(401, "application/json", b'{"error": {"code": "c", "message": "m", "detail": null}}',
                        "x") is None
    assert check_answer(200, "text/html", b"<html>", "x") is None
