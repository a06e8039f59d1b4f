"""Every 4xx/5xx answer has ONE shape: {"error": {"code", "message", "detail"}}.
Request shapes only: the app in-process (tests/support/inprocess.py)."""
from __future__ import annotations

from fastapi.testclient import TestClient

from tests.service.conftest import assert_error_shape


def test_error_shape_everywhere(app: TestClient) -> None:
    assert_error_shape(app.get("/no/such/route"), 404, "not_found")
    assert_error_shape(app.delete("/healthz"), 405, "method_not_allowed")
    v = assert_error_shape(app.get("/api/v1/calibrations", params={"limit": "many"}), 422, "invalid_request")
    assert v["detail"][0]["loc"] == ["query", "limit"]
    assert_error_shape(app.get("/api/v1/calibrations", params={"cursor": "%%%"}), 422, "invalid_cursor")
    assert_error_shape(app.post("/api/v1/calibrations", json={"board": "x"}), 415, "unsupported_media_type")
    assert_error_shape(app.get("/api/v1/calibrations/abc"), 404, "not_found")
    assert_error_shape(app.get("/api/v1/calibrations/abc/model/zero"), 422, "invalid_request")
    assert_error_shape(app.post("/api/v1/calibrations/abc/cancel"), 404, "not_found")


def test_error_schema_in_openapi(app: TestClient) -> None:
    spec = app.get("/api/v1/openapi.json").json()
    err = spec["components"]["schemas"]["ErrorResponse"]
    assert err["required"] == ["error"]
    body = spec["components"]["schemas"]["ErrorBody"]
    assert set(body["properties"]) == {"code", "message", "detail"}
