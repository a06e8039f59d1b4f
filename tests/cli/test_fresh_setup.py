"""`calsvc demo` with no arguments works right after the plain set-up
(`bash scripts/bootstrap.sh`, which `scripts/serve.sh` runs: no test extra):
the checkout's tracked files are copied to a fresh directory, the plain
bootstrap makes its venv there (uv's cache keeps it quick), and the demo
runs to the end in it."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _copy_checkout(dest: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                           capture_output=True, check=True).stdout.split(b"\0")
    for f in filter(None, files):
        src = REPO / os.fsdecode(f)
        (dest / os.fsdecode(f)).parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():  # e.g. store/migrations -> ../migrations: a link, as git checks it out
            (dest / os.fsdecode(f)).symlink_to(os.readlink(src))
        elif src.is_file():
            shutil.copy2(src, dest / os.fsdecode(f))


@pytest.mark.slow
def test_demo_after_plain_bootstrap(tmp_path: Path) -> None:
    clone = tmp_path / "calsvc"
    clone.mkdir()
    _copy_checkout(clone)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "PYTHONPATH", "CALSVC_"))}
    boot = subprocess.run(["bash", "scripts/bootstrap.sh"], cwd=clone, env=env, capture_output=True, text=True,
                          timeout=900)
    assert boot.returncode == 0, boot.stderr[-3000:]
    py = clone / ".venv" / "bin" / "python"
    # the plain set-up: no test extra in this venv
    assert subprocess.run([str(py), "-c", "import httpx"], capture_output=True).returncode != 0
    demo = subprocess.run([str(clone / ".venv" / "bin" / "calsvc"), "demo"], cwd=clone, env=env,
                          capture_output=True, text=True, timeout=900)
    assert demo.returncode == 0, demo.stderr[-3000:]
    assert "succeeded" in demo.stdout.splitlines()[0] and "report: http://127.0.0.1:" in demo.stdout
    assert (clone / "var-demo").is_dir() and not (clone / "var").exists()  # its own data dir, not serve's
    # and --json with --port on the same venv
    port = subprocess.run([str(py), "-c", "import socket; s = socket.socket(); s.bind(('127.0.0.1', 0)); "
                           "print(s.getsockname()[1])"], capture_output=True, text=True).stdout.strip()
    demo = subprocess.run([str(clone / ".venv" / "bin" / "calsvc"), "demo", "--port", port, "--views", "5",
                           "--imagersize", "640", "400", "--json"], cwd=clone, env=env,
                          capture_output=True, text=True, timeout=900)
    assert demo.returncode == 0, demo.stderr[-3000:]
    assert json.loads(demo.stdout)["report_url"].startswith(f"http://127.0.0.1:{port}/reports/")
