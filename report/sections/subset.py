"""The subset-search section: the search's figures and its trace."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from report import plots
from report.sections.common import format_value


def subset_context(sub: Any, extras: Mapping[str, Any]) -> dict[str, Any] | None:
    if not isinstance(sub, Mapping):
        return None
    e_all, e_chosen = sub.get("e_all_px"), sub.get("e_chosen_px")
    bars = None
    if isinstance(e_all, (int, float)) and isinstance(e_chosen, (int, float)):
        bars = plots.bars(["all images", "chosen subset"], [float(e_all), float(e_chosen)],
                          "Objective e", "px", [plots.BAD, plots.GOOD])
    dropped = [d for d in (sub.get("dropped") or []) if isinstance(d, Mapping)]
    scalars = [(k, format_value(v)) for k, v in sub.items()
               if k not in ("chosen", "dropped") and not isinstance(v, (list, dict, tuple))]
    diagnosis = [d for d in (sub.get("diagnosis") or []) if isinstance(d, Mapping)]
    return {
        "scalars": scalars,
        "chosen": list(sub.get("chosen") or []),
        "dropped": dropped,
        "dropped_extra_keys": sorted({k for d in dropped for k in d
                                      if not isinstance(d[k], (list, dict))} - {"image", "reason"}),
        "diagnosis": diagnosis,
        "diagnosis_keys": [k for k in (diagnosis[0].keys() if diagnosis else [])
                           if not isinstance(diagnosis[0][k], (list, dict))],
        "bars": bars,
        "trace": plots.subset_trace(extras.get("subset_trace", sub.get("trace"))),
    }
