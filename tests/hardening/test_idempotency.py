"""Idempotency-Key on POST /api/v1/calibrations: the same key and body give
the same job (200 on the repeat), a different body with the same key is
409, keys are scoped per station, and concurrent duplicates create ONE job."""
from __future__ import annotations

import threading
import uuid

from store.db import connect_data_dir
from tests.hardening.conftest import BOARD, Server, assert_error_shape, image_files, left_images, submit


def _count_jobs_with_key(server: Server, key: str) -> int:
    conn = connect_data_dir(server.data_dir)
    try:
        return conn.execute("SELECT COUNT(*) FROM jobs WHERE idempotency_key = ?", (key,)).fetchone()[0]
    finally:
        conn.close()


def test_same_key_same_body_same_job(keyed_server: Server, datasets) -> None:
    key = uuid.uuid4().hex
    files = image_files(left_images(datasets, 3))
    with keyed_server.client("a") as c:
        first = submit(c, files, headers={"Idempotency-Key": key})
        again = submit(c, files, headers={"Idempotency-Key": key})
        assert first.status_code == 202 and again.status_code == 200
        assert first.json()["id"] == again.json()["id"]
        assert again.headers["location"].endswith(first.json()["id"])
        # a different body (other images, or another config) with the same key
        other = submit(c, image_files(left_images(datasets, 3, 3)), headers={"Idempotency-Key": key})
        err = assert_error_shape(other, 409, "idempotency_conflict")
        assert err["detail"]["job_id"] == first.json()["id"]
        assert_error_shape(submit(c, files, {"board": BOARD, "seed": 7}, headers={"Idempotency-Key": key}),
                           409, "idempotency_conflict")
        c.post(f"/api/v1/calibrations/{first.json()['id']}/cancel")
    assert _count_jobs_with_key(keyed_server, key) == 1


def test_keys_are_scoped_per_station(keyed_server: Server, datasets) -> None:
    key = uuid.uuid4().hex
    files = image_files(left_images(datasets, 3))
    ids = {}
    for role in ("a", "b"):
        with keyed_server.client(role) as c:
            r = submit(c, files, headers={"Idempotency-Key": key})
            assert r.status_code == 202, r.text
            ids[role] = r.json()["id"]
            c.post(f"/api/v1/calibrations/{ids[role]}/cancel")
    assert ids["a"] != ids["b"]  # station B cannot hit (or probe) station A's key
    # the same station with another of its keys (a rotated key) finds its job
    with keyed_server.client("a_submit") as c:
        r = submit(c, files, headers={"Idempotency-Key": key})
        assert r.status_code == 200 and r.json()["id"] == ids["a"]


def test_concurrent_duplicates_make_one_job(keyed_server: Server, datasets) -> None:
    key = uuid.uuid4().hex
    files = image_files(left_images(datasets, 4))
    answers: list[tuple[int, str]] = []
    lock = threading.Lock()

    def post() -> None:
        with keyed_server.client("a") as c:
            r = submit(c, files, headers={"Idempotency-Key": key})
            with lock:
                answers.append((r.status_code, r.json().get("id", r.text)))

    threads = [threading.Thread(target=post) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert len(answers) == 6
    assert sorted(s for s, _ in answers) == [200] * 5 + [202], answers
    assert len({i for _, i in answers}) == 1
    assert _count_jobs_with_key(keyed_server, key) == 1
    with keyed_server.client("a") as c:
        c.post(f"/api/v1/calibrations/{answers[0][1]}/cancel")
