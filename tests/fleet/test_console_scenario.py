"""The fleet acceptance scenario on a real `calsvc serve` (uvicorn + worker
processes) with the real opencv_samples_stereo_9x6 views:

- calibrate the 13 left views as serial X; again with every other left view
  (same camera, less data); then the right camera's views under serial X
  (a swapped module). The drift API calls the second not significant and
  the third significant; the console's camera page shows all three.
- In headless Chromium through chromedriver: sign in, filter the list to
  one station, open the camera page and its history plot, open a drift
  map, start a batch re-run and watch it reach done, sign out and be
  refused. Screenshots go to the test's tmp dir.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "service"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import BOARD, create_key, image_files, start_server, stop_server, wait_done
from seed import Version, seed_versions

from store import open_data_dir

SERIAL = "X-0001"


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory, datasets: Path):
    data = tmp_path_factory.mktemp("fleet-scenario") / "data"
    srv = start_server(data, workers=2)
    fleet_key = create_key(data, "submit,read,fleet", "L3")
    station_key = create_key(data, "read", "L3")
    other_key = create_key(data, "read", "L9")
    # another station's calibrations, seeded through the store API
    conn, _ = open_data_dir(data)
    seed_versions(conn, [Version(f"L9-SN{k}", "L9", time.time() - 3600 * k, 1000.0 + k, 640.0) for k in range(5)])
    conn.close()
    d = datasets / "opencv_samples_stereo_9x6"
    left, right = sorted(d.glob("left*.jpg")), sorted(d.glob("right*.jpg"))
    cfg = json.dumps({"board": BOARD, "camera_serials": [SERIAL]})
    ids = []
    with httpx.Client(base_url=srv.url, timeout=120, headers={"Authorization": f"Bearer {fleet_key}"}) as c:
        for views in (left, left[::2], right):
            r = c.post("/api/v1/calibrations", data={"config": cfg}, files=image_files(views))
            assert r.status_code == 202, r.text
            ids.append(r.json()["id"])
            time.sleep(0.05)  # distinct creation times: the history order is the submission order
        for jid in ids:
            job = wait_done(c, jid, timeout=900)
            assert job["status"] == "succeeded", job
    yield srv, ids, {"fleet": fleet_key, "station": station_key, "other": other_key}
    assert stop_server(srv) == 0, srv.log.read_text()[-3000:]


def client(srv, token: str) -> httpx.Client:
    return httpx.Client(base_url=srv.url, timeout=120, headers={"Authorization": f"Bearer {token}"})


def test_history_and_drift_api(scenario) -> None:
    srv, (full, half, swapped), keys = scenario
    with client(srv, keys["station"]) as c:
        hist = c.get(f"/api/v1/cameras/{SERIAL}").json()
        assert [v["id"] for v in hist["versions"]] == [swapped, half, full]  # newest first
        same = c.get(f"/api/v1/cameras/{SERIAL}/drift", params={"from": full, "to": half})
        assert same.status_code == 200, same.text
        swap = c.get(f"/api/v1/cameras/{SERIAL}/drift", params={"from": full, "to": swapped}).json()
        default = c.get(f"/api/v1/cameras/{SERIAL}/drift").json()  # first vs latest
        same = same.json()
        assert same["significant"] is False, same
        assert swap["significant"] is True, swap
        assert (default["from"], default["to"], default["significant"]) == (full, swapped, True)
        cam = swap["cameras"][0]
        # the swapped module's difference is several times the combined uncertainty; the same camera's within 2 sigma
        assert cam["ratio_median"] > 3.0 and same["cameras"][0]["ratio_median"] < 2.0
        assert 0 < cam["median_px"] <= cam["p95_px"] <= cam["max_px"]
        png = c.get(swap["map"])
        assert png.status_code == 200 and png.headers["content-type"] == "image/png" and png.content[:4] == b"\x89PNG"
        # bad input
        assert c.get("/api/v1/cameras/NO-SUCH-SERIAL").status_code == 404
        assert c.get(f"/api/v1/cameras/{SERIAL}/drift", params={"from": "nope"}).status_code == 422
        assert c.get("/api/v1/fleet", params={"since": "2026-02-30"}).status_code == 422
    with client(srv, keys["other"]) as c:  # another station: 404 as for an unknown serial
        assert c.get(f"/api/v1/cameras/{SERIAL}").status_code == 404
        assert c.get(f"/api/v1/cameras/{SERIAL}/drift").status_code == 404


def test_console_camera_page_shows_all_three(scenario) -> None:
    srv, ids, keys = scenario
    with httpx.Client(base_url=srv.url, timeout=120, follow_redirects=True) as c:
        r = c.get("/")
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html") and 'name="api_key"' in r.text
        r = c.post("/signin", data={"api_key": keys["station"]})
        assert r.status_code == 200 and "Calibrations" in r.text
        page = c.get(f"/console/cameras/{SERIAL}")
        assert page.status_code == 200
        assert page.text.count('class="version"') == 3 and all(i in page.text for i in ids)
        assert page.text.count('data-points="3"') == 6  # fx fy cx cy RMS MPE over time
        assert len(page.content) < 500_000
        for url in ("/", "/console/fleet", "/console/batches", f"/console/calibrations/{ids[0]}"):
            r = c.get(url)
            assert r.status_code == 200 and len(r.content) < 500_000, url
        assert c.get("/console/cameras/L9-SN1").status_code == 404  # another station's camera


def _driver(tmp: Path):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    chromedriver = shutil.which("chromedriver")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if not chromedriver or not chromium:
        pytest.fail("chromium and chromedriver are needed (bash scripts/bootstrap.sh --test installs them)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1280,900",
              f"--user-data-dir={tmp / 'chrome-profile'}"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(chromedriver), options=opts)


@pytest.mark.browser
def test_console_in_chromium(scenario, tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    srv, ids, keys = scenario
    shots = tmp_path / "screenshots"
    shots.mkdir()
    drv = _driver(tmp_path)
    wait = WebDriverWait(drv, 60)
    try:
        drv.get(srv.url + "/")
        drv.save_screenshot(str(shots / "01-signin.png"))
        drv.find_element(By.ID, "api_key").send_keys(keys["fleet"])
        drv.find_element(By.ID, "signin").click()
        wait.until(lambda d: d.find_elements(By.ID, "calibrations"))
        stations = {tr.get_attribute("data-station") for tr in drv.find_elements(By.CSS_SELECTOR, "#calibrations tbody tr")}
        assert stations == {"L3", "L9"}  # the fleet key sees every station
        box = drv.find_element(By.NAME, "station")
        box.send_keys("L3")
        drv.find_element(By.ID, "filter").click()
        wait.until(lambda d: "station=L3" in d.current_url)
        rows = drv.find_elements(By.CSS_SELECTOR, "#calibrations tbody tr")
        assert len(rows) == 3 and {r.get_attribute("data-station") for r in rows} == {"L3"}
        drv.save_screenshot(str(shots / "02-list-L3.png"))
        drv.find_element(By.LINK_TEXT, SERIAL).click()
        wait.until(lambda d: d.find_elements(By.ID, "history"))
        assert len(drv.find_elements(By.CSS_SELECTOR, "#history tr.version")) == 3
        plots = drv.find_elements(By.CSS_SELECTOR, "#plots svg.plot")
        assert len(plots) == 6 and plots[0].size["width"] > 200 and plots[0].get_attribute("data-points") == "3"
        maps = drv.find_elements(By.CSS_SELECTOR, "img.drift-map")
        assert len(maps) == 2
        wait.until(lambda d: d.execute_script("return Array.from(document.querySelectorAll('img.drift-map'))"
                                              ".every(i => i.complete && i.naturalWidth > 0)"))
        assert "significant" in drv.find_element(By.CSS_SELECTOR, "figure.drift").text
        drv.save_screenshot(str(shots / "03-camera.png"))
        maps[0].find_element(By.XPATH, "..").click()  # open the drift map itself
        wait.until(lambda d: d.execute_script("return document.images.length == 1 && document.images[0].naturalWidth > 0"))
        drv.save_screenshot(str(shots / "04-drift-map.png"))
        # a batch re-run of the camera's three calibrations with another lens model
        drv.get(srv.url + "/console/batches")
        drv.find_element(By.NAME, "serials").send_keys(SERIAL)
        drv.find_element(By.NAME, "config").send_keys('{"lensmodel": "LENSMODEL_OPENCV4", "subset": {"method": "none"}}')
        drv.find_element(By.ID, "start-batch").click()
        wait.until(lambda d: d.find_elements(By.ID, "progress"))
        assert "/ 3 finished" in drv.find_element(By.ID, "progress").text
        drv.save_screenshot(str(shots / "05-batch-started.png"))
        WebDriverWait(drv, 900, poll_frequency=1).until(
            lambda d: d.find_element(By.ID, "progress").get_attribute("data-done") == "true")
        assert "3 / 3 finished" in drv.find_element(By.ID, "progress").text
        statuses = [tr.find_elements(By.TAG_NAME, "td")[2].text
                    for tr in drv.find_elements(By.CSS_SELECTOR, "#batch-jobs tbody tr")]
        assert statuses == ["succeeded"] * 3
        drv.save_screenshot(str(shots / "06-batch-done.png"))
        drv.find_element(By.ID, "signout").click()
        wait.until(lambda d: d.find_elements(By.ID, "api_key"))
        drv.get(srv.url + f"/console/cameras/{SERIAL}")
        assert drv.find_elements(By.ID, "api_key") and not drv.find_elements(By.ID, "history")  # refused
        drv.save_screenshot(str(shots / "07-refused.png"))
    finally:
        drv.quit()
    assert len(list(shots.glob("*.png"))) == 7
