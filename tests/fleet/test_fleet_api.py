"""Camera history and fleet statistics over the real app (in-process) on a
temp data dir seeded through the store API: newest-first versions, station
isolation (another station's camera is 404, like an unknown one), the
fleet scope, robust outliers, group_by day, and 422s for bad filters."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).resolve().parent))
from seed import Version, seed_versions

from service.app import create_app
from service.settings import Settings
from store import open_data_dir
from store.keys import create_key

DAY = 86400.0
T0 = 1_767_225_600.0  # 2026-01-01T00:00:00Z


@pytest.fixture(scope="module")
def seeded(tmp_path_factory: pytest.TempPathFactory):
    data = tmp_path_factory.mktemp("fleet")
    conn, _ = open_data_dir(data)
    rng = np.random.default_rng(7)
    versions = []
    for st in ("S1", "S2"):
        for k in range(40):
            serial = f"{st}-SN{k:03d}"
            versions.append(Version(serial, st, T0 + k * 3600 + (0 if st == "S1" else 1800),
                                    fx=1000 + rng.normal(0, 1.0), cx=640 + rng.normal(0, 1.0),
                                    passed=k % 4 != 0, failing=("coverage",) if k % 4 == 0 else ()))
    # a mis-assembled lens on S1: fx 3 % off
    versions.append(Version("S1-BAD", "S1", T0 + 2 * DAY, fx=1030.0, cx=640.0))
    # camera S1-SN000 calibrated twice more, a day and two days later
    versions += [Version("S1-SN000", "S1", T0 + DAY, 1001.0, 641.0), Version("S1-SN000", "S1", T0 + 3 * DAY, 1002.0, 642.0)]
    ids = seed_versions(conn, versions)
    tokens = {name: create_key(conn, station=st, scopes=sc)[1] for name, st, sc in
              (("s1", "S1", "submit,read"), ("s2", "S2", "read"), ("fleet", "S2", "submit,read,fleet"))}
    conn.close()
    client = TestClient(create_app(Settings(data_dir=data)))
    return client, tokens, ids


def get(seeded, path: str, key: str = "fleet", **params):
    client, tokens, _ = seeded
    return client.get(path, params=params, headers={"Authorization": f"Bearer {tokens[key]}"})


def test_camera_history_newest_first(seeded) -> None:
    r = get(seeded, "/api/v1/cameras/S1-SN000", "s1")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["serial"] == "S1-SN000" and len(body["versions"]) == 3
    fxs = [v["cameras"][0]["fx"] for v in body["versions"]]
    assert fxs[:2] == [1002.0, 1001.0]
    times = [v["created_at"] for v in body["versions"]]
    assert times == sorted(times, reverse=True) and times[0].startswith("2026-01-04")
    v = body["versions"][0]
    assert v["station"] == "S1" and v["verdict"] == "pass" and v["cameras"][0]["imagersize"] == [1280, 720]
    assert v["cameras"][0]["serial"] == "S1-SN000" and v["id"] in seeded[2]


def test_station_isolation_and_fleet_scope(seeded) -> None:
    assert get(seeded, "/api/v1/cameras/S1-SN000", "s2").status_code == 404  # another station's camera
    unknown = get(seeded, "/api/v1/cameras/NOPE", "s1")
    assert unknown.status_code == 404 and unknown.json()["error"]["code"] == "not_found"
    assert get(seeded, "/api/v1/cameras/S1-SN000", "fleet").status_code == 200  # fleet: every station
    s2 = get(seeded, "/api/v1/fleet", "s2").json()
    assert [g["key"] for g in s2["groups"]] == ["S2"] and s2["count"] == 40
    assert get(seeded, "/api/v1/fleet", "s2", station="S1").json()["count"] == 0
    client = seeded[0]
    assert client.get("/api/v1/fleet").status_code == 401


def test_fleet_groups_and_outliers(seeded) -> None:
    body = get(seeded, "/api/v1/fleet", since="2026-01-01", until="2026-02-01").json()
    groups = {g["key"]: g for g in body["groups"]}
    assert set(groups) == {"S1", "S2"} and groups["S1"]["count"] == 43 and groups["S2"]["count"] == 40
    assert groups["S2"]["passed"] == 30 and groups["S2"]["failed"] == 10
    assert groups["S2"]["pass_rate"] == pytest.approx(0.75)
    assert groups["S2"]["failing_gates"] == [{"gate": "coverage", "count": 10}]
    fx = groups["S2"]["figures"]["fx"]
    assert fx["median"] == pytest.approx(1000.0, abs=0.6) and 0.2 < fx["mad"] < 1.5
    # the 30 px focal length error is found, with its station and a link to its camera
    bad = [o for o in body["outliers"] if o["serial"] == "S1-BAD"]
    assert len(bad) == 1 and bad[0]["figures"]["fx"]["z"] > 3.5 and bad[0]["links"]["camera"] == "/api/v1/cameras/S1-BAD"
    assert body["outliers"][0]["serial"] == "S1-BAD"  # sorted by |z|
    # normal noise rarely passes 3.5 robust z: at most a few of the 83
    assert len(body["outliers"]) <= 4
    days = get(seeded, "/api/v1/fleet", group_by="day", station="S1").json()
    assert [g["key"] for g in days["groups"]] == ["2026-01-01", "2026-01-02", "2026-01-03", "2026-01-04"]
    assert days["count"] == 43
    none = get(seeded, "/api/v1/fleet", lensmodel="LENSMODEL_PINHOLE").json()
    assert none["count"] == 0 and none["groups"] == []
    assert get(seeded, "/api/v1/fleet", imagersize="1280x720").json()["count"] == 83


@pytest.mark.parametrize("params", [{"since": "yesterday"}, {"until": "2026-13-01"}, {"group_by": "week"},
                                    {"imagersize": "1280"}, {"imagersize": "axb"}, {"stations": "S1"}])
def test_bad_filters_are_422(seeded, params) -> None:
    r = get(seeded, "/api/v1/fleet", **params)
    assert r.status_code == 422, r.text
    assert set(r.json()["error"]) == {"code", "message", "detail"}


def test_list_verdict_filter_uses_figures(seeded) -> None:
    client, tokens, _ = seeded
    r = client.get("/api/v1/calibrations", params={"verdict": "fail", "station": "S2", "limit": 500},
                   headers={"Authorization": f"Bearer {tokens['fleet']}"})
    assert r.status_code == 200
    items = r.json()["items"]
    assert len(items) == 10 and all(i["verdict"] == "fail" and i["station"] == "S2" for i in items)
