"""The fleet figures table on a real SQLite file: written with the result in
one transaction, backfilled by the migration for older jobs, and read by
the serial history query."""
from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from store import open_data_dir
from store.db import Conn, connect_data_dir, write_tx
from store.figures import backfill_figures, camera_figures, serial_history
from store.jobs import NewInput, NewJob, claim_job, create_job
from store.migrate import MIGRATIONS_DIR, list_migrations, migrate
from store.results import ResultSet, complete_job


def _doc(fx: float, passed: bool, stereo: bool = False) -> dict:
    cam = {"lensmodel": "LENSMODEL_OPENCV8", "intrinsics": [fx, fx + 1, 320.5, 240.25, 0.1], "imagersize": [640, 480],
           "rms_px": 0.31, "quality": {"mpe_px": 0.12, "verdict": {"pass": passed, "gates": [
               {"name": "mpe_px", "value": 0.12, "threshold": 0.5, "pass": True},
               {"name": "coverage", "value": 0.5, "threshold": 0.9, "pass": passed}], "reasons": []}}}
    doc: dict = {"cameras": [cam] * (2 if stereo else 1)}
    if stereo:
        doc["stereo"] = {"baseline_m": 0.12, "rotation_angle_deg": 1.5}
    return doc


def _submit(conn: Conn, blobs, serials: list[str], station: str, now: float) -> str:
    data = f"img {now}".encode()
    inp = [NewInput(c, 0, "image", f"c{c}.png", blobs.put_bytes(data), len(data), 640, 480) for c in range(len(serials))]
    jid, _ = create_job(conn, NewJob(mode="stereo" if len(serials) == 2 else "mono", input_kind="images",
                                     config={"board": "chessboard:9x6:0.025"}, inputs=inp, station=station,
                                     camera_serials=serials), now=now)
    return jid


def test_result_and_figures_in_one_transaction(tmp_path: Path) -> None:
    conn, blobs = open_data_dir(tmp_path)
    jid = _submit(conn, blobs, ["SN1", "SN2"], "line3", 1000.0)
    claim = claim_job(conn, "w1", 30)
    assert claim is not None and claim.job_id == jid
    assert complete_job(conn, claim, ResultSet(document=_doc(500.0, False, stereo=True), models={}, blob_sizes={}))
    rows = serial_history(conn, "SN2")
    assert len(rows) == 1
    r = rows[0]
    assert (r.job_id, r.camera, r.station, r.mode, r.created_at) == (jid, 1, "line3", "stereo", 1000.0)
    assert (r.fx, r.fy, r.cx, r.cy, r.width, r.height) == (500.0, 501.0, 320.5, 240.25, 640, 480)
    assert r.verdict == "fail" and r.job_verdict == "fail" and r.failing == ["coverage"]
    assert r.baseline_m == pytest.approx(0.12) and r.rotation_deg == pytest.approx(1.5)
    assert serial_history(conn, "SN2", station="other") == []
    # a failing figures write rolls the result back with it: no half-stored job
    jid2 = _submit(conn, blobs, ["SN3"], "line3", 1001.0)
    claim2 = claim_job(conn, "w1", 30)
    assert claim2 is not None and claim2.job_id == jid2
    conn.execute("CREATE TRIGGER no_figs BEFORE INSERT ON camera_figures BEGIN SELECT RAISE(ABORT, 'x'); END")
    with pytest.raises(sqlite3.IntegrityError):
        complete_job(conn, claim2, ResultSet(document=_doc(510.0, True), models={}, blob_sizes={}))
    assert conn.execute("SELECT status FROM jobs WHERE id = ?", (jid2,)).fetchone()[0] == "running"
    assert conn.execute("SELECT COUNT(*) FROM results WHERE job_id = ?", (jid2,)).fetchone()[0] == 0
    conn.close()


def test_migration_backfills_older_jobs(tmp_path: Path) -> None:
    """A database at the schema before the fleet migration, with succeeded
    jobs: applying the fleet migration fills their figures rows."""
    older = tmp_path / "migs"
    older.mkdir()
    fleet = next(m for m in list_migrations() if m.name == "fleet")
    for m in list_migrations():
        if m.version < fleet.version:
            (older / m.path.name).write_text(m.path.read_text())
    conn = connect_data_dir(tmp_path / "d")
    migrate(conn, older)
    now = 2000.0
    ids = []
    for i, fx in enumerate((600.0, 610.0)):
        jid = f"job{i}"
        with write_tx(conn):
            conn.execute("INSERT INTO jobs (id, status, mode, input_kind, config, station, created_at, updated_at)"
                         " VALUES (?, 'succeeded', 'mono', 'images', '{}', 'st9', ?, ?)", (jid, now + i, now + i))
            conn.execute("INSERT INTO job_cameras (job_id, camera, serial) VALUES (?, 0, 'SNB')", (jid,))
            conn.execute("INSERT INTO results (job_id, attempt, document, created_at) VALUES (?, 1, ?, ?)",
                         (jid, __import__("json").dumps(_doc(fx, True)), now + i))
        ids.append(jid)
    assert conn.execute("SELECT name FROM sqlite_master WHERE name = 'camera_figures'").fetchone() is None
    assert fleet.version in migrate(conn, MIGRATIONS_DIR)
    rows = serial_history(conn, "SNB")
    assert [r.job_id for r in rows] == ids[::-1]  # newest first
    assert [r.fx for r in rows] == [610.0, 600.0] and all(r.verdict == "pass" for r in rows)
    with write_tx(conn):
        assert backfill_figures(conn) == 0  # nothing left to fill
    conn.close()


def test_figures_of_a_document_without_quality() -> None:
    f = camera_figures({"cameras": [{"intrinsics": [1.0, 2.0], "imagersize": "bad", "rms_px": float("nan")}]})
    assert len(f) == 1 and f[0].fx == 1.0 and f[0].cx is None and f[0].width is None and f[0].rms_px is None
    assert f[0].verdict is None and f[0].failing_gates == ()
