"""A job's config as the service receives it: validated (422 in the one
error shape), merged over a stored config (re-runs), and resolved against an
acceptance profile (store.profiles).

Resolution: the profile named by ``config.profile`` (``name`` = its newest
version, ``name@N`` = version N), or else the submitting key's default
profile, gives the base keys; the keys the request states win (``subset``
and ``gates`` key by key, anything else as a whole). The resolved config names
the profile pinned (``"profile": "name@N"``), so the job, its result document
and a later re-run all say which version judged it. An unknown profile or
version is a 422 ``unknown_profile`` before anything is stored.
"""
from __future__ import annotations

import json
from typing import Any

from pydantic import ValidationError

from calib.config import CalibrationConfig
from service.api_error import ApiError
from service.presenters import iso
from store.db import Conn
from store.profiles import Profile, check_name, get_profile, parse_ref, profile_versions, put_profile

# the job config keys a profile may hold (the ones CalibrationConfig has are
# stored; a key it does not have is refused by the same validation as a job's)
PROFILE_KEYS = ("board", "lensmodel", "backend", "subset", "roi", "gates", "sigma_px", "working_distance_m",
                "confidence")
# keys whose values are merged key by key; every other key is replaced whole
# (a new ``roi`` replaces the old one rather than mixing two ROI kinds)
NESTED_KEYS = ("subset", "gates")


def merge_config(base: dict[str, Any], change: dict[str, Any]) -> dict[str, Any]:
    """``change`` merged over ``base``: ``subset`` and ``gates`` key by key (so
    ``{"subset": {"method": "mcm"}}`` keeps the other subset settings), any
    other value replaces."""
    out = dict(base)
    for k, v in change.items():
        if k in NESTED_KEYS and isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = {**out[k], **v}
        else:
            out[k] = v
    return out


def validated_config(data: Any, *, code: str = "invalid_config", what: str = "config") -> CalibrationConfig:
    """``data`` as a CalibrationConfig; 422 ``code`` naming the first bad key."""
    try:
        return CalibrationConfig.model_validate(data)
    except ValidationError as e:
        errors = json.loads(e.json(include_url=False, include_context=False))
        first = errors[0] if errors else {}
        where = ".".join(str(p) for p in first.get("loc", [])) or what
        raise ApiError(422, code, f"{what}.{where}: {first.get('msg', 'invalid')}", errors) from None


def config_object(text: str | None) -> dict[str, Any]:
    """The ``config`` form field as a JSON object; 422 ``invalid_config`` otherwise."""
    if text is None:
        raise ApiError(422, "invalid_config", "missing form field 'config' (calibration config JSON)")
    try:
        data = json.loads(text)
    except ValueError as e:
        raise ApiError(422, "invalid_config", f"config is not valid JSON: {e}",
                       [{"loc": [], "msg": str(e), "type": "json_invalid"}]) from None
    if not isinstance(data, dict):
        raise ApiError(422, "invalid_config", "config must be a JSON object",
                       [{"loc": [], "msg": "not an object", "type": "model_type"}])
    return data


def profile_config(data: Any) -> dict[str, Any]:
    """A profile's config checked as a job config is (the same validation,
    so a profile that validates gives jobs that validate) and returned with
    every profile key filled in, defaults included: a version always means
    the same settings even if a default changes later. 422 ``invalid_profile``."""
    if not isinstance(data, dict):
        raise ApiError(422, "invalid_profile", "a profile's config must be a JSON object")
    unknown = sorted(set(data) - set(PROFILE_KEYS))
    if unknown:
        raise ApiError(422, "invalid_profile", f"a profile cannot hold {', '.join(unknown)} (a profile holds "
                       f"{', '.join(k for k in PROFILE_KEYS if k in CalibrationConfig.model_fields)})",
                       {"unknown": unknown, "allowed": [k for k in PROFILE_KEYS if k in CalibrationConfig.model_fields]})
    config = validated_config(data, code="invalid_profile", what="profile.config")
    keys = {k for k in PROFILE_KEYS if k in CalibrationConfig.model_fields}
    return config.model_dump(mode="json", include=keys)


def find_profile(conn: Conn, ref: Any) -> Profile:
    """The profile version ``ref`` names; 422 ``invalid_config`` for a malformed
    reference, 422 ``unknown_profile`` for an unknown name or version."""
    try:
        name, version = parse_ref(ref)
    except ValueError as e:
        raise ApiError(422, "invalid_config", f"config.profile: {e}",
                       [{"loc": ["profile"], "msg": str(e), "type": "value_error"}]) from None
    profile = get_profile(conn, name, version)
    if profile is None:
        versions = [p.version for p in profile_versions(conn, name)]
        what = f"profile {name!r} has no version {version}" if versions else f"unknown profile {name!r}"
        raise ApiError(422, "unknown_profile", f"config.profile: {what}",
                       {"profile": ref, "name": name, "version": version, "versions": versions})
    return profile


def apply_profile(conn: Conn, base: dict[str, Any], explicit: dict[str, Any],
                  default_ref: str | None = None) -> dict[str, Any]:
    """``explicit`` merged over ``base``, with the profile's keys between them
    when a profile applies: ``explicit["profile"]`` if the key is there (None:
    no profile), else ``default_ref``. Returns the unvalidated config dict;
    its ``profile`` is pinned to ``name@version`` when a profile applied."""
    ref = explicit["profile"] if "profile" in explicit else default_ref
    rest = {k: v for k, v in explicit.items() if k != "profile"}
    if ref is None:
        out = merge_config(base, rest)
        if "profile" in explicit:
            out["profile"] = None
        return out
    profile = find_profile(conn, ref)
    out = merge_config(merge_config(base, profile.config), rest)
    out["profile"] = f"{profile.name}@{profile.version}"
    return out


def resolve_config(conn: Conn, explicit: dict[str, Any], default_ref: str | None = None
                   ) -> CalibrationConfig:
    """A submitted config resolved against its profile (module docstring) and validated."""
    return validated_config(apply_profile(conn, {}, explicit, default_ref))


def save_profile(conn: Conn, name: Any, config: Any, description: Any = "",
                 created_by: str | None = None) -> tuple[Profile, bool]:
    """Validate and store a profile (store.profiles.put_profile: a changed
    config is the next version). (version, created); 422 ``invalid_profile``."""
    try:
        check_name(name)
    except ValueError as e:
        raise ApiError(422, "invalid_profile", str(e), {"name": name}) from None
    if not isinstance(description, str):
        raise ApiError(422, "invalid_profile", "a profile's description is a string")
    normalized = profile_config(config)
    try:
        return put_profile(conn, name, normalized, description=description, created_by=created_by)
    except ValueError as e:
        raise ApiError(422, "invalid_profile", str(e)) from None


def profile_view(p: Profile, versions: list[int] | None = None) -> dict[str, Any]:
    """A profile version as the API and the CLI show it (``versions``: every
    version number of the name, when known)."""
    out: dict[str, Any] = {"name": p.name, "version": p.version, "ref": f"{p.name}@{p.version}",
                           "config": p.config, "description": p.description, "created_at": iso(p.created_at),
                           "created_by": p.created_by}
    if versions is not None:
        out["versions"] = versions
    return out
