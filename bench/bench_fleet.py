"""Fleet queries at factory scale: N calibration versions seeded through the
store API (synthetic figures; S stations, K serials, over D days), then a
real `calsvc serve` (no workers) answering, p95 over repeated requests:

- the calibrations list with filters (station + status + verdict + since),
- a camera's history (GET /api/v1/cameras/{serial}),
- GET /api/v1/fleet over the last 30 days grouped by station, and over
  every version (the worst case: all N rows in the window),
- the drift between two real calibrations (opencv_samples_stereo_9x6: all
  13 left views, every other one, the right views) computed afresh (every
  ordered pair once; the server keeps computed drifts, so repeats are cached),
- console pages (time and size).

Baseline in the same run: GET /healthz (the HTTP + auth round trip floor).

    .venv/bin/python bench/bench_fleet.py [--versions 100000 --stations 200 --serials 20000 --days 90]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests" / "fleet"))

from bench.common import datasets_root, wait_healthy  # noqa: E402

DAY = 86400.0


def server_cpu_s(pid: int) -> float:
    """User + system CPU seconds the process ``pid`` has used (Linux /proc):
    wall times are upper bounds on a loaded machine, CPU time per request is
    what the request itself costs."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def p95(xs: list[float]) -> float:
    return float(np.percentile(np.asarray(xs) * 1000.0, 95))


def seed(data: Path, n: int, stations: int, serials: int, days: int, rng: np.random.Generator) -> float:
    from seed import Version, seed_versions

    from store import open_data_dir

    conn, _ = open_data_dir(data)
    now = time.time()
    st_fx = 1000 + rng.normal(0, 5, stations)  # each station's lens batch differs a little
    vs = []
    owner = rng.permutation(n) % serials  # every serial gets n / serials versions
    for i in range(n):
        k = int(owner[i])
        s = k % stations
        fails = rng.random() < 0.1
        vs.append(Version(f"SN{k:06d}", f"ST{s:03d}", now - float(rng.random()) * days * DAY,
                          fx=float(st_fx[s] + rng.normal(0, 1.5)), cx=float(640 + rng.normal(0, 2)),
                          passed=not fails, failing=("coverage",) if fails else ()))
    vs.sort(key=lambda v: v.t)
    t0 = time.perf_counter()
    seed_versions(conn, vs, rng, batch=2000)
    conn.close()
    return time.perf_counter() - t0


def real_versions(data: Path) -> list[str]:
    """Three real calibrations of serial REAL-1 stored through the worker's
    store path (jobs with images, pipeline result, models)."""
    from calib.config import CalibrationConfig
    from calib.pipeline import run_pipeline
    from calib.types import ImageInput
    from store import open_data_dir
    from store.jobs import NewInput, NewJob, claim_job, create_job
    from store.results import complete_job
    from worker.jobs.common import store_artifacts

    d = datasets_root() / "opencv_samples_stereo_9x6"
    left, right = sorted(d.glob("left*.jpg")), sorted(d.glob("right*.jpg"))
    conn, blobs = open_data_dir(data)
    ids = []
    for views in (left, left[::2], right):
        # no subset search: the drift only needs the models, and the search is most of the solve time
        cfg = CalibrationConfig.model_validate({"board": "chessboard:9x6:0.025", "camera_serials": ["REAL-1"],
                                                "subset": {"method": "none"}})
        images = [ImageInput(p.name, p.read_bytes()) for p in views]
        inputs = [NewInput(0, i, "image", im.name, blobs.put_bytes(im.data), len(im.data), 640, 480)
                  for i, im in enumerate(images)]
        jid, _ = create_job(conn, NewJob("mono", "images", cfg.model_dump(mode="json"), inputs, station="ST000",
                                         camera_serials=["REAL-1"]))
        claim = claim_job(conn, "bench", 600)
        assert claim is not None and claim.job_id == jid
        result = run_pipeline(cfg, [images])
        assert complete_job(conn, claim, store_artifacts(blobs, result, [images]))
        ids.append(jid)
    conn.close()
    return ids


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--versions", type=int, default=100_000)
    ap.add_argument("--stations", type=int, default=200)
    ap.add_argument("--serials", type=int, default=20_000)
    ap.add_argument("--days", type=int, default=90)
    ap.add_argument("--repeat", type=int, default=40)
    a = ap.parse_args()
    import httpx

    rng = np.random.default_rng(17)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        t_seed = seed(data, a.versions, a.stations, a.serials, a.days, rng)
        print(f"seeded {a.versions} versions ({a.stations} stations, {a.serials} serials, {a.days} days) "
              f"through the store API in {t_seed:.1f} s")
        t0 = time.perf_counter()
        real = real_versions(data)
        print(f"3 real calibrations of REAL-1 in {time.perf_counter() - t0:.1f} s")
        from store import open_data_dir
        from store.keys import create_key

        conn, _ = open_data_dir(data)
        token = create_key(conn, station="ST000", scopes="read,fleet")[1]
        conn.close()
        import socket

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        calsvc = REPO / ".venv" / "bin" / "calsvc"
        proc = subprocess.Popen([str(calsvc), "serve", "--data-dir", str(data), "--port", str(port), "--workers", "0"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp, env=dict(os.environ))
        url = f"http://127.0.0.1:{port}"
        try:
            assert wait_healthy(url, 180), "server did not start"
            c = httpx.Client(base_url=url, timeout=60, headers={"Authorization": f"Bearer {token}"})
            since30 = time.time() - 30 * DAY

            def timed(path: str, params: dict | None = None) -> tuple[float, httpx.Response]:
                t = time.perf_counter()
                r = c.get(path, params=params)
                dt = time.perf_counter() - t
                assert r.status_code == 200, (path, r.status_code, r.text[:300])
                return dt, r

            cpu: dict[str, float] = {}

            def series(make, n: int = a.repeat) -> tuple[list[float], httpx.Response]:
                timed(*make(0))  # warm
                out, last = [], None
                c0 = server_cpu_s(proc.pid)
                for i in range(n):
                    t, last = timed(*make(i))
                    out.append(t)
                cpu["last"] = (server_cpu_s(proc.pid) - c0) / n * 1000.0
                return out, last

            rows = []
            base, _ = series(lambda i: ("/healthz", None))
            rows.append(("GET /healthz (baseline)", p95(base), None, cpu["last"]))
            lst, r = series(lambda i: ("/api/v1/calibrations", {"station": f"ST{int(rng.integers(a.stations)):03d}",
                                                                "status": "succeeded", "verdict": "fail",
                                                                "since": str(since30), "limit": 50}))
            rows.append(("list: station+status+verdict+since, 50/page", p95(lst), len(r.json()["items"]), cpu["last"]))
            lst2, r = series(lambda i: ("/api/v1/calibrations", {"verdict": "pass", "limit": 50}))
            rows.append(("list: verdict=pass, 50/page (all stations)", p95(lst2), len(r.json()["items"]), cpu["last"]))
            hist, r = series(lambda i: (f"/api/v1/cameras/SN{int(rng.integers(a.serials)):06d}", None))
            rows.append(("camera history", p95(hist), len(r.json()["versions"]), cpu["last"]))
            fl, r = series(lambda i: ("/api/v1/fleet", {"since": str(since30), "group_by": "station"}), 15)
            rows.append(("/api/v1/fleet, 30 days, by station", p95(fl), r.json()["count"], cpu["last"]))
            fl_all, r = series(lambda i: ("/api/v1/fleet", {"group_by": "station"}), 8)
            rows.append((f"/api/v1/fleet, all {a.versions}, by station", p95(fl_all), r.json()["count"], cpu["last"]))
            drifts, sig = [], []
            c0 = server_cpu_s(proc.pid)
            for x in real:
                for y in real:
                    if x != y:
                        t, r = timed("/api/v1/cameras/REAL-1/drift", {"from": x, "to": y})
                        drifts.append(t)
                        sig.append(r.json()["significant"])
            drift_cpu = (server_cpu_s(proc.pid) - c0) / len(drifts) * 1000.0
            cached, _ = series(lambda i: ("/api/v1/cameras/REAL-1/drift", {"from": real[0], "to": real[1]}), 10)
            rows.append(("drift, two real calibrations (6 pairs, uncached; max)", max(drifts) * 1000, sum(sig),
                         drift_cpu))
            rows.append(("drift, repeated (cached)", p95(cached), None, cpu["last"]))
            # console pages, signed in with the same key
            cc = httpx.Client(base_url=url, timeout=60, follow_redirects=True)
            assert cc.post("/signin", data={"api_key": token}).status_code == 200
            for name, path in (("console: calibrations list", "/?station=ST001"),
                               ("console: camera page (3 real versions + drift maps)", "/console/cameras/REAL-1"),
                               ("console: fleet page (30 days)", "/console/fleet"),
                               ("console: batches page", "/console/batches")):
                cc.get(path)
                ts, size = [], 0
                for _ in range(8 if "fleet" in path else 20):
                    t = time.perf_counter()
                    r = cc.get(path)
                    ts.append(time.perf_counter() - t)
                    assert r.status_code == 200, (path, r.status_code)
                    size = len(r.content)
                rows.append((f"{name} [{size / 1024:.0f} kB]", p95(ts), size, None))
            print(f"{'request':60s} {'p95 ms':>9s} {'x healthz':>9s} {'n':>8s} {'cpu ms':>8s}")
            for name, ms, n, c in rows:
                print(f"{name:60s} {ms:9.1f} {ms / rows[0][1]:9.1f} {'' if n is None else n:>8} "
                      f"{'' if c is None else f'{c:.1f}':>8}")
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    print(json.dumps({"note": "p95 in ms; 'n' = items / versions / rows counted / significant pairs / bytes; 'cpu ms' = the"
                      " server's CPU time per request (mean)"}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
