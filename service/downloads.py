"""File downloads with the HTTP conventions caches and download tools
expect: a strong ``ETag`` (the sha256 of the body), ``If-None-Match`` ->
304, ``Cache-Control: private, no-cache`` (keys are per station; always
revalidate, which the ETag makes cheap), ``HEAD`` (headers only) and a
``Content-Disposition`` file name that says what the file is (job id,
camera, serial, format).

Stored files (.cameramodel, corners.vnl) are served by :func:`blob_download`,
the one place a blob's bytes leave the store for a client."""
from __future__ import annotations

import hashlib

from fastapi import Request
from fastapi.responses import Response

from store.blobs import BlobStore

CACHE_CONTROL = "private, no-cache"


def _etag_matches(if_none_match: str | None, etag: str) -> bool:
    """RFC 9110 weak comparison of ``If-None-Match`` against ``etag``."""
    if not if_none_match:
        return False
    if if_none_match.strip() == "*":
        return True
    bare = etag.removeprefix("W/")
    return any(tag.strip().removeprefix("W/") == bare for tag in if_none_match.split(","))


def _headers(etag: str, filename: str) -> dict[str, str]:
    return {"ETag": etag, "Cache-Control": CACHE_CONTROL,
            "Content-Disposition": f'attachment; filename="{filename}"'}


def _conditional(request: Request, etag: str, filename: str, media_type: str, size: int) -> Response | None:
    """The body-less answer (304, or HEAD's 200) when no body is to be sent."""
    headers = _headers(etag, filename)
    if _etag_matches(request.headers.get("if-none-match"), etag):
        return Response(status_code=304, headers=headers)
    if request.method == "HEAD":
        return Response(status_code=200, media_type=media_type, headers={**headers, "Content-Length": str(size)})
    return None


def bytes_download(request: Request, body: bytes, media_type: str, filename: str) -> Response:
    """A computed file (an export): ETag = sha256 of ``body``."""
    etag = f'"{hashlib.sha256(body).hexdigest()}"'
    early = _conditional(request, etag, filename, media_type, len(body))
    if early is not None:
        return early
    return Response(body, media_type=media_type, headers=_headers(etag, filename))


def blob_download(request: Request, blobs: BlobStore, sha256: str, media_type: str, filename: str) -> Response:
    """A stored blob: its sha256 is the ETag, so a 304 or a HEAD never reads
    the file; a GET reads it once."""
    etag = f'"{sha256}"'
    size = blobs.size_verified(sha256) if request.method == "HEAD" else 0
    early = _conditional(request, etag, filename, media_type, size)
    if early is not None:
        return early
    return Response(blobs.read_verified(sha256), media_type=media_type, headers=_headers(etag, filename))
