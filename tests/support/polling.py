"""Waiting for a condition that another process makes true."""
from __future__ import annotations

import time
from collections.abc import Callable


def wait_until[T](pred: Callable[[], T], timeout: float, what: str, every: float = 0.05) -> T:
    """``pred()``'s first truthy value, polled every ``every`` s; AssertionError
    naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(every)
    raise AssertionError(f"timed out waiting for {what}")
