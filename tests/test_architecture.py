"""The package arrows stay one way (README, Architecture):

calib <- report <- worker <- service, store <- worker, store <- service.
calib is pure computation: no web framework, no SQL, no queue.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

FORBIDDEN = {
    "calib": {"fastapi", "starlette", "uvicorn", "sqlite3", "store", "service", "worker", "report", "jinja2"},
    "report": {"fastapi", "starlette", "sqlite3", "store", "service", "worker"},
    "store": {"fastapi", "starlette", "service", "worker", "report"},
    "worker": {"fastapi", "starlette", "service"},
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_point_one_way(package: str) -> None:
    files = sorted((REPO / package).rglob("*.py"))
    assert files, f"package {package} has no modules"
    bad = {
        str(f.relative_to(REPO)): sorted(_imports(f) & FORBIDDEN[package])
        for f in files
        if _imports(f) & FORBIDDEN[package]
    }
    assert not bad, f"{package} imports what it must not: {bad}"
