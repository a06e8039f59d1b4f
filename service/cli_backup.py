"""``calsvc backup DEST`` and ``calsvc restore SRC`` (see store.backup).

Backup runs online (server and workers may keep running): a consistent
SQLite snapshot plus the blob files it references, checked by sha256.

Restore, step by step:
  1. stop the service (``calsvc serve``) using the data dir;
  2. ``calsvc restore SRC --data-dir NEW_DIR`` into a data dir without a
     database (move a damaged one away first; restore refuses to overwrite);
  3. start ``calsvc serve --data-dir NEW_DIR``. Jobs that were queued or
     running at backup time are picked up again (running ones once their
     lease expires); API keys and report links keep working.
Manual restore, if the command is unavailable: copy ``calsvc.sqlite3``,
``blobs/`` and ``secrets/`` of the backup into the new data dir, then run
``calsvc migrate --data-dir NEW_DIR``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any


def _data_dir(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data-dir", type=Path, default=None,
                   help="data dir (database + blobs); env CALSVC_DATA_DIR, default ./var")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Registers ``backup`` (returned) and ``restore``."""
    b = subparsers.add_parser("backup", help="online, consistent backup of the data dir into DEST")
    b.add_argument("dest", type=Path, help="new or empty directory")
    _data_dir(b)
    r = subparsers.add_parser("restore", help="restore a backup into a fresh data dir (server stopped)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("src", type=Path, help="a directory made by `calsvc backup`")
    _data_dir(r)
    r.set_defaults(func=run_restore)
    return b


def _dir(args: argparse.Namespace) -> Path:
    return args.data_dir or Path(os.environ.get("CALSVC_DATA_DIR", "./var"))


def run(args: argparse.Namespace) -> int:
    """``calsvc backup``: prints a JSON summary."""
    from store.backup import BackupError, backup_data_dir

    try:
        rep = backup_data_dir(_dir(args), args.dest)
    except BackupError as e:
        print(f"calsvc backup: error: {e}", file=sys.stderr)
        return 1
    print(json.dumps(asdict(rep)))
    return 0


def run_restore(args: argparse.Namespace) -> int:
    from store.backup import BackupError, restore_data_dir

    try:
        rep = restore_data_dir(args.src, _dir(args))
    except BackupError as e:
        print(f"calsvc restore: error: {e}", file=sys.stderr)
        return 1
    print(json.dumps(asdict(rep)))
    return 0
