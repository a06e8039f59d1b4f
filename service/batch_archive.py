"""A batch from one archive upload (``.tar``, optionally gzip/bz2/xz, or
``.zip``): one folder per camera serial, holding the images of a mono
camera or ``cam0/`` and ``cam1/`` of a rig; one calibration job per folder.

Hostile archives are refused with the one error shape before anything is
stored, and their temp files are removed:

- a member path that is absolute, has ``..``, a backslash, a drive letter
  or a control character, or is deeper than SERIAL/cam0/file: 422
  ``unsafe_archive``; a symlink, hard link, device or FIFO: 422 ``unsafe_archive``;
- more members than ``CALSVC_MAX_FILES``: 413 ``too_many_members``;
- a member larger than ``CALSVC_MAX_FILE_BYTES`` or a total larger than
  ``CALSVC_MAX_UPLOAD_BYTES`` (declared sizes, and the bytes actually
  decompressed, counted while extracting, so a header that lies does not
  help a compression bomb): 413 ``archive_too_large``;
- not a tar or zip: 422 ``invalid_archive``.

Archive names are never used as paths: members are written to numbered
temp files and keep their base name for display only.
"""
from __future__ import annotations

import hashlib
import json
import re
import shutil
import stat
import tarfile
import uuid
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from fastapi import Request
from starlette.concurrency import run_in_threadpool

from service.api_error import ApiError
from service.auth import Principal, check_station_claim
from service.settings import Settings
from service.submit import camera_file_lists, check_images, parse_config, submit
from service.upload import Upload, UploadedFile, receive_multipart, safe_name
from store import blob_dir, connect
from store.batches import add_batch_jobs, create_batch
from store.blobs import BlobStore
from store.db import Conn

SERIAL_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")
CAM_DIRS = ("cam0", "cam1")
CHUNK = 1 << 20


@dataclass(frozen=True)
class Member:
    parts: tuple[str, ...]  # SERIAL, [cam0|cam1,] file name
    size: int
    open: Any  # () -> binary file object


def _unsafe(name: str, why: str) -> ApiError:
    return ApiError(422, "unsafe_archive", f"archive member {name[:200]!r}: {why}", {"member": name[:200]})


def _parts(name: str) -> tuple[str, ...] | None:
    """Path parts of a member name, None for entries to skip (macOS and
    hidden files); raises unsafe_archive for a name that could escape."""
    if "\\" in name or "\x00" in name or any(ord(ch) < 32 for ch in name):
        raise _unsafe(name, "backslash or control character in the name")
    if name.startswith("/") or re.match(r"^[A-Za-z]:", name):
        raise _unsafe(name, "absolute path")
    parts = tuple(p for p in name.split("/") if p not in ("", "."))
    if ".." in parts:
        raise _unsafe(name, "'..' in the path")
    if not parts or parts[0] == "__MACOSX" or any(p.startswith(".") for p in parts):
        return None
    if len(parts) > 3:
        raise _unsafe(name, "deeper than SERIAL/cam0/FILE")
    return parts


def _tar_members(path: Path, max_members: int) -> Iterator[Member]:
    try:
        tf = tarfile.open(path, "r:*")
    except (tarfile.TarError, OSError, EOFError) as e:
        raise ApiError(422, "invalid_archive", f"not a readable tar archive: {e}") from None
    n = 0
    try:
        while True:
            try:
                info = tf.next()
            except (tarfile.TarError, OSError, EOFError) as e:
                raise ApiError(422, "invalid_archive", f"corrupt tar archive: {e}") from None
            if info is None:
                return
            n += 1
            if n > max_members:
                raise ApiError(413, "too_many_members", f"the archive has more than {max_members} members",
                               {"max_members": max_members})
            if info.issym() or info.islnk():
                raise _unsafe(info.name, "links are not accepted")
            if info.isdir():
                _parts(info.name)
                continue
            if not info.isfile():
                raise _unsafe(info.name, "only regular files and folders are accepted")
            parts = _parts(info.name)
            if parts is None:
                continue
            yield Member(parts, info.size, lambda info=info: tf.extractfile(info))
    finally:
        tf.close()


def _zip_members(path: Path, max_members: int) -> Iterator[Member]:
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as e:
        raise ApiError(422, "invalid_archive", f"not a readable zip archive: {e}") from None
    try:
        infos = zf.infolist()
        if len(infos) > max_members:
            raise ApiError(413, "too_many_members", f"the archive has {len(infos)} members, more than {max_members}",
                           {"max_members": max_members, "members": len(infos)})
        for info in infos:
            mode = info.external_attr >> 16
            if stat.S_ISLNK(mode):
                raise _unsafe(info.filename, "links are not accepted")
            if stat.S_IFMT(mode) and not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
                raise _unsafe(info.filename, "only regular files and folders are accepted")
            if info.is_dir():
                _parts(info.filename)
                continue
            parts = _parts(info.filename)
            if parts is None:
                continue
            yield Member(parts, info.file_size, lambda info=info: zf.open(info))
    finally:
        zf.close()


def _copy_limited(src: IO[bytes], dst: Path, limit: int, name: str) -> tuple[str, int]:
    h = hashlib.sha256()
    n = 0
    with open(dst, "wb") as out:
        while True:
            chunk = src.read(CHUNK)
            if not chunk:
                break
            n += len(chunk)
            if n > limit:
                raise ApiError(413, "archive_too_large", f"archive member {name!r} decompresses to more than "
                               f"{limit} bytes", {"member": name, "limit": limit})
            h.update(chunk)
            out.write(chunk)
    return h.hexdigest(), n


def extract_folders(archive: Path, out_dir: Path, settings: Settings) -> dict[str, list[UploadedFile]]:
    """serial -> its files (field ``images``, or ``cam0`` / ``cam1``), in
    name order. Raises ApiError for a hostile or malformed archive."""
    head = archive.open("rb").read(8)
    if zipfile.is_zipfile(archive):
        members = _zip_members(archive, settings.max_files)
    elif tarfile.is_tarfile(archive) or head[:2] == b"\x1f\x8b":
        members = _tar_members(archive, settings.max_files)
    else:
        raise ApiError(422, "invalid_archive", "the archive is neither a tar nor a zip file")
    folders: dict[str, list[UploadedFile]] = {}
    total = 0
    for k, m in enumerate(members):
        shown = "/".join(m.parts)
        if m.size > settings.max_file_bytes:
            raise ApiError(413, "archive_too_large", f"archive member {shown!r} is {m.size} bytes, over the "
                           f"limit of {settings.max_file_bytes}", {"member": shown, "limit": settings.max_file_bytes})
        total += m.size
        if total > settings.max_upload_bytes:
            raise ApiError(413, "archive_too_large", f"the archive holds more than {settings.max_upload_bytes} bytes",
                           {"limit": settings.max_upload_bytes})
        if len(m.parts) == 1:
            raise ApiError(422, "invalid_archive", f"{shown!r} is not inside a folder: put each camera's images "
                           "in a folder named by its serial", {"member": shown})
        serial = m.parts[0]
        if not SERIAL_RE.match(serial):
            raise ApiError(422, "invalid_archive", f"folder name {serial!r} is not a camera serial "
                           "(letters, digits, '.', '_', '-')", {"folder": serial})
        if len(m.parts) == 3 and m.parts[1] not in CAM_DIRS:
            raise ApiError(422, "invalid_archive", f"{shown!r}: sub-folders of a serial must be cam0/ and cam1/",
                           {"member": shown})
        field = m.parts[1] if len(m.parts) == 3 else "images"
        tmp = out_dir / f"m{k:06d}"
        src = m.open()
        try:
            sha, size = _copy_limited(src, tmp, min(settings.max_file_bytes, m.size), shown)
        finally:
            src.close()
        total += size - m.size
        folders.setdefault(serial, []).append(UploadedFile(field, safe_name(m.parts[-1], f"image{k}"), tmp, sha, size))
    if not folders:
        raise ApiError(422, "invalid_archive", "the archive holds no camera folder")
    for files in folders.values():
        files.sort(key=lambda f: (f.field, f.name))
    return folders


def _folder_upload(serial: str, files: list[UploadedFile], base: dict[str, Any], tmp: Path) -> Upload:
    fields = {f.field for f in files}
    if "images" in fields and fields & set(CAM_DIRS):
        raise ApiError(422, "invalid_archive", f"folder {serial!r} mixes images with cam0/ cam1/", {"folder": serial})
    stereo = bool(fields & set(CAM_DIRS))
    cfg = {**base, "mode": "stereo" if stereo else "mono", "camera_serials": [serial, serial] if stereo else [serial]}
    return Upload(fields={"config": json.dumps(cfg)}, files=files, tmp_dir=tmp)


def _run(settings: Settings, principal: Principal, upload: Upload) -> tuple[str, int]:
    archives = upload.files_of("archive")
    if len(archives) != 1:
        raise ApiError(422, "invalid_request", "send exactly one file in the 'archive' field")
    text = upload.fields.get("config") or "{}"
    check_station_claim(principal, text)
    try:
        base = json.loads(text)
    except ValueError as e:
        raise ApiError(422, "invalid_config", f"config is not JSON: {e}") from None
    if not isinstance(base, dict):
        raise ApiError(422, "invalid_config", "config must be a JSON object")
    if "camera_serials" in base or "mode" in base:
        raise ApiError(422, "invalid_config", "an archive batch takes the serials and the mode from its folders")
    out_dir = upload.tmp_dir / f"x{uuid.uuid4().hex}"
    out_dir.mkdir()
    folders = extract_folders(archives[0].tmp_path, out_dir, settings)
    uploads = {s: _folder_upload(s, files, base, out_dir) for s, files in sorted(folders.items())}
    for serial, up in uploads.items():  # everything is checked before anything is stored
        try:
            config = parse_config(up)
            kind, cams = camera_file_lists(config, up)
            if kind == "images":
                check_images(cams)
        except ApiError as e:
            raise ApiError(e.status, e.code, f"folder {serial!r}: {e.message}", e.detail) from None
    conn: Conn = connect(settings.db_url)
    blobs = BlobStore(blob_dir(settings.data_dir))
    try:
        batch_id = create_batch(conn, "archive", None if principal.all_stations else principal.station,
                                {"archive": archives[0].name, "config": base, "folders": sorted(uploads)})
        rows = []
        for serial, up in uploads.items():
            done = submit(conn, blobs, up, max_attempts=settings.max_attempts, station=principal.submit_station)
            rows.append((done.job_id, None, serial))
        add_batch_jobs(conn, batch_id, rows)
    finally:
        conn.close()
    return batch_id, len(rows)


async def start_archive_batch(request: Request, settings: Settings, principal: Principal) -> tuple[str, int]:
    upload = await receive_multipart(
        request, settings.upload_tmp_dir, max_bytes=settings.max_upload_bytes, max_files=1,
        max_field_bytes=settings.max_config_bytes, file_fields={"archive"}, text_fields={"config"},
        max_file_bytes=settings.max_upload_bytes)
    try:
        return await run_in_threadpool(_run, settings, principal, upload)
    finally:
        upload.cleanup()
        shutil.rmtree(upload.tmp_dir, ignore_errors=True)
