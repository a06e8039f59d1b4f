"""The fleet figures table (``camera_figures``): one row per camera of each
succeeded calibration job, written with the result (same transaction) and
backfilled for jobs that succeeded before the table existed. Fleet queries
(camera history, line and station statistics, list filters on the verdict)
read these rows and never parse result documents.

Figures of one camera (:class:`CameraFigures`): lens model, imager size
(px), fx, fy, cx, cy (px), RMS reprojection error (px), MPE (px), the
camera's verdict and failing gates, and for a rig the baseline (m) and
relative rotation angle (deg) (the same on both cameras' rows)."""
from __future__ import annotations

import json
import math
import sqlite3
from dataclasses import dataclass
from typing import Any

from store.db import Conn


@dataclass(frozen=True)
class CameraFigures:
    camera: int
    lensmodel: str | None
    width: int | None
    height: int | None
    fx: float | None
    fy: float | None
    cx: float | None
    cy: float | None
    rms_px: float | None
    mpe_px: float | None
    verdict: str | None  # "pass" | "fail" | None (no verdict in the document)
    failing_gates: tuple[str, ...]
    baseline_m: float | None = None
    rotation_deg: float | None = None


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _verdict(quality: dict[str, Any]) -> tuple[str | None, tuple[str, ...]]:
    v = quality.get("verdict")
    if not isinstance(v, dict) or not isinstance(v.get("pass"), bool):
        return None, ()
    failing = [g.get("name") for g in v.get("gates") or []
               if isinstance(g, dict) and g.get("pass") is False and g.get("applicable", True) is not False]
    failing += [r.get("code") for r in v.get("reasons") or [] if isinstance(r, dict)]
    return ("pass" if v["pass"] else "fail"), tuple(str(x) for x in failing if x)


def document_verdict(document: dict[str, Any] | None) -> str | None:
    """"pass" / "fail" of a whole result document: a top-level verdict when
    there is one, else every camera's quality verdict; None without verdicts."""
    if not isinstance(document, dict):
        return None
    top = document.get("verdict")
    if isinstance(top, dict) and isinstance(top.get("pass"), bool):
        return "pass" if top["pass"] else "fail"
    passes = [((c.get("quality") or {}).get("verdict") or {}).get("pass") for c in document.get("cameras") or []
              if isinstance(c, dict)]
    passes = [p for p in passes if isinstance(p, bool)]
    if not passes:
        return None
    return "pass" if all(passes) else "fail"


def _dict(v: Any) -> dict[str, Any]:
    return v if isinstance(v, dict) else {}


def _list(v: Any) -> list[Any]:
    return v if isinstance(v, list) else []


def camera_figures(document: dict[str, Any]) -> list[CameraFigures]:
    """The figures of each camera of ``document`` (a result document of
    calib.pipeline), in camera order; [] when it holds no cameras."""
    stereo = _dict(document.get("stereo"))
    baseline = _num(stereo.get("baseline_m"))
    rotation = _num(stereo.get("rotation_angle_deg"))
    out = []
    for i, cam in enumerate(document.get("cameras") or []):
        if not isinstance(cam, dict):
            continue
        intr = _list(cam.get("intrinsics"))
        fx, fy, cx, cy = ([_num(x) for x in intr[:4]] + [None] * 4)[:4]
        size = _list(cam.get("imagersize"))
        w, h = (int(size[0]), int(size[1])) if len(size) == 2 and all(isinstance(s, int) for s in size) else (None, None)
        quality = _dict(cam.get("quality"))
        verdict, failing = _verdict(quality)
        out.append(CameraFigures(
            camera=i, lensmodel=cam.get("lensmodel") if isinstance(cam.get("lensmodel"), str) else None,
            width=w, height=h, fx=fx, fy=fy, cx=cx, cy=cy, rms_px=_num(cam.get("rms_px")),
            mpe_px=_num(quality.get("mpe_px")), verdict=verdict, failing_gates=failing,
            baseline_m=baseline, rotation_deg=rotation))
    return out


COLUMNS = ("job_id", "camera", "serial", "station", "mode", "created_at", "lensmodel", "width", "height",
           "fx", "fy", "cx", "cy", "rms_px", "mpe_px", "verdict", "job_verdict", "failing_gates",
           "baseline_m", "rotation_deg")

# job kinds whose result is a calibration version of its cameras
CALIBRATION_KINDS = ("calibration", "selfcal")


def write_figures(conn: Conn, job_id: str, document: dict[str, Any]) -> int:
    """Inside the caller's write transaction: replace the figures rows of
    ``job_id`` from its result ``document``. Returns the rows written."""
    job = conn.execute("SELECT station, mode, created_at, kind FROM jobs WHERE id = ?", (job_id,)).fetchone()
    conn.execute("DELETE FROM camera_figures WHERE job_id = ?", (job_id,))
    if job is None or job["kind"] not in CALIBRATION_KINDS:
        return 0
    serials = {int(r[0]): r[1] for r in conn.execute("SELECT camera, serial FROM job_cameras WHERE job_id = ?",
                                                    (job_id,))}
    verdict = document_verdict(document)
    n = 0
    for f in camera_figures(document):
        conn.execute(
            f"INSERT INTO camera_figures ({', '.join(COLUMNS)}) VALUES ({', '.join('?' * len(COLUMNS))})",
            (job_id, f.camera, serials.get(f.camera), job["station"], job["mode"], job["created_at"], f.lensmodel,
             f.width, f.height, f.fx, f.fy, f.cx, f.cy, f.rms_px, f.mpe_px, f.verdict, verdict,
             ",".join(f.failing_gates), f.baseline_m, f.rotation_deg))
        n += 1
    return n


def backfill_figures(conn: Conn) -> int:
    """Inside the caller's write transaction: figures rows for every
    succeeded job with a result and no rows yet. Returns the jobs filled."""
    rows = conn.execute(
        "SELECT r.job_id, r.document FROM results r JOIN jobs j ON j.id = r.job_id WHERE j.status = 'succeeded'"
        " AND NOT EXISTS (SELECT 1 FROM camera_figures f WHERE f.job_id = r.job_id)").fetchall()
    for r in rows:
        write_figures(conn, r["job_id"], json.loads(r["document"]))
    return len(rows)


@dataclass(frozen=True)
class FigureRow:
    job_id: str
    camera: int
    serial: str | None
    station: str | None
    mode: str
    created_at: float
    lensmodel: str | None
    width: int | None
    height: int | None
    fx: float | None
    fy: float | None
    cx: float | None
    cy: float | None
    rms_px: float | None
    mpe_px: float | None
    verdict: str | None
    job_verdict: str | None
    failing_gates: str
    baseline_m: float | None
    rotation_deg: float | None

    @property
    def failing(self) -> list[str]:
        return [g for g in self.failing_gates.split(",") if g]


def _rows(cur: sqlite3.Cursor) -> list[FigureRow]:
    return [FigureRow(**{k: r[k] for k in COLUMNS}) for r in cur.fetchall()]


def serial_history(conn: Conn, serial: str, station: str | None = None) -> list[FigureRow]:
    """Every figures row of camera ``serial`` (a rig's serial names one of
    its cameras), newest first; only ``station``'s when given."""
    sql = f"SELECT {', '.join(COLUMNS)} FROM camera_figures WHERE serial = ?"
    args: list[Any] = [serial]
    if station is not None:
        sql += " AND station = ?"
        args.append(station)
    return _rows(conn.execute(sql + " ORDER BY created_at DESC, job_id DESC, camera", args))


def job_figures(conn: Conn, job_ids: list[str]) -> dict[str, list[FigureRow]]:
    """job id -> its figures rows in camera order."""
    out: dict[str, list[FigureRow]] = {}
    for i in range(0, len(job_ids), 500):
        chunk = job_ids[i:i + 500]
        cur = conn.execute(f"SELECT {', '.join(COLUMNS)} FROM camera_figures WHERE job_id IN"
                           f" ({', '.join('?' * len(chunk))}) ORDER BY job_id, camera", chunk)
        for r in _rows(cur):
            out.setdefault(r.job_id, []).append(r)
    return out


FLEET_COLUMNS = ("id", "station", "created_at", "verdict", "failing_gates", "fx", "fy", "cx", "cy", "rms_px", "mpe_px")


def fleet_rows(conn: Conn, *, station: str | None = None, since: float | None = None,
               until: float | None = None, lensmodel: str | None = None,
               imagersize: tuple[int, int] | None = None) -> list[tuple[Any, ...]]:
    """Plain tuples (FLEET_COLUMNS order) of the figures rows matching the
    filters (no order): the input of the group statistics; the identity of
    a row (job, camera, serial) is looked up by its id for the few that
    need it (:func:`figure_ids`)."""
    where, args = _window_filters(station, since, until, lensmodel, imagersize)
    sql = f"SELECT {', '.join(FLEET_COLUMNS)} FROM camera_figures{where}"
    cur = conn.execute(sql, args)
    cur.row_factory = None  # plain tuples: ~3x faster than sqlite3.Row here
    return cur.fetchall()


# what the statistics read of each row, all numbers: the row id, (per-day
# groups only) the time and the camera's verdict as 1 pass / 0 fail / NULL,
# and the figures
STATION_STAT_COLUMNS = ("id", "fx", "fy", "cx", "cy", "rms_px", "mpe_px")
DAY_STAT_COLUMNS = ("id", "created_at", "passed", "fx", "fy", "cx", "cy", "rms_px", "mpe_px")
_FIGURES_SQL = "fx, fy, cx, cy, rms_px, mpe_px"
_PASSED_SQL = "CASE verdict WHEN 'pass' THEN 1 WHEN 'fail' THEN 0 END"


@dataclass
class FleetWindow:
    """The figures rows of a window in group order, for the statistics.

    rows: plain number tuples. Grouped by station: STATION_STAT_COLUMNS,
    sorted by station, ``groups`` [(station, rows, passed, failed)] in the
    same order (a group's rows are contiguous). Per day: DAY_STAT_COLUMNS
    sorted by created_at (the caller cuts days), ``groups`` None.
    failing: (station, created_at, failing_gates) of only the rows with
    failing gates (a minority)."""

    rows: list[tuple[Any, ...]]
    groups: list[tuple[str | None, int, int, int]] | None
    failing: list[tuple[str | None, float, str]]


def _window_filters(station: str | None, since: float | None, until: float | None, lensmodel: str | None,
                    imagersize: tuple[int, int] | None) -> tuple[str, list[Any]]:
    where: list[str] = []
    args: list[Any] = []
    for col, val in (("station", station), ("lensmodel", lensmodel)):
        if val is not None:
            where.append(f"{col} = ?")
            args.append(val)
    if imagersize is not None:
        where += ["width = ?", "height = ?"]
        args += list(imagersize)
    if since is not None:
        where.append("created_at >= ?")
        args.append(since)
    if until is not None:
        where.append("created_at < ?")
        args.append(until)
    return (" WHERE " + " AND ".join(where)) if where else "", args


def fleet_window(conn: Conn, *, by_station: bool, station: str | None = None,
                 since: float | None = None, until: float | None = None, lensmodel: str | None = None,
                 imagersize: tuple[int, int] | None = None) -> FleetWindow:
    """The figures rows matching the filters, compactly (:class:`FleetWindow`):
    grouped by station when ``by_station``, else in time order. Without a
    lens model or imager size filter the rows come from a covering index
    (migration 0007) in that order: no table access and no sort."""
    where, args = _window_filters(station, since, until, lensmodel, imagersize)
    for _attempt in range(5):
        groups = None
        if by_station:
            groups = [(r[0], int(r[1]), int(r[2] or 0), int(r[3] or 0)) for r in conn.execute(
                f"SELECT station, COUNT(*), SUM(CASE WHEN verdict = 'pass' THEN 1 ELSE 0 END),"
                f" SUM(CASE WHEN verdict = 'fail' THEN 1 ELSE 0 END) FROM camera_figures{where}"
                " GROUP BY station ORDER BY station", args)]
            cur = conn.execute(f"SELECT id, {_FIGURES_SQL} FROM camera_figures{where} ORDER BY station", args)
        else:
            cur = conn.execute(f"SELECT id, created_at, {_PASSED_SQL}, {_FIGURES_SQL} FROM camera_figures{where}"
                               " ORDER BY created_at", args)
        cur.row_factory = None  # plain tuples: ~3x faster than sqlite3.Row here
        rows = cur.fetchall()
        # two statements: a job finishing between them shifts the groups; then read again
        if groups is None or sum(g[1] for g in groups) == len(rows):
            break
    else:
        raise RuntimeError("the figures table kept changing while the statistics were read")
    cur = conn.execute(f"SELECT station, created_at, failing_gates FROM camera_figures{where}"
                       f" {'AND' if where else 'WHERE'} failing_gates <> ''", args)
    cur.row_factory = None
    return FleetWindow(rows=rows, groups=groups, failing=cur.fetchall())


def figure_ids(conn: Conn, ids: list[int]) -> dict[int, tuple[str, int, str | None, str | None, float]]:
    """figures row id -> (job id, camera, serial, station, created_at)."""
    out = {}
    for i in range(0, len(ids), 500):
        chunk = ids[i:i + 500]
        for r in conn.execute("SELECT id, job_id, camera, serial, station, created_at FROM camera_figures WHERE id IN"
                              f" ({', '.join('?' * len(chunk))})", chunk):
            out[int(r[0])] = (r[1], int(r[2]), r[3], r[4], float(r[5]))
    return out


def serial_job_ids(conn: Conn, serial: str, station: str | None = None) -> list[str]:
    """Ids of the jobs with a figures row for camera ``serial`` (only
    ``station``'s when given), newest first."""
    sql = "SELECT DISTINCT job_id, created_at FROM camera_figures WHERE serial = ?"
    args: list[Any] = [serial]
    if station is not None:
        sql += " AND station = ?"
        args.append(station)
    return [r[0] for r in conn.execute(sql + " ORDER BY created_at DESC, job_id DESC", args)]


def job_kinds(conn: Conn, job_ids: list[str]) -> dict[str, tuple[str, str | None]]:
    """job id -> (kind, parent id)."""
    out: dict[str, tuple[str, str | None]] = {}
    for i in range(0, len(job_ids), 500):
        chunk = job_ids[i:i + 500]
        for r in conn.execute(f"SELECT id, kind, parent_id FROM jobs WHERE id IN ({', '.join('?' * len(chunk))})",
                              chunk):
            out[r[0]] = (r[1], r[2])
    return out
