"""``calsvc demo``: calibrate a synthetic camera through the real service.

Renders chessboard images seen by a known camera (``calib.testing.synthetic``),
submits them over HTTP (multipart ``POST /api/v1/calibrations``) to the
service at ``--url`` or, without ``--url``, to an embedded one started here
(``calsvc serve`` as a subprocess on ``--port``, default a free one, with its
own data dir ``--data-dir``, default ./var-demo, never the service's ./var),
follows the job to its end and prints the report URL and the recovered vs
true intrinsics. The embedded service is stopped at the end unless
``--keep-serving`` is given; the report is also saved under the data dir so
it outlives it. Only the standard library speaks HTTP here (urllib), so the
demo runs on the plain set-up (no test extra).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from service import serve_process
from service.cli_console import Console

DEMO_DATA_DIR = "./var-demo"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``demo`` on an ``argparse`` subparsers object."""
    p = subparsers.add_parser("demo", help="calibrate a synthetic camera through a running or embedded service",
                              description=__doc__.split("\n\n")[0].replace("``", ""))
    p.add_argument("--url", default=None, help="base URL of a running service (default: start an embedded one)")
    p.add_argument("--data-dir", default=DEMO_DATA_DIR,
                   help=f"data dir of the embedded service (default {DEMO_DATA_DIR}: its own, not the service's)")
    p.add_argument("--port", type=int, default=0,
                   help="port of the embedded service on 127.0.0.1 (default 0: a free one)")
    p.add_argument("--board", default="chessboard:9x6:0.03", help="board string (chessboard)")
    p.add_argument("--lensmodel", default="LENSMODEL_OPENCV8", help="lens model of the true camera and the solve")
    p.add_argument("--backend", choices=("mrcal", "opencv"), default="mrcal")
    p.add_argument("--views", type=int, default=16, help="number of rendered board images")
    p.add_argument("--imagersize", nargs=2, type=int, default=(1280, 800), metavar=("W", "H"))
    p.add_argument("--seed", type=int, default=0, help="seed of the poses and the image noise")
    p.add_argument("--workers", type=int, default=1, help="worker processes of the embedded service")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds to wait for the job")
    p.add_argument("--wait", type=float, default=None, metavar="S",
                   help="seconds to wait for /healthz (default 10 with --url, 60 embedded)")
    p.add_argument("--token", default=os.environ.get("CALSVC_TOKEN"),
                   help="API key for --url (env CALSVC_TOKEN), e.g. from `calsvc keys create --station line3`")
    p.add_argument("--station", default=None,
                   help="config.station of the job (default: none, so a station key's own station is used)")
    p.add_argument("--keep-serving", action="store_true", help="leave the embedded service running (Ctrl-C stops)")
    p.add_argument("--json", action="store_true", help="print a JSON summary to stdout instead of text")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Execute ``calsvc demo``; returns the process exit status."""
    if args.views < 3:
        _err("error: --views must be at least 3")
        return 2
    if args.url and args.port:
        _err("error: --port is the embedded service's; with --url the port is in the URL")
        return 2
    try:
        truth, files = render_dataset(args.board, args.lensmodel, tuple(args.imagersize), args.views, args.seed)
    except Exception as e:  # noqa: BLE001 - unknown board / lens model without a truth camera
        _err(f"error: cannot render the demo images: {e}")
        return 2
    # no "station" unless asked: a station key's jobs belong to its station
    config: dict[str, Any] = {"board": args.board, "lensmodel": args.lensmodel, "backend": args.backend,
                              "seed": args.seed}
    if args.station:
        config["station"] = args.station
    try:
        with _service(args) as base:
            token = args.token if args.url else (args.token or _embedded_token(Path(args.data_dir)))
            client = HttpClient(base, token)
            job = submit(client, config, files)
            _err(f"submitted job {job['id']} ({len(files)} images)")
            final = wait_for_job(client, job["id"], args.timeout)
            report_url = _report_url(client, base, job["id"])
            saved = None
            if final["status"] == "succeeded":
                saved = _save_report(client, job["id"], Path(args.data_dir))
            out = summarise(final, truth, report_url, saved)
            out["embedded"] = args.url is None and not args.keep_serving
            if args.json:
                sys.stdout.write(json.dumps(out) + "\n")
            else:
                sys.stdout.write(summary_text(out))
            sys.stdout.flush()
            if args.keep_serving and args.url is None and final["status"] == "succeeded":
                _err(f"serving at {base} until Ctrl-C")
                _wait_forever()
            return 0 if final["status"] == "succeeded" else 1
    except DemoError as e:
        _err(f"error: {e}")
        return 1


class DemoError(Exception):
    pass


class HttpClient:
    """The few HTTP calls the demo makes, on urllib (standard library).
    Answers are (status, body bytes); a connection failure is a DemoError."""

    def __init__(self, base: str, token: str | None, timeout: float = 60.0) -> None:
        self.base, self.timeout = base.rstrip("/"), timeout
        self.headers = {"Authorization": f"Bearer {token}"} if token else {}

    def request(self, method: str, path: str, body: bytes | None = None,
                headers: dict[str, str] | None = None) -> tuple[int, bytes]:
        import urllib.error
        import urllib.request

        req = urllib.request.Request(self.base + path, data=body, method=method,
                                     headers={**self.headers, **(headers or {})})
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:  # 4xx / 5xx: an answer, not a failure to connect
            return e.code, e.read()
        except (urllib.error.URLError, OSError) as e:
            raise DemoError(f"HTTP {method} {self.base + path}: {getattr(e, 'reason', e)}") from None

    def get(self, path: str) -> tuple[int, bytes]:
        return self.request("GET", path)

    def get_json(self, path: str) -> tuple[int, Any]:
        status, body = self.get(path)
        try:
            return status, json.loads(body)
        except ValueError:
            return status, None

    def post_multipart(self, path: str, fields: dict[str, str],
                       files: list[tuple[str, str, bytes, str]]) -> tuple[int, bytes]:
        """fields: name -> text; files: (field, file name, bytes, media type)."""
        boundary = "calsvc-demo-" + os.urandom(12).hex()
        parts = []
        for name, value in fields.items():
            parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n'.encode()
                         + value.encode() + b"\r\n")
        for field, fname, data, media in files:
            parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="{field}"; filename="{fname}"\r\n'
                         f"Content-Type: {media}\r\n\r\n".encode() + data + b"\r\n")
        body = b"".join(parts) + f"--{boundary}--\r\n".encode()
        return self.request("POST", path, body, {"Content-Type": f"multipart/form-data; boundary={boundary}"})


def render_dataset(board_str: str, lensmodel: str, imagersize: tuple[int, int], n_views: int,
                   seed: int) -> tuple[Any, list[tuple[str, bytes]]]:
    """Render the synthetic image set: (true mrcal.cameramodel, [(name, PNG bytes)])."""
    import cv2

    from calib.boards import parse_board
    from calib.testing import synthetic

    board = parse_board(board_str)
    if board.kind != "chessboard":
        raise ValueError("the demo renders chessboards only")
    truth = synthetic.truth_model(lensmodel, imagersize)
    t = time.perf_counter()
    images, _, _ = synthetic.render_views(truth, board, n_views, seed)
    files = []
    for name, img in images:
        ok, enc = cv2.imencode(".png", img)
        if not ok:
            raise RuntimeError(f"PNG encoding failed for {name}")
        files.append((name, enc.tobytes()))
    _err(f"rendered {n_views} images {imagersize[0]}x{imagersize[1]} in {time.perf_counter() - t:.1f} s")
    return truth, files


def submit(client: HttpClient, config: dict[str, Any], files: list[tuple[str, bytes]]) -> dict[str, Any]:
    """POST the job; returns the 202 body {"id", "status"}."""
    status, body = client.post_multipart("/api/v1/calibrations", {"config": json.dumps(config)},
                                         [("images", name, data, "image/png") for name, data in files])
    if status not in (200, 202):
        raise DemoError(f"submit answered {status}: {body[:500].decode(errors='replace')}")
    return json.loads(body)


def wait_for_job(client: HttpClient, job_id: str, timeout_s: float, console: Console | None = None) -> dict[str, Any]:
    """Poll GET /api/v1/calibrations/{id} until it leaves queued/running;
    progress goes to stderr (a bar on a terminal, a line per stage
    otherwise). Returns the final job body."""
    console = console or Console("calsvc demo")
    t_end = time.monotonic() + timeout_s
    try:
        while True:
            status, job = client.get_json(f"/api/v1/calibrations/{job_id}")
            if status != 200 or not isinstance(job, dict):
                raise DemoError(f"GET job answered {status}: {str(job)[:300]}")
            prog = job.get("progress") or {}
            if job["status"] == "queued":
                console.progress("queued", 0, 0)
            elif prog.get("stage"):
                console.progress(str(prog["stage"]), int(prog.get("done") or 0), int(prog.get("total") or 0))
            if job["status"] not in ("queued", "running"):
                console.close()
                if job["status"] != "succeeded":
                    err = job.get("error") or {}
                    console.message(f"job {job['status']}: {err.get('code', '')} {err.get('message', '')}")
                return job
            if time.monotonic() > t_end:
                raise DemoError(f"job {job_id} not finished after {timeout_s:.0f} s (status {job['status']})")
            time.sleep(0.3)
    finally:
        console.close()


def summarise(job: dict[str, Any], truth, report_url: str, saved: Path | None) -> dict[str, Any]:
    """Recovered vs true intrinsics (px) and the report location."""
    out: dict[str, Any] = {"id": job["id"], "status": job["status"], "report_url": report_url,
                           "report_file": str(saved) if saved else None, "error": job.get("error")}
    lensmodel, true_intr = truth.intrinsics()
    out["true"] = {"lensmodel": lensmodel, "intrinsics": [float(x) for x in true_intr]}
    doc = job.get("result") or {}
    cams = doc.get("cameras") or []
    if cams:
        c = cams[0]
        rec = [float(x) for x in c.get("intrinsics") or []]
        out["recovered"] = {"lensmodel": c.get("lensmodel"), "intrinsics": rec, "rms_px": c.get("rms_px"),
                            "images_used": len(c.get("images_used") or []),
                            "images_rejected": c.get("images_rejected") or []}
        n = min(4, len(rec))
        out["core_error_px"] = {k: rec[i] - float(true_intr[i]) for i, k in enumerate(("fx", "fy", "cx", "cy")[:n])}
    return out


def summary_text(s: dict[str, Any]) -> str:
    lines = [f"job {s['id']}: {s['status']}",
             f"report: {s['report_url']}" + (" (the embedded service is stopped now; --keep-serving keeps it)"
                                             if s.get("embedded") else "")]
    if s.get("report_file"):
        lines.append(f"report saved: {s['report_file']}")
    if s.get("recovered"):
        rec, tru = s["recovered"]["intrinsics"], s["true"]["intrinsics"]
        lines.append(f"{'':4}{'true':>12}{'recovered':>12}{'error':>10}  (px)")
        for i, k in enumerate(("fx", "fy", "cx", "cy")):
            if i < len(rec):
                lines.append(f"{k:4}{tru[i]:12.3f}{rec[i]:12.3f}{rec[i] - tru[i]:+10.3f}")
        rms = s["recovered"]["rms_px"]
        lines.append(f"rms {rms if rms is None else format(rms, '.4f')} px over "
                     f"{s['recovered']['images_used']} images")
    elif s.get("error"):
        lines.append(f"error: {s['error']}")
    return "\n".join(lines) + "\n"


def _embedded_token(data_dir: Path) -> str | None:
    """A submit+read API key for station "demo" in the embedded service's
    data dir (the service requires keys unless CALSVC_AUTH=off)."""
    from service.cli_keys import create_key_token

    return create_key_token(data_dir, station="demo", scopes="submit,read", label="calsvc demo")


def _report_url(client: HttpClient, base: str, job_id: str) -> str:
    """A browser-openable report URL: the signed, expiring link when the
    service offers one (no API key needed to open it), else /reports/{id}."""
    status, link = client.get_json(f"/api/v1/calibrations/{job_id}/report-link")
    if status == 200 and isinstance(link, dict) and isinstance(link.get("url"), str):
        return link["url"]
    return f"{base}/reports/{job_id}"


def _save_report(client: HttpClient, job_id: str, data_dir: Path) -> Path | None:
    status, body = client.get(f"/reports/{job_id}")
    if status != 200:
        _err(f"warning: report answered {status}: {body[:200].decode(errors='replace')}")
        return None
    d = data_dir / "demo"
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"report-{job_id}.html"
    path.write_bytes(body)
    return path.resolve()


@contextmanager
def _service(args: argparse.Namespace) -> Iterator[str]:
    """Yields the base URL: --url as given, or an embedded service's."""
    if args.url:
        base = args.url.rstrip("/")
        _wait_healthy(base, args.wait if args.wait is not None else 10.0)
        yield base
        return
    log = Path(tempfile.NamedTemporaryFile(prefix="calsvc-demo-serve-", suffix=".log", delete=False).name)
    port = args.port or serve_process.free_port()
    cmd = serve_process.serve_command(str(args.data_dir), port, args.workers)
    _err(f"starting embedded service: {' '.join(cmd)} (log {log})")
    try:
        sp = serve_process.start_serve(args.data_dir, port=port, workers=args.workers, log=log,
                                       timeout_s=args.wait if args.wait is not None else 60.0)
    except serve_process.ServeNotReady as e:
        raise DemoError(f"embedded service: {e}") from None
    try:
        yield sp.url
    finally:
        sp.stop(10.0, group=True)


def _wait_healthy(base: str, timeout_s: float) -> None:
    try:
        serve_process.wait_healthy(base, timeout_s, interval_s=0.2)
    except serve_process.ServeNotReady as e:
        raise DemoError(str(e).strip()) from None


def _wait_forever() -> None:
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass


def _err(msg: str) -> None:
    print(f"calsvc demo: {msg}", file=sys.stderr, flush=True)

