"""Batches from an archive upload, over the real app (in-process) on a temp
data dir: one job per serial folder (mono, or cam0/ cam1/ as a rig), and
hostile archives refused with the one error shape leaving nothing on disk
(no temp file, no blob, no job, no batch)."""
from __future__ import annotations

import io
import json
import tarfile
import zipfile
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from store import open_data_dir
from store.keys import create_key

MB = 1024 * 1024


@pytest.fixture
def app(tmp_path: Path):
    data = tmp_path / "data"
    conn, _ = open_data_dir(data)
    token = create_key(conn, station="L3", scopes="submit,read")[1]
    conn.close()
    settings = Settings(data_dir=data, max_files=60, max_file_bytes=12 * MB, max_upload_bytes=30 * MB)
    client = TestClient(create_app(settings))
    client.headers["Authorization"] = f"Bearer {token}"
    return client, data


def post(client: TestClient, name: str, body: bytes, config: dict | None = None):
    return client.post("/api/v1/batches", files={"archive": (name, body, "application/octet-stream")},
                       data={"config": json.dumps(config or {"board": "chessboard:9x6:0.025"})})


def nothing_stored(data: Path) -> None:
    tmp = data / "tmp" / "uploads"
    assert not tmp.exists() or list(tmp.iterdir()) == []
    blobs = data / "blobs"
    assert not blobs.exists() or [p for p in blobs.rglob("*") if p.is_file()] == []
    conn, _ = open_data_dir(data)
    try:
        assert conn.execute("SELECT COUNT(*) FROM jobs").fetchone()[0] == 0
        assert conn.execute("SELECT COUNT(*) FROM batches").fetchone()[0] == 0
    finally:
        conn.close()


def _tar(entries: list[tarfile.TarInfo | tuple[str, bytes]], mode: str = "w") -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode=mode) as tf:
        for e in entries:
            if isinstance(e, tarfile.TarInfo):
                tf.addfile(e)
            else:
                info = tarfile.TarInfo(e[0])
                info.size = len(e[1])
                tf.addfile(info, io.BytesIO(e[1]))
    return buf.getvalue()


def test_one_job_per_folder(app, datasets: Path) -> None:
    client, data = app
    d = datasets / "opencv_samples_stereo_9x6"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for p in sorted(d.glob("left0[1-6].jpg")):
            zf.writestr(f"SN-MONO/{p.name}", p.read_bytes())
        for p in sorted(d.glob("left0[1-6].jpg")):
            zf.writestr(f"RIG-7/cam0/{p.name}", p.read_bytes())
        for p in sorted(d.glob("right0[1-6].jpg")):
            zf.writestr(f"RIG-7/cam1/{p.name}", p.read_bytes())
        zf.writestr("__MACOSX/._junk", b"x")
    r = post(client, "cams.zip", buf.getvalue())
    assert r.status_code == 202, r.text
    batch = client.get(r.headers["Location"]).json()
    assert batch["kind"] == "archive" and batch["progress"]["total"] == 2 and batch["progress"]["queued"] == 2
    jobs = {j["label"]: client.get(j["links"]["self"]).json() for j in batch["jobs"]}
    assert set(jobs) == {"SN-MONO", "RIG-7"}
    assert jobs["SN-MONO"]["mode"] == "mono" and jobs["SN-MONO"]["camera_serials"] == ["SN-MONO"]
    assert jobs["SN-MONO"]["images"] == [6] and jobs["SN-MONO"]["station"] == "L3"
    assert jobs["RIG-7"]["mode"] == "stereo" and jobs["RIG-7"]["images"] == [6, 6]
    assert jobs["RIG-7"]["camera_serials"] == ["RIG-7", "RIG-7"]
    tmp = data / "tmp" / "uploads"
    assert not tmp.exists() or list(tmp.iterdir()) == []


def _symlink_tar() -> bytes:
    link = tarfile.TarInfo("SN1/left01.jpg")
    link.type = tarfile.SYMTYPE
    link.linkname = "/etc/passwd"
    return _tar([link])


def _hardlink_tar() -> bytes:
    link = tarfile.TarInfo("SN1/a.jpg")
    link.type = tarfile.LNKTYPE
    link.linkname = "../../x"
    return _tar([link])


def _symlink_zip() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        info = zipfile.ZipInfo("SN1/left01.jpg")
        info.external_attr = (0o120777 << 16)
        zf.writestr(info, "/etc/passwd")
    return buf.getvalue()


def _traversal_zip() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("SN1/../../../evil.jpg", b"\xff\xd8 not really")
    return buf.getvalue()


def _many_members() -> bytes:
    return _tar([(f"SN1/f{i}.jpg", b"") for i in range(10_000)])


def _zip_bomb() -> bytes:
    """One 1 GiB member of zeros, deflated to about 1 MB."""
    buf = io.BytesIO()
    zero = bytes(MB)
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as zf:
        with zf.open("SN1/left01.jpg", "w", force_zip64=True) as f:
            for _ in range(1024):
                f.write(zero)
    return buf.getvalue()


@pytest.mark.parametrize(("make", "name", "status", "code"), [
    (lambda: _tar([("../evil.jpg", b"x")]), "a.tar", 422, "unsafe_archive"),
    (lambda: _tar([("/abs/SN1/x.jpg", b"x")]), "a.tar", 422, "unsafe_archive"),
    (_traversal_zip, "a.zip", 422, "unsafe_archive"),
    (_symlink_tar, "a.tar", 422, "unsafe_archive"),
    (_hardlink_tar, "a.tar", 422, "unsafe_archive"),
    (_symlink_zip, "a.zip", 422, "unsafe_archive"),
    (_many_members, "a.tar", 413, "too_many_members"),
    (_zip_bomb, "bomb.zip", 413, "archive_too_large"),
    (lambda: b"just some bytes, not an archive" * 10, "a.tar", 422, "invalid_archive"),
    (lambda: _tar([("loose.jpg", b"x")]), "a.tar", 422, "invalid_archive"),
    (lambda: _tar([("SN1/notanimage.jpg", b"garbage")]), "a.tar", 422, None),
])
def test_hostile_archives_refused(app, make, name, status, code) -> None:
    client, data = app
    body = make()
    assert len(body) < 30 * MB  # the bomb is small on the wire
    r = post(client, name, body)
    assert r.status_code == status, r.text[:500]
    err = r.json()["error"]
    assert set(err) == {"code", "message", "detail"} and err["message"]
    if code is not None:
        assert err["code"] == code, err
    nothing_stored(data)


def test_gzip_bomb_in_a_tar_is_refused(app) -> None:
    """A tar.gz whose header declares a 1 GiB member: refused from the header."""
    client, data = app
    info = tarfile.TarInfo("SN1/left01.jpg")
    info.size = 1024 * MB

    class Zeros(io.RawIOBase):
        def __init__(self, n: int) -> None:
            self.left = n

        def readable(self) -> bool:
            return True

        def readinto(self, b) -> int:  # type: ignore[override]
            n = min(len(b), self.left)
            b[:n] = bytes(n)
            self.left -= n
            return n

    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=1) as tf:
        tf.addfile(info, io.BufferedReader(Zeros(info.size), MB))
    assert len(buf.getvalue()) < 10 * MB
    r = post(client, "bomb.tar.gz", buf.getvalue())
    assert r.status_code == 413 and r.json()["error"]["code"] == "archive_too_large"
    nothing_stored(data)
