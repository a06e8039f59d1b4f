"""Upload throughput and server memory while receiving.

Starts a real `calsvc serve` (no workers, so only the upload path runs) on a
temp data dir, uploads 20 x ~5 MB valid JPEG images in one multipart request
(sent from the files with sendfile(), so the client is not the limit), and prints MB/s plus the server
process's RSS: idle, peak while receiving (sampled every 10 ms, and the
kernel's VmHWM high-water mark), and the peak growth relative to the upload
size. A server that buffered whole uploads would grow by >= the upload size.
It prints the server's CPU seconds per upload too (all its threads): on a
loaded machine the rate says more about the other work than about the
server, its CPU time less so.

Baseline of the same run: the same bytes sent by the same client machinery
over a plain loopback TCP socket to a receiver that reads them into a file
(the raw socket rate, what the machine can move at all).

    .venv/bin/python bench/bench_upload.py [--images 20] [--mb 5] [--repeat 3]
"""
from __future__ import annotations

import argparse
import http.client
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import httpx
import numpy as np

REPO = Path(__file__).resolve().parent.parent
CALSVC = REPO / ".venv" / "bin" / "calsvc"


def _rss_kb(pid: int, field: str = "VmRSS") -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"no {field} for pid {pid}")


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds the process has used so far."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def make_images(d: Path, n: int, mb: float, seed: int = 0) -> list[Path]:
    """n colour JPEGs of about ``mb`` MB each (smoothed noise at quality 95,
    about what a 20 Mpixel station camera writes)."""
    rng = np.random.default_rng(seed)
    side = int(np.sqrt(mb * 1e6 / 0.62))  # ~0.62 byte per pixel at this quality
    paths = []
    for i in range(n):
        img = rng.integers(0, 256, size=(side // 4, side // 4, 3), dtype=np.uint8)
        img = cv2.resize(img, (side, side), interpolation=cv2.INTER_LINEAR)
        p = d / f"img{i:02d}.jpg"
        cv2.imwrite(str(p), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
        paths.append(p)
    return paths


def post_multipart(url: str, headers: dict[str, str], fields: dict[str, str],
                   files: list[tuple[str, Path, str]]) -> tuple[int, bytes]:
    """POST a multipart/form-data body with the files sent by sendfile()
    (as curl would: the client must not be what limits the rate). files:
    (field, path, content type). Returns (status, body)."""
    host, port = url.removeprefix("http://").split("/")[0].split(":")
    path = "/" + url.removeprefix("http://").split("/", 1)[1]
    boundary = "calsvc-bench-" + os.urandom(8).hex()
    pre = b"".join(f'--{boundary}\r\nContent-Disposition: form-data; name="{k}"\r\n\r\n{v}\r\n'.encode()
                   for k, v in fields.items())
    heads = [(f'--{boundary}\r\nContent-Disposition: form-data; name="{fld}"; filename="{p.name}"\r\n'
              f"Content-Type: {ctype}\r\n\r\n").encode() for fld, p, ctype in files]
    end = f"\r\n--{boundary}--\r\n".encode()
    length = (len(pre) + sum(len(h) + p.stat().st_size for h, (_, p, _) in zip(heads, files, strict=True))
              + 2 * (len(files) - 1) + len(end))
    head = (f"POST {path} HTTP/1.1\r\nHost: {host}:{port}\r\nContent-Length: {length}\r\n"
            f"Content-Type: multipart/form-data; boundary={boundary}\r\n"
            + "".join(f"{k}: {v}\r\n" for k, v in headers.items()) + "\r\n").encode()
    with socket.create_connection((host, int(port))) as s:
        s.sendall(head + pre)
        for i, (h, (_, p, _)) in enumerate(zip(heads, files, strict=True)):
            s.sendall((b"\r\n" if i else b"") + h)
            with open(p, "rb") as f:
                s.sendfile(f)
        s.sendall(end)
        r = http.client.HTTPResponse(s)
        r.begin()
        return r.status, r.read()


def raw_socket_rate(paths: list[Path], sink: Path) -> float:
    """MB/s of sending the files' bytes over a loopback TCP socket to a
    thread that writes them to ``sink`` (the baseline)."""
    total = sum(p.stat().st_size for p in paths)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)

    def receive() -> None:
        conn, _ = srv.accept()
        buf = bytearray(1 << 20)
        view = memoryview(buf)
        with conn, open(sink, "wb") as out:
            while True:
                n = conn.recv_into(buf)
                if not n:
                    break
                out.write(view[:n])

    th = threading.Thread(target=receive)
    th.start()
    t0 = time.perf_counter()
    with socket.create_connection(srv.getsockname()) as c:
        for p in paths:
            with open(p, "rb") as f:
                c.sendfile(f)
    th.join()
    dt = time.perf_counter() - t0
    srv.close()
    assert sink.stat().st_size == total
    sink.unlink()
    return total / 1e6 / dt


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=20)
    ap.add_argument("--mb", type=float, default=5.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        imgs = make_images(tmp, a.images, a.mb)
        total = sum(p.stat().st_size for p in imgs)
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        env = {**os.environ, "CALSVC_MAX_UPLOAD_BYTES": str(4 * total)}
        token = subprocess.run([str(CALSVC), "keys", "create", "--data-dir", str(tmp / "data"), "--station", "bench",
                                "--scope", "submit,read"], env=env, check=True, capture_output=True,
                               text=True).stdout.strip().splitlines()[-1]
        auth = {"Authorization": f"Bearer {token}"}
        proc = subprocess.Popen([str(CALSVC), "serve", "--data-dir", str(tmp / "data"), "--port", str(port),
                                 "--workers", "0"], env=env, stdout=subprocess.DEVNULL,
                                stderr=open(tmp / "serve.log", "wb"))
        url = f"http://127.0.0.1:{port}"
        try:
            for _ in range(200):
                try:
                    if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    time.sleep(0.1)
            idle_kb = _rss_kb(proc.pid)
            print(f"upload: {a.images} images, {total / 1e6:.1f} MB per request; server idle RSS {idle_kb / 1024:.1f} MiB")
            rates, peaks, raw, cpus = [], [], [], []
            for rep in range(a.repeat):
                raw.append(raw_socket_rate(imgs, tmp / "sink.bin"))
                peak = [0]
                stop = threading.Event()

                def sample(stop: threading.Event = stop, peak: list[int] = peak) -> None:
                    while not stop.is_set():
                        peak[0] = max(peak[0], _rss_kb(proc.pid))
                        time.sleep(0.01)

                th = threading.Thread(target=sample)
                th.start()
                c0, t0 = _cpu_s(proc.pid), time.perf_counter()
                status, body = post_multipart(url + "/api/v1/calibrations", auth,
                                              {"config": json.dumps({"board": "chessboard:9x6:0.025"})},
                                              [("images", p, "image/jpeg") for p in imgs])
                dt = time.perf_counter() - t0
                cpus.append(_cpu_s(proc.pid) - c0)
                stop.set()
                th.join()
                assert status == 202, body
                rates.append(total / 1e6 / dt)
                peaks.append(peak[0])
                print(f"  run {rep + 1}: raw socket {raw[-1]:.0f} MB/s; upload {dt:.2f} s, {total / 1e6 / dt:.1f} MB/s, "
                      f"server CPU {cpus[-1]:.2f} s, peak RSS {peak[0] / 1024:.1f} MiB "
                      f"(+{(peak[0] - idle_kb) / 1024:.1f} MiB over idle)")
            hwm = _rss_kb(proc.pid, "VmHWM")
            growth = (max(peaks) - idle_kb) * 1024
            med, raw_med = sorted(rates)[len(rates) // 2], sorted(raw)[len(raw) // 2]
            print(f"throughput: median {med:.1f} MB/s (header check of every image, fsync, blob store and the DB "
                  f"transaction); raw loopback socket median {raw_med:.0f} MB/s in the same run "
                  f"(upload = {med / raw_med:.2f} x raw); target 300 MB/s: {'met' if med >= 300 else 'MISSED'}")
            print(f"server CPU per upload: median {sorted(cpus)[len(cpus) // 2]:.2f} s (user + system, all its "
                  f"threads; load average {os.getloadavg()[0]:.1f})")
            print(f"server peak RSS {max(peaks) / 1024:.1f} MiB (VmHWM {hwm / 1024:.1f} MiB); growth while "
                  f"receiving = {growth / total:.2f} x the upload size "
                  f"({'streams to disk' if growth < 0.5 * total else 'HOLDS UPLOADS IN MEMORY'})")
            for line in (tmp / "serve.log").read_text().splitlines():
                if "checked and stored" in line:
                    print("  server:", line.split("INFO ", 1)[-1])
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
