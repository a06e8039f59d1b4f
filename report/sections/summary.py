"""The summary: the flat effective configuration and the warning card of the views the
subset diagnosis flagged or the search left out."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from report.sections.common import num


def flat_config(config: Mapping[str, Any]) -> list[tuple[str, str]]:
    out = []
    for k, v in config.items():
        if v is None or v == {} or v == []:
            continue
        if isinstance(v, Mapping):
            v = ", ".join(f"{a}={b}" for a, b in v.items() if b is not None)
        out.append((k, str(v)))
    return out


def flagged_views(sub: Any, cameras: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The summary's warning card: views the subset diagnosis
    flagged as not belonging with the others (first) and views the search
    left out, each with its reason, errors and thumbnail(s); None when the
    subset search dropped and flagged nothing. Also marks those views in
    each camera's per-image rows (row["dropped"], row["flagged"]).

    Stereo: a dropped pair lists both cameras' image names in "images".
    """
    if not isinstance(sub, Mapping):
        return None
    diag = {d.get("image"): d for d in (sub.get("diagnosis") or []) if isinstance(d, Mapping)}
    entries: list[dict[str, Any]] = []
    seen: set[str] = set()
    for d in (sub.get("dropped") or []):
        if isinstance(d, Mapping) and d.get("image") is not None:
            entries.append({**d, "dropped": True})
            seen.add(d["image"])
    # flagged but kept (e.g. too few views left to drop it): still shown
    entries += [{"image": n, "reason": d.get("reason"), "flagged": True, "dropped": False}
                for n, d in diag.items() if d.get("flagged") and n not in seen]
    if not entries:
        return None
    rows_by_cam = [{r["name"]: r for r in cam["rows"]} for cam in cameras]
    views = []
    for e in entries:
        dg = diag.get(e["image"], {})
        is_flagged = bool(e.get("flagged", dg.get("flagged", False)))
        names = e.get("images") if isinstance(e.get("images"), (list, tuple)) else [e["image"]]
        thumbs = []
        for icam, name in enumerate(names[:len(rows_by_cam)]):
            row = rows_by_cam[icam].get(name)
            if row is None:
                continue
            row["dropped"] = e.get("reason") or ("flagged by the diagnosis" if is_flagged else "dropped")
            row["flagged"] = is_flagged
            if not e.get("dropped", True):
                row["dropped"] = "flagged, kept: " + row["dropped"]
            thumbs.append({"camera": icam, "name": name, "src": row["thumb"]})
        err, loo = num(dg.get("error_px", e.get("own_error_px"))), num(dg.get("loo_error_px"))
        if e.get("dropped", True) or (loo is not None and err is not None and abs(loo - err) <= 1e-9):
            # calibrated without it already: one error says it all
            err_rows = [("its error under the calibration (made without it)", loo if loo is not None else err)]
        else:
            err_rows = [("error under the final calibration", err), ("error when calibrated without it", loo)]
        figures = [(label, v) for label, v in (
            *err_rows,
            ("robust z-score vs the other views", num(dg.get("z"))),
            ("change of the objective e if added back", num(e.get("effect_on_e_px"))))]
        views.append({"image": e["image"], "names": list(names), "flagged": is_flagged,
                      "kept": not e.get("dropped", True), "reason": e.get("reason") or dg.get("reason") or "",
                      "figures": [(lab, v) for lab, v in figures if v is not None], "thumbs": thumbs})
    views.sort(key=lambda v: not v["flagged"])  # flagged first (stable: the document's order otherwise)
    errs = [num(d.get("error_px")) for n, d in diag.items() if not d.get("flagged") and d.get("in_subset")]
    errs = [x for x in errs if x is not None]
    typical = float(np.median(errs)) if errs else None
    for v in views:
        top = v["figures"][0][1] if v["figures"] and "error" in v["figures"][0][0] else None
        v["times_typical"] = top / typical if typical and top is not None else None
    return {"views": views, "n_flagged": sum(v["flagged"] for v in views), "typical_error": typical}


def overall_verdict(cameras: list[dict[str, Any]]) -> dict[str, str]:
    """The summary's headline from the cameras' verdicts: state "pass" |
    "fail" | "none" (no gates configured) and its label."""
    verdicts = [c["verdict"] for c in cameras if c["verdict"] is not None]
    if not verdicts:
        return {"state": "none", "label": "no gates configured"}
    if all(v["pass"] for v in verdicts):
        return {"state": "pass", "label": "PASS"}
    return {"state": "fail", "label": "FAIL"}
