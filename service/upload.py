"""Streaming multipart/form-data receiver: file parts go straight to temp
files on the data-dir filesystem (their sha256 computed by two threads that
read them back from the page cache as they are written: hashing is the
largest cost and runs beside the event loop), small text fields are kept in
memory up to a cap. The whole body is never in memory,
and the size limit is enforced while the bytes arrive (413 at the first
byte over it, not after)."""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import threading
import uuid
from collections.abc import AsyncIterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from python_multipart.exceptions import FormParserError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.concurrency import run_in_threadpool
from starlette.requests import ClientDisconnect, Request

from service.errors import ApiError, insufficient_storage, storage_trouble

# After the limit is hit we keep reading (and discarding) up to this much more
# so the client finishes sending and can read our 413; beyond it we just close.
DRAIN_CAP_BYTES = 256 * 1024 * 1024
# sha256 is the largest cost of receiving (~200-400 MB/s on one core here):
# HASH_THREADS threads of each upload hash its files (one file each, several
# at once) by reading them back from the page cache as they are written, in
# blocks of HASH_BLOCK_BYTES (both release the GIL; memory stays flat).
HASH_THREADS = 2
HASH_BLOCK_BYTES = 256 * 1024


@dataclass
class UploadedFile:
    """One received file part: ``name`` is the client's file name, sanitised,
    for display only (never used as a path)."""

    field: str
    name: str
    tmp_path: Path
    sha256: str = ""
    size: int = 0
    synced: bool = False  # fsync()ed while the rest of the body arrived


@dataclass
class Upload:
    fields: dict[str, str]
    files: list[UploadedFile]
    tmp_dir: Path
    body_bytes: int = 0

    def cleanup(self) -> None:
        shutil.rmtree(self.tmp_dir, ignore_errors=True)

    def files_of(self, field_name: str) -> list[UploadedFile]:
        return [f for f in self.files if f.field == field_name]


def too_large(limit: int) -> ApiError:
    return ApiError(413, "payload_too_large", f"request body exceeds the limit of {limit} bytes",
                    {"max_upload_bytes": limit}, headers={"Connection": "close"})


def safe_name(raw: str, fallback: str) -> str:
    """A display name from a client file name: basename only, no control
    characters, at most 200 characters."""
    base = re.split(r"[\\/]", raw)[-1]
    base = "".join(ch for ch in base if ch.isprintable()).strip()
    return base[:200] or fallback


class _Receiver:
    def __init__(self, tmp_dir: Path, file_fields: set[str], text_fields: set[str],
                 max_files: int, max_field_bytes: int, max_file_bytes: int) -> None:
        self.tmp_dir = tmp_dir
        self.max_file_bytes = max_file_bytes
        self.file_fields, self.text_fields = file_fields, text_fields
        self.max_files, self.max_field_bytes = max_files, max_field_bytes
        self.fields: dict[str, str] = {}
        self.files: list[UploadedFile] = []
        self._hname = b""
        self._hval = b""
        self._disposition = b""
        self._field = ""
        self._text: bytearray | None = None
        self._file: UploadedFile | None = None
        self._fh: BinaryIO | None = None
        self._hash: _Hashing | None = None
        self.error: ApiError | None = None
        # each file is hashed here, read back while it is written
        self.hasher = ThreadPoolExecutor(max_workers=HASH_THREADS, thread_name_prefix="upload-hash")
        self.hashings: list[_Hashing] = []
        # each finished file is fsync()ed here while the next one arrives
        self.syncer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="upload-fsync")
        self.synced: list[Future[None]] = []

    def callbacks(self) -> dict:
        return {"on_part_begin": self.on_part_begin, "on_part_data": self.on_part_data,
                "on_part_end": self.on_part_end, "on_header_field": self.on_header_field,
                "on_header_value": self.on_header_value, "on_header_end": self.on_header_end,
                "on_headers_finished": self.on_headers_finished}

    def on_part_begin(self) -> None:
        self._disposition, self._text, self._file = b"", None, None

    def on_header_field(self, data: bytes, start: int, end: int) -> None:
        self._hname += data[start:end]

    def on_header_value(self, data: bytes, start: int, end: int) -> None:
        self._hval += data[start:end]

    def on_header_end(self) -> None:
        if self._hname.lower() == b"content-disposition":
            self._disposition = self._hval
        self._hname, self._hval = b"", b""

    def on_headers_finished(self) -> None:
        _, opts = parse_options_header(self._disposition)
        if b"name" not in opts:
            raise _Reject(ApiError(422, "invalid_request", "multipart part without a field name"))
        self._field = opts[b"name"].decode("utf-8", "replace")
        if self._field in self.file_fields and not opts.get(b"filename"):
            # filename="" (httpx and curl then leave the parameter out): results and
            # stereo pairing name images by it, so a generated name would surprise
            n = len(self.files) + 1
            raise _Reject(ApiError(422, "invalid_request",
                                   f"file part {n} of field {self._field!r} has an empty file name; send every "
                                   f"file with its name (Content-Disposition: form-data; name=\"{self._field}\"; "
                                   'filename="left01.jpg"): results and stereo pairing refer to files by name',
                                   {"field": self._field, "part": n, "reason": "empty_filename"}))
        if b"filename" in opts:
            if self._field not in self.file_fields:
                raise _Reject(ApiError(422, "invalid_request",
                                       f"unexpected file field {self._field!r}; expected one of "
                                       f"{sorted(self.file_fields)}", {"field": self._field}))
            if len(self.files) >= self.max_files:
                raise _Reject(ApiError(413, "too_many_files", f"more than {self.max_files} files in one upload",
                                       {"max_files": self.max_files}, headers={"Connection": "close"}))
            idx = len(self.files)
            name = safe_name(opts[b"filename"].decode("utf-8", "replace"), f"{self._field}-{idx}")
            self._file = UploadedFile(self._field, name, self.tmp_dir / f"{idx:05d}.part")
            self._fh = open(self._file.tmp_path, "wb", buffering=0)  # chunks are large: no second copy
            self._hash = _Hashing(self._file)
            self._hash.future = self.hasher.submit(self._hash.run)
            self.hashings.append(self._hash)
        else:
            if self._field not in self.text_fields:
                raise _Reject(ApiError(422, "invalid_request", f"unexpected form field {self._field!r}",
                                       {"field": self._field}))
            self._text = bytearray()

    def on_part_data(self, data: bytes, start: int, end: int) -> None:
        chunk = memoryview(data)[start:end]  # no copy: written in place
        if self._file is not None:
            assert self._fh is not None and self._hash is not None
            n = len(chunk)
            while chunk:  # an unbuffered write may be short
                chunk = chunk[self._fh.write(chunk) or 0:]
            self._hash.advance(n)
            self._file.size += n
            if self._file.size > self.max_file_bytes:
                raise _Reject(ApiError(413, "file_too_large", f"file {self._file.name!r} exceeds the per-file "
                                       f"limit of {self.max_file_bytes} bytes",
                                       {"file": self._file.name, "max_file_bytes": self.max_file_bytes},
                                       headers={"Connection": "close"}))
        elif self._text is not None:
            if len(self._text) + len(chunk) > self.max_field_bytes:
                raise _Reject(ApiError(413, "field_too_large",
                                       f"form field {self._field!r} exceeds {self.max_field_bytes} bytes"))
            self._text.extend(chunk)

    def on_part_end(self) -> None:
        if self._file is not None:
            assert self._fh is not None and self._hash is not None
            self._fh.close()
            self._hash.close()
            self.files.append(self._file)
            self.synced.append(self.syncer.submit(_sync_after, self._hash, self._file))
            self._fh = self._hash = self._file = None
        elif self._text is not None:
            if self._field in self.fields:
                raise _Reject(ApiError(422, "invalid_request", f"form field {self._field!r} given twice"))
            try:
                self.fields[self._field] = self._text.decode("utf-8")
            except UnicodeDecodeError:
                raise _Reject(ApiError(422, "invalid_request", f"form field {self._field!r} is not UTF-8")) from None
            self._text = None

    def close(self) -> None:
        """Stop: the open file is closed and every hashing stops."""
        for hashing in self.hashings:
            hashing.abort()
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def wait_synced_quietly(self) -> None:
        try:
            self.wait_synced()
        except Exception:  # noqa: BLE001 - the upload failed already; this only waits for the threads
            pass

    def wait_synced(self) -> None:
        """Block until every finished file is hashed and on disk (raises what
        hashing or fsync raised)."""
        try:
            for fut in self.synced:
                fut.result()
        finally:
            self.syncer.shutdown(wait=True)
            self.hasher.shutdown(wait=True)


class _Hashing:
    """The sha256 of one file part, computed in a hash thread by reading the
    file back (from the page cache) as the event loop writes it."""

    def __init__(self, f: UploadedFile) -> None:
        self.f = f
        self.cond = threading.Condition()
        self.written = 0
        self.closed = False  # all of it written and the file closed
        self.aborted = False
        self.future: Future[None] | None = None

    def advance(self, n: int) -> None:
        with self.cond:
            self.written += n
            self.cond.notify()

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify()

    def abort(self) -> None:
        with self.cond:
            self.aborted = True
            self.cond.notify()

    def run(self) -> None:
        h = hashlib.sha256()
        buf = memoryview(bytearray(HASH_BLOCK_BYTES))
        pos = 0
        fd = os.open(self.f.tmp_path, os.O_RDONLY)
        try:
            while True:
                with self.cond:
                    while pos >= self.written and not self.closed and not self.aborted:
                        self.cond.wait()
                    if self.aborted:
                        return
                    end, closed = self.written, self.closed
                while pos < end:
                    n = os.preadv(fd, [buf[:min(HASH_BLOCK_BYTES, end - pos)]], pos)
                    if n <= 0:
                        raise OSError(f"{self.f.tmp_path}: short read at {pos} of {end} bytes")
                    h.update(buf[:n])
                    pos += n
                if closed:
                    break
        finally:
            os.close(fd)
        self.f.sha256 = h.hexdigest()

    def result(self) -> None:
        """Wait until hashed (raises what hashing raised)."""
        assert self.future is not None
        self.future.result()


def _sync_after(hashing: _Hashing, f: UploadedFile) -> None:
    hashing.result()  # raises what the hashing raised
    fsync_file(f.tmp_path)
    f.synced = True


class _Reject(Exception):
    def __init__(self, err: ApiError) -> None:
        self.err = err


async def receive_multipart(request: Request, tmp_root: Path, *, max_bytes: int, max_files: int,
                            max_field_bytes: int, file_fields: set[str], text_fields: set[str],
                            max_file_bytes: int | None = None, min_free_bytes: int = 0) -> Upload:
    """Receive the request body into an :class:`Upload` (temp dir under
    ``tmp_root``; the caller must ``cleanup()`` it). Raises ApiError: 413
    over ``max_bytes`` / ``max_files`` / ``max_file_bytes``, 415 when not multipart, 422 for
    malformed bodies or unexpected fields, 400 on client disconnect, 507 when
    the body would leave less than ``min_free_bytes`` free (or the disk fills)."""
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    if ctype != b"multipart/form-data":
        raise ApiError(415, "unsupported_media_type", "expected a multipart/form-data body")
    boundary = params.get(b"boundary")
    if not boundary:
        raise ApiError(422, "invalid_request", "multipart body without a boundary")
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > max_bytes:
        await _drain(_Body(request), min(int(declared), DRAIN_CAP_BYTES))
        raise too_large(max_bytes)
    needed = (int(declared) if declared is not None and declared.isdigit() else 0) + min_free_bytes
    tmp_root.mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(tmp_root).free
    if free < needed:
        raise insufficient_storage(free, needed)

    tmp_dir = tmp_root / uuid.uuid4().hex
    tmp_dir.mkdir(parents=True)
    rcv = _Receiver(tmp_dir, file_fields, text_fields, max_files, max_field_bytes,
                    max_file_bytes if max_file_bytes is not None else max_bytes)
    parser = MultipartParser(boundary, rcv.callbacks())
    total = 0
    body = _Body(request)
    upload = Upload(rcv.fields, rcv.files, tmp_dir)
    try:
        try:
            async for chunk in body.chunks():
                total += len(chunk)
                if total > max_bytes:
                    rcv.close()
                    await _drain(body, DRAIN_CAP_BYTES)
                    raise too_large(max_bytes)
                parser.write(chunk)
            parser.finalize()
        except _Reject as r:
            rcv.close()
            await _drain(body, DRAIN_CAP_BYTES)
            raise r.err from None
        except FormParserError as e:
            raise ApiError(422, "invalid_request", f"malformed multipart body: {e}") from None
        except ClientDisconnect:
            raise ApiError(400, "client_disconnected", "the client went away during the upload") from None
        except OSError as e:
            if storage_trouble(e):
                raise ApiError(507, "insufficient_storage", "the service's storage filled up during the upload; "
                               "nothing was stored; try again later", {"reason": str(e)},
                               headers={"Connection": "close", "Retry-After": "60"}) from None
            raise
        if rcv._file is not None or rcv._text is not None:
            raise ApiError(422, "invalid_request", "multipart body ended inside a part")
    except BaseException:
        rcv.close()
        await run_in_threadpool(rcv.wait_synced_quietly)
        upload.cleanup()
        raise
    await run_in_threadpool(rcv.wait_synced)
    upload.body_bytes = total
    return upload


def shutting_down() -> ApiError:
    return ApiError(503, "shutting_down", "the service is shutting down; nothing of this upload was stored; "
                    "send it again", {"retryable": True}, headers={"Connection": "close", "Retry-After": "5"})


class _Body:
    """The request body as it arrives (request.stream() cannot be woken):
    answers 503 ``shutting_down`` as soon as the server drains
    (service.http_server.DrainingServer wakes a receive() waiting for
    bytes). ``done`` once the last chunk was received."""

    def __init__(self, request: Request) -> None:
        self.request = request
        self.done = False
        self.draining = getattr(request.app.state, "draining", None)

    async def chunks(self) -> AsyncIterator[bytes]:
        while not self.done:
            if self.draining is not None and self.draining.is_set:
                raise shutting_down()
            message = await self.request.receive()
            if self.draining is not None and self.draining.is_set and message.get("more_body", False):
                raise shutting_down()  # a body that just ended completely is kept: it is stored at once
            if message["type"] == "http.disconnect":
                raise ClientDisconnect()
            self.done = not message.get("more_body", False)
            body = message.get("body", b"")
            if body:
                yield body


async def _drain(body: _Body, cap: int) -> None:
    """Read and discard the rest of the body, at most ``cap`` bytes."""
    n = 0
    try:
        async for chunk in body.chunks():
            n += len(chunk)
            if n > cap:
                return
    except Exception:  # noqa: BLE001 - best effort: the answer is already decided
        return


def fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
