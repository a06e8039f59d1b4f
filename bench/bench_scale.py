"""Scale-out figures on both store backends (SQLite + local workers;
PostgreSQL + procrastinate), one run:

1. jobs/hour with 1, 2 and 3 `calsvc worker` processes behind one
   `calsvc serve --workers 0` (real 4-image calibrations of the 9x6 set,
   LENSMODEL_OPENCV4), every job must succeed;
2. submit -> claimed latency p50/p99 (``jobs.started_at - created_at``),
   jobs submitted one at a time to idle workers;
3. API status p99 (GET /api/v1/calibrations/{id}) from 20 concurrent
   stations while the 3-worker run is busy;
4. queue overhead per job in-process, without any computation: claim (on
   PostgreSQL procrastinate's fetch + the row claim) + a progress write +
   the terminal status write (+ procrastinate's finish), p50/p99.

On 2 cores, 3 workers cannot be 3x one worker: a job is CPU-bound (corner
detection, the solve), so throughput tops out at about the core count; the
ratio printed is that bound, not a queue limit (README).

    .venv/bin/python bench/bench_scale.py                 # 12 jobs per worker count, both backends
    .venv/bin/python bench/bench_scale.py --jobs 3 --backends postgresql   # smoke
    .venv/bin/python bench/bench_scale.py --overhead-only                  # part 4 only, with its parts
PostgreSQL: CALSVC_TEST_PG (default postgresql://postgres@127.0.0.1:5432/postgres);
the run creates and drops its own database.
"""
from __future__ import annotations

import argparse
import json
import os
import secrets
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
CALSVC = REPO / ".venv" / "bin" / "calsvc"
from bench.common import datasets_root, wait_healthy  # noqa: E402

BOARD = "chessboard:9x6:0.025"
PG_ADMIN = os.environ.get("CALSVC_TEST_PG", "postgresql://postgres@127.0.0.1:5432/postgres")


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))] if xs else float("nan")


def images(k: int, n: int = 4) -> list:
    paths = sorted((datasets_root() / "opencv_samples_stereo_9x6").glob("left*.jpg"))
    return [("images", (p.name, p.read_bytes(), "image/jpeg")) for p in (paths[(k + j) % len(paths)] for j in range(n))]


class Cluster:
    """One API server and N worker processes on a data dir (and database)."""

    def __init__(self, root: Path, env: dict[str, str]) -> None:
        self.root, self.env = root, env
        self.data = root / "data"
        self.data.mkdir(parents=True)
        out = subprocess.run([str(CALSVC), "keys", "create", "--data-dir", str(self.data), "--scope", "admin"],
                             env=env, capture_output=True, text=True, check=True, cwd=root)
        self.token = out.stdout.strip().splitlines()[-1]
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.api = subprocess.Popen([str(CALSVC), "serve", "--data-dir", str(self.data), "--port", str(self.port),
                                     "--workers", "0"], env=env, cwd=root,
                                    stdout=open(root / "api.log", "wb"), stderr=subprocess.STDOUT)
        if not wait_healthy(self.url, 300):
            raise SystemExit(f"API server did not start:\n{(root / 'api.log').read_text()[-2000:]}")
        self.workers: list[subprocess.Popen] = []

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers={"Authorization": f"Bearer {self.token}"}, timeout=60)

    def start_workers(self, n: int) -> None:
        for _ in range(n):
            log = open(self.root / f"worker-{len(self.workers)}.log", "wb")
            self.workers.append(subprocess.Popen([str(CALSVC), "worker", "--data-dir", str(self.data)],
                                                 env=self.env, cwd=self.root, stdout=log, stderr=subprocess.STDOUT))
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:  # all registered (they log in the workers table when ready)
            if self.live_workers() >= n:
                return
            time.sleep(0.5)
        raise SystemExit("workers did not start")

    def live_workers(self) -> int:
        from store import connect_data_dir

        conn = connect_data_dir(self.data)
        try:
            return int(conn.execute("SELECT COUNT(*) FROM workers WHERE stopped_at IS NULL AND heartbeat_at > ?",
                                    (time.time() - 15,)).fetchone()[0])
        finally:
            conn.close()

    def stop_workers(self) -> None:
        for p in self.workers:
            p.send_signal(signal.SIGTERM)
        for p in self.workers:
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
        self.workers = []

    def close(self) -> None:
        self.stop_workers()
        self.api.send_signal(signal.SIGTERM)
        try:
            self.api.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.api.kill()

    def submit(self, c: httpx.Client, k: int) -> str:
        r = c.post("/api/v1/calibrations", files=images(k),
                   data={"config": json.dumps({"board": BOARD, "lensmodel": "LENSMODEL_OPENCV4", "seed": k})})
        assert r.status_code == 202, r.text
        return r.json()["id"]

    def rows(self, ids: list[str]) -> list[dict]:
        from store import connect_data_dir

        conn = connect_data_dir(self.data)
        try:
            q = ",".join("?" * len(ids))
            return [dict(r) for r in conn.execute(
                f"SELECT id, status, created_at, started_at, finished_at FROM jobs WHERE id IN ({q})", ids)]
        finally:
            conn.close()

    def wait_done(self, ids: list[str], timeout: float = 1800) -> list[dict]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rows = self.rows(ids)
            if all(r["status"] in ("succeeded", "failed", "cancelled") for r in rows):
                bad = [r for r in rows if r["status"] != "succeeded"]
                if bad:
                    raise SystemExit(f"jobs did not succeed: {bad}")
                return rows
            time.sleep(0.3)
        raise SystemExit("jobs not finished in time")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def status_load(cl: Cluster, ids: list[str], stations: int, stop: threading.Event) -> list[float]:
    lat: list[float] = []
    lock = threading.Lock()

    def station(i: int) -> None:
        with cl.client() as c:
            while not stop.is_set():
                t0 = time.perf_counter()
                r = c.get(f"/api/v1/calibrations/{ids[i % len(ids)]}")
                dt = time.perf_counter() - t0
                assert r.status_code == 200
                with lock:
                    lat.append(dt)
                time.sleep(0.05)

    ts = [threading.Thread(target=station, args=(i,), daemon=True) for i in range(stations)]
    for t in ts:
        t.start()
    stop.wait()
    for t in ts:
        t.join(30)
    return lat


OVERHEAD_PARTS = ("fetch", "claim", "progress", "terminal", "finish")


def queue_overhead(data_dir: Path, n: int) -> dict[str, list[float]]:
    """Seconds per job of claim + one progress write + the terminal write,
    in this process, on the data dir's backend (no computation): "total",
    each part (``OVERHEAD_PARTS``; fetch and finish are procrastinate's, on
    PostgreSQL only), and "round_trip", a ``SELECT 1`` on the store's
    connection measured between the jobs (the baseline of the same run)."""
    from store import connect_data_dir, migrate
    from store.db import dialect
    from store.jobs import NewJob, claim_job, claim_job_by_id, create_job, fail_job, set_progress
    from store.queue import QUEUE

    conn = connect_data_dir(data_dir)
    migrate(conn)
    pg = dialect(conn) == "postgresql"
    qconn = conn
    if pg:  # procrastinate's statements on a connection of its own, set up as the worker's (no WAL flush wait)
        import psycopg

        from store.db import database_url, pg_conninfo

        conninfo, schema = pg_conninfo(database_url(data_dir))
        qconn = psycopg.connect(conninfo, autocommit=True, options=f"-c synchronous_commit=off -c search_path={schema}")
    for _ in range(n):
        create_job(conn, NewJob(mode="mono", input_kind="images", config={"board": BOARD}, inputs=[]))
    pw = qconn.execute("SELECT worker_id FROM procrastinate_register_worker_v1()").fetchone()[0] if pg else None
    out: dict[str, list[float]] = {k: [] for k in ("total", "round_trip", *OVERHEAD_PARTS)}
    for _ in range(n):
        t = [time.perf_counter()]
        if pg:
            qj = qconn.execute("SELECT id, args FROM procrastinate_fetch_job_v2(ARRAY[%s]::varchar[], %s)",
                               (QUEUE, pw)).fetchone()
            t.append(time.perf_counter())
            claim = claim_job_by_id(conn, qj[1]["job_id"], "bench", 30.0)
        else:
            t.append(time.perf_counter())
            claim = claim_job(conn, "bench", 30.0)
        t.append(time.perf_counter())
        assert claim is not None and not isinstance(claim, str)
        set_progress(conn, claim, "detect", 1, 4)
        t.append(time.perf_counter())
        fail_job(conn, claim, "bench", "queue overhead run")
        t.append(time.perf_counter())
        if pg:
            qconn.execute("SELECT procrastinate_finish_job_v1(%s, 'succeeded', true)", (qj[0],))
        t.append(time.perf_counter())
        out["total"].append(t[-1] - t[0])
        for k, a, b in zip(OVERHEAD_PARTS, t[:-1], t[1:], strict=True):
            out[k].append(b - a)
        r0 = time.perf_counter()
        conn.execute("SELECT 1").fetchone()
        out["round_trip"].append(time.perf_counter() - r0)
    conn.close()
    if pg:
        qconn.close()
    return out


def run_backend(backend: str, args: argparse.Namespace, root: Path) -> dict:
    env = {**os.environ, "CALSVC_LEASE_SECONDS": "10", "CALSVC_POLL_SECONDS": "0.2", "CALSVC_AUTH": "on"}
    env.pop("CALSVC_DATABASE_URL", None)
    dbname = None
    if backend == "postgresql":
        import psycopg

        dbname = f"calsvc_bench_{os.getpid()}_{secrets.token_hex(3)}"
        with psycopg.connect(PG_ADMIN, autocommit=True) as c:
            c.execute(f"CREATE DATABASE {dbname}")
        env["CALSVC_DATABASE_URL"] = PG_ADMIN.rsplit("/", 1)[0] + f"/{dbname}?schema={{data_dir}}"
    os.environ.pop("CALSVC_DATABASE_URL", None)
    if "CALSVC_DATABASE_URL" in env:
        os.environ["CALSVC_DATABASE_URL"] = env["CALSVC_DATABASE_URL"]
    out: dict = {"backend": backend}
    try:
        overhead = queue_overhead(root / f"{backend}-overhead", args.overhead_jobs)
        out["queue_overhead_ms_p50"] = 1000 * pct(overhead["total"], 50)
        out["queue_overhead_ms_p99"] = 1000 * pct(overhead["total"], 99)
        for part in (*OVERHEAD_PARTS, "round_trip"):
            out[f"overhead_{part}_ms_p50"] = 1000 * pct(overhead[part], 50)
        if args.overhead_only:
            return out
        cl = Cluster(root / backend, env)
        try:
            with cl.client() as c:
                k = 0
                for w in (1, 2, 3):
                    cl.start_workers(w)
                    stop = threading.Event()
                    lat: list[float] = []
                    ids: list[str] = []
                    t_sub = time.time()
                    for _ in range(args.jobs):
                        ids.append(cl.submit(c, k))
                        k += 1
                    if w == 3:
                        lt = threading.Thread(target=lambda lat=lat, ids=ids, stop=stop: lat.extend(
                            status_load(cl, ids, args.stations, stop)))
                        lt.start()
                    rows = cl.wait_done(ids)
                    if w == 3:
                        stop.set()
                        lt.join()
                        out["status_ms_p50"] = 1000 * pct(lat, 50)
                        out["status_ms_p99"] = 1000 * pct(lat, 99)
                        out["status_requests"] = len(lat)
                    span = max(r["finished_at"] for r in rows) - t_sub
                    out[f"jobs_per_hour_{w}w"] = 3600 * len(rows) / span
                    cl.stop_workers()
                # latency to a claim: one job at a time, idle workers
                cl.start_workers(3)
                lats = []
                for _ in range(args.latency_jobs):
                    jid = cl.submit(c, k)
                    k += 1
                    r = cl.wait_done([jid])[0]
                    lats.append(r["started_at"] - r["created_at"])
                out["submit_to_claimed_ms_p50"] = 1000 * pct(lats, 50)
                out["submit_to_claimed_ms_p99"] = 1000 * pct(lats, 99)
        finally:
            cl.close()
    finally:
        if dbname:
            import psycopg

            from store.db import close_pools

            close_pools()
            with psycopg.connect(PG_ADMIN, autocommit=True) as c:
                c.execute(f"DROP DATABASE IF EXISTS {dbname} WITH (FORCE)")
    if "jobs_per_hour_1w" in out:
        out["ratio_3w_1w"] = out["jobs_per_hour_3w"] / out["jobs_per_hour_1w"]
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--jobs", type=int, default=12, help="jobs per worker count")
    p.add_argument("--latency-jobs", type=int, default=20)
    p.add_argument("--overhead-jobs", type=int, default=200)
    p.add_argument("--stations", type=int, default=20)
    p.add_argument("--backends", default="sqlite,postgresql")
    p.add_argument("--overhead-only", action="store_true", help="only the queue overhead (part 4)")
    args = p.parse_args()
    results = []
    with tempfile.TemporaryDirectory(prefix="bench-scale-") as tmp:
        for b in args.backends.split(","):
            results.append(run_backend(b, args, Path(tmp)))
    print(f"bench_scale: {args.jobs} jobs per worker count, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.1f}")
    keys = ["jobs_per_hour_1w", "jobs_per_hour_2w", "jobs_per_hour_3w", "ratio_3w_1w", "submit_to_claimed_ms_p50",
            "submit_to_claimed_ms_p99", "status_ms_p50", "status_ms_p99", "status_requests",
            "queue_overhead_ms_p50", "queue_overhead_ms_p99",
            *(f"overhead_{part}_ms_p50" for part in (*OVERHEAD_PARTS, "round_trip"))]
    keys = [k for k in keys if all(k in r for r in results)]
    print(f"{'':28s}" + "".join(f"{r['backend']:>14s}" for r in results))
    for key in keys:
        print(f"{key:28s}" + "".join(f"{r[key]:14.1f}" for r in results))
    print(json.dumps(results))
    pg = [r for r in results if r["backend"] == "postgresql"]
    if pg and pg[0]["queue_overhead_ms_p50"] >= 20:
        print("queue overhead p50 on PostgreSQL is not under 20 ms", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
