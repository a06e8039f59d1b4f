"""Helpers shared by the benchmarks (bench/*.py print their figures)."""
from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def datasets_root() -> Path:
    """CALSVC_DATASETS, default ../shared/datasets beside the checkout."""
    return Path(os.environ.get("CALSVC_DATASETS", REPO.parent / "shared" / "datasets")).resolve()
