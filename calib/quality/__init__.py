"""Trust figures per calibrated camera (papers.md part A, issue 5).

Entry point: ``calib.quality.api.assess_camera``.
"""
from .api import assess_camera

__all__ = ["assess_camera"]
