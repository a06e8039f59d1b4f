"""The stereo section: the rig and the rectified preview with epipolar lines."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from report import plots
from report.sections.common import format_value


def stereo_context(st: Any, extras: Mapping[str, Any]) -> dict[str, Any] | None:
    if not isinstance(st, Mapping):
        return None
    import mrcal

    ctx: dict[str, Any] = {"scalars": [(k, format_value(v)) for k, v in st.items()
                                       if not isinstance(v, (list, dict, tuple))]}
    if isinstance(st.get("baseline_m"), (int, float)):
        ctx["baseline_mm"] = 1000.0 * float(st["baseline_m"])
    for k, v in st.items():  # nested summaries (pairs, rectification, ...) as "key.sub" rows
        if isinstance(v, Mapping):
            ctx["scalars"] += [(f"{k}.{k2}", format_value(v2) if not isinstance(v2, (list, dict)) else
                                ", ".join(str(x) for x in v2) if isinstance(v2, list) and len(v2) <= 8 else "...")
                               for k2, v2 in v.items()]
    rt = st.get("rt_cam1_cam0")
    if isinstance(rt, (list, tuple)) and len(rt) == 6:
        rt = np.asarray(rt, dtype=float)
        rt01 = mrcal.invert_rt(rt)  # cam1 -> cam0: its t is cam1's centre in cam0
        R01 = mrcal.R_from_r(rt01[:3])
        ctx["rotation_deg"] = float(np.degrees(np.linalg.norm(rt[:3])))
        ctx["r"] = rt[:3].tolist()
        ctx["t"] = rt[3:].tolist()
        ctx["center1"] = rt01[3:].tolist()
        ctx["rig"] = plots.rig_top_view(rt01[3:], R01)
    pair = next((extras[k] for k in ("rectified_preview", "rectified_pair") if extras.get(k) is not None), None)
    ctx["rectified"] = _image_uri(_with_epipolar_lines(pair))
    dy = extras.get("epipolar_residuals_px")
    if dy is not None and np.size(dy):
        ctx["epipolar_hist"] = plots.residual_histogram_1d(np.asarray(dy, dtype=float).ravel(),
                                                           "Epipolar error of corner pairs after rectification",
                                                           "row difference (px)")
    return ctx


def _with_epipolar_lines(pair: Any) -> Any:
    """A rectified pair (two grey/colour arrays) side by side with
    horizontal lines (12 over the height): matching features must sit on
    the same line in both images."""
    import cv2

    if not (isinstance(pair, (list, tuple)) and len(pair) == 2 and all(isinstance(a, np.ndarray) for a in pair)):
        return pair
    a, b = (cv2.cvtColor(x, cv2.COLOR_GRAY2BGR) if x.ndim == 2 else x for x in pair)
    h = min(a.shape[0], b.shape[0])
    a = cv2.resize(a, (round(a.shape[1] * h / a.shape[0]), h))
    b = cv2.resize(b, (round(b.shape[1] * h / b.shape[0]), h))
    img = np.hstack([a, b])
    step = max(20, h // 12)
    for y in range(step // 2, h, step):
        cv2.line(img, (0, y), (img.shape[1] - 1, y), (0, 140, 255), max(1, h // 400))
    return img


def _image_uri(img: Any) -> str | None:
    """A data URI for an image given as encoded bytes, an ndarray, or a pair
    of ndarrays (drawn side by side); None for anything else."""
    import base64

    import cv2

    if img is None:
        return None
    if isinstance(img, (bytes, bytearray)):
        from calib.io.images import sniff_format

        fmt = sniff_format(bytes(img))
        if fmt not in ("jpeg", "png"):
            return None
        return f"data:image/{fmt};base64," + base64.b64encode(bytes(img)).decode("ascii")
    if isinstance(img, (list, tuple)) and len(img) == 2 and all(isinstance(a, np.ndarray) for a in img):
        h = min(a.shape[0] for a in img)
        img = np.hstack([cv2.resize(a, (round(a.shape[1] * h / a.shape[0]), h)) for a in img])
    if isinstance(img, np.ndarray):
        if img.shape[1] > 1280:
            img = cv2.resize(img, (1280, round(img.shape[0] * 1280 / img.shape[1])), interpolation=cv2.INTER_AREA)
        ok, enc = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
        return "data:image/jpeg;base64," + base64.b64encode(enc.tobytes()).decode("ascii") if ok else None
    return None
