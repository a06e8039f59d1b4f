"""Helpers shared by the benchmarks (bench/*.py print their figures)."""
from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def datasets_root() -> Path:
    """CALSVC_DATASETS, default ../shared/datasets beside the checkout."""
    return Path(os.environ.get("CALSVC_DATASETS", REPO.parent / "shared" / "datasets")).resolve()


def wait_healthy(url: str, timeout_s: float = 60.0) -> bool:
    """Poll ``url``/healthz until it answers 200; False after ``timeout_s``
    (service.serve_process does the polling, as for the demo and the tests)."""
    from service.serve_process import ServeNotReady
    from service.serve_process import wait_healthy as _wait

    try:
        _wait(url, timeout_s)
    except ServeNotReady:
        return False
    return True
