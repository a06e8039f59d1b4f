"""Migrations applied to an empty database give the declared schema (on
the run's backend: --db)."""
from __future__ import annotations

from pathlib import Path

import pytest

from store.db import Conn, IntegrityError, connect, connect_data_dir, dialect
from store.migrate import applied_versions, list_migrations, migrate
from store.schema import describe

# The declared schema: table -> columns (in order). Changing a migration
# without updating this (or vice versa) fails the test.
DECLARED = {
    "schema_migrations": ["version", "name", "applied_at"],
    "blobs": ["sha256", "size_bytes", "created_at"],
    "jobs": ["id", "status", "mode", "input_kind", "config", "station", "idempotency_scope",
             "idempotency_key", "request_sha256", "attempts", "max_attempts", "worker_id",
             "lease_expires_at", "progress_stage", "progress_done", "progress_total", "error_code",
             "error_message", "error_detail", "created_at", "updated_at", "started_at", "finished_at",
             "kind", "parent_id"],
    "job_cameras": ["job_id", "camera", "serial"],
    "job_inputs": ["job_id", "camera", "idx", "kind", "name", "sha256", "size_bytes", "width", "height"],
    "job_progress": ["id", "job_id", "attempt", "stage", "done", "total", "at"],
    "results": ["job_id", "attempt", "document", "report_sha256", "report_error", "corners_sha256",
                "created_at", "report_inputs_sha256"],
    "result_models": ["job_id", "camera", "sha256"],
    "report_sections": ["id", "job_id", "name", "position", "html", "created_at"],
    "workers": ["id", "pid", "host", "started_at", "heartbeat_at", "current_job", "stopped_at"],
    "api_keys": ["id", "token_sha256", "station", "scopes", "label", "created_at", "revoked_at",
                 "profile"],
    "derived_jobs": ["job_id", "parent_id", "options", "correspondences", "input_source"],
    "stereo_error_models": ["job_id", "calibration_id", "document", "created_at"],
    "calibration_versions": ["job_id", "root_id", "parent_id", "version", "reason", "created_at"],
    "profiles": ["name", "version", "config", "description", "created_by", "created_at"],
    "camera_figures": ["id", "job_id", "camera", "serial", "station", "mode", "created_at", "lensmodel", "width",
                       "height", "fx", "fy", "cx", "cy", "rms_px", "mpe_px", "verdict", "job_verdict",
                       "failing_gates", "baseline_m", "rotation_deg"],
    "batches": ["id", "kind", "station", "request", "created_at"],
    "batch_jobs": ["batch_id", "job_id", "position", "source_id", "label"],
    "console_sessions": ["id", "key_id", "created_at", "expires_at", "ended_at"],
    "capture_sessions": ["id", "station", "mode", "config", "options", "status", "width", "height", "frames",
                         "views", "state", "version", "job_id", "created_at", "updated_at", "finished_at"],
    "capture_frames": ["session_id", "idx", "camera", "name", "sha256", "size_bytes", "width", "height",
                       "corners"],
}
DECLARED_INDEXES = {"jobs_queue", "jobs_station_created", "jobs_station_status_created", "jobs_created", "jobs_idempotency",
                    "job_cameras_serial", "job_inputs_sha", "job_progress_job", "api_keys_station",
                    "jobs_parent", "stereo_error_models_calibration", "camera_figures_serial",
                    "camera_figures_station_stats", "camera_figures_created_stats", "camera_figures_job_verdict",
                    "batches_created", "batch_jobs_position",
                    "capture_sessions_status", "capture_frames_sha"}


@pytest.fixture
def conn(tmp_path: Path) -> Conn:
    """An empty database on the run's backend (its own schema on PostgreSQL)."""
    c = connect_data_dir(tmp_path)
    yield c
    c.close()


def test_empty_database_gets_declared_schema(conn: Conn) -> None:
    applied = migrate(conn)
    assert applied == [m.version for m in list_migrations()] and applied[0] == 1
    schema = describe(conn)
    assert set(schema) == set(DECLARED)
    for table, cols in DECLARED.items():
        assert [c.name for c in schema[table].columns] == cols, table
    assert {name for t in schema.values() for name in t.indexes} == DECLARED_INDEXES
    if dialect(conn) == "sqlite":
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_sqlite_connection_pragmas(tmp_path: Path) -> None:
    conn = connect(tmp_path / "db.sqlite3")
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    assert conn.execute("PRAGMA busy_timeout").fetchone()[0] >= 5000
    conn.close()


def test_migrate_is_idempotent_and_recorded(conn: Conn) -> None:
    migrate(conn)
    assert migrate(conn) == []
    assert applied_versions(conn) == {m.version for m in list_migrations()}
    rows = conn.execute("SELECT version, name FROM schema_migrations ORDER BY version").fetchall()
    assert [(r[0], r[1]) for r in rows] == [(m.version, m.name) for m in list_migrations()]


def test_failing_migration_leaves_nothing(tmp_path: Path, conn: Conn) -> None:
    d = tmp_path / "migs"
    d.mkdir()
    (d / "0001_ok.sql").write_text("CREATE TABLE a (x INTEGER);\n")
    (d / "0002_bad.sql").write_text("CREATE TABLE b (y INTEGER);\nINSERT INTO nope VALUES (1);\n")
    with pytest.raises(Exception, match="nope"):  # sqlite3.OperationalError / psycopg UndefinedTable
        migrate(conn, d)
    assert applied_versions(conn) == {1}
    names = set(describe(conn))
    assert "a" in names and "b" not in names  # 0002 rolled back as a whole


def test_foreign_keys_enforced(conn: Conn) -> None:
    migrate(conn)
    with pytest.raises(IntegrityError):
        conn.execute("INSERT INTO job_cameras (job_id, camera, serial) VALUES ('nope', 0, 'S1')")


def test_migration_names_checked(tmp_path: Path) -> None:
    (tmp_path / "0001_a.sql").write_text("SELECT 1;")
    (tmp_path / "0003_c.sql").write_text("SELECT 1;")
    with pytest.raises(ValueError, match="gaps"):
        list_migrations(tmp_path)
