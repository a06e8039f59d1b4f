"""Fleet answers built from the figures table (store.figures): a camera's
calibration versions, its drift between two versions, and line / station
statistics. Shared by the JSON API (service.routes.fleet) and the web
console (service.console)."""
from __future__ import annotations

import datetime as dt
import io
import threading
from collections import Counter, OrderedDict
from typing import Any

import numpy as np

from calib.fleet.drift import CameraDrift, camera_drift, difference_map_png, rig_change
from calib.fleet.stats import Z_LIMIT, sorted_group_stats
from service.auth import Principal
from service.errors import ApiError, not_found
from service.presenters import API, iso
from store.blobs import BlobStore
from store.db import Conn
from store.figures import (
    DAY_STAT_COLUMNS,
    STATION_STAT_COLUMNS,
    FigureRow,
    FleetWindow,
    figure_ids,
    fleet_window,
    job_figures,
    job_kinds,
    serial_job_ids,
)
from store.results import get_result

CAMERAS = "/api/v1/cameras"
EPOCH = dt.date(1970, 1, 1)


def _figure_view(r: FigureRow) -> dict[str, Any]:
    return {"camera": r.camera, "serial": r.serial, "lensmodel": r.lensmodel,
            "imagersize": [r.width, r.height] if r.width is not None else None,
            "fx": r.fx, "fy": r.fy, "cx": r.cx, "cy": r.cy, "rms_px": r.rms_px, "mpe_px": r.mpe_px,
            "verdict": r.verdict, "failing_gates": r.failing}


def versions_of(conn: Conn, serial: str, principal: Principal) -> list[dict[str, Any]]:
    """Every calibration version of camera (or rig) ``serial`` the caller may
    see, newest first: one item per job with every camera's figures. 404
    ``not_found`` when there is none (unknown serial and another station's
    serial answer alike)."""
    station = principal.station_filter
    if station is None and not principal.all_stations:
        raise not_found("camera", serial)
    ids = serial_job_ids(conn, serial, station)
    if not ids:
        raise not_found("camera", serial)
    figs = job_figures(conn, ids)
    kinds = job_kinds(conn, ids)
    out = []
    for jid in ids:
        rows = figs.get(jid, [])
        first = rows[0]
        kind, parent = kinds.get(jid, ("calibration", None))
        out.append({"id": jid, "created_at": iso(first.created_at), "station": first.station, "mode": first.mode,
                    "kind": kind, "parent_id": parent, "verdict": first.job_verdict,
                    "camera": next(r.camera for r in rows if r.serial == serial),
                    "baseline_m": first.baseline_m, "rotation_deg": first.rotation_deg,
                    "cameras": [_figure_view(r) for r in rows],
                    "links": {"self": f"{API}/{jid}", "report_link": f"{API}/{jid}/report-link"}})
    return out


class DriftCache:
    """The last drift computations (JSON and maps), by (from, to): the
    console asks for a drift and then for its maps; a drift is a pure
    function of two stored results, so it never goes stale."""

    def __init__(self, size: int = 32) -> None:
        self.size = size
        self._items: OrderedDict[tuple[str, str], tuple[dict[str, Any], list[CameraDrift]]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple[str, str]) -> tuple[dict[str, Any], list[CameraDrift]] | None:
        with self._lock:
            item = self._items.get(key)
            if item is not None:
                self._items.move_to_end(key)
            return item

    def put(self, key: tuple[str, str], value: tuple[dict[str, Any], list[CameraDrift]]) -> None:
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)


def _models(conn: Conn, blobs: BlobStore, job_id: str) -> tuple[dict[int, Any], dict[str, Any]]:
    import mrcal

    result = get_result(conn, job_id)
    if result is None:
        raise ApiError(409, "not_ready", f"calibration {job_id!r} has no stored result")
    models = {c: mrcal.cameramodel(io.StringIO(blobs.read_bytes(sha).decode())) for c, sha in result.models.items()}
    return models, result.document


def _distance(doc_a: dict[str, Any], doc_b: dict[str, Any], cam_a: int, cam_b: int) -> float | None:
    ds = []
    for doc, cam in ((doc_a, cam_a), (doc_b, cam_b)):
        cams = doc.get("cameras") or []
        q = (cams[cam].get("quality") or {}) if cam < len(cams) and isinstance(cams[cam], dict) else {}
        d = q.get("working_distance_m")
        if isinstance(d, int | float) and d > 0:
            ds.append(float(d))
    return float(np.mean(ds)) if ds else None


def drift_of(conn: Conn, blobs: BlobStore, cache: DriftCache, serial: str, principal: Principal,
             from_id: str | None, to_id: str | None) -> tuple[dict[str, Any], list[CameraDrift]]:
    """The drift document of ``serial`` from version ``from_id`` (default:
    the first) to ``to_id`` (default: the latest) and each camera's drift.
    A rig compares camera i with camera i; a mono camera the camera with
    that serial in each version."""
    versions = versions_of(conn, serial, principal)
    by_id = {v["id"]: v for v in versions}
    for name, value in (("from", from_id), ("to", to_id)):
        if value is not None and value not in by_id:
            raise ApiError(422, "invalid_request", f"{name}: {value!r} is not a calibration version of camera "
                           f"{serial!r}", {"parameter": name, "value": value,
                                           "versions": [v["id"] for v in versions]})
    a = by_id[from_id] if from_id else versions[-1]
    b = by_id[to_id] if to_id else versions[0]
    key = (a["id"], b["id"])
    hit = cache.get(key)
    if hit is not None:
        return hit
    models_a, doc_a = _models(conn, blobs, a["id"])
    models_b, doc_b = _models(conn, blobs, b["id"])
    rig = a["mode"] == "stereo" and b["mode"] == "stereo"
    pairs = [(c, c) for c in sorted(set(models_a) & set(models_b))] if rig else [(a["camera"], b["camera"])]
    cams, drifts = [], []
    for ca, cb in pairs:
        if ca not in models_a or cb not in models_b:
            raise ApiError(409, "not_ready", "a version has no stored model for this camera")
        try:
            d = camera_drift(models_a[ca], models_b[cb], _distance(doc_a, doc_b, ca, cb),
                             roi=(doc_b.get("config") or {}).get("roi"))
        except ValueError as e:
            raise ApiError(422, "not_comparable", str(e)) from None
        drifts.append(d)
        ser = next((c["serial"] for c in a["cameras"] if c["camera"] == ca), None)
        cams.append({"camera": ca, "serial": ser, **d.document(),
                     "map": f"{CAMERAS}/{serial}/drift/map.png?from={a['id']}&to={b['id']}&camera={len(cams)}"})
    doc: dict[str, Any] = {
        "serial": serial, "from": a["id"], "to": b["id"], "from_created_at": a["created_at"],
        "to_created_at": b["created_at"], "significant": any(c["significant"] for c in cams),
        "median_px": max(c["median_px"] for c in cams), "p95_px": max(c["p95_px"] for c in cams),
        "max_px": max(c["max_px"] for c in cams), "cameras": cams,
        "map": cams[0]["map"] if cams else None}
    if rig:
        doc["rig"] = rig_change((doc_a.get("stereo") or {}).get("rt_cam1_cam0"),
                                (doc_b.get("stereo") or {}).get("rt_cam1_cam0"))
    cache.put(key, (doc, drifts))
    return doc, drifts


def drift_map(drifts: list[CameraDrift], camera: int) -> bytes:
    if not 0 <= camera < len(drifts):
        raise ApiError(422, "invalid_request", f"camera: {camera} is not one of 0..{len(drifts) - 1}",
                       {"parameter": "camera"})
    return difference_map_png(drifts[camera])


def parse_imagersize(value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    w, sep, h = value.lower().partition("x")
    if not sep or not w.isdigit() or not h.isdigit() or not (0 < int(w) < 100_000 and 0 < int(h) < 100_000):
        raise ApiError(422, "invalid_request", f"imagersize: {value!r} is not WIDTHxHEIGHT, e.g. 1280x720",
                       {"parameter": "imagersize", "value": value})
    return int(w), int(h)


def _day(t: float) -> str:
    return dt.datetime.fromtimestamp(t, dt.UTC).date().isoformat()


def fleet_stats(conn: Conn, principal: Principal, *, station: str | None, since: float | None,
                until: float | None, lensmodel: str | None, imagersize: tuple[int, int] | None,
                group_by: str, z_limit: float = Z_LIMIT) -> dict[str, Any]:
    """Counts, pass rate, failing gates by frequency, median and MAD of the
    figures per group, and outliers (robust z > ``z_limit``), over the
    figures rows that match the filters (a station key: its station only)."""
    only = principal.station_filter
    by_station = group_by != "day"
    if only is not None and station is not None and station != only:
        win = FleetWindow(rows=[], groups=[] if by_station else None, failing=[])
    else:
        win = fleet_window(conn, by_station=by_station, station=only or station, since=since, until=until,
                           lensmodel=lensmodel, imagersize=imagersize)
    gates: dict[str, Counter[str]] = {}
    if by_station:
        # STATION_STAT_COLUMNS: id, fx .. mpe_px; the counts come with the groups
        assert win.groups is not None
        table = np.array(win.rows, dtype=float).reshape(len(win.rows), len(STATION_STAT_COLUMNS))
        keys = [k if k is not None else "" for k, *_ in win.groups]
        starts = np.cumsum([0] + [g[1] for g in win.groups[:-1]]).astype(np.int64) if win.groups else \
            np.zeros(0, np.int64)
        passed: Any = ([g[2] for g in win.groups], [g[3] for g in win.groups])
        values = table[:, 1:]
        for st, _t, f in win.failing:
            gates.setdefault(st if st is not None else "", Counter()).update(g for g in f.split(",") if g)
    else:
        # DAY_STAT_COLUMNS: id, created_at, passed (1 / 0 / NaN), fx .. mpe_px
        table = np.array(win.rows, dtype=float).reshape(len(win.rows), len(DAY_STAT_COLUMNS))
        days = np.floor(table[:, 1] / 86400.0).astype(np.int64)
        starts = np.flatnonzero(np.r_[True, days[1:] != days[:-1]]) if len(days) else np.zeros(0, np.int64)
        keys = [(EPOCH + dt.timedelta(days=int(d))).isoformat() for d in days[starts]]
        passed, values = table[:, 2], table[:, 3:]
        for _st, t, f in win.failing:
            gates.setdefault(_day(t), Counter()).update(g for g in f.split(",") if g)
    groups = sorted_group_stats(keys, starts, values, passed, gates, table[:, 0].astype(np.int64), z_limit)
    rows = win.rows
    who = figure_ids(conn, [int(o["ids"]) for g in groups for o in g.outliers])
    outliers = []
    for g in groups:
        for o in g.outliers:
            job_id, camera, serial, st, t = who[int(o["ids"])]
            outliers.append({"job_id": job_id, "camera": camera, "serial": serial, "station": st,
                             "created_at": iso(t), "group": g.key, "max_abs_z": o["max_abs_z"],
                             "figures": o["figures"],
                             "links": {"camera": f"{CAMERAS}/{serial}" if serial else None,
                                       "calibration": f"{API}/{job_id}"}})
    outliers.sort(key=lambda o: -o["max_abs_z"])
    return {
        "group_by": group_by, "count": len(rows), "z_limit": z_limit,
        "filters": {"station": station, "since": iso(since), "until": iso(until), "lensmodel": lensmodel,
                    "imagersize": list(imagersize) if imagersize else None},
        "groups": [{"key": g.key, "count": g.count, "passed": g.passed, "failed": g.failed,
                    "pass_rate": (g.passed / (g.passed + g.failed)) if g.passed + g.failed else None,
                    "failing_gates": [{"gate": k, "count": n} for k, n in g.failing_gates],
                    "figures": g.figures, "outliers": len(g.outliers)} for g in groups],
        "outliers": outliers,
    }
