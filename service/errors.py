"""The ONE error shape of the API, for every 4xx and 5xx:

    {"error": {"code": str, "message": str, "detail": any}}

``code`` is stable and machine-readable; ``message`` is for people;
``detail`` is extra structure (validation errors, the offending file...) or
null. Handlers here turn HTTPException (incl. 404 for unknown routes, 405),
FastAPI's request validation errors and unexpected exceptions into it.
"""
from __future__ import annotations

import errno
import logging
import math
import sqlite3
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.api_error import ApiError
from store.blobs import BlobCorrupt

log = logging.getLogger(__name__)

_STATUS_CODES = {
    400: "bad_request", 401: "unauthorized", 403: "forbidden", 404: "not_found",
    405: "method_not_allowed", 406: "not_acceptable", 409: "conflict", 411: "length_required",
    413: "payload_too_large", 415: "unsupported_media_type", 422: "invalid_request",
    429: "too_many_requests", 500: "internal_error", 503: "unavailable", 507: "insufficient_storage",
}


class ErrorBody(BaseModel):
    code: str
    message: str
    detail: Any = None


class ErrorResponse(BaseModel):
    """Schema of every error answer (referenced in the OpenAPI document)."""

    error: ErrorBody


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by its name ("nan",
    "inf"): JSON has no such numbers, and an error echoing a NaN input must
    still be answered."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def error_response(status: int, code: str, message: str, detail: Any = None,
                   headers: dict[str, str] | None = None) -> JSONResponse:
    body = {"error": {"code": code, "message": message, "detail": _finite(jsonable_encoder(detail))}}
    return JSONResponse(body, status_code=status, headers=headers)


def storage_trouble(exc: BaseException) -> bool:
    """Whether ``exc`` says the disk is full or the storage read-only (an
    OSError, or SQLite's own words for it)."""
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS):
        return True
    text = str(exc).lower()
    return isinstance(exc, sqlite3.Error) and ("disk is full" in text or "readonly" in text
                                               or "read-only" in text or "disk i/o error" in text)


def insufficient_storage(free: int, needed: int) -> ApiError:
    return ApiError(507, "insufficient_storage", f"not enough free storage for this upload ({free} bytes free, "
                    f"{needed} needed with the reserve); nothing was stored; try again later",
                    {"free_bytes": free, "needed_bytes": needed}, headers={"Connection": "close", "Retry-After": "60"})


def not_found(what: str, ident: str) -> ApiError:
    return ApiError(404, "not_found", f"{what} {ident!r} not found")


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError) -> JSONResponse:
        return error_response(exc.status, exc.code, exc.message, exc.detail, exc.headers)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = _STATUS_CODES.get(exc.status_code, "http_error")
        message = exc.detail if isinstance(exc.detail, str) else code.replace("_", " ")
        if exc.status_code == 404 and message == "Not Found":
            message = f"no route {request.method} {request.url.path}"
        detail = None if isinstance(exc.detail, str) else exc.detail
        return error_response(exc.status_code, code, message, detail, getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{k: v for k, v in e.items() if k in ("loc", "msg", "type")} for e in exc.errors()]
        first = errors[0] if errors else {"loc": [], "msg": "invalid request"}
        where = ".".join(str(p) for p in first.get("loc", []))
        return error_response(422, "invalid_request", f"{where}: {first.get('msg')}", errors)

    @app.exception_handler(BlobCorrupt)
    async def _blob_corrupt(request: Request, exc: BlobCorrupt) -> JSONResponse:
        log.error("damaged blob %s served by %s %s: %s", exc.sha256, request.method, request.url.path, exc.reason)
        return error_response(500, "blob_corrupt", "a stored file of this resource is damaged or missing; "
                              "the operator has been told (see /healthz)", {"reason": exc.reason})

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        if storage_trouble(exc):
            log.error("storage trouble on %s %s: %s", request.method, request.url.path, exc)
            return error_response(507, "insufficient_storage", "the service's storage is full or read-only; "
                                  "nothing was stored; try again later", {"reason": str(exc)},
                                  headers={"Connection": "close", "Retry-After": "60"})
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return error_response(500, "internal_error", f"internal error: {type(exc).__name__}")
