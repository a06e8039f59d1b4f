"""Robust statistics of calibration figures per group (station or day).

Per group: count, pass rate, failing gates by frequency, median and MAD of
each figure, and outliers: cameras whose figure sits more than
``z_limit`` robust z from their group's median, robust z being
``0.6745 (x - median) / MAD`` (Iglewicz and Hoaglin's modified z-score;
3.5 is their outlier limit). MAD here is the raw median absolute deviation
(px for fx, fy, cx, cy, RMS, MPE), not scaled to a standard deviation.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

FIGURES = ("fx", "fy", "cx", "cy", "rms_px", "mpe_px")
Z_LIMIT = 3.5
MAD_TO_Z = 0.6745


@dataclass
class Group:
    key: str
    count: int
    passed: int
    failed: int
    failing_gates: list[tuple[str, int]]
    figures: dict[str, dict[str, float | None]]  # name -> {"median", "mad"}
    outliers: list[dict[str, Any]] = field(default_factory=list)


def group_stats(keys: list[str], values: np.ndarray, verdicts: list[str | None], failing: list[str],
                ids: list[tuple[Any, ...]], z_limit: float = Z_LIMIT) -> list[Group]:
    """keys: group key per row (N); values: (N, len(FIGURES)) float, NaN
    where unknown; verdicts: "pass" / "fail" / None per row; failing:
    comma-separated failing gates per row; ids: what identifies each row in
    the outliers list (e.g. the figures row id). Groups in key
    order; outliers of a group sorted by |z| descending."""
    if not keys:
        return []
    index: dict[str, int] = {}
    codes = np.fromiter((index.setdefault(k, len(index)) for k in keys), dtype=np.int64, count=len(keys))
    names = np.empty(len(index), dtype=object)
    for k, i in index.items():
        names[i] = k
    order = np.argsort(codes, kind="stable")
    cs = codes[order]
    starts = np.flatnonzero(np.r_[True, cs[1:] != cs[:-1]])
    ends = np.r_[starts[1:], len(cs)]
    failing_rows = {i for i, f in enumerate(failing) if f}
    out = []
    for s, e in zip(starts, ends, strict=True):
        idx = order[s:e]
        v = values[idx]
        med, mad = _median_mad(v)
        with np.errstate(all="ignore"):
            z = MAD_TO_Z * (v - med) / np.where(mad > 0, mad, np.nan)
        vd = [verdicts[i] for i in idx]
        gates: Counter[str] = Counter()
        for i in failing_rows.intersection(idx.tolist()) if failing_rows else ():
            gates.update(g for g in failing[i].split(",") if g)
        g = Group(key=str(names[cs[s]]), count=len(idx), passed=vd.count("pass"), failed=vd.count("fail"),
                  failing_gates=sorted(gates.items(), key=lambda kv: (-kv[1], kv[0])),
                  figures={name: {"median": _f(med[j]), "mad": _f(mad[j])} for j, name in enumerate(FIGURES)})
        az = np.abs(np.nan_to_num(z, nan=0.0))
        rows = np.flatnonzero((az > z_limit).any(axis=1))
        for r in rows:
            flagged = {FIGURES[j]: {"value": _f(v[r, j]), "z": _f(z[r, j])} for j in range(len(FIGURES))
                       if az[r, j] > z_limit}
            g.outliers.append({"ids": ids[idx[r]], "max_abs_z": float(az[r].max()), "figures": flagged})
        g.outliers.sort(key=lambda o: -o["max_abs_z"])
        out.append(g)
    out.sort(key=lambda g: g.key)
    return out


def _median_mad(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column median and MAD of (n, m) ``v`` ignoring NaN (np.nanmedian
    goes through masked arrays and is ~50x slower on small groups)."""
    if not np.isnan(v).any():
        med = np.median(v, axis=0)
        return med, np.median(np.abs(v - med), axis=0)
    med = np.full(v.shape[1], np.nan)
    mad = np.full(v.shape[1], np.nan)
    for j in range(v.shape[1]):
        col = v[:, j][~np.isnan(v[:, j])]
        if col.size:
            med[j] = np.median(col)
            mad[j] = np.median(np.abs(col - med[j]))
    return med, mad


def _f(x: float) -> float | None:
    x = float(x)
    return None if np.isnan(x) else x
