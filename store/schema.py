"""The schema a database holds, described the same way on SQLite and on
PostgreSQL, so the two can be compared after ``calsvc migrate`` (a drift
between backends means a migration was not portable).

:func:`describe` returns ``{table: TableShape}`` for calsvc's tables (not
procrastinate's, not SQLite's internals). Types are normalised to the
common vocabulary: ``integer`` (SQLite INTEGER; PostgreSQL integer, bigint,
smallint), ``real`` (REAL; double precision), ``text`` (TEXT; text, varchar).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from store.db import Conn, dialect

_TYPES = {"integer": "integer", "int": "integer", "bigint": "integer", "smallint": "integer",
          "real": "real", "double precision": "real", "double": "real", "float": "real",
          "text": "text", "character varying": "text", "varchar": "text"}


@dataclass(frozen=True)
class Column:
    name: str
    type: str
    not_null: bool
    has_default: bool


@dataclass(frozen=True)
class Index:
    columns: tuple[str, ...]
    unique: bool
    partial: bool


@dataclass(frozen=True)
class TableShape:
    columns: tuple[Column, ...]
    primary_key: tuple[str, ...]
    unique: frozenset[tuple[str, ...]]  # UNIQUE constraints (column tuples)
    foreign_keys: frozenset[tuple[tuple[str, ...], str, tuple[str, ...], str]]  # (cols, table, ref cols, on delete)
    checks: int  # how many CHECK constraints
    indexes: dict[str, Index]  # named indexes (CREATE INDEX), not constraint-backing ones


def describe(conn: Conn) -> dict[str, TableShape]:
    """The schema of the database ``conn`` is connected to."""
    return _describe_pg(conn) if dialect(conn) == "postgresql" else _describe_sqlite(conn)


def _norm_type(t: str) -> str:
    t = t.strip().lower()
    return _TYPES.get(t, t)


def _describe_sqlite(conn: Conn) -> dict[str, TableShape]:
    out: dict[str, TableShape] = {}
    tables = [(r[0], r[1]) for r in conn.execute(
        "SELECT name, sql FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'"
        " AND name NOT LIKE 'procrastinate%' ORDER BY name")]
    for table, sql in tables:
        info = conn.execute(f"PRAGMA table_info({table})").fetchall()
        pk = tuple(r["name"] for r in sorted(info, key=lambda r: r["pk"]) if r["pk"] > 0)
        # SQLite lets a PRIMARY KEY column be NULL unless declared NOT NULL; PostgreSQL implies NOT NULL
        cols = tuple(Column(r["name"], _norm_type(r["type"]), bool(r["notnull"]) or r["name"] in pk,
                            r["dflt_value"] is not None) for r in info)
        fks: dict[int, list[Any]] = {}
        for r in conn.execute(f"PRAGMA foreign_key_list({table})").fetchall():
            fks.setdefault(r["id"], []).append(r)
        foreign = frozenset((tuple(r["from"] for r in rows), rows[0]["table"],
                             tuple(r["to"] or _pk_of(conn, rows[0]["table"])[i] for i, r in enumerate(rows)),
                             rows[0]["on_delete"].upper()) for rows in fks.values())
        unique: set[tuple[str, ...]] = set()
        indexes: dict[str, Index] = {}
        for r in conn.execute(f"PRAGMA index_list({table})").fetchall():
            icols = tuple(x["name"] for x in conn.execute(f"PRAGMA index_info({r['name']})").fetchall())
            if r["origin"] == "u":
                unique.add(icols)
            elif r["origin"] == "c":
                indexes[r["name"]] = Index(icols, bool(r["unique"]), bool(r["partial"]))
        checks = len(re.findall(r"\bCHECK\s*\(", sql or "", flags=re.IGNORECASE))
        out[table] = TableShape(cols, pk, frozenset(unique), foreign, checks, indexes)
    return out


def _pk_of(conn: Conn, table: str) -> list[str]:
    info = conn.execute(f"PRAGMA table_info({table})").fetchall()
    return [r["name"] for r in sorted(info, key=lambda r: r["pk"]) if r["pk"] > 0]


def _describe_pg(conn: Conn) -> dict[str, TableShape]:
    out: dict[str, TableShape] = {}
    tables = [r[0] for r in conn.execute(
        "SELECT table_name FROM information_schema.tables WHERE table_schema = current_schema()"
        " AND table_type = 'BASE TABLE' AND table_name NOT LIKE 'procrastinate%' ORDER BY table_name")]
    for table in tables:
        cols = tuple(Column(r[0], _norm_type(r[1]), r[2] == "NO", r[3] is not None and not r[4]) for r in conn.execute(
            "SELECT column_name, data_type, is_nullable, column_default, is_identity = 'YES'"
            " FROM information_schema.columns WHERE table_schema = current_schema() AND table_name = ?"
            " ORDER BY ordinal_position", (table,)))
        cons = conn.execute(
            "SELECT c.conname, c.contype, c.confdeltype,"
            " ARRAY(SELECT a.attname FROM unnest(c.conkey) WITH ORDINALITY k(n, o)"
            "       JOIN pg_attribute a ON a.attrelid = c.conrelid AND a.attnum = k.n ORDER BY k.o),"
            " f.relname,"
            " ARRAY(SELECT a.attname FROM unnest(c.confkey) WITH ORDINALITY k(n, o)"
            "       JOIN pg_attribute a ON a.attrelid = c.confrelid AND a.attnum = k.n ORDER BY k.o)"
            " FROM pg_constraint c JOIN pg_class t ON t.oid = c.conrelid"
            " LEFT JOIN pg_class f ON f.oid = c.confrelid"
            " WHERE t.relname = ? AND t.relnamespace = current_schema()::regnamespace", (table,)).fetchall()
        pk: tuple[str, ...] = ()
        unique: set[tuple[str, ...]] = set()
        foreign: set[tuple[tuple[str, ...], str, tuple[str, ...], str]] = set()
        checks = 0
        constraint_names = set()
        ondel = {"a": "NO ACTION", "r": "RESTRICT", "c": "CASCADE", "n": "SET NULL", "d": "SET DEFAULT"}
        for name, kind, deltype, keys, ftable, fkeys in cons:
            constraint_names.add(name)
            if kind == "p":
                pk = tuple(keys)
            elif kind == "u":
                unique.add(tuple(keys))
            elif kind == "f":
                foreign.add((tuple(keys), ftable, tuple(fkeys), ondel[deltype]))
            elif kind == "c":
                checks += 1
        indexes: dict[str, Index] = {}
        for iname, is_unique, has_pred, icols in conn.execute(
                "SELECT i.relname, x.indisunique, x.indpred IS NOT NULL,"
                " ARRAY(SELECT a.attname FROM unnest(x.indkey) WITH ORDINALITY k(n, o)"
                "       JOIN pg_attribute a ON a.attrelid = x.indrelid AND a.attnum = k.n ORDER BY k.o)"
                " FROM pg_index x JOIN pg_class i ON i.oid = x.indexrelid JOIN pg_class t ON t.oid = x.indrelid"
                " WHERE t.relname = ? AND t.relnamespace = current_schema()::regnamespace", (table,)):
            if iname not in constraint_names:
                indexes[iname] = Index(tuple(icols), bool(is_unique), bool(has_pred))
        out[table] = TableShape(cols, pk, frozenset(unique), frozenset(foreign), checks, indexes)
    return out
