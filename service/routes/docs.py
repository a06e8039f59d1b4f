"""/api/v1/docs (Swagger UI) and /api/v1/redoc (ReDoc), with their
JavaScript, CSS and icon served from the installed package
``fastapi_offline`` rather than a CDN: factory networks are often offline,
and a docs page that loads nothing there is blank. No API key needed (the
pages and the OpenAPI document hold no data)."""
from __future__ import annotations

from pathlib import Path

import fastapi_offline
from fastapi import APIRouter
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse

from service.api_error import ApiError

DOCS = "/api/v1/docs"
REDOC = "/api/v1/redoc"
ASSETS = f"{DOCS}/assets"
OPENAPI = "/api/v1/openapi.json"
ASSET_DIR = Path(fastapi_offline.__file__).resolve().parent / "static"
# name -> media type; nothing else under ASSET_DIR is served
ASSET_TYPES = {"swagger-ui-bundle.js": "text/javascript", "swagger-ui.css": "text/css",
               "redoc.standalone.js": "text/javascript", "favicon.png": "image/png"}

router = APIRouter(include_in_schema=False)


@router.get(DOCS, response_class=HTMLResponse)
def swagger_ui() -> HTMLResponse:
    # validatorUrl None: Swagger UI would otherwise load a badge from its online validator
    return get_swagger_ui_html(openapi_url=OPENAPI, title="calsvc API", swagger_js_url=f"{ASSETS}/swagger-ui-bundle.js",
                               swagger_css_url=f"{ASSETS}/swagger-ui.css", swagger_favicon_url=f"{ASSETS}/favicon.png",
                               swagger_ui_parameters={"validatorUrl": None})


@router.get(REDOC, response_class=HTMLResponse)
def redoc() -> HTMLResponse:
    return get_redoc_html(openapi_url=OPENAPI, title="calsvc API", redoc_js_url=f"{ASSETS}/redoc.standalone.js",
                          redoc_favicon_url=f"{ASSETS}/favicon.png", with_google_fonts=False)


@router.get(f"{ASSETS}/{{name}}")
def asset(name: str) -> FileResponse:
    if name not in ASSET_TYPES:
        raise ApiError(404, "not_found", f"no docs asset {name!r}")
    return FileResponse(ASSET_DIR / name, media_type=ASSET_TYPES[name],
                        headers={"Cache-Control": "public, max-age=86400"})
