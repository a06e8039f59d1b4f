"""Partial uploads left by a killed server are removed when the next one
starts, whatever their age, and stale ones periodically while it runs."""
from __future__ import annotations

import os
import time
from pathlib import Path

from service.app import _clean_stale_uploads
from service.settings import Settings
from tests.hardening.conftest import start_server, stop_server


def _partial(root: Path, name: str, age_s: float = 0.0) -> Path:
    d = root / name
    d.mkdir(parents=True)
    f = d / "00000.part"
    f.write_bytes(b"\xff\xd8\xff" + b"\0" * 100_000)
    if age_s:
        t = time.time() - age_s
        os.utime(f, (t, t))
        os.utime(d, (t, t))
    return d


def test_fresh_partial_upload_is_removed_at_start(tmp_path: Path) -> None:
    data = tmp_path / "data"
    left = _partial(data / "tmp" / "uploads", "a" * 32)  # seconds old, as after a SIGKILL mid-upload
    srv = start_server(data, workers=0)
    try:
        assert not left.exists()
    finally:
        assert stop_server(srv) == 0


def test_periodic_clean_keeps_uploads_in_progress(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "data")
    root = settings.upload_tmp_dir
    old = _partial(root, "old", age_s=2 * 3600)
    busy = _partial(root, "busy", age_s=2 * 3600)
    (busy / "00001.part").write_bytes(b"being written")  # its newest file is fresh
    fresh = _partial(root, "fresh")
    assert _clean_stale_uploads(settings, older_than=3600) == 1
    assert not old.exists() and busy.exists() and fresh.exists()
