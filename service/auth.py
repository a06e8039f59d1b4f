"""API-key authentication and station isolation.

Every route but ``/healthz`` (and the OpenAPI document / docs page, which
hold no data) takes ``Authorization: Bearer TOKEN``. Keys are made with
``calsvc keys create`` (see :mod:`store.keys`: only sha256 digests are
stored). Scopes: ``submit`` (POST a job, cancel it), ``read`` (jobs,
results, models, reports), ``fleet`` (what ``read`` and ``submit`` allow
extends to every station: fleet statistics, every camera's history, batch
re-runs across stations), ``admin`` (every scope, every station, and the
acceptance profiles of ``/api/v1/profiles``).

Answers:

- 401 ``unauthorized`` (with ``WWW-Authenticate: Bearer``): no key, a
  malformed header, an unknown or revoked key.
- 403 ``missing_scope``: a valid key without the scope the route needs. The
  scope is checked before the job is looked up, so a 403 says nothing about
  whether a job exists.
- 404 ``not_found`` for a job of another station, exactly as for a job
  that does not exist: a station key cannot learn which ids exist (the issue
  allows "403 for another station's job" or "404 for a job the key may not
  see"; we pick 404 so ids never leak).
- 403 ``station_mismatch``: a station key submitting a config whose
  ``station`` names another station.

``CALSVC_AUTH=off`` turns all of this off (every request acts as an admin
without a station): only for a local demo or development.
"""
from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.deps import ConnDep, SettingsDep
from service.errors import ApiError, not_found
from store.db import Conn
from store.jobs import JobRecord, get_job
from store.keys import ApiKey, lookup_token

_WWW = {"WWW-Authenticate": 'Bearer realm="calsvc"'}
MAX_TOKEN_CHARS = 200


@dataclass(frozen=True)
class Principal:
    """Who is calling: a key (its id, station, scopes) or, with auth off, an
    anonymous admin (``key_id`` None)."""

    key_id: str | None
    station: str | None
    scopes: frozenset[str]
    profile: str | None = None  # the key's default acceptance profile (service.job_config)

    @property
    def admin(self) -> bool:
        return "admin" in self.scopes

    def has(self, scope: str) -> bool:
        return self.admin or scope in self.scopes

    @property
    def all_stations(self) -> bool:
        """Sees every station's jobs: an admin or a ``fleet`` key."""
        return self.admin or "fleet" in self.scopes

    @property
    def station_filter(self) -> str | None:
        """The station a query must be restricted to (None: every station)."""
        return None if self.all_stations else self.station

    def can_see(self, job: JobRecord) -> bool:
        return self.all_stations or (self.station is not None and job.station == self.station)

    @property
    def idempotency_scope(self) -> str:
        """Namespace of Idempotency-Key values: the station (so a retry with a
        rotated key still finds its job), an admin key's id, '' with auth off."""
        if self.key_id is None:
            return ""
        if self.station is not None and not self.admin:
            return f"station:{self.station}"
        return f"key:{self.key_id}"

    @property
    def submit_station(self) -> str | None:
        """The station a submitted job belongs to: the key's for a station key;
        None for admin (the config's ``station`` is used)."""
        return None if self.admin else self.station

    @classmethod
    def of_key(cls, key: ApiKey) -> Principal:
        return cls(key.id, key.station, key.scopes, key.profile)


ANONYMOUS_ADMIN = Principal(None, None, frozenset({"admin", "submit", "read", "fleet"}))


def unauthorized(message: str) -> ApiError:
    return ApiError(401, "unauthorized", message, headers=_WWW)


def bearer_token(request: Request) -> str | None:
    """The token of ``Authorization: Bearer TOKEN``; None when absent; 401
    when the header is there but malformed."""
    header = request.headers.get("authorization")
    if header is None:
        return None
    scheme, _, token = header.strip().partition(" ")
    token = token.strip()
    if scheme.lower() != "bearer" or not token:
        raise unauthorized("the Authorization header must be 'Bearer TOKEN'")
    if len(token) > MAX_TOKEN_CHARS or not token.isascii():
        raise unauthorized("invalid API key")
    return token


def principal_of(request: Request, conn: Conn, auth: str) -> Principal:
    """Authenticate the request (no scope check). 401 on a missing / bad key."""
    if auth == "off":
        return ANONYMOUS_ADMIN
    token = bearer_token(request)
    if token is None:
        raise unauthorized("an API key is required: send 'Authorization: Bearer TOKEN' "
                           "(create one with `calsvc keys create`)")
    key = lookup_token(conn, token)
    if key is None:
        raise unauthorized("invalid or revoked API key")
    return Principal.of_key(key)


# documents the scheme in the OpenAPI document; the header is parsed by bearer_token()
_bearer_scheme = HTTPBearer(auto_error=False, description="a station API key from `calsvc keys create`")


def authenticated(request: Request, conn: ConnDep, settings: SettingsDep,
                  _doc: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer_scheme)] = None,
                  ) -> Principal:
    """Dependency: the caller, any scope."""
    p = principal_of(request, conn, settings.auth)
    request.state.principal = p
    return p


def require(scope: str) -> Callable[..., Principal]:
    """Dependency factory: the caller, who must hold ``scope`` (403 if not)."""

    def dep(p: Annotated[Principal, Depends(authenticated)]) -> Principal:
        if not p.has(scope):
            raise ApiError(403, "missing_scope", f"this API key lacks the '{scope}' scope",
                           {"required": scope, "scopes": sorted(p.scopes)})
        return p

    dep.__name__ = f"require_{scope}"
    return dep


AnyKey = Annotated[Principal, Depends(authenticated)]
ReadKey = Annotated[Principal, Depends(require("read"))]
SubmitKey = Annotated[Principal, Depends(require("submit"))]
AdminKey = Annotated[Principal, Depends(require("admin"))]


def visible_job(conn: Conn, job_id: str, principal: Principal) -> JobRecord:
    """The job, if it exists and ``principal`` may see it; otherwise the same
    404 either way (no id enumeration across stations)."""
    job = get_job(conn, job_id)
    if job is None or not principal.can_see(job):
        raise not_found("calibration", job_id)
    return job


def list_station(principal: Principal, requested: str | None) -> tuple[str | None, bool]:
    """(station filter to apply, whether the page is empty by construction):
    admin filters as asked; a station key always sees only its own jobs, and
    asking for another station's gives an empty page (not an error)."""
    if principal.all_stations:
        return requested, False
    if requested is not None and requested != principal.station:
        return principal.station, True
    return principal.station, False


def check_station_claim(principal: Principal, config_text: str | None) -> None:
    """403 when a station key submits a config naming another station. A
    config that is not valid JSON is left to the config validation (422)."""
    if principal.admin or principal.station is None or not config_text:
        return
    try:
        cfg = json.loads(config_text)
    except ValueError:
        return
    claimed = cfg.get("station") if isinstance(cfg, dict) else None
    if claimed is not None and claimed != principal.station:
        raise ApiError(403, "station_mismatch", f"this API key belongs to station {principal.station!r}, "
                       f"the config names station {claimed!r}", {"key_station": principal.station})
