"""GET /api/v1/calibrations/{id}/events streams progress and status as
server-sent events until the job ends."""
from __future__ import annotations

import json
from pathlib import Path

from tests.service.conftest import Server, assert_error_shape, image_files, submit

# 20 wide-angle 1280x960 views (a job of ~2 s, several of the stream's 0.25 s polls): 5 of the 640x480
# views made a job shorter than one poll with detector v4 ("running" never seen), 8 of these one of
# two polls with v5 (no progress event seen)
N_WIDE = 20
WIDE = {"board": "chessboard:8x6:0.025", "subset": {"method": "none"}}


def _wide(datasets: Path) -> list:
    return image_files(sorted((datasets / "udacity_gopro_wide_8x6").glob("GOPR*.jpg"))[:N_WIDE])


def _parse_sse(lines) -> list[tuple[str, dict]]:
    events, kind, data = [], None, []
    for line in lines:
        if line == "":
            if kind is not None:
                events.append((kind, json.loads("\n".join(data))))
                if kind == "end":
                    return events
            kind, data = None, []
        elif line.startswith("event:"):
            kind = line[6:].strip()
        elif line.startswith("data:"):
            data.append(line[5:].strip())
    return events


def test_events_stream_until_terminal(server: Server, datasets: Path) -> None:
    with server.client() as c:
        jid = submit(c, _wide(datasets), WIDE).json()["id"]
        with c.stream("GET", f"/api/v1/calibrations/{jid}/events", timeout=120) as r:
            assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
            events = _parse_sse(r.iter_lines())
    kinds = [k for k, _ in events]
    assert kinds[0] == "status" and kinds[-1] == "end"
    statuses = [d["status"] for k, d in events if k == "status"]
    assert statuses[-1] == "succeeded" and "running" in statuses
    assert statuses == sorted(statuses, key=["queued", "running", "succeeded"].index)  # never goes back
    # progress is streamed as the stream's polls see it (a stage shorter than a
    # poll, e.g. detecting 20 images, may be skipped): stages appear in pipeline
    # order, counts only grow within a stage, and totals are the job's
    progress = [d["progress"] for _, d in events if (d.get("progress") or {}).get("stage")]
    assert [k for k, _ in events].count("progress") >= 1 and progress
    order = ["load", "detect", "subset", "solve", "quality", "report"]
    firsts = list(dict.fromkeys(p["stage"] for p in progress))
    assert firsts == sorted(firsts, key=order.index), firsts
    for stage in firsts:
        dones = [p["done"] for p in progress if p["stage"] == stage]
        assert dones == sorted(dones), (stage, dones)
    assert all(p["total"] == N_WIDE for p in progress if p["stage"] == "detect")
    assert progress[-1]["stage"] == "report" and progress[-1]["done"] == progress[-1]["total"] == 1
    final = events[-1][1]
    assert final["id"] == jid and final["status"] == "succeeded" and final["result"]["cameras"]


def test_events_unknown_id(server: Server) -> None:
    with server.client() as c:
        assert_error_shape(c.get("/api/v1/calibrations/0123/events"), 404, "not_found")


def _events_with_ids(lines, stop_after: int | None = None) -> list[tuple[int, str, dict]]:
    """(id, event, data) until the end event (or ``stop_after`` events)."""
    out, eid, kind, data = [], None, None, []
    for line in lines:
        if line == "":
            if kind is not None:
                out.append((int(eid), kind, json.loads("\n".join(data))))
                if kind == "end" or (stop_after is not None and len(out) >= stop_after):
                    return out
            eid, kind, data = None, None, []
        elif line.startswith("id:"):
            eid = line[3:].strip()
        elif line.startswith("event:"):
            kind = line[6:].strip()
        elif line.startswith("data:"):
            data.append(line[5:].strip())
    return out


def test_events_resume_after_last_event_id(server: Server, datasets: Path) -> None:
    """Event ids continue across connections: a reconnect with Last-Event-ID
    gets only later events, and the ids of the job's final events are the
    same on every connection; past the end the answer is 204."""
    with server.client() as c:
        jid = submit(c, _wide(datasets), WIDE).json()["id"]
        url = f"/api/v1/calibrations/{jid}/events"
        with c.stream("GET", url, timeout=120) as r:  # a connection dropped after two events
            first = _events_with_ids(r.iter_lines(), stop_after=2)
        assert len(first) == 2 and first[0][0] < first[1][0]
        last_id = first[-1][0]
        with c.stream("GET", url, timeout=120, headers={"Last-Event-ID": str(last_id)}) as r:
            assert r.status_code == 200
            resumed = _events_with_ids(r.iter_lines())
        ids = [i for i, _, _ in resumed]
        assert ids and min(ids) > last_id and ids == sorted(set(ids))
        assert resumed[-1][1] == "end" and resumed[-2][2]["status"] == "succeeded"
        # a third connection after the end: the same final ids, nothing before them
        with c.stream("GET", url, timeout=120) as r:
            whole = _events_with_ids(r.iter_lines())
        assert [(i, k) for i, k, _ in whole] == [(i, k) for i, k, _ in resumed[-2:]]
        with c.stream("GET", url, timeout=120, headers={"Last-Event-ID": str(resumed[-2][0])}) as r:
            assert [k for _, k, _ in _events_with_ids(r.iter_lines())] == ["end"]
        assert c.get(url, headers={"Last-Event-ID": str(resumed[-1][0])}).status_code == 204
