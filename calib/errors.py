"""Typed errors raised by the pure calibration code.

Each carries a stable machine-readable ``code`` that the service maps to its
single JSON error shape (``{"error": {"code", "message", "detail"}}``).
"""
from __future__ import annotations


class CalibError(Exception):
    """Base class. ``code`` is stable; ``message`` is for people."""

    code = "calibration_error"

    def __init__(self, message: str, detail: object | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.detail = detail


class BoardSpecError(CalibError, ValueError):
    code = "invalid_board"


class ConfigError(CalibError, ValueError):
    code = "invalid_config"


class ImageError(CalibError, ValueError):
    code = "invalid_image"


class TooFewViewsError(CalibError):
    code = "too_few_views"


class NoBoardFoundError(TooFewViewsError):
    """No image of a camera gave a view of the board (usually a wrong board
    string); ``detail["rejected"]`` lists every image with its reason."""

    code = "no_board_found"


class SolveError(CalibError):
    code = "solve_failed"
