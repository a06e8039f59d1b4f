"""/api/v1/profiles: acceptance profiles (service.job_config), admin scope.

- ``POST /api/v1/profiles`` ``{"name", "config", "description"}``: 201 with
  the new version (1 for a new name, the next one for a changed config), or
  200 with the newest version when it already holds exactly this config;
- ``GET /api/v1/profiles``: the newest version of every profile;
- ``GET /api/v1/profiles/{name}``: its newest version and the list of versions;
- ``GET /api/v1/profiles/{name}/versions/{n}``: version n (old versions stay readable).
"""
from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Path
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from service.auth import AdminKey
from service.deps import ConnDep
from service.errors import ErrorResponse, not_found
from service.job_config import profile_view, save_profile
from service.strict_query import STRICT_QUERY
from store.profiles import get_profile, list_profiles, profile_versions

PROFILES = "/api/v1/profiles"
router = APIRouter(prefix=PROFILES, tags=["profiles"], dependencies=[STRICT_QUERY])
_ERRORS = {s: {"model": ErrorResponse} for s in (401, 403, 404, 422)}
_NAME = Path(max_length=100, description="profile name")


class ProfileCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(max_length=100, description="letters, digits, '.', '_', '-'")
    config: dict[str, Any] = Field(description="job config keys: board (required), lensmodel, backend, subset, "
                                   "roi, gates, sigma_px, working_distance_m, confidence")
    description: str = Field("", max_length=2000)


class ProfileOut(BaseModel):
    name: str
    version: int
    ref: str = Field(description="name@version, as a job's config.profile pins it")
    config: dict[str, Any] = Field(description="the profile's keys, defaults filled in")
    description: str
    created_at: str | None
    created_by: str | None = Field(None, description="id of the API key that stored this version")
    versions: list[int] | None = None


class ProfileList(BaseModel):
    items: list[ProfileOut]


@router.post("", status_code=201, response_model=ProfileOut, responses={200: {"model": ProfileOut}, **_ERRORS},
             summary="Create a profile, or a new version of one")
def create_profile(body: ProfileCreate, conn: ConnDep, principal: AdminKey) -> JSONResponse:
    profile, created = save_profile(conn, body.name, body.config, body.description, created_by=principal.key_id)
    versions = [p.version for p in profile_versions(conn, profile.name)]
    return JSONResponse(profile_view(profile, versions), status_code=201 if created else 200,
                        headers={"Location": f"{PROFILES}/{profile.name}/versions/{profile.version}"})


@router.get("", response_model=ProfileList, responses=_ERRORS, summary="The newest version of every profile")
def get_profiles(conn: ConnDep, principal: AdminKey) -> dict:
    return {"items": [profile_view(p) for p in list_profiles(conn)]}


@router.get("/{name}", response_model=ProfileOut, responses=_ERRORS, summary="A profile's newest version")
def get_one(conn: ConnDep, principal: AdminKey, name: str = _NAME) -> dict:
    versions = profile_versions(conn, name)
    if not versions:
        raise not_found("profile", name)
    return profile_view(versions[-1], [p.version for p in versions])


@router.get("/{name}/versions/{version}", response_model=ProfileOut, responses=_ERRORS,
            summary="One version of a profile")
def get_version(conn: ConnDep, principal: AdminKey, name: str = _NAME,
                version: int = Path(ge=1, le=999_999_999)) -> dict:
    profile = get_profile(conn, name, version)
    if profile is None:
        raise not_found("profile version", f"{name}@{version}")
    return profile_view(profile, [p.version for p in profile_versions(conn, name)])
