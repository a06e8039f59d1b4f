"""`calsvc backup DEST` while the service runs, `calsvc restore` into a fresh
data dir, and a server on the restored dir answers every job, result,
model, corners file and report exactly as the original did; a job that was
queued at backup time finishes after the restore. Damaged backups and
non-empty targets are refused."""
from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest

from store.db import connect_data_dir, dialect
from tests.hardening.conftest import (
    BOARD,
    assert_error_shape,
    calsvc,
    image_files,
    left_images,
    standard_keys,
    start_server,
    stop_server,
    submit,
    wait_done,
)


def _snapshot(c: httpx.Client, jid: str) -> dict:
    """Everything the API tells about a finished job."""
    job = c.get(f"/api/v1/calibrations/{jid}").json()
    out = {"job": job}
    if job["status"] == "succeeded":
        out["models"] = [c.get(f"/api/v1/calibrations/{jid}/model/{i}").text
                         for i in range(len(job["links"]["models"]))]
        out["corners"] = c.get(f"/api/v1/calibrations/{jid}/corners").text
        out["report"] = c.get(f"/reports/{jid}").text
        assert out["models"] and out["corners"] and "<html" in out["report"].lower()
    return out


@pytest.fixture(autouse=True)
def _embedded_store(monkeypatch: pytest.MonkeyPatch) -> None:
    """calsvc backup/restore are the embedded (SQLite) store's tools: on a
    PostgreSQL run these tests still use SQLite data dirs."""
    monkeypatch.delenv("CALSVC_DATABASE_URL", raising=False)


def test_backup_refuses_postgresql(tmp_path: Path, pg_database: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CALSVC_DATABASE_URL", pg_database + "?schema=backup_refused")
    r = calsvc("backup", str(tmp_path / "b"), "--data-dir", str(tmp_path / "d"), cwd=tmp_path, check=False)
    assert r.returncode != 0 and "pg_dump" in r.stderr, (r.returncode, r.stderr)
    assert not (tmp_path / "b").exists() or not any((tmp_path / "b").iterdir())


def _child_pids(pid: int) -> list[int]:
    """The direct child processes of ``pid`` (Linux /proc)."""
    return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


@pytest.mark.slow
def test_backup_restore_round_trip(tmp_path: Path, datasets) -> None:
    data = tmp_path / "data"
    keys = standard_keys(data)
    srv = start_server(data, workers=1, keys=keys)
    blank = cv2.imencode(".png", np.full((480, 640), 90, np.uint8))[1].tobytes()
    try:
        with srv.client("a") as c:
            done_ids = []
            for start in (0, 4, 8):
                r = submit(c, image_files(left_images(datasets, 4, start)))
                assert r.status_code == 202
                done_ids.append(r.json()["id"])
            r = submit(c, [("images", (f"blank{i}.png", blank, "image/png")) for i in range(3)])
            done_ids.append(r.json()["id"])  # fails: no board in any image
            finals = {jid: wait_done(c, jid) for jid in done_ids}
            assert [finals[j]["status"] for j in done_ids] == ["succeeded"] * 3 + ["failed"]
            link = c.get(f"/api/v1/calibrations/{done_ids[0]}/report-link").json()["path"]
            before = {jid: _snapshot(c, jid) for jid in done_ids}
            # a job still queued while the backup is taken (online backup): the
            # server's workers are stopped meanwhile, else the job may finish before
            # the backup command has started on a loaded machine
            workers = _child_pids(srv.proc.pid)
            assert workers, "the server runs no worker process"
            for pid in workers:
                os.kill(pid, signal.SIGSTOP)
            try:
                pending = submit(c, image_files(left_images(datasets, 6, 2))).json()["id"]
                dest = tmp_path / "backup"
                out = calsvc("backup", str(dest), "--data-dir", str(data), cwd=tmp_path)
            finally:
                for pid in workers:
                    os.kill(pid, signal.SIGCONT)
            rep = json.loads(out.stdout)
            assert rep["jobs"] == 5 and rep["results"] == 3, rep
            pending_final = wait_done(c, pending)
            assert pending_final["status"] == "succeeded"
    finally:
        assert stop_server(srv) == 0

    manifest = json.loads((dest / "MANIFEST.json").read_text())
    assert manifest["blobs"] == rep["blobs"] > 0 and manifest["db_sha256"]
    # refuses to restore over an existing database
    r = calsvc("restore", str(dest), "--data-dir", str(data), cwd=tmp_path, check=False)
    assert r.returncode == 1 and "already holds a database" in r.stderr

    fresh = tmp_path / "restored"
    out = json.loads(calsvc("restore", str(dest), "--data-dir", str(fresh), cwd=tmp_path).stdout)
    assert out["jobs"] == 5 and out["results"] == 3
    conn = connect_data_dir(fresh)
    assert dialect(conn) == "postgresql" or conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    conn.close()
    srv2 = start_server(fresh, workers=1, keys=keys)  # the same keys: they live in the database
    try:
        with srv2.client("a") as c:
            after = {jid: _snapshot(c, jid) for jid in done_ids}
            assert after == before
            # the job that was pending at backup time runs again and succeeds
            again = wait_done(c, pending)
            assert again["status"] == "succeeded"
            fx0 = pending_final["result"]["cameras"][0]["intrinsics"][0]
            assert abs(again["result"]["cameras"][0]["intrinsics"][0] - fx0) < 1e-6 * fx0
        with srv2.client("b") as c:  # isolation survives the restore
            assert_error_shape(c.get(f"/api/v1/calibrations/{done_ids[0]}"), 404, "not_found")
        # a report link signed before the backup still opens (the link secret is backed up)
        assert httpx.get(srv2.url + link, timeout=30).status_code == 200
    finally:
        assert stop_server(srv2) == 0


def test_damaged_backup_is_refused(tmp_path: Path) -> None:
    from store import open_data_dir
    from store.backup import BackupError, backup_data_dir, restore_data_dir
    from store.jobs import NewInput, NewJob, create_job

    data = tmp_path / "d"
    conn, blobs = open_data_dir(data)
    payload = b"corner data " * 100
    sha = blobs.put_bytes(payload)
    create_job(conn, NewJob(mode="mono", input_kind="corners", config={"board": BOARD},
                            inputs=[NewInput(0, 0, "corners", "c.vnl", sha, len(payload))]))
    conn.close()
    with pytest.raises(BackupError, match="not empty"):
        (tmp_path / "full").mkdir()
        (tmp_path / "full" / "x").write_text("x")
        backup_data_dir(data, tmp_path / "full")
    rep = backup_data_dir(data, tmp_path / "b")
    assert rep.blobs == 1 and rep.blob_bytes == len(payload)
    blob = tmp_path / "b" / "blobs" / sha[:2] / sha[2:]
    blob.write_bytes(payload[:-1] + b"X")
    with pytest.raises(BackupError, match="damaged"):
        restore_data_dir(tmp_path / "b", tmp_path / "r1")
    blob.unlink()
    with pytest.raises(BackupError, match="missing"):
        restore_data_dir(tmp_path / "b", tmp_path / "r2")
    (tmp_path / "b" / "MANIFEST.json").unlink()
    with pytest.raises(BackupError, match="not a complete backup"):
        restore_data_dir(tmp_path / "b", tmp_path / "r3")
