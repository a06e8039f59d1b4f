"""`uv pip install .` into a fresh venv outside the checkout (migrations and
templates are package data), then `calsvc migrate`, `calsvc serve` and
`calsvc demo` run from a directory that is not the checkout. The versions
are pinned to the checkout's venv (uv's cache makes the install quick);
mrcal's pyfltk requirement is overridden as in pyproject's [tool.uv]."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

from service.serve_process import free_port, stop_process, wait_healthy
from store.db import connect_data_dir

REPO = Path(__file__).resolve().parents[2]


def _uv() -> list[str]:
    """uv as bootstrap.sh runs it: the module of the venv's base Python."""
    base = Path(sys.base_prefix) / "bin" / "python3"
    return [str(base), "-m", "uv"]


@pytest.mark.slow
def test_install_outside_checkout_then_migrate_serve_demo(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "PYTHONPATH", "CALSVC_"))}
    env["UV_PYTHON_DOWNLOADS"] = "never"
    # Python may cache the bytecode it compiles in the new venv (this machine kind sets
    # PYTHONDONTWRITEBYTECODE=1: every process of this test compiled ~500 modules from source)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    venv, work = tmp_path / "venv", tmp_path / "site"
    work.mkdir()
    run = dict(env=env, capture_output=True, text=True, timeout=900)
    r = subprocess.run([*_uv(), "venv", "--quiet", "--python", sys.executable, str(venv)], **run)
    assert r.returncode == 0, r.stderr[-2000:]
    frozen = subprocess.run([*_uv(), "pip", "freeze", "--python", sys.executable], **run)
    assert frozen.returncode == 0, frozen.stderr[-2000:]
    (tmp_path / "constraints.txt").write_text(
        "\n".join(line for line in frozen.stdout.splitlines() if line and not line.startswith(("-e", "calsvc"))) + "\n")
    (tmp_path / "overrides.txt").write_text("pyfltk; sys_platform == 'never'\n")
    r = subprocess.run([*_uv(), "pip", "install", "--quiet", "--python", str(venv / "bin" / "python"),
                        "--constraint", str(tmp_path / "constraints.txt"),
                        "--override", str(tmp_path / "overrides.txt"), str(REPO)], cwd=work, **run)
    assert r.returncode == 0, r.stderr[-3000:]
    calsvc = venv / "bin" / "calsvc"

    # the installed packages, not the checkout's: their files live in the venv, SQL and templates included
    where = subprocess.run([str(venv / "bin" / "python"), "-c", "from importlib.resources import files; "
                            "from store.migrate import MIGRATIONS_DIR; print(MIGRATIONS_DIR); "
                            "print(files('report') / 'templates')"], cwd=work, **run)
    assert where.returncode == 0, where.stderr[-2000:]
    mig_dir, tpl_dir = (Path(p) for p in where.stdout.split())
    assert venv in mig_dir.parents and venv in tpl_dir.parents, where.stdout
    assert sorted(p.name for p in mig_dir.glob("*.sql")) == sorted(p.name for p in (REPO / "migrations").glob("*.sql"))
    assert (tpl_dir / "report.html").is_file()

    data = work / "data"
    r = subprocess.run([str(calsvc), "migrate", "--data-dir", str(data)], cwd=work, **run)
    assert r.returncode == 0, r.stderr[-2000:]
    conn = connect_data_dir(data)
    versions = [v for (v,) in conn.execute("SELECT version FROM schema_migrations ORDER BY version")]
    conn.close()
    assert versions == list(range(1, len(list((REPO / "migrations").glob("*.sql"))) + 1))

    port = free_port()
    with open(work / "serve.log", "wb") as log:
        srv = subprocess.Popen([str(calsvc), "serve", "--data-dir", str(data), "--host", "127.0.0.1", "--port",
                                str(port), "--workers", "1"], cwd=work, env=env, stdout=log,
                               stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_healthy(f"http://127.0.0.1:{port}", 180, srv, work / "serve.log")
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/docs", timeout=30) as page:
            assert page.status == 200 and b"swagger" in page.read().lower()  # assets from the installed package
    finally:
        assert stop_process(srv, 30) == 0, (work / "serve.log").read_text()[-3000:]

    demo = subprocess.run([str(calsvc), "demo", "--views", "8", "--imagersize", "800", "500", "--json"],
                          cwd=work, **run)
    assert demo.returncode == 0, demo.stderr[-3000:]
    out = json.loads(demo.stdout)
    assert out["status"] == "succeeded", out
    true, rec = out["true"]["intrinsics"], out["recovered"]["intrinsics"]
    # as tests/cli/test_cli_demo.py: 8 rendered views, focal lengths to 0.5 %, centre to 2 px
    assert all(abs(rec[i] / true[i] - 1) < 0.005 for i in (0, 1)), (rec[:4], true[:4])
    assert all(abs(rec[i] - true[i]) < 2.0 for i in (2, 3)), (rec[:4], true[:4])
    assert out["report_file"] and Path(out["report_file"]).is_file()
    assert (work / "var-demo").is_dir()
