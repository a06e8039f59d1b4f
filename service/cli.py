"""The ``calsvc`` console script: serve, worker, migrate here, and the
commands with modules of their own (calibrate, demo, keys, profiles, backup/restore,
stereo-errors). Every command takes ``--data-dir`` (env CALSVC_DATA_DIR,
default ./var)."""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import signal
import time
from pathlib import Path

from service.settings import Settings

# (command, module with add_parser(sub) and run(args)); backup also adds restore
_COMMAND_MODULES = [("calibrate", "service.cli_calibrate"), ("demo", "service.cli_demo"),
                    ("keys", "service.cli_keys"), ("profiles", "service.cli_profiles"), ("backup", "service.cli_backup"),
                    ("stereo-errors", "service.cli_stereo_errors")]


def _data_dir_arg(p: argparse.ArgumentParser) -> None:
    try:
        p.add_argument("--data-dir", type=Path, default=None,
                       help="data dir (database + blobs); env CALSVC_DATA_DIR, default ./var")
    except argparse.ArgumentError:
        pass  # the plugged-in module declared it already


def _settings(args: argparse.Namespace, **overrides: object) -> Settings:
    s = Settings()
    upd = {k: v for k, v in overrides.items() if v is not None}
    if getattr(args, "data_dir", None) is not None:
        upd["data_dir"] = args.data_dir
    return s.model_copy(update=upd) if upd else s


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="calsvc", description="camera calibration service")
    sub = p.add_subparsers(dest="command", required=True)

    sp = sub.add_parser("serve", help="run the API with N worker processes")
    _data_dir_arg(sp)
    sp.add_argument("--host", default=None, help="listen address (env CALSVC_HOST, default 127.0.0.1)")
    sp.add_argument("--port", type=int, default=None, help="listen port (env CALSVC_PORT, default 8000)")
    sp.add_argument("--workers", type=int, default=None, help="worker processes (env CALSVC_WORKERS, default 2)")
    sp.set_defaults(func=cmd_serve)

    wp = sub.add_parser("worker", help="run one worker process (claims and runs jobs)")
    _data_dir_arg(wp)
    wp.add_argument("--max-jobs", type=int, default=None, help="exit after this many jobs (SQLite store)")
    wp.add_argument("--concurrency", type=int, default=1,
                    help="jobs run at once by this process (PostgreSQL store: a procrastinate worker)")
    wp.set_defaults(func=cmd_worker)

    mp = sub.add_parser("migrate", help="apply database migrations")
    _data_dir_arg(mp)
    mp.set_defaults(func=cmd_migrate)

    for name, modname in _COMMAND_MODULES:
        mod = importlib.import_module(modname)
        sub_p = mod.add_parser(sub) or sub.choices[name]
        _data_dir_arg(sub_p)
        sub_p.set_defaults(func=mod.run)
    return p


def cmd_migrate(args: argparse.Namespace) -> int:
    from store import connect
    from store.migrate import migrate

    s = _settings(args)
    conn = connect(s.db_url)
    try:
        done = migrate(conn)
    finally:
        conn.close()
    print(f"applied {done}" if done else "database is up to date")
    return 0


def _worker_options(s: Settings, parent_pid: int | None = None):
    from worker.options import WorkerOptions

    return WorkerOptions(data_dir=s.data_dir, lease_seconds=s.lease_seconds, poll_seconds=s.poll_seconds,
                         reconcile_seconds=max(0.5, min(s.lease_seconds / 2, 5.0)), parent_pid=parent_pid,
                         detect_threads=s.detect_threads, max_decoded_pixels=s.max_decoded_pixels,
                         max_run_seconds=s.max_run_seconds, stop_grace_seconds=s.stop_grace_seconds)


def cmd_worker(args: argparse.Namespace) -> int:
    from worker.__main__ import run_worker

    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker[%(process)d] %(levelname)s %(message)s")
    return run_worker(_worker_options(_settings(args)), concurrency=args.concurrency, max_jobs=args.max_jobs)


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.app import create_app
    from service.http_server import DrainingServer, header_timeout_protocol
    from store.db import dialect_of
    from worker.supervisor import Supervisor

    logging.basicConfig(level=logging.INFO, format="%(asctime)s serve[%(process)d] %(levelname)s %(message)s")
    s = _settings(args, host=args.host, port=args.port, workers=args.workers)
    s = s.model_copy(update={"require_workers": s.workers > 0})
    app = create_app(s)  # migrates before any worker starts
    sup = Supervisor(s.workers, _worker_options(s, parent_pid=os.getpid()))
    if dialect_of(s.db_url) == "sqlite":  # PostgreSQL: procrastinate's LISTEN/NOTIFY wakes its workers
        app.state.wake_workers = sup.wake  # a job accepted: its workers claim it now (service/worker_wakeup.py)
    # uvicorn re-raises SIGTERM after its graceful shutdown; with a Python
    # handler installed that no longer kills us before the workers are stopped.
    signal.signal(signal.SIGTERM, lambda signum, frame: None)
    sup.start()
    try:
        # httptools: uvicorn's h11 parser caps uploads near 200 MB/s on loopback (docs/hardening.md).
        # asyncio's loop, not uvloop even when installed: the protocol's 1 MiB reads are asyncio's
        # (service/http_server.py), and uvloop measured no faster here (bench_upload A/B, README).
        config = uvicorn.Config(app, host=s.host, port=s.port, log_level="info", timeout_graceful_shutdown=5,
                                http=header_timeout_protocol(s.header_timeout_seconds), loop="asyncio",
                                timeout_keep_alive=s.keep_alive_seconds)
        server = DrainingServer(config, app.state.draining)
        server.run()
        if not server.started:
            return 3  # uvicorn's startup failure (the port in use...), as uvicorn.run exits
    except KeyboardInterrupt:  # uvicorn re-raises the SIGINT it handled gracefully
        pass
    finally:
        t0 = time.monotonic()
        sup.stop()
        logging.info("workers stopped in %.1f s", time.monotonic() - t0)
    return 0


def main(argv: list[str] | None = None) -> int:
    import sys

    from store.db import DatabaseConfigError
    from store.migrate import SchemaMismatch

    args = build_parser().parse_args(argv)
    try:
        rc = args.func(args)
    except (DatabaseConfigError, SchemaMismatch) as e:  # bad configuration: say so at start, write nothing
        print(f"calsvc {args.command}: error: {e}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":
    raise SystemExit(main())
