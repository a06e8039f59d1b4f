"""Re-running a stored calibration vs calibrating from the images again
(README, Using it: follow-ups): the real store and worker runner on a temp data dir (no HTTP).

An image job (detect + solve + report) is run once, then re-runs of it with
other lens models (stored corners, no detection) and, as the baseline in the
same run, a fresh image job per lens model. Printed per lens model: the
detector calls (from the jobs' own progress rows), the time from the claim
to the solve's start, the job's total run time, and the ratios.

    .venv/bin/python bench/bench_rerun.py [--images 13]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import datasets_root

LENSMODELS = ["LENSMODEL_OPENCV4", "LENSMODEL_OPENCV5", "LENSMODEL_OPENCV8"]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=13)
    a = ap.parse_args()

    from calib.config import CalibrationConfig
    from service.followup_submit import submit_rerun
    from store import open_data_dir
    from store.jobs import NewInput, NewJob, claim_job, create_job, get_job, progress_history
    from store.results import get_result
    from worker.jobs import run_claimed_job

    paths = sorted((datasets_root() / "opencv_samples_stereo_9x6").glob("left*.jpg"))[: a.images]
    with tempfile.TemporaryDirectory() as tmp:
        conn, blobs = open_data_dir(tmp)
        inputs = []
        for i, p in enumerate(paths):
            data = p.read_bytes()
            inputs.append(NewInput(0, i, "image", p.name, blobs.put_bytes(data), len(data), 640, 480))

        def image_job(lensmodel: str) -> str:
            cfg = CalibrationConfig(board="chessboard:9x6:0.025", lensmodel=lensmodel).model_dump(mode="json")
            return create_job(conn, NewJob("mono", "images", cfg, inputs))[0]

        def run(job_id: str) -> dict:
            claim = claim_job(conn, "bench", 600)
            assert claim is not None and claim.job_id == job_id
            t0 = time.perf_counter()
            out = run_claimed_job(conn, blobs, claim)
            total = time.perf_counter() - t0
            assert out == "succeeded", get_job(conn, job_id).error_message
            rows = progress_history(conn, job_id)
            started = get_job(conn, job_id).started_at
            solve = min(r["at"] for r in rows if r["stage"] == "solve")
            return {"total": total, "pre_solve": solve - started,
                    "detector_calls": get_result(conn, job_id).document["provenance"]["detector_calls"]}

        run(image_job("LENSMODEL_OPENCV8"))  # warm-up: imports, first-call costs
        parent_id = image_job("LENSMODEL_OPENCV8")
        run(parent_id)
        parent = get_job(conn, parent_id)
        print(f"{len(paths)} images 640x480, board chessboard:9x6:0.025; times in s")
        print(f"{'lens model':20s} {'job':8s} {'detector calls':>14s} {'claim->solve':>12s} {'total':>7s}")
        for lm in LENSMODELS:
            fresh = run(image_job(lm))
            rerun = run(submit_rerun(conn, parent, {"lensmodel": lm}, max_attempts=1))
            for name, r in (("images", fresh), ("re-run", rerun)):
                print(f"{lm:20s} {name:8s} {r['detector_calls']:14d} {r['pre_solve']:12.3f} {r['total']:7.3f}")
            print(f"{'':20s} ratio re-run/images: claim->solve {rerun['pre_solve'] / fresh['pre_solve']:.3f}, "
                  f"total {rerun['total'] / fresh['total']:.2f} (re-run adds the projection-diff comparison)")
        conn.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
