"""Service settings, from ``CALSVC_*`` environment variables (pydantic-settings).
Build them in the app factory / CLI (``Settings()``), never at import time.
Every field carries a description: it is the documentation of the setting."""
from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CALSVC_", extra="ignore")

    data_dir: Path = Field(Path("./var"), description="Data dir: the SQLite database and the blob directory.")
    database_url: str | None = Field(None, description="Database: `sqlite:///PATH` or `postgresql://USER@HOST:PORT/DB`"
                                     " (default: the SQLite file in the data dir). On PostgreSQL jobs run on"
                                     " procrastinate's queue; `?schema=NAME` selects a schema, `{data_dir}` in the"
                                     " URL is replaced by a tag of the data dir.")
    database_pool_size: int = Field(8, ge=1, le=200, description="PostgreSQL connections per process (pool size).")
    blob_dir: Path | None = Field(None, description="Blob directory, shared by every host of a cluster"
                                  " (default: `<data-dir>/blobs`).")
    host: str = Field("127.0.0.1", description="`calsvc serve` listen address.")
    port: int = Field(8000, ge=0, le=65535, description="`calsvc serve` listen port.")
    workers: int = Field(2, ge=0, le=64, description="Worker processes started by `calsvc serve`.")
    max_upload_bytes: int = Field(2 * 1024**3, ge=1024,
                                  description="Largest accepted request body in bytes; larger answers 413.")
    max_file_bytes: int = Field(256 * 1024**2, ge=1024, description="Largest accepted single file in bytes (413).")
    max_files: int = Field(2000, ge=1, description="Most files accepted in one upload.")
    max_config_bytes: int = Field(1024**2, ge=1024, description="Largest `config` form field in bytes.")
    max_json_bytes: int = Field(1024**2, ge=1024, description="Largest non-multipart request body (JSON, "
                                "url-encoded) in bytes; larger answers 413 before it is read.")
    max_decoded_pixels: int = Field(100_000_000, ge=1024, description="Largest image accepted, in pixels "
                                    "(width x height, checked from the header at upload; the worker decodes "
                                    "within it); larger answers 422.")
    max_run_seconds: float = Field(900.0, gt=0, description="Longest a job may run (s); past it the job fails "
                                   "with `timeout` and its worker process is replaced. A job's "
                                   "`config.max_run_seconds` can ask for less, never more.")
    stop_grace_seconds: float = Field(2.0, gt=0, description="How long a cancelled or timed-out job may take to "
                                      "stop before its worker process is ended.")
    min_free_bytes: int = Field(512 * 1024**2, ge=0, description="Free space the data dir must keep: an upload "
                                "that would leave less answers 507 `insufficient_storage`; /healthz reports "
                                "less as a problem.")
    keep_alive_seconds: int = Field(5, ge=1, le=300, description="An idle HTTP keep-alive connection is closed "
                                    "after this many seconds.")
    header_timeout_seconds: float = Field(10.0, gt=0, le=300, description="A connection whose request headers "
                                          "are not complete this many seconds after it opened (or after the "
                                          "request's first byte) is answered 408 and closed (slow-header clients).")
    lease_seconds: float = Field(30.0, gt=0,
                                 description="Job lease; a worker silent this long loses its job to the reconciler.")
    poll_seconds: float = Field(0.5, gt=0, description="Worker sleep between claims when the queue is empty "
                                "(a worker of `calsvc serve` is woken at once when the server accepts a job).")
    max_attempts: int = Field(3, ge=1, description="Claims of a job before it fails with worker_lost.")
    sse_poll_seconds: float = Field(0.25, gt=0, description="How often the events stream checks the job.")
    sse_keepalive_seconds: float = Field(15.0, gt=0, description="Keep-alive comment interval of the events stream.")
    detect_threads: int | None = Field(None, ge=1, description="Corner-detection threads per worker (default: CPUs).")
    require_workers: bool = Field(False, description="/healthz answers 503 until a worker process is alive "
                                                     "(set by `calsvc serve` when it starts workers).")
    auth: Literal["on", "off"] = Field("on", description="API keys required on every route but /healthz "
                                       "(`on`); `off` only for a local demo or development.")
    report_link_seconds: float = Field(3600.0, gt=0, le=30 * 86400,
                                       description="Lifetime of a signed report link (report-link route).")
    console_session_seconds: float = Field(8 * 3600.0, gt=0, le=30 * 86400,
                                           description="Lifetime of a web console sign-in (its cookie and "
                                           "server-side session).")
    session_idle_seconds: float = Field(900.0, gt=0, description="A capture session idle this long expires "
                                        "(its frames are dropped).")
    session_max_frames: int = Field(500, ge=1, description="Most frames one capture session accepts to "
                                     "receive (429 after).")

    @property
    def db_url(self) -> str:
        """The database URL (``CALSVC_DATABASE_URL`` or the data dir's SQLite file)."""
        from store import database_url

        return database_url(self.data_dir)

    @property
    def upload_tmp_dir(self) -> Path:
        return self.data_dir / "tmp" / "uploads"
