"""The app in-process: ``TestClient(create_app(settings))`` on a temp data
dir, for tests of request shapes (validation, error shape, headers, the
OpenAPI document) that need no worker. Tests that kill or restart
processes, run jobs end to end or open a browser use a real
`calsvc serve` (:mod:`tests.support.servers`) instead."""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings


@contextmanager
def app_client(data_dir: Path, *, admin_key: bool = True, **settings: object) -> Iterator[TestClient]:
    """A TestClient of the app on ``data_dir`` (migrated here), with an
    admin key in its headers unless ``admin_key`` is False; ``settings``
    override the Settings fields (e.g. ``max_files=3``). The lifespan (stale
    upload and blob clean-up) runs as in `calsvc serve`."""
    from store import open_data_dir
    from store.keys import create_key

    data_dir.mkdir(parents=True, exist_ok=True)
    headers: dict[str, str] = {}
    if admin_key:
        conn, _ = open_data_dir(data_dir)
        try:
            headers["Authorization"] = f"Bearer {create_key(conn, station=None, scopes='admin')[1]}"
        finally:
            conn.close()
    app = create_app(Settings(data_dir=data_dir, **settings))  # type: ignore[arg-type]
    with TestClient(app, headers=headers) as client:
        yield client
