"""Starting and stopping a `calsvc serve` process: the one place that knows
the command line, how to wait for ``/healthz`` and how to stop the server
with its worker processes. Used by ``calsvc demo``, the benchmarks and the
test support code. Standard library only (urllib), so it works on the
plain set-up without the test extra."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path


class ServeNotReady(RuntimeError):
    """The server exited, or ``/healthz`` did not answer 200 in time."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def calsvc_command() -> list[str]:
    """The `calsvc` console script next to this Python when installed,
    else ``python -m service.cli``."""
    exe = Path(sys.executable).with_name("calsvc")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "service.cli"]


def serve_command(data_dir: str | Path | None, port: int, workers: int, host: str = "127.0.0.1") -> list[str]:
    """The `calsvc serve` command line (``data_dir`` None: the setting's)."""
    cmd = calsvc_command() + ["serve", "--host", host, "--port", str(port), "--workers", str(workers)]
    return cmd + (["--data-dir", str(data_dir)] if data_dir is not None else [])


def healthz_ok(base: str, timeout_s: float = 2.0) -> bool:
    """True when ``GET base/healthz`` answers 200."""
    try:
        with urllib.request.urlopen(f"{base.rstrip('/')}/healthz", timeout=timeout_s) as r:
            return bool(r.status == 200)
    except (urllib.error.URLError, OSError):
        return False


def wait_healthy(base: str, timeout_s: float, proc: subprocess.Popen | None = None,
                 log: Path | str | None = None, interval_s: float = 0.1) -> None:
    """Until ``/healthz`` answers 200. ServeNotReady when ``proc`` exits
    first or after ``timeout_s`` (with the tail of ``log`` when given)."""
    t_end = time.monotonic() + timeout_s
    while not healthz_ok(base):
        if proc is not None and proc.poll() is not None:
            raise ServeNotReady(f"calsvc serve exited with status {proc.returncode}:\n{_tail(log)}")
        if time.monotonic() > t_end:
            raise ServeNotReady(f"{base}/healthz not ready after {timeout_s:.0f} s:\n{_tail(log)}")
        time.sleep(interval_s)


@dataclass
class ServeProcess:
    """A started `calsvc serve` (its own process group: server and workers)."""

    url: str
    port: int
    proc: subprocess.Popen
    log: Path | None

    def stop(self, timeout_s: float = 30.0, *, group: bool = False) -> int:
        """SIGTERM the server (it stops its workers), SIGKILL of the whole
        group after ``timeout_s``; the server's exit status."""
        return stop_process(self.proc, timeout_s, group=group)


def start_serve(data_dir: str | Path | None, *, port: int = 0, workers: int = 1, env: dict[str, str] | None = None,
                log: Path | None = None, cwd: Path | None = None, timeout_s: float = 180.0) -> ServeProcess:
    """Start `calsvc serve` on 127.0.0.1 (``port`` 0: a free one) and wait
    until it is healthy. ``env`` is the whole environment (default: ours);
    output goes to ``log`` (default: discarded). Raises ServeNotReady (the
    process is stopped then)."""
    port = port or free_port()
    cmd = serve_command(data_dir, port, workers)
    environ = env if env is not None else dict(os.environ)
    if log is None:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, env=environ, cwd=cwd,
                                start_new_session=True)
    else:
        with open(log, "ab") as out:  # the child keeps its own descriptor
            proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=environ, cwd=cwd,
                                    start_new_session=True)
    sp = ServeProcess(f"http://127.0.0.1:{port}", port, proc, log)
    try:
        wait_healthy(sp.url, timeout_s, proc, log)
    except ServeNotReady:
        stop_process(proc, 5.0)
        raise
    return sp


def stop_process(proc: subprocess.Popen, timeout_s: float = 30.0, *, group: bool = False) -> int:
    """SIGTERM ``proc`` (``group``: its whole process group, as Ctrl-C
    would); SIGKILL of the group after ``timeout_s`` (it was started in its
    own session). Its exit status."""
    if proc.poll() is not None:
        return int(proc.returncode)
    try:
        if group:
            os.killpg(proc.pid, signal.SIGTERM)
        else:
            proc.terminate()
        return int(proc.wait(timeout=timeout_s))
    except ProcessLookupError:
        return int(proc.wait())
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            proc.kill()
        return int(proc.wait())


def _tail(log: Path | str | None, n: int = 3000) -> str:
    if log is None:
        return ""
    try:
        return Path(log).read_text(errors="replace")[-n:]
    except OSError:
        return ""
