"""Wall time of one 20-image job from upload to result, split by stage,
against detection + a bare `mrcal-calibrate-cameras` run on the same corners
measured in the same run (the "service adds under 25 %" target in README).

    .venv/bin/python bench/bench_job.py [--dataset photonvision_picam_chessboard_7x7/1920_1080_1]
        [--board chessboard:7x7:0.0254] [--n 20] [--repeat 2]

Prints, per job configuration (subset search off / the default on):
upload -> 202, claim wait, each pipeline stage (from the job's progress rows),
total upload -> result, and the ratio to the baseline.
"""
from __future__ import annotations

import argparse
import json
import os
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from bench.common import REPO, datasets_root
from service.serve_process import ServeNotReady, start_serve

BIN = REPO / ".venv" / "bin"


def baseline(paths: list[Path], board_str: str, tmp: Path) -> dict[str, float]:
    """Our detector in-process (same threads as a worker) + the bare
    mrcal-calibrate-cameras on the corners it found."""
    from calib.boards import parse_board
    from calib.detect import detect_images
    from calib.io.corners_vnl import write_corners_vnl
    from calib.mono.mrcal_solve import estimate_focal_px, observations_array
    from calib.types import ImageInput

    board = parse_board(board_str)
    imgs = [ImageInput(p.name, p.read_bytes()) for p in paths]
    t0 = time.perf_counter()
    views = detect_images(imgs, board)
    t_detect = time.perf_counter() - t0
    usable = [v for v in views if v.usable]
    write_corners_vnl(views, board, tmp / "corners.vnl")
    w, h = usable[0].imagersize
    focal = estimate_focal_px(observations_array(usable, board), board, (w, h))
    cmd = [str(BIN / "mrcal-calibrate-cameras"), "--corners-cache", "corners.vnl",
           "--lensmodel", "LENSMODEL_OPENCV8", "--focal", f"{float(focal):.3f}",
           "--object-spacing", str(board.square_m), "--object-width-n", str(board.cols),
           "--object-height-n", str(board.rows), "--imagersize", str(w), str(h), "--outdir", str(tmp), "*"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
    t_solve = time.perf_counter() - t0
    if r.returncode != 0:
        print(r.stderr[-2000:], file=sys.stderr)
        raise SystemExit("mrcal-calibrate-cameras failed")
    return {"detect": t_detect, "solve": t_solve, "views": len(usable)}


def stage_times(db: Path, job_id: str) -> dict[str, float]:
    """Seconds per stage: from a stage's first progress row to the next stage's."""
    conn = sqlite3.connect(db)
    rows = conn.execute("SELECT stage, at FROM job_progress WHERE job_id = ? ORDER BY id", (job_id,)).fetchall()
    fin = conn.execute("SELECT started_at, finished_at FROM jobs WHERE id = ?", (job_id,)).fetchone()
    conn.close()
    firsts: list[tuple[str, float]] = []
    for stage, at in rows:
        if not firsts or firsts[-1][0] != stage:
            firsts.append((stage, at))
    out: dict[str, float] = {}
    for (stage, at), nxt in zip(firsts, firsts[1:] + [("end", fin[1])], strict=False):
        out[stage] = out.get(stage, 0.0) + (nxt[1] - at)
    out["claim->done"] = fin[1] - fin[0]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", default="photonvision_picam_chessboard_7x7/1920_1080_1")
    ap.add_argument("--board", default="chessboard:7x7:0.0254")
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    paths = sorted((datasets_root() / a.dataset).glob("*.[jp][pn]g"))[: a.n]
    mb = sum(p.stat().st_size for p in paths) / 1e6
    print(f"dataset {a.dataset}: {len(paths)} images, {mb:.1f} MB, board {a.board}")
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        base = [baseline(paths, a.board, tmp) for _ in range(a.repeat)]
        b_det = min(b["detect"] for b in base)
        b_sol = min(b["solve"] for b in base)
        print(f"baseline (best of {a.repeat}): detection {b_det:.2f} s + bare mrcal-calibrate-cameras "
              f"{b_sol:.2f} s = {b_det + b_sol:.2f} s ({base[0]['views']} views)")
        data = tmp / "data"
        env = {**os.environ, "CALSVC_DATA_DIR": str(data)}
        token = subprocess.run([str(BIN / "calsvc"), "keys", "create", "--station", "bench", "--scope",
                                "submit,read"], env=env, check=True, capture_output=True,
                               text=True).stdout.strip().splitlines()[-1]
        try:
            srv = start_serve(None, workers=1, env=env, timeout_s=60)
        except ServeNotReady as e:
            raise SystemExit(f"server not healthy: {e}") from None
        url = srv.url
        try:
            client = httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=300)
            for label, subset in (("subset search off", {"method": "none"}), ("default (mcm+det r=250)", None)):
                cfg = {"board": a.board, "lensmodel": "LENSMODEL_OPENCV8"}
                if subset is not None:
                    cfg["subset"] = subset
                best = None
                for _ in range(a.repeat):
                    files = [("images", (p.name, p.read_bytes(), "image/jpeg")) for p in paths]
                    t0 = time.perf_counter()
                    r = client.post("/api/v1/calibrations", data={"config": json.dumps(cfg)}, files=files)
                    t_202 = time.perf_counter() - t0
                    r.raise_for_status()
                    jid = r.json()["id"]
                    while True:
                        j = client.get(f"/api/v1/calibrations/{jid}").json()
                        if j["status"] in ("succeeded", "failed"):
                            break
                        time.sleep(0.05)
                    total = time.perf_counter() - t0
                    if j["status"] != "succeeded":
                        raise SystemExit(f"job failed: {j['error']}")
                    st = stage_times(data / "calsvc.sqlite3", jid)
                    if best is None or total < best[0]:
                        best = (total, t_202, st, j["result"]["cameras"][0])
                total, t_202, st, cam = best
                stages = ", ".join(f"{k} {v:.2f} s" for k, v in st.items())
                print(f"\n[{label}] best of {a.repeat}: upload->202 {t_202:.2f} s; {stages}")
                print(f"  upload -> result {total:.2f} s; ratio to detection + bare solve "
                      f"{total / (b_det + b_sol):.2f} (target < 1.25 for the service overhead)")
                core = st.get("detect", 0) + st.get("solve", 0)
                print(f"  in-job detection + solve {core:.2f} s vs baseline {b_det + b_sol:.2f} s "
                      f"(ratio {core / (b_det + b_sol):.2f}); RMS {cam['rms_px']:.3f} px, "
                      f"{len(cam['images_used'])} views used")
        finally:
            srv.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
