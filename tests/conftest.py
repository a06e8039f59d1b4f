"""Shared pytest fixtures.

Real datasets are read from the setting CALSVC_DATASETS (default:
``../shared/datasets`` next to the checkout); they are never copied here.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def datasets_root() -> Path:
    return Path(os.environ.get("CALSVC_DATASETS", REPO.parent / "shared" / "datasets")).resolve()


@pytest.fixture(scope="session")
def datasets() -> Path:
    root = datasets_root()
    if not root.is_dir():
        pytest.fail(f"datasets not found at {root} (set CALSVC_DATASETS)")
    return root


@pytest.fixture(scope="session")
def artifacts_dir() -> Path:
    """Where tests keep artifacts a person may want to look at (screenshots)."""
    d = Path(os.environ.get("CALSVC_ARTIFACTS", REPO / "artifacts"))
    d.mkdir(parents=True, exist_ok=True)
    return d
