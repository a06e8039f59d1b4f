"""Unknown query parameters answer 422 instead of being ignored: a typo such
as ``?stauts=failed`` would otherwise return an unfiltered list that looks
like an answer. Add :data:`STRICT_QUERY` to a router's dependencies."""
from __future__ import annotations

from typing import Any

from fastapi import Depends, Request

from service.api_error import ApiError

_ALLOWED: dict[int, frozenset[str]] = {}


def _query_names(dependant: Any) -> set[str]:
    names = {getattr(p, "alias", None) or p.name for p in dependant.query_params}
    for sub in dependant.dependencies:
        names |= _query_names(sub)
    return names


def allowed_query(route: Any) -> frozenset[str]:
    """The query parameter names ``route`` (a FastAPI APIRoute) declares,
    its dependencies' included."""
    key = id(route)
    if key not in _ALLOWED:
        _ALLOWED[key] = frozenset(_query_names(route.dependant))
    return _ALLOWED[key]


def reject_unknown_query(request: Request) -> None:
    """422 ``unknown_parameter`` when the query string names a parameter the
    route does not take."""
    route = request.scope.get("route")
    if route is None or not hasattr(route, "dependant"):
        return
    allowed = allowed_query(route)
    unknown = sorted(set(request.query_params.keys()) - allowed)
    if unknown:
        raise ApiError(422, "unknown_parameter",
                       f"unknown query parameter(s) {', '.join(map(repr, unknown))}; "
                       f"{request.url.path} takes {', '.join(sorted(allowed)) or 'none'}",
                       {"unknown": unknown, "allowed": sorted(allowed)})


STRICT_QUERY = Depends(reject_unknown_query)
