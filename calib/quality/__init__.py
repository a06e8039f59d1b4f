"""Trust figures per calibrated camera (papers.md part A).

Entry point: ``calib.quality.assess.assess_camera``. Imported lazily so that
``calib.config`` can use the small leaf modules (``roi``, ``gates``) without
an import cycle (assess imports calib.config).
"""
from __future__ import annotations

from typing import Any

__all__ = ["assess_camera"]


def __getattr__(name: str) -> Any:
    if name == "assess_camera":
        from calib.quality.assess import assess_camera

        return assess_camera
    raise AttributeError(name)
