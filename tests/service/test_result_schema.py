"""The result document has a published, versioned schema: the pydantic
models of calib.result_document, shown in the OpenAPI document (not a
free-form object), written to docs/result_schema.json, and every real
result validates against them and comes back unchanged."""
from __future__ import annotations

import json
from pathlib import Path

from fastapi.testclient import TestClient

from calib.result_document import SCHEMA_VERSION, ResultDocument, result_json_schema
from tests.service.conftest import Server, image_files, left_images, submit, wait_done

REPO = Path(__file__).resolve().parents[2]


def test_openapi_shows_the_result_schema(app: TestClient) -> None:
    spec = app.get("/api/v1/openapi.json").json()
    schemas = spec["components"]["schemas"]
    result = schemas["JobResource"]["properties"]["result"]
    assert {"$ref": "#/components/schemas/ResultDocument"} in result["anyOf"], result
    doc = schemas["ResultDocument"]
    assert {"cameras", "config", "versions"} <= set(doc["required"])
    assert doc["properties"]["schema_version"]["default"] == SCHEMA_VERSION
    cam = schemas["CameraResult"]["properties"]
    assert {"lensmodel", "intrinsics", "imagersize", "rms_px", "quality", "exports"} <= set(cam)
    assert schemas["StereoResult"]["properties"]["baseline_m"]


def test_docs_schema_file_is_current() -> None:
    on_disk = json.loads((REPO / "docs" / "result_schema.json").read_text())
    assert on_disk == result_json_schema(), "regenerate: python -m calib.result_document > docs/result_schema.json"
    assert (REPO / "docs" / "result_schema.md").read_text().count("schema_version") >= 2


def test_a_real_result_validates_and_round_trips(server: Server, datasets: Path) -> None:
    with server.client() as c:
        r = submit(c, image_files(left_images(datasets, 6)), {"board": "chessboard:9x6:0.025",
                                                              "subset": {"method": "none"}})
        assert r.status_code == 202, r.text
        job = wait_done(c, r.json()["id"])
    assert job["status"] == "succeeded", job
    doc = job["result"]
    assert doc["schema_version"] == SCHEMA_VERSION
    typed = ResultDocument.model_validate(doc)
    assert typed.cameras[0].imagersize == [640, 480]
    assert typed.cameras[0].rms_px == doc["cameras"][0]["rms_px"]
    assert typed.cameras[0].quality is not None and typed.cameras[0].quality.verdict is not None
    # nothing added, nothing lost: the typed document dumps back to the one the API answered
    assert typed.model_dump(mode="json", by_alias=True, exclude_unset=True) == doc
    assert "stereo" not in doc and "subset" not in doc  # unset optional parts are not filled with nulls
