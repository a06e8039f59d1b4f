"""Seeding calibration versions through the store API (a job, a claim, a
completed result set per version) with synthetic figures: for the fleet
tests and bench/bench_fleet.py."""
from __future__ import annotations

import sqlite3
from dataclasses import dataclass

import numpy as np

from store.db import write_tx
from store.jobs import Claim, NewJob, create_jobs
from store.results import ResultSet, replace_result_set

GATES = ("mpe_px", "coverage", "uncertainty_px_at_working_distance")


@dataclass
class Version:
    serial: str
    station: str
    t: float
    fx: float
    cx: float
    passed: bool = True
    failing: tuple[str, ...] = ()


def document(v: Version, rng: np.random.Generator | None = None) -> dict:
    fy = v.fx * 1.0005
    cy = 360.0 + (rng.normal(0, 2) if rng is not None else 0.0)
    gates = [{"name": g, "value": 1.0, "threshold": 0.5, "pass": g not in v.failing} for g in GATES]
    return {"cameras": [{"lensmodel": "LENSMODEL_OPENCV8", "intrinsics": [v.fx, fy, v.cx, cy, 0.0, 0.0, 0.0, 0.0,
                                                                          0.0, 0.0, 0.0, 0.0],
                         "imagersize": [1280, 720], "rms_px": 0.3,
                         "quality": {"mpe_px": 0.1, "verdict": {"pass": v.passed, "gates": gates, "reasons": []}}}]}


def seed_versions(conn: sqlite3.Connection, versions: list[Version], rng: np.random.Generator | None = None,
                  batch: int = 500) -> list[str]:
    """Create a succeeded job with its result and figures per version
    (``batch`` versions per transaction). Returns the job ids."""
    ids: list[str] = []
    for i in range(0, len(versions), batch):
        chunk = versions[i:i + batch]
        ids += create_jobs(conn, [(NewJob(mode="mono", input_kind="images", config={"board": "chessboard:9x6:0.025"},
                                          inputs=[], station=v.station, camera_serials=[v.serial]), v.t)
                                   for v in chunk])
        with write_tx(conn):
            for jid, v in zip(ids[i:], chunk, strict=True):
                conn.execute("UPDATE jobs SET status = 'succeeded', attempts = 1, worker_id = 'seed',"
                             " finished_at = ? WHERE id = ?", (v.t + 5, jid))
                replace_result_set(conn, Claim(jid, "seed", 1, "mono", "images", {}),
                                   ResultSet(document=document(v, rng), models={}, blob_sizes={}), v.t + 5)
    return ids
