"""FastAPI dependencies: settings, a per-request database connection, the
blob store (``Annotated`` aliases used by the routers)."""
from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request

from service.settings import Settings
from store import connect
from store.blobs import BlobStore
from store.db import Conn


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_conn(request: Request) -> Iterator[Conn]:
    conn = connect(request.app.state.settings.db_url)
    try:
        yield conn
    finally:
        conn.close()


def get_blobs(request: Request) -> BlobStore:
    return request.app.state.blobs


SettingsDep = Annotated[Settings, Depends(get_settings)]
ConnDep = Annotated[Conn, Depends(get_conn)]
BlobsDep = Annotated[BlobStore, Depends(get_blobs)]
