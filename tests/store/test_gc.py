"""Unreferenced blobs are collected; referenced and recent ones are not."""
from __future__ import annotations

import os
from pathlib import Path

from store import open_data_dir
from store.gc import collect_garbage
from store.jobs import NewInput, NewJob, create_job


def test_gc_removes_only_old_orphans(tmp_path: Path) -> None:
    conn, blobs = open_data_dir(tmp_path)
    used = blobs.put_bytes(b"used image")
    create_job(conn, NewJob("mono", "images", {"board": "chessboard:9x6:0.025"},
                            [NewInput(0, 0, "image", "a.png", used, 10)]), now=0.0)
    old_orphan = blobs.put_bytes(b"failed upload")
    new_orphan = blobs.put_bytes(b"upload in flight")
    stale_tmp = blobs.new_tmp_path()
    stale_tmp.write_bytes(b"partial")
    for p in (blobs.path(used), blobs.path(old_orphan), stale_tmp):
        os.utime(p, (1000.0, 1000.0))
    rep = collect_garbage(conn, blobs, older_than_seconds=3600)
    assert (rep.files_removed, rep.bytes_removed, rep.tmp_removed) == (1, len(b"failed upload"), 1)
    assert blobs.exists(used) and blobs.exists(new_orphan) and not blobs.exists(old_orphan)
    assert not stale_tmp.exists()
    # re-adopting an old orphan refreshes it, so a concurrent upload keeps it
    os.utime(blobs.path(new_orphan), (1000.0, 1000.0))
    blobs.put_bytes(b"upload in flight")
    assert collect_garbage(conn, blobs).files_removed == 0 and blobs.exists(new_orphan)
    conn.close()
