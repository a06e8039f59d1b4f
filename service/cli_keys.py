"""``calsvc keys create|list|revoke``: station API keys (see service.auth).

``calsvc keys create --data-dir D --station S --scope submit,read`` prints
the key id and then the new token ALONE on its last line; the token is shown
only this once (the database keeps its sha256). ``--scope admin`` makes an
admin key (every scope, every station; ``--station`` optional).
``--profile NAME`` (or ``NAME@VERSION``) binds the key to a default
acceptance profile: its jobs use it when their config names none.
"""
from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import sys
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser("keys", help="create, list and revoke station API keys",
                              description=__doc__.split("\n\n")[0].replace("``", ""))
    ksub = p.add_subparsers(dest="keys_command", required=True)

    def data_dir(sp: argparse.ArgumentParser) -> None:
        # SUPPRESS: `keys --data-dir D create` keeps D (a child default would overwrite it)
        sp.add_argument("--data-dir", type=Path, default=argparse.SUPPRESS,
                        help="data dir (database + blobs); env CALSVC_DATA_DIR, default ./var")

    c = ksub.add_parser("create", help="create a key; prints the token once, alone on the last line")
    data_dir(c)
    c.add_argument("--station", default=None, help="station the key acts for (required unless --scope admin)")
    c.add_argument("--scope", default="submit,read",
                   help="comma-separated: submit, read, fleet (every station's calibrations), admin "
                   "(default submit,read)")
    c.add_argument("--label", default="", help="free text shown by `keys list`")
    c.add_argument("--profile", default=None, help="default acceptance profile of the key's jobs: NAME (its newest "
                   "version when a job is submitted) or NAME@VERSION; it must exist")
    c.set_defaults(keys_func=_create)

    ls = ksub.add_parser("list", help="list keys (never their tokens)")
    data_dir(ls)
    ls.add_argument("--json", action="store_true", help="JSON lines instead of a table")
    ls.set_defaults(keys_func=_list)

    rv = ksub.add_parser("revoke", help="revoke a key by id (effective at its next request)")
    data_dir(rv)
    rv.add_argument("key_id")
    rv.set_defaults(keys_func=_revoke)
    return p


def run(args: argparse.Namespace) -> int:
    from store import open_data_dir

    data_dir = getattr(args, "data_dir", None) or Path(os.environ.get("CALSVC_DATA_DIR", "./var"))
    conn, _ = open_data_dir(data_dir)
    try:
        return int(args.keys_func(conn, args) or 0)
    finally:
        conn.close()


def create_key_token(data_dir: Path | str, station: str | None, scopes: str = "submit,read",
                     label: str = "", profile: str | None = None) -> str:
    """Create a key in ``data_dir`` and return its token (for programs that
    start their own server, e.g. a demo or a test)."""
    from store import open_data_dir
    from store.keys import create_key

    conn, _ = open_data_dir(data_dir)
    try:
        return create_key(conn, station=station, scopes=scopes, label=label, profile=profile)[1]
    finally:
        conn.close()


def _create(conn, args: argparse.Namespace) -> int:
    from service.api_error import ApiError
    from service.job_config import find_profile
    from store.keys import create_key

    if args.profile is not None:
        try:
            find_profile(conn, args.profile)
        except ApiError as e:
            print(f"calsvc keys: error: --profile: {e.message.removeprefix('config.profile: ')}", file=sys.stderr)
            return 2
    try:
        key, token = create_key(conn, station=args.station, scopes=args.scope, label=args.label,
                                profile=args.profile)
    except ValueError as e:
        print(f"calsvc keys: error: {e}", file=sys.stderr)
        return 2
    print(f"created key {key.id} station={key.station or '-'} scopes={','.join(sorted(key.scopes))}"
          + (f" profile={key.profile}" if key.profile else "") + " (the token below is shown only once)")
    print(token)
    return 0


def _list(conn, args: argparse.Namespace) -> int:
    from store.keys import list_keys

    keys = list_keys(conn)
    if args.json:
        for k in keys:
            print(json.dumps({"id": k.id, "station": k.station, "scopes": sorted(k.scopes), "label": k.label,
                              "profile": k.profile, "created_at": k.created_at, "revoked_at": k.revoked_at}))
        return 0
    print(f"{'id':14}{'station':20}{'scopes':22}{'profile':20}{'created (UTC)':22}{'state':10}label")
    for k in keys:
        state = "revoked" if k.revoked_at is not None else "active"
        print(f"{k.id:14}{(k.station or '-'):20}{','.join(sorted(k.scopes)):22}{(k.profile or '-'):20}"
              f"{_t(k.created_at):22}{state:10}{k.label}")
    return 0


def _revoke(conn, args: argparse.Namespace) -> int:
    from store.keys import revoke_key

    if not revoke_key(conn, args.key_id):
        print(f"calsvc keys: error: no active key {args.key_id!r}", file=sys.stderr)
        return 1
    print(f"revoked key {args.key_id}")
    return 0


def _t(t: float) -> str:
    return dt.datetime.fromtimestamp(t, dt.UTC).strftime("%Y-%m-%d %H:%M:%S")
