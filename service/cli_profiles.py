"""``calsvc profiles create|list|show``: acceptance profiles in the data dir's
database (the same store and validation as ``/api/v1/profiles``).

``calsvc profiles create FILE`` reads a JSON or YAML file (``-``: stdin)
``{"name": ..., "config": {...}, "description": ...}`` and stores it as a new
profile, or as the next version when the name exists and the config
differs; it prints the stored version. ``--format yaml`` prints YAML instead
of JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import yaml


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser("profiles", help="create, list and show acceptance profiles",
                              description=__doc__.split("\n\n")[0].replace("``", ""))
    psub = p.add_subparsers(dest="profiles_command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        # SUPPRESS: `profiles --data-dir D create` keeps D (a child default would overwrite it)
        sp.add_argument("--data-dir", type=Path, default=argparse.SUPPRESS,
                        help="data dir (database + blobs); env CALSVC_DATA_DIR, default ./var")
        sp.add_argument("--format", choices=("json", "yaml"), default="json", help="output format (default json)")

    c = psub.add_parser("create", help="store a profile (a new version when it changed) from a JSON/YAML file")
    common(c)
    c.add_argument("file", help='JSON or YAML file {"name", "config", "description"}; - for stdin')
    c.add_argument("--name", default=None, help="profile name (overrides the file's name)")
    c.add_argument("--description", default=None, help="free text (overrides the file's description)")
    c.set_defaults(profiles_func=_create)

    ls = psub.add_parser("list", help="the newest version of every profile")
    common(ls)
    ls.set_defaults(profiles_func=_list)

    sh = psub.add_parser("show", help="one profile: NAME (its newest version) or NAME@VERSION")
    common(sh)
    sh.add_argument("ref", help="NAME or NAME@VERSION")
    sh.set_defaults(profiles_func=_show)
    return p


def run(args: argparse.Namespace) -> int:
    from store import open_data_dir

    data_dir = getattr(args, "data_dir", None) or Path(os.environ.get("CALSVC_DATA_DIR", "./var"))
    conn, _ = open_data_dir(data_dir)
    try:
        return int(args.profiles_func(conn, args) or 0)
    finally:
        conn.close()


def read_profile_file(path: str) -> dict[str, Any]:
    """The profile document of a JSON or YAML file (``-``: stdin); ValueError
    when it cannot be read or is not a mapping."""
    try:
        text = sys.stdin.read() if path == "-" else Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read {path}: {e}") from None
    try:
        doc = json.loads(text) if path.endswith(".json") else yaml.safe_load(text)
    except (ValueError, yaml.YAMLError) as e:
        raise ValueError(f"{path} is not valid {'JSON' if path.endswith('.json') else 'YAML/JSON'}: {e}") from None
    if not isinstance(doc, dict):
        raise ValueError(f'{path}: expected a mapping {{"name", "config", "description"}}')
    unknown = sorted(set(doc) - {"name", "config", "description"})
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {', '.join(map(str, unknown))}; a profile file holds "
                         "name, config, description")
    return doc


def _print(doc: Any, fmt: str) -> None:
    if fmt == "yaml":
        print(yaml.safe_dump(doc, sort_keys=False), end="")
    else:
        print(json.dumps(doc, indent=2))


def _fail(message: str, code: int = 2) -> int:
    print(f"calsvc profiles: error: {message}", file=sys.stderr)
    return code


def _create(conn, args: argparse.Namespace) -> int:
    from service.api_error import ApiError
    from service.job_config import profile_view, save_profile
    from store.profiles import profile_versions

    try:
        doc = read_profile_file(args.file)
    except ValueError as e:
        return _fail(str(e))
    name = args.name if args.name is not None else doc.get("name")
    if name is None:
        return _fail("no profile name: put 'name' in the file or pass --name")
    description = args.description if args.description is not None else doc.get("description", "")
    try:
        profile, created = save_profile(conn, name, doc.get("config"), description)
    except ApiError as e:
        return _fail(e.message)
    print(f"{'created' if created else 'unchanged'} profile {profile.name} version {profile.version}", file=sys.stderr)
    _print(profile_view(profile, [p.version for p in profile_versions(conn, profile.name)]), args.format)
    return 0


def _list(conn, args: argparse.Namespace) -> int:
    from service.job_config import profile_view
    from store.profiles import list_profiles

    _print({"items": [profile_view(p) for p in list_profiles(conn)]}, args.format)
    return 0


def _show(conn, args: argparse.Namespace) -> int:
    from service.job_config import profile_view
    from store.profiles import get_profile, parse_ref, profile_versions

    try:
        name, version = parse_ref(args.ref)
    except ValueError as e:
        return _fail(str(e))
    profile = get_profile(conn, name, version)
    if profile is None:
        return _fail(f"no profile {args.ref!r}", 1)
    _print(profile_view(profile, [p.version for p in profile_versions(conn, name)]), args.format)
    return 0
