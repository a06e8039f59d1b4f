"""The import arrows of my packages point one way: store -> nothing of ours;
worker -> calib, store, report; service -> calib, store, report (only
the CLI, the composition root, starts workers)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
OURS = {"calib", "store", "worker", "service", "report"}
ALLOWED = {
    "store": set(),
    "worker": {"calib", "store", "report"},  # report.render is loaded by name at job end
    "service": {"calib", "store", "report"},  # the report is rendered on its first request (service.report_cache)
}
# the console-script entry points compose everything (cli_* are the CLI subcommands)
COMPOSITION_ROOT = {REPO / "service" / n for n in ("cli.py", "cli_calibrate.py", "cli_demo.py", "cli_stereo_errors.py")}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out & OURS


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_import_arrows(package: str) -> None:
    bad = []
    for path in sorted((REPO / package).rglob("*.py")):
        if path in COMPOSITION_ROOT:
            continue
        extra = _imports(path) - ALLOWED[package] - {package}
        if extra:
            bad.append(f"{path.relative_to(REPO)} imports {sorted(extra)}")
    assert not bad, "\n".join(bad)


def test_only_store_speaks_sql() -> None:
    offenders = [str(p.relative_to(REPO)) for pkg in ("worker", "service")
                 for p in (REPO / pkg).rglob("*.py")
                 if any(s in p.read_text() for s in (".execute(", ".executemany(", ".executescript("))]
    assert offenders == []
