"""The one exception a request handler raises to answer in the error shape
(service.errors installs the handlers that turn it into a response). Kept
free of FastAPI so the CLI commands that share the job-config code import
in a fraction of the time."""
from __future__ import annotations

from typing import Any


class ApiError(Exception):
    """Raise anywhere in a request to answer ``status`` in the error shape."""

    def __init__(self, status: int, code: str, message: str, detail: Any = None,
                 headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status, self.code, self.message, self.detail = status, code, message, detail
        self.headers = headers
