"""GET /capture: the operator page of live capture sessions (service.capture_page)."""
from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from service.capture_page import PAGE

router = APIRouter(tags=["sessions"])


@router.get("/capture", response_class=HTMLResponse, summary="Operator page of a capture session "
            "(open as /capture#session=ID&token=KEY)")
def capture_page() -> HTMLResponse:
    """Static: holds no data; the page fetches the session with the key from its URL fragment."""
    return HTMLResponse(PAGE, headers={"Cache-Control": "no-cache", "Content-Security-Policy":
                                       "default-src 'self'; style-src 'unsafe-inline'; script-src 'unsafe-inline'; "
                                       "img-src 'self' data:"})
