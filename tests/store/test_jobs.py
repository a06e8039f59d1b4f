"""Job lifecycle on a real SQLite file: atomic creation, atomic claims,
lease expiry, results written once per job."""
from __future__ import annotations

import threading
from pathlib import Path

import pytest

from store import open_data_dir
from store.blobs import BlobStore
from store.db import Conn, IntegrityError, connect_data_dir
from store.jobs import (
    IdempotencyConflict,
    NewInput,
    NewJob,
    claim_job,
    create_job,
    fail_job,
    get_job,
    heartbeat,
    job_inputs,
    list_jobs,
    progress_history,
    reconcile_expired,
    release_job,
    set_progress,
)
from store.results import ResultSet, complete_job, count_results, get_result, put_report_section, report_sections


@pytest.fixture
def store(tmp_path: Path) -> tuple[Conn, BlobStore]:
    conn, blobs = open_data_dir(tmp_path)
    yield conn, blobs
    conn.close()


def _job(blobs: BlobStore, n: int = 2, **kw: object) -> NewJob:
    inputs = []
    for i in range(n):
        data = f"image {i}".encode()
        inputs.append(NewInput(0, i, "image", f"img{i}.png", blobs.put_bytes(data), len(data), 640, 480))
    return NewJob(mode="mono", input_kind="images", config={"board": "chessboard:9x6:0.025"}, inputs=inputs, **kw)


def test_create_job_with_inputs(store) -> None:
    conn, blobs = store
    jid, created = create_job(conn, _job(blobs, 3, station="st1", camera_serials=["SN7"]))
    assert created
    job = get_job(conn, jid)
    assert job is not None and job.status == "queued" and job.attempts == 0 and job.camera_serials == ["SN7"]
    assert [i.name for i in job_inputs(conn, jid)] == ["img0.png", "img1.png", "img2.png"]


def test_failed_creation_leaves_nothing(store) -> None:
    conn, blobs = store
    job = _job(blobs, 2)
    job.inputs.append(job.inputs[0])  # duplicate (camera, idx): the transaction must fail as a whole
    with pytest.raises(IntegrityError):
        create_job(conn, job)
    assert conn.execute("SELECT COUNT(*) FROM jobs").fetchone()[0] == 0
    assert conn.execute("SELECT COUNT(*) FROM job_inputs").fetchone()[0] == 0
    assert conn.execute("SELECT COUNT(*) FROM blobs").fetchone()[0] == 0


def test_idempotency_key(store) -> None:
    conn, blobs = store
    a, created_a = create_job(conn, _job(blobs, idempotency_key="k1", request_sha256="r1"))
    b, created_b = create_job(conn, _job(blobs, idempotency_key="k1", request_sha256="r1"))
    assert created_a and not created_b and a == b
    with pytest.raises(IdempotencyConflict):
        create_job(conn, _job(blobs, idempotency_key="k1", request_sha256="r2"))
    c, _ = create_job(conn, _job(blobs, idempotency_key="k1", idempotency_scope="other", request_sha256="r2"))
    assert c != a


def test_concurrent_claims_take_each_job_once(tmp_path: Path, store) -> None:
    conn, blobs = store
    ids = {create_job(conn, _job(blobs, 1))[0] for _ in range(30)}
    claimed: list[str] = []
    lock = threading.Lock()

    def claimer(k: int) -> None:
        c = connect_data_dir(tmp_path)
        while (cl := claim_job(c, f"w{k}", 30)) is not None:
            with lock:
                claimed.append(cl.job_id)
        c.close()

    threads = [threading.Thread(target=claimer, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(claimed) == sorted(ids)  # every job exactly once


def test_lease_expiry_requeues_then_fails(store) -> None:
    conn, blobs = store
    jid, _ = create_job(conn, _job(blobs, 1, max_attempts=2))
    c1 = claim_job(conn, "w1", lease_seconds=10, now=1000.0)
    assert c1 is not None and c1.attempt == 1
    assert reconcile_expired(conn, now=1005.0) == ([], [])  # lease still valid
    assert reconcile_expired(conn, now=1011.0) == ([jid], [])
    assert get_job(conn, jid).status == "queued"
    assert not heartbeat(conn, c1, 10)  # the old worker lost it
    c2 = claim_job(conn, "w2", lease_seconds=10, now=1020.0)
    assert c2 is not None and c2.attempt == 2
    assert not set_progress(conn, c1, "detect", 1, 2)  # stale claim writes nothing
    assert set_progress(conn, c2, "detect", 1, 2)
    assert reconcile_expired(conn, now=1031.0) == ([], [jid])
    job = get_job(conn, jid)
    assert job.status == "failed" and job.error_code == "worker_lost" and job.attempts == 2
    assert [p["attempt"] for p in progress_history(conn, jid)] == [2]


def test_release_does_not_count_attempt(store) -> None:
    conn, blobs = store
    jid, _ = create_job(conn, _job(blobs, 1))
    c = claim_job(conn, "w", 30)
    assert release_job(conn, c)
    job = get_job(conn, jid)
    assert job.status == "queued" and job.attempts == 0


def test_results_written_once_and_replaced(store) -> None:
    conn, blobs = store
    jid, _ = create_job(conn, _job(blobs, 1))
    c1 = claim_job(conn, "w1", 10, now=1000.0)
    reconcile_expired(conn, now=2000.0)
    c2 = claim_job(conn, "w2", 10, now=2001.0)
    model = blobs.put_bytes(b"model text")
    rs = ResultSet(document={"cameras": [{"rms_px": 0.2}]}, models={0: model}, blob_sizes={model: 10},
                   sections=[("extra", "<p>x</p>")])
    assert not complete_job(conn, c1, rs)  # lost its lease: nothing written
    assert count_results(conn, jid) == 0
    assert complete_job(conn, c2, rs)
    assert not fail_job(conn, c2, "x", "y")  # terminal now
    # a re-run (e.g. re-queued by an operator) replaces, never duplicates
    conn.execute("UPDATE jobs SET status = 'queued' WHERE id = ?", (jid,))
    c3 = claim_job(conn, "w3", 10)
    rs.document = {"cameras": [{"rms_px": 0.1}]}
    assert complete_job(conn, c3, rs)
    assert count_results(conn, jid) == 1
    res = get_result(conn, jid)
    assert res.document["cameras"][0]["rms_px"] == 0.1 and res.models == {0: model} and res.attempt == 3
    assert conn.execute("SELECT COUNT(*) FROM result_models WHERE job_id = ?", (jid,)).fetchone()[0] == 1
    put_report_section(conn, jid, "later", "<p>later</p>", position=200)
    assert report_sections(conn, jid) == [("extra", "<p>x</p>"), ("later", "<p>later</p>")]
    with pytest.raises(IntegrityError):  # the schema itself forbids a second result set
        conn.execute("INSERT INTO results (job_id, attempt, document, created_at) VALUES (?, 9, '{}', 0)", (jid,))


def test_list_pagination_and_filters(store) -> None:
    conn, blobs = store
    ids = []
    for i in range(7):
        ids.append(create_job(conn, _job(blobs, 1, station="A" if i % 2 else "B",
                                         camera_serials=[f"SN{i % 3}"]), now=100.0 + i // 2)[0])
    seen, cursor = [], None
    while True:
        page, cursor = list_jobs(conn, limit=3, cursor=cursor)
        seen += [j.id for j in page]
        if cursor is None:
            break
    assert sorted(seen) == sorted(ids) and len(seen) == 7  # ties on created_at handled, no repeats
    times = [get_job(conn, j).created_at for j in seen]
    assert times == sorted(times, reverse=True)
    a, _ = list_jobs(conn, station="A")
    assert {j.id for j in a} == {ids[i] for i in (1, 3, 5)}
    sn0, _ = list_jobs(conn, camera_serial="SN0")
    assert {j.id for j in sn0} == {ids[i] for i in (0, 3, 6)}
    with pytest.raises(ValueError):
        list_jobs(conn, cursor="!!!")
