"""Server memory under hostile input: decode bombs and large unauthenticated
bodies sent in parallel to a real `calsvc serve`.

Sends, all at once (one thread each): 4 uploads holding a 16-bit RGBA
9000x9000 PNG (~630 KB, ~648 MB if decoded), 2 holding an 8-bit 11000x10000
PNG header (over the pixel budget), and 4 unauthenticated 300 MB bodies to
the JSON POST routes (re-run, stereo-error-model, selfcal, cancel) plus 2
authenticated ones over CALSVC_MAX_JSON_BYTES. Prints each answer's status
and the API process's RSS: idle, peak (sampled every 10 ms), and the peak
growth, against the target of 300 MiB above idle.

    .venv/bin/python bench/bench_hostile.py [--rounds 3]
"""
from __future__ import annotations

import argparse
import collections
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
CALSVC = REPO / ".venv" / "bin" / "calsvc"

from bench.common import datasets_root, wait_healthy  # noqa: E402
from tests.hardening.test_hostile_files import deep_rgba_bomb, huge_declared_png  # noqa: E402

BODY_MB = 300


def _rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


def _multipart(boundary: str, files: list[tuple[str, bytes]]) -> bytes:
    out = [f'--{boundary}\r\nContent-Disposition: form-data; name="config"\r\n\r\n'
           f'{json.dumps({"board": "chessboard:9x6:0.025"})}\r\n'.encode()]
    for name, data in files:
        out.append(f'--{boundary}\r\nContent-Disposition: form-data; name="images"; filename="{name}"\r\n'
                   f"Content-Type: image/png\r\n\r\n".encode() + data + b"\r\n")
    out.append(f"--{boundary}--\r\n".encode())
    return b"".join(out)


def _send(port: int, head: str, body: bytes | None, stream_mb: int = 0) -> int:
    """Send a request (``body``, or ``stream_mb`` MB of filler while the server
    lets us); return the answer's status (0 if none)."""
    with socket.create_connection(("127.0.0.1", port), timeout=120) as s:
        s.sendall(head.encode())
        try:
            if body is not None:
                s.sendall(body)
            chunk = b"1" * (1 << 20)
            for _ in range(stream_mb):
                s.sendall(chunk)
        except OSError:
            pass
        data = b""
        try:
            while b"\r\n" not in data:
                got = s.recv(4096)
                if not got:
                    break
                data += got
        except OSError:
            pass
    try:
        return int(data.split(b" ", 2)[1])
    except (IndexError, ValueError):
        return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    from store import open_data_dir
    from store.keys import create_key

    bomb16, budget = deep_rgba_bomb(), huge_declared_png(11_000, 10_000)
    good = [p.read_bytes() for p in sorted((datasets_root() / "opencv_samples_stereo_9x6").glob("left*.jpg"))[:2]]
    with tempfile.TemporaryDirectory(prefix="calsvc-hostile-") as tmp:
        tmp = Path(tmp)
        conn, _ = open_data_dir(tmp / "data")
        token = create_key(conn, station="bench", scopes="submit,read")[1]
        conn.close()
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        proc = subprocess.Popen([str(CALSVC), "serve", "--data-dir", str(tmp / "data"), "--port", str(port),
                                 "--workers", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp)
        try:
            if not wait_healthy(f"http://127.0.0.1:{port}", 120):
                raise SystemExit("server not healthy")
            time.sleep(1.0)
            idle = _rss_kb(proc.pid)
            print(f"server idle RSS {idle / 1024:.1f} MiB; bombs: 16-bit RGBA 9000x9000 PNG {len(bomb16) / 1e3:.0f} KB, "
                  f"11000x10000 PNG header {len(budget)} B; bodies {BODY_MB} MB")
            jid = "0" * 32
            peak, stop = [idle], threading.Event()

            def sample() -> None:
                while not stop.is_set():
                    peak[0] = max(peak[0], _rss_kb(proc.pid))
                    time.sleep(0.01)

            sampler = threading.Thread(target=sample)
            sampler.start()
            statuses: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
            t0 = time.perf_counter()
            for _ in range(a.rounds):
                jobs: list[tuple[str, str, bytes | None, int]] = []
                for i, bomb in enumerate([bomb16] * 4 + [budget] * 2):
                    body = _multipart("b0undary", [(f"g{k}.jpg", g) for k, g in enumerate(good)] + [(f"bomb{i}.png", bomb)])
                    jobs.append(("bomb upload", f"POST /api/v1/calibrations HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer "
                                 f"{token}\r\nContent-Type: multipart/form-data; boundary=b0undary\r\n"
                                 f"Content-Length: {len(body)}\r\n\r\n", body, 0))
                for route in ("rerun", "stereo-error-model", "selfcal", "cancel"):
                    jobs.append((f"no key, {BODY_MB} MB", f"POST /api/v1/calibrations/{jid}/{route} HTTP/1.1\r\nHost: x\r\n"
                                 f"Content-Type: application/json\r\nContent-Length: {BODY_MB << 20}\r\n\r\n", None, BODY_MB))
                for _ in range(2):
                    jobs.append((f"key, {BODY_MB} MB declared", f"POST /api/v1/calibrations/{jid}/rerun HTTP/1.1\r\nHost: x\r\n"
                                 f"Authorization: Bearer {token}\r\nContent-Type: application/json\r\n"
                                 f"Content-Length: {BODY_MB << 20}\r\n\r\n", None, BODY_MB))

                def run(job: tuple[str, str, bytes | None, int]) -> None:
                    statuses[job[0]][_send(port, job[1], job[2], job[3])] += 1

                threads = [threading.Thread(target=run, args=(j,)) for j in jobs]
                for th in threads:
                    th.start()
                for th in threads:
                    th.join()
            stop.set()
            sampler.join()
            dt = time.perf_counter() - t0
            for kind, counts in statuses.items():
                print(f"  {kind}: " + ", ".join(f"{n} x {st or 'no answer'}" for st, n in sorted(counts.items())))
            growth = (peak[0] - idle) / 1024
            print(f"{a.rounds} round(s) in {dt:.1f} s; server peak RSS {peak[0] / 1024:.1f} MiB = +{growth:.1f} MiB "
                  f"over idle (target < 300 MiB: {'met' if growth < 300 else 'MISSED'})")
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
