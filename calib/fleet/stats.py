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
    names = [""] * len(index)
    for k, i in index.items():
        names[i] = k
    order = np.argsort(codes, kind="stable")
    cs = codes[order]
    starts = np.flatnonzero(np.r_[True, cs[1:] != cs[:-1]])
    passed = np.array([1.0 if v == "pass" else 0.0 if v == "fail" else np.nan for v in verdicts])[order]
    gates: dict[str, Counter[str]] = {}
    for i, f in enumerate(failing):
        if f:
            gates.setdefault(keys[i], Counter()).update(g for g in f.split(",") if g)
    return sorted_group_stats([names[cs[s]] for s in starts], starts, values[order], passed, gates,
                              [ids[i] for i in order], z_limit)


def sorted_group_stats(keys: list[str], starts: np.ndarray, values: np.ndarray,
                       passed: np.ndarray | tuple[list[int], list[int]], gates: dict[str, Counter[str]], ids: Any,
                       z_limit: float = Z_LIMIT) -> list[Group]:
    """The statistics of rows already in group order: group g holds rows
    ``starts[g]`` .. ``starts[g + 1]`` (the last one: to the end) and is
    named ``keys[g]`` (G keys, G ascending starts). values: (N,
    len(FIGURES)) float, NaN where unknown; passed: (N,) 1 pass / 0 fail /
    NaN no verdict, or already counted: (passed per group, failed per
    group); gates: key -> failing gate counts; ids[i]: what names row i in
    the outliers list. Groups in key order; outliers of a group
    sorted by |z| descending."""
    n = len(values)
    out: list[Group] = []
    if not keys:
        return out
    ends = np.r_[starts[1:], n].astype(np.int64)
    if isinstance(passed, tuple):
        n_pass, n_fail = passed
    else:
        n_pass = np.add.reduceat(passed == 1, starts).tolist() if n else [0] * len(keys)
        n_fail = np.add.reduceat(passed == 0, starts).tolist() if n else [0] * len(keys)
    meds, mads = grouped_median_mad(values, starts)
    for gi, (s, e) in enumerate(zip(starts.tolist(), ends.tolist(), strict=True)):
        v = values[s:e]
        med, mad = meds[gi], mads[gi]
        with np.errstate(all="ignore"):
            z = MAD_TO_Z * (v - med) / np.where(mad > 0, mad, np.nan)
        key = keys[gi]
        g = Group(key=str(key), count=e - s, passed=int(n_pass[gi]), failed=int(n_fail[gi]),
                  failing_gates=sorted((gates.get(key) or {}).items(), key=lambda kv: (-kv[1], kv[0])),
                  figures={name: {"median": _f(med[j]), "mad": _f(mad[j])} for j, name in enumerate(FIGURES)})
        az = np.abs(np.nan_to_num(z, nan=0.0))
        for r in np.flatnonzero((az > z_limit).any(axis=1)).tolist():
            flagged = {FIGURES[j]: {"value": _f(v[r, j]), "z": _f(z[r, j])} for j in range(len(FIGURES))
                       if az[r, j] > z_limit}
            g.outliers.append({"ids": ids[s + r], "max_abs_z": float(az[r].max()), "figures": flagged})
        g.outliers.sort(key=lambda o: -o["max_abs_z"])
        out.append(g)
    out.sort(key=lambda g: g.key)
    return out


def grouped_median_mad(values: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per group and column median and MAD of (n, m) ``values`` ignoring
    NaN, the groups being the contiguous row ranges from ``starts`` (G,);
    (G, m) each, NaN where a group's column has no value. The same numbers
    as np.median (the mean of the two middle values for an even count),
    from one sort of each group's block: np.median per group and column
    costs ~20x more in call overhead on groups of a few hundred rows."""
    n, m = values.shape
    med = np.full((len(starts), m), np.nan)
    mad = np.full((len(starts), m), np.nan)
    ends = np.r_[starts[1:], n].astype(np.int64)
    for gi, (s, e) in enumerate(zip(np.asarray(starts).tolist(), ends.tolist(), strict=True)):
        v = values[s:e]
        med[gi] = _block_median(v)
        mad[gi] = _block_median(np.abs(v - med[gi]))
    return med, mad


def _block_median(v: np.ndarray) -> np.ndarray:
    """Column medians of (k, m) ``v`` ignoring NaN (NaN for an all-NaN column)."""
    vs = np.sort(v, axis=0)  # NaN sort last
    valid = v.shape[0] - np.count_nonzero(np.isnan(v), axis=0)
    cols = np.arange(v.shape[1])
    if not v.shape[0]:
        return np.full(v.shape[1], np.nan)
    lo = np.maximum(valid - 1, 0) // 2
    hi = np.minimum(valid // 2, v.shape[0] - 1)
    return np.where(valid > 0, (vs[lo, cols] + vs[hi, cols]) / 2.0, np.nan)


def _f(x: float) -> float | None:
    x = float(x)
    return None if np.isnan(x) else x
