"""Console routes: ``/`` (sign-in page or the calibrations list),
``/signin``, ``/signout``, ``/console/...`` pages and the drift map images
they show. Pages answer HTML errors (401 with the sign-in form, 404, 422),
never the API's JSON."""
from __future__ import annotations

import datetime as dt
import json
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlencode

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from jinja2 import Environment, FileSystemLoader, select_autoescape

from service.api_error import ApiError
from service.auth import Principal
from service.batches import BatchFilter, BatchRequest, batch_summary_item, batch_view, counts_for, start_rerun_batch
from service.batches import visible_batch as visible_batch_of
from service.console.session import clear_cookie, console_principal, session_id, set_cookie
from service.console.svg import box_plots, time_series
from service.fleet_views import drift_map, drift_of, fleet_stats, versions_of
from service.report_links import report_secret, sign_report_token
from service.routes.fleet import drift_cache
from store import connect
from store.batches import list_batches
from store.console_sessions import end_session, start_session
from store.db import Conn
from store.figures import job_figures
from store.jobs import STATUSES, get_job, list_jobs
from store.keys import lookup_token

router = APIRouter(include_in_schema=False)
_env = Environment(loader=FileSystemLoader(Path(__file__).resolve().parent / "templates"),
                   autoescape=select_autoescape(["html"]))
PAGE = 50
BATCH_REFRESH_S = 2


class Refused(Exception):
    """Not signed in: the sign-in page, 401."""


def _conn(request: Request) -> Conn:
    return connect(request.app.state.settings.db_url)


def _render(name: str, principal: Principal | None, status: int = 200, **ctx: Any) -> HTMLResponse:
    who = ""
    if principal is not None:
        who = f"station {principal.station}" if principal.station else "no station"
        who += " · " + ",".join(sorted(principal.scopes))
    html = _env.get_template(name).render(principal=principal, who=who, **ctx)
    return HTMLResponse(html, status_code=status, headers={"Cache-Control": "no-store"})


def _signed_in(request: Request, conn: Conn) -> Principal:
    p = console_principal(request, conn)
    if p is None:
        raise Refused()
    if not p.has("read"):
        raise ApiError(403, "missing_scope", "this API key lacks the 'read' scope")
    return p


def _page(request: Request, render) -> Response:
    """Run a page body with a connection; turn refusals and API errors into
    HTML pages."""
    conn = _conn(request)
    try:
        return render(conn, _signed_in(request, conn))
    except Refused:
        return _render("signin.html", None, 401, title="Sign in", error="Please sign in.")
    except ApiError as e:
        p = console_principal(request, conn)
        return _render("message.html", p, e.status, title=f"{e.status}", message=e.message, error=True)
    finally:
        conn.close()


def _time(t: float | None) -> str:
    return "" if t is None else dt.datetime.fromtimestamp(t, dt.UTC).strftime("%Y-%m-%d %H:%M:%S")


def _num(v: float | None, digits: int = 3) -> str:
    return "" if v is None else f"{v:.{digits}f}"


def _date_param(name: str, value: str | None, end: bool = False) -> float | None:
    if not value:
        return None
    try:
        d = dt.date.fromisoformat(value)
    except ValueError:
        raise ApiError(422, "invalid_request", f"{name}: {value!r} is not a date (YYYY-MM-DD)") from None
    t = dt.datetime(d.year, d.month, d.day, tzinfo=dt.UTC).timestamp()
    return t + 86400 if end else t  # "to" includes that day


# ---- sign-in -------------------------------------------------------------

@router.get("/", response_class=HTMLResponse)
def home(request: Request) -> Response:
    conn = _conn(request)
    try:
        p = console_principal(request, conn)
    finally:
        conn.close()
    if p is None:
        return _render("signin.html", None, title="Sign in")
    return _page(request, lambda conn, p: _list_page(request, conn, p))


@router.post("/signin")
async def signin(request: Request) -> Response:
    form = await request.form()
    token = str(form.get("api_key") or "").strip()
    settings = request.app.state.settings
    conn = _conn(request)
    try:
        key = lookup_token(conn, token) if token and len(token) <= 200 and token.isascii() else None
        if key is None:
            return _render("signin.html", None, 401, title="Sign in", error="Invalid or revoked API key.")
        sid = start_session(conn, key.id, settings.console_session_seconds)
    finally:
        conn.close()
    resp = RedirectResponse("/", status_code=303)
    set_cookie(resp, request, sid, settings.console_session_seconds)
    return resp


@router.post("/signout")
def signout(request: Request) -> Response:
    sid = session_id(request)
    if sid is not None:
        conn = _conn(request)
        try:
            end_session(conn, sid)
        finally:
            conn.close()
    resp = RedirectResponse("/", status_code=303)
    clear_cookie(resp, request)
    return resp


# ---- calibrations --------------------------------------------------------

def _list_page(request: Request, conn: Conn, p: Principal) -> Response:
    q = request.query_params
    f = {k: (q.get(k) or None) for k in ("station", "serial", "status", "verdict", "since", "until", "cursor")}
    if f["status"] is not None and f["status"] not in STATUSES:
        raise ApiError(422, "invalid_request", f"status: {f['status']!r} is not one of {', '.join(STATUSES)}")
    if f["verdict"] is not None and f["verdict"] not in ("pass", "fail"):
        raise ApiError(422, "invalid_request", "verdict: pass or fail")
    station = f["station"]
    only = p.station_filter
    rows: list[dict[str, Any]] = []
    nxt = None
    if only is None or station in (None, only):
        try:
            jobs, nxt = list_jobs(conn, station=only or station, camera_serial=f["serial"], limit=PAGE,
                                  cursor=f["cursor"], statuses=[f["status"]] if f["status"] else None,
                                  since=_date_param("since", f["since"]), until=_date_param("until", f["until"], True),
                                  verdict=f["verdict"])
        except ValueError as e:
            raise ApiError(422, "invalid_cursor", str(e)) from None
        figs = job_figures(conn, [j.id for j in jobs if j.status == "succeeded"])
        for j in jobs:
            fr = figs.get(j.id, [])
            rows.append({"id": j.id, "time": _time(j.created_at), "station": j.station, "serials": j.camera_serials,
                         "status": j.status, "verdict": fr[0].job_verdict if fr else None,
                         "rms": " / ".join(_num(r.rms_px) for r in fr), "mpe": " / ".join(_num(r.mpe_px) for r in fr),
                         "failing": ", ".join(sorted({g for r in fr for g in r.failing}))})
    next_url = None
    if nxt:
        next_url = "/?" + urlencode({**{k: v for k, v in f.items() if v and k != "cursor"}, "cursor": nxt})
    return _render("list.html", p, title="Calibrations", rows=rows, f=f, statuses=STATUSES, next_url=next_url)


@router.get("/console/calibrations/{job_id}", response_class=HTMLResponse)
def job_page(job_id: str, request: Request) -> Response:
    def render(conn: Conn, p: Principal) -> Response:
        job = get_job(conn, job_id)
        if job is None or not p.can_see(job):
            raise ApiError(404, "not_found", f"calibration {job_id!r} not found")
        fr = job_figures(conn, [job.id]).get(job.id, [])
        cams = [{"camera": r.camera, "serial": r.serial, "lensmodel": r.lensmodel,
                 "size": f"{r.width}×{r.height}" if r.width else "", "fx": _num(r.fx, 2), "fy": _num(r.fy, 2),
                 "cx": _num(r.cx, 2), "cy": _num(r.cy, 2), "rms": _num(r.rms_px), "mpe": _num(r.mpe_px),
                 "verdict": r.verdict, "failing": ", ".join(r.failing)} for r in fr]
        report_url = None
        if job.status == "succeeded":
            token, _ = sign_report_token(report_secret(request), job.id, request.app.state.settings.report_link_seconds)
            report_url = f"/reports/{job.id}?{urlencode({'token': token})}"
        return _render("job.html", p, title=f"Calibration {job.id[:12]}", job=job, cams=cams,
                       verdict=fr[0].job_verdict if fr else None, time=_time(job.created_at), report_url=report_url,
                       refresh=3 if job.status in ("queued", "running") else None)

    return _page(request, render)


# ---- cameras -------------------------------------------------------------

@router.get("/console/cameras/{serial}", response_class=HTMLResponse)
def camera_page(serial: str, request: Request) -> Response:
    def render(conn: Conn, p: Principal) -> Response:
        versions = versions_of(conn, serial, p)
        rows = []
        for v in versions:
            c = next(x for x in v["cameras"] if x["serial"] == serial)
            rows.append({"id": v["id"], "time": v["created_at"][:19].replace("T", " "), "station": v["station"],
                         "kind": v["kind"], "verdict": v["verdict"], "fx": _num(c["fx"], 2), "fy": _num(c["fy"], 2),
                         "cx": _num(c["cx"], 2), "cy": _num(c["cy"], 2), "rms": _num(c["rms_px"]),
                         "mpe": _num(c["mpe_px"]),
                         "baseline": _num(v["baseline_m"] * 1000, 2) if v["baseline_m"] is not None else "",
                         "failing": ", ".join(c["failing_gates"])})
        times = [dt.datetime.fromisoformat(v["created_at"].replace("Z", "+00:00")).timestamp() for v in versions]
        cams = [next(x for x in v["cameras"] if x["serial"] == serial) for v in versions]
        marks = [v["verdict"] for v in versions]
        plots = [time_series(name, times, [c[key] for c in cams], marks=marks)
                 for name, key in (("fx", "fx"), ("fy", "fy"), ("cx", "cx"), ("cy", "cy"), ("RMS", "rms_px"),
                                   ("MPE", "mpe_px"))]
        drifts = []
        if len(versions) > 1:
            latest, first, prev = versions[0]["id"], versions[-1]["id"], versions[1]["id"]
            pairs = [("latest vs first", first, latest)]
            if prev != first:
                pairs.append(("latest vs previous", prev, latest))
            blobs = request.app.state.blobs
            for title, a, b in pairs:
                try:
                    doc, _ = drift_of(conn, blobs, drift_cache(request), serial, p, a, b)
                except ApiError as e:
                    drifts.append({"title": title, "error": e.message, "maps": []})
                    continue
                rig = doc.get("rig")
                drifts.append({
                    "title": title, "median": _num(doc["median_px"]), "p95": _num(doc["p95_px"]),
                    "max": _num(doc["max_px"]), "significant": doc["significant"],
                    "unc": " / ".join(_num(c["combined_uncertainty_median_px"]) for c in doc["cameras"]),
                    "rig": {"baseline": _num(rig["baseline_change_mm"], 2),
                            "rotation": _num(rig["rotation_change_deg"], 3)} if rig else None,
                    "maps": [f"/console/cameras/{serial}/drift.png?" + urlencode({"from": a, "to": b, "camera": i})
                             for i in range(len(doc["cameras"]))]})
        return _render("camera.html", p, title=f"Camera {serial}", serial=serial, versions=rows, plots=plots,
                       drifts=drifts)

    return _page(request, render)


@router.get("/console/cameras/{serial}/drift.png")
def camera_drift_png(serial: str, request: Request) -> Response:
    q = request.query_params

    def render(conn: Conn, p: Principal) -> Response:
        try:
            camera = int(q.get("camera", "0"))
        except ValueError:
            raise ApiError(422, "invalid_request", "camera: an integer") from None
        _, drifts = drift_of(conn, request.app.state.blobs, drift_cache(request), serial, p, q.get("from"), q.get("to"))
        return Response(drift_map(drifts, camera), media_type="image/png", headers={"Cache-Control": "private, max-age=3600"})

    return _page(request, render)


# ---- fleet ---------------------------------------------------------------

def _colour(rate: float) -> str:
    # red (0 %) -> amber -> green (100 %)
    r, g = (int(200 * min(1.0, 2 * (1 - rate))), int(160 * min(1.0, 2 * rate)))
    return f"rgb({r},{g},40)"


@router.get("/console/fleet", response_class=HTMLResponse)
def fleet_page(request: Request) -> Response:
    q = request.query_params

    def render(conn: Conn, p: Principal) -> Response:
        f = {k: (q.get(k) or None) for k in ("station", "since", "until")}
        until = _date_param("until", f["until"], True)
        since = _date_param("since", f["since"])
        if since is None and until is None:
            until = time.time()
            since = until - 30 * 86400
        kw = dict(station=f["station"], since=since, until=until, lensmodel=None, imagersize=None)
        by_station = fleet_stats(conn, p, group_by="station", **kw)
        from store.figures import fleet_rows

        only = p.station_filter
        rows = [] if only is not None and f["station"] not in (None, only) else \
            fleet_rows(conn, station=only or f["station"], since=since, until=until)
        cells: dict[tuple[str, str], list[int]] = {}
        per_station: dict[str, list[float]] = {}
        per_station_cx: dict[str, list[float]] = {}
        for r in rows:
            # FLEET_COLUMNS: id, station, created_at, verdict, failing_gates, fx, fy, cx, ...
            st, day = r[1] or "", dt.datetime.fromtimestamp(r[2], dt.UTC).date().isoformat()
            c = cells.setdefault((st, day), [0, 0])
            if r[3] in ("pass", "fail"):
                c[0] += r[3] == "pass"
                c[1] += 1
            per_station.setdefault(st, []).append(r[5])
            per_station_cx.setdefault(st, []).append(r[7])
        days = sorted({d for _, d in cells})[-14:]
        pass_rows = []
        for g in by_station["groups"][:60]:
            st = g["key"]
            out = []
            for d in days:
                c = cells.get((st, d))
                out.append({"rate": f"{100 * c[0] / c[1]:.0f}", "colour": _colour(c[0] / c[1]), "n": c[1]}
                           if c and c[1] else None)
            rate = g["pass_rate"]
            pass_rows.append({"station": st, "cells": out, "n": g["count"],
                              "rate": f"{100 * rate:.0f} %" if rate is not None else "—",
                              "pct": f"{100 * (rate or 0):.0f}"})
        groups = [(g["key"], per_station.get(g["key"], [])) for g in by_station["groups"][:40]]
        groups_cx = [(g["key"], per_station_cx.get(g["key"], [])) for g in by_station["groups"][:40]]
        gates: dict[str, int] = {}
        for g in by_station["groups"]:
            for x in g["failing_gates"]:
                gates[x["gate"]] = gates.get(x["gate"], 0) + x["count"]
        outliers = [{"serial": o["serial"], "job_id": o["job_id"], "station": o["station"],
                     "time": (o["created_at"] or "")[:19].replace("T", " "),
                     "figs": "; ".join(f"{k} {_num(v['value'], 2)} (z {_num(v['z'], 1)})" for k, v in o["figures"].items())}
                    for o in by_station["outliers"][:100]]
        period = f"from {_time(since)[:10]} to {_time(until - 1)[:10]}" if since and until else ""
        return _render("fleet.html", p, title="Fleet", f=f, stats=by_station, days=days, pass_rows=pass_rows,
                       fx_plot=box_plots("fx per station", groups), cx_plot=box_plots("cx per station", groups_cx),
                       gates=[{"gate": k, "count": n} for k, n in sorted(gates.items(), key=lambda kv: -kv[1])],
                       outliers=outliers, period=period)

    return _page(request, render)


# ---- batches -------------------------------------------------------------

def _pct(progress: dict[str, Any]) -> str:
    return f"{100 * progress['finished'] / progress['total']:.0f}" if progress["total"] else "0"


def _batches_page(request: Request, conn: Conn, p: Principal, error: str | None = None,
                  status: int = 200) -> Response:
    items = list_batches(conn, p.station_filter, 50)
    counts = counts_for(conn, items)
    rows = []
    for b in items:
        s = batch_summary_item(b, counts[b.id])
        rows.append({"id": b.id, "kind": b.kind, "time": _time(b.created_at), "p": s["progress"],
                     "pct": _pct(s["progress"])})
    return _render("batches.html", p, status, title="Batches", batches=rows, can_submit=p.has("submit"), error=error)


@router.get("/console/batches", response_class=HTMLResponse)
def batches_page(request: Request) -> Response:
    return _page(request, lambda conn, p: _batches_page(request, conn, p))


@router.post("/console/batches")
async def start_batch(request: Request) -> Response:
    form = await request.form()
    settings = request.app.state.settings

    def render(conn: Conn, p: Principal) -> Response:
        if not p.has("submit"):
            raise ApiError(403, "missing_scope", "this API key lacks the 'submit' scope")
        try:
            change = json.loads(str(form.get("config") or "").strip() or "{}")
            serials = [s.strip() for s in str(form.get("serials") or "").split(",") if s.strip()] or None
            body = BatchRequest(filter=BatchFilter(station=str(form.get("station") or "").strip() or None,
                                                   serials=serials), config=change)
            since = _date_param("since", str(form.get("since") or "") or None)
            until = _date_param("until", str(form.get("until") or "") or None, True)
            batch_id, _ = start_rerun_batch(conn, p, body, max_attempts=settings.max_attempts, since=since,
                                            until=until)
        except (ValueError, ApiError) as e:
            msg = e.message if isinstance(e, ApiError) else f"config change: {e}"
            return _batches_page(request, conn, p, error=msg, status=422)
        return RedirectResponse(f"/console/batches/{batch_id}", status_code=303)

    return _page(request, render)


@router.get("/console/batches/{batch_id}", response_class=HTMLResponse)
def batch_page(batch_id: str, request: Request) -> Response:
    def render(conn: Conn, p: Principal) -> Response:
        view = batch_view(conn, visible_batch_of(conn, batch_id, p))
        done = view["progress"]["done"]
        return _render("batch.html", p, title=f"Batch {batch_id[:12]}", b=view, time=view["created_at"],
                       pct=_pct(view["progress"]), refresh=None if done else BATCH_REFRESH_S)

    return _page(request, render)



