"""Acceptance profiles end to end over a real `calsvc serve`: a profile made
with `calsvc profiles create` and named in an HTTP upload is recorded (name
and version) in the result document with the resolved config; editing the
profile makes a new version and leaves the old job's record alone; a key
bound to a profile with `calsvc keys create --profile` uses it; a re-run
keeps or re-resolves it; admin scope and bad input answer in the one error
shape, with nothing stored."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
import yaml

from store.db import connect_data_dir
from tests.service.conftest import (
    BOARD,
    CALSVC,
    Server,
    assert_error_shape,
    image_files,
    left_images,
    submit,
    wait_done,
)

NAME = "line-e2e"
N_IMAGES = 6
V1 = {"board": BOARD, "lensmodel": "LENSMODEL_OPENCV4", "subset": {"method": "none"},
      "gates": {"mpe_px": 40.0, "coverage": 0.05}, "working_distance_m": 0.5,
      "roi": {"kind": "circle", "radius_frac": 0.6}, "confidence": 0.9}
V2 = {**V1, "gates": {"mpe_px": 30.0, "coverage": 0.06}}


def _cli(server: Server, *args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([str(CALSVC), *args, "--data-dir", str(server.data_dir)], capture_output=True, text=True,
                          timeout=120, input=stdin, cwd=server.data_dir.parent)


def _create(server: Server, tmp_path: Path, config: dict, fmt: str = "yaml") -> dict:
    f = tmp_path / f"profile-{len(list(tmp_path.iterdir()))}.{fmt}"
    doc = {"name": NAME, "description": "end-to-end test station", "config": config}
    f.write_text(yaml.safe_dump(doc) if fmt == "yaml" else json.dumps(doc))
    out = _cli(server, "profiles", "create", str(f))
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def _jobs(server: Server) -> int:
    conn = connect_data_dir(server.data_dir)
    try:
        return conn.execute("SELECT COUNT(*) FROM jobs").fetchone()[0]
    finally:
        conn.close()


@pytest.fixture(scope="module")
def first(server: Server, datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Profile version 1 (from a YAML file), a job naming it, then version 2
    (from a JSON file) stored after that job finished."""
    tmp = tmp_path_factory.mktemp("profiles")
    v1 = _create(server, tmp, V1)
    with server.client() as c:
        r = submit(c, image_files(left_images(datasets, N_IMAGES)), {"profile": NAME, "gates": {"mpe_px": 50.0}})
        assert r.status_code == 202, r.text
        # an explicit roi replaces the profile's whole (never a mix of two kinds)
        rect = submit(c, image_files(left_images(datasets, N_IMAGES)),
                      {"profile": NAME, "roi": {"kind": "rect", "xywh_frac": [0.1, 0.1, 0.8, 0.8]}})
        assert rect.status_code == 202, rect.text
        job, rect_job = wait_done(c, r.json()["id"]), wait_done(c, rect.json()["id"])
    v2 = _create(server, tmp, V2, fmt="json")
    return {"v1": v1, "v2": v2, "job": job, "rect_job": rect_job, "tmp": tmp}


def test_profile_recorded_in_result(first: dict) -> None:
    assert first["v1"]["version"] == 1 and first["v1"]["ref"] == f"{NAME}@1"
    job = first["job"]
    assert job["status"] == "succeeded", job["error"]
    res = job["result"]
    assert res["profile"] == {"name": NAME, "version": 1}
    # the resolved config: the profile's keys, the upload's explicit key over them (gates key by key)
    cfg = res["config"]
    assert cfg["profile"] == f"{NAME}@1" and cfg["lensmodel"] == "LENSMODEL_OPENCV4"
    assert cfg["subset"]["method"] == "none" and cfg["working_distance_m"] == 0.5 and cfg["board"] == BOARD
    assert cfg["gates"] == {"mpe_px": 50.0, "coverage": 0.05}
    assert cfg["roi"] == {"kind": "circle", "radius_frac": 0.6} and cfg["confidence"] == 0.9
    assert res["cameras"][0]["lensmodel"] == "LENSMODEL_OPENCV4"
    assert "subset" not in res  # the profile turned the search off
    assert job["config"] == cfg  # the job's stored config is the resolved one
    rect = first["rect_job"]
    assert rect["status"] == "succeeded", rect["error"]
    assert rect["result"]["config"]["roi"] == {"kind": "rect", "xywh_frac": [0.1, 0.1, 0.8, 0.8]}
    assert rect["result"]["profile"] == {"name": NAME, "version": 1}


def test_edit_makes_new_version_old_job_unchanged(server: Server, first: dict, datasets: Path) -> None:
    assert first["v2"]["version"] == 2 and first["v2"]["versions"] == [1, 2]
    with server.client() as c:
        old = c.get(f"/api/v1/calibrations/{first['job']['id']}").json()
        assert old["result"]["profile"] == {"name": NAME, "version": 1}
        assert old["result"]["config"]["gates"] == {"mpe_px": 50.0, "coverage": 0.05}
        v1 = c.get(f"/api/v1/profiles/{NAME}/versions/1")
        assert v1.status_code == 200 and v1.json()["config"]["gates"] == V1["gates"]
        newest = c.get(f"/api/v1/profiles/{NAME}").json()
        assert newest["version"] == 2 and newest["config"]["gates"] == V2["gates"] and newest["versions"] == [1, 2]
        listed = {p["name"]: p["version"] for p in c.get("/api/v1/profiles").json()["items"]}
        assert listed[NAME] == 2
        # by name: the newest version; pinned: the old one
        files = image_files(left_images(datasets, N_IMAGES))
        by_name = submit(c, files, {"profile": NAME})
        pinned = submit(c, files, {"profile": f"{NAME}@1", "lensmodel": "LENSMODEL_OPENCV5"})
        assert by_name.status_code == 202 and pinned.status_code == 202, (by_name.text, pinned.text)
        j2, j1 = wait_done(c, by_name.json()["id"]), wait_done(c, pinned.json()["id"])
    assert j2["status"] == "succeeded" and j1["status"] == "succeeded", (j2["error"], j1["error"])
    assert j2["result"]["profile"] == {"name": NAME, "version": 2}
    assert j2["result"]["config"]["gates"] == V2["gates"]
    assert j1["result"]["profile"] == {"name": NAME, "version": 1}
    assert j1["result"]["config"]["gates"] == V1["gates"]
    assert j1["result"]["cameras"][0]["lensmodel"] == "LENSMODEL_OPENCV5"  # explicit key over the profile
    # storing version 2's content again adds no version
    again = _create(server, first["tmp"], V2)
    assert again["version"] == 2


def test_cli_list_and_show(server: Server, first: dict) -> None:
    shown = _cli(server, "profiles", "show", f"{NAME}@1", "--format", "yaml")
    assert shown.returncode == 0, shown.stderr
    doc = yaml.safe_load(shown.stdout)
    assert doc["version"] == 1 and doc["config"]["gates"] == V1["gates"]
    listed = json.loads(_cli(server, "profiles", "list").stdout)
    assert {(p["name"], p["version"]) for p in listed["items"]} >= {(NAME, 2)}
    missing = _cli(server, "profiles", "show", f"{NAME}@9")
    assert missing.returncode == 1 and "no profile" in missing.stderr
    bad = _cli(server, "profiles", "create", "-", stdin=json.dumps({"name": "bad", "config": {"board": BOARD,
                                                                                               "gates": "x"}}))
    assert bad.returncode == 2 and "gates" in bad.stderr


def test_key_bound_to_profile_and_rerun(server: Server, first: dict, datasets: Path) -> None:
    out = subprocess.run([str(CALSVC), "keys", "create", "--data-dir", str(server.data_dir), "--station", "prof-st",
                          "--scope", "submit,read", "--profile", f"{NAME}@1"], capture_output=True, text=True,
                         timeout=60, check=True)
    token = out.stdout.strip().splitlines()[-1]
    nope = subprocess.run([str(CALSVC), "keys", "create", "--data-dir", str(server.data_dir), "--station", "x",
                           "--profile", "no-such-profile"], capture_output=True, text=True, timeout=60)
    assert nope.returncode == 2 and "unknown profile" in nope.stderr
    with server.client(headers={"Authorization": f"Bearer {token}"}) as c:
        # the config names no profile (and no board): the key's profile gives both
        r = submit(c, image_files(left_images(datasets, N_IMAGES)), {})
        assert r.status_code == 202, r.text
        job = wait_done(c, r.json()["id"])
        assert job["status"] == "succeeded", job["error"]
        assert job["result"]["profile"] == {"name": NAME, "version": 1} and job["station"] == "prof-st"
        # a re-run keeps the pinned version; naming the profile re-resolves it (newest: 2)
        keep = c.post(f"/api/v1/calibrations/{job['id']}/rerun", json={"config": {"lensmodel": "LENSMODEL_OPENCV5"}})
        moved = c.post(f"/api/v1/calibrations/{job['id']}/rerun", json={"config": {"profile": NAME}})
        assert keep.status_code == 202 and moved.status_code == 202, (keep.text, moved.text)
        bad = c.post(f"/api/v1/calibrations/{job['id']}/rerun", json={"config": {"profile": f"{NAME}@7"}})
        assert_error_shape(bad, 422, "unknown_profile")
        k, m = wait_done(c, keep.json()["id"]), wait_done(c, moved.json()["id"])
        # a station key is not an admin: the profile routes answer 403, the scope checked first
        assert_error_shape(c.get("/api/v1/profiles"), 403, "missing_scope")
        assert_error_shape(c.get(f"/api/v1/profiles/{NAME}"), 403, "missing_scope")
        assert_error_shape(c.post("/api/v1/profiles", json={"name": "x", "config": {"board": BOARD}}), 403,
                           "missing_scope")
    assert k["status"] == "succeeded" and m["status"] == "succeeded", (k["error"], m["error"])
    assert k["result"]["profile"] == {"name": NAME, "version": 1}
    assert k["result"]["config"]["lensmodel"] == "LENSMODEL_OPENCV5" and k["result"]["config"]["gates"] == V1["gates"]
    assert m["result"]["profile"] == {"name": NAME, "version": 2} and m["result"]["config"]["gates"] == V2["gates"]


def test_admin_api_and_auth(server: Server) -> None:
    with server.client() as c:
        r = c.post("/api/v1/profiles", json={"name": "api-made", "config": {"board": BOARD, "sigma_px": 0.3}})
        assert r.status_code == 201, r.text
        assert r.headers["location"] == "/api/v1/profiles/api-made/versions/1"
        body = r.json()
        assert body["version"] == 1 and body["config"]["sigma_px"] == 0.3 and body["created_by"]
        again = c.post("/api/v1/profiles", json={"name": "api-made", "config": {"board": BOARD, "sigma_px": 0.3}})
        assert again.status_code == 200 and again.json()["version"] == 1
        assert_error_shape(c.get("/api/v1/profiles/no-such"), 404, "not_found")
        assert_error_shape(c.get("/api/v1/profiles/api-made/versions/2"), 404, "not_found")
        assert_error_shape(c.get("/api/v1/profiles?x=1"), 422, "unknown_parameter")
    with server.client(headers={}) as anon:
        assert_error_shape(anon.get("/api/v1/profiles"), 401, "unauthorized")
        assert_error_shape(anon.post("/api/v1/profiles", json={"name": "x", "config": {"board": BOARD}}), 401)


@pytest.mark.parametrize("body, code", [
    ({"name": "bad name", "config": {"board": BOARD}}, "invalid_profile"),
    ({"name": "b1", "config": {"board": "hexagon:9x6:0.025"}}, "invalid_profile"),
    ({"name": "b2", "config": {"board": BOARD, "gates": {"mpe_px": "tight"}}}, "invalid_profile"),
    ({"name": "b3", "config": {"board": BOARD, "sigma_px": -1}}, "invalid_profile"),
    ({"name": "b4", "config": {"board": BOARD, "mode": "stereo"}}, "invalid_profile"),
    ({"name": "b5", "config": {"lensmodel": "LENSMODEL_OPENCV4"}}, "invalid_profile"),  # a profile needs a board
    ({"name": "b6", "config": {"board": BOARD, "lensmodel": "OPENCV_FISHEYE"}}, "invalid_profile"),
    ({"name": "b7", "config": []}, "invalid_request"),
    ({"name": "b9", "config": {"board": BOARD, "roi": {"kind": "circle"}}}, "invalid_profile"),
    ({"name": "b10", "config": {"board": BOARD, "roi": {"kind": "rect", "xywh_frac": [0.5, 0.5, 0.8, 0.8]}}},
     "invalid_profile"),
    ({"name": "b11", "config": {"board": BOARD, "confidence": "high"}}, "invalid_profile"),
    ({"name": "b12", "config": {"board": BOARD, "gates": {"no_such_gate": 1.0}}}, "invalid_profile"),
    ({"name": "b8", "config": {"board": BOARD}, "extra": 1}, "invalid_request"),
])
def test_bad_profile_422_nothing_stored(server: Server, body: dict, code: str) -> None:
    with server.client() as c:
        assert_error_shape(c.post("/api/v1/profiles", json=body), 422, code)
        names = {p["name"] for p in c.get("/api/v1/profiles").json()["items"]}
    assert body["name"] not in names


@pytest.mark.parametrize("config, code", [
    ({"profile": "no-such-profile"}, "unknown_profile"),
    ({"profile": f"{NAME}@99"}, "unknown_profile"),
    ({"profile": "bad name"}, "invalid_config"),
    ({"profile": 3, "board": BOARD}, "invalid_config"),
    ({"profile": NAME, "gates": {"mpe_px": "tight"}}, "invalid_config"),  # the merged config is validated
    ({"profile": NAME, "roi": {"kind": "polygon", "points_px": [[0, 0], [5000, 0], [0, 400]]}}, "invalid_config"),
])
def test_bad_profile_reference_422_nothing_stored(server: Server, first: dict, datasets: Path, config: dict,
                                                  code: str) -> None:
    before = _jobs(server)
    with server.client() as c:
        err = assert_error_shape(submit(c, image_files(left_images(datasets, 3)), config), 422, code)
    if code == "unknown_profile":
        assert err["detail"]["name"] in (NAME, "no-such-profile")
        assert err["detail"]["versions"] == ([1, 2] if err["detail"]["name"] == NAME else [])
    assert _jobs(server) == before


def test_calibrate_cli_with_profile(server: Server, first: dict, datasets: Path) -> None:
    """`calsvc calibrate --profile NAME@1` resolves from the data dir as the
    service does: the same resolved config and profile record as the job."""
    images = [str(p) for p in left_images(datasets, N_IMAGES)]
    out = subprocess.run([str(CALSVC), "calibrate", "--data-dir", str(server.data_dir), "--profile", f"{NAME}@1",
                          "--gate", "mpe_px=50", "--json", "-q", *images], capture_output=True, text=True,
                         timeout=300, cwd=server.data_dir.parent)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads(out.stdout)
    assert doc["profile"] == {"name": NAME, "version": 1}
    job_cfg = first["job"]["result"]["config"]
    assert {k: v for k, v in doc["config"].items() if k != "station"} == \
        {k: v for k, v in job_cfg.items() if k != "station"}
    missing = subprocess.run([str(CALSVC), "calibrate", "--data-dir", str(server.data_dir), "--profile", "nope",
                              *images], capture_output=True, text=True, timeout=120)
    assert missing.returncode == 2 and "unknown profile 'nope'" in missing.stderr
