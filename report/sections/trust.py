"""The Trust block of a camera: prediction surface with the MPE, projection uncertainty at
the working distance and at infinity, coverage, next-view guidance (docs/verdict.md)."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from report import maps, plots
from report.sections.common import format_value, num


def grid_map(values: Any, grid: Any) -> maps.ImagerMap | None:
    """An ImagerMap from calib.quality's (Ny, Nx) values at (Ny, Nx, 2) pixel
    positions (a regular grid); None when either is missing or misshapen."""
    if not (isinstance(values, np.ndarray) and isinstance(grid, np.ndarray)):
        return None
    if values.ndim != 2 or grid.shape != (*values.shape, 2) or not np.isfinite(values).any():
        return None
    return maps.ImagerMap(grid[0, :, 0].astype(float), grid[:, 0, 1].astype(float), values.astype(float))


# the small trust figures: ~0.06 s each at this size and resolution
_TRUST_W_IN = 4.2


_TRUST_DPI = 90


def trust_context(q: Mapping[str, Any], cx: Mapping[str, Any], imagersize: tuple[int, int],
                   corners: np.ndarray, lensmodel: str, intrinsics: np.ndarray,
                   board: str | None) -> dict[str, Any] | None:
    """The summary's per-camera "Trust" block from the quality
    document ``q`` and calib.quality's grids in ``cx``: prediction surface
    with the MPE, uncertainty at the working distance and at infinity,
    coverage map, next-view guidance. Each figure is left out, with a
    sentence saying why, when its data is missing (OpenCV backend: no
    covariance). None when there is no quality assessment at all.

    corners: (M, 2) px observed corners (drawn on the uncertainty maps when
    calib.quality did not keep its own list).
    """
    if not q:
        return None
    figures: list[dict[str, Any]] = []
    missing: list[str] = []
    alpha = num(q.get("alpha")) or 0.05
    conf = f"{100 * (1 - alpha):g} %"
    mpe = num(q.get("mpe_px"))
    pts = cx.get("corners_px") if isinstance(cx.get("corners_px"), np.ndarray) else corners
    no_cov = next((n.split(":", 1)[-1].strip() for n in (q.get("notes") or [])
                   if isinstance(n, str) and n.startswith("uncertainty unavailable")),
                  "the job kept no grids for the report" if q.get("uncertainty_available")
                  else "the solve kept no covariance")
    missing_what: dict[str, list[str]] = {}  # reason -> what is missing for it
    outlines = verdict_outlines(q, imagersize)
    roi_words = q.get("roi_description") if isinstance(q.get("roi_description"), str) else None
    over = f" over the region of interest ({roi_words})" if roi_words and roi_words != "the whole image" else ""

    surf = grid_map(cx.get("prediction_surface"), cx.get("prediction_grid_px"))
    pmask = cx.get("prediction_roi_mask")
    if surf is not None and np.isfinite(surf.values).any():
        sv = surf.values
        if isinstance(pmask, np.ndarray) and pmask.shape == sv.shape and (pmask & np.isfinite(sv)).any():
            sv = np.where(pmask, sv, np.nan)
        iy, ix = np.unravel_index(int(np.nanargmax(sv)), sv.shape)
        top = float(surf.values[iy, ix])
        label = f"MPE {mpe if mpe is not None else top:.3g} px"
        figures.append({
            "src": plots.heat_map(surf.grid_x, surf.grid_y, surf.values, imagersize,
                                  f"Prediction band, {conf}", "px (log scale)",
                                  vmax=max(top, float(np.nanmax(surf.values))), log=True,
                                  mark=(float(surf.grid_x[ix]), float(surf.grid_y[iy]), label),
                                  width_in=_TRUST_W_IN, dpi=_TRUST_DPI, outlines=outlines),
            "alt": "prediction surface",
            "caption": f"How far (px) a new measurement of a point may land from where this calibration "
                       f"predicts it, with {conf} confidence; the largest value (star) is the maximum "
                       f"prediction error, MPE = {label[4:]}: the calibration's worst case"
                       + (over if over else " anywhere in the image") + ".",
        })
    else:
        missing_what.setdefault(no_cov, []).append("prediction surface and MPE")

    unc = q.get("uncertainty_px") if isinstance(q.get("uncertainty_px"), Mapping) else {}
    wd = num(q.get("working_distance_m"))
    grids = [("working_distance", "uncertainty_working_distance",
              f"at {wd:.3g} m" if wd else "at the working distance"),
             ("infinity", "uncertainty_infinity", "at infinity")]
    umaps = [(key, where, grid_map(cx.get(name), cx.get("uncertainty_grid_px"))) for key, name, where in grids]
    vmax = max((float(np.nanmax(m.values)) for _, _, m in umaps if m is not None), default=None)
    for key, where, m in umaps:
        if m is None:
            continue
        st = unc.get(key) if isinstance(unc.get(key), Mapping) else m.stats()
        stats = ", ".join(f"{k} {format_value(st.get(k), 3)} px" for k in ("max", "p95", "median") if k in st)
        far = ("objects at the distance the boards were held" if key == "working_distance"
               else "far-away objects (direction only)")
        figures.append({
            "src": plots.heat_map(m.grid_x, m.grid_y, m.values, imagersize, f"Uncertainty {where}",
                                  "px (log scale)", vmax=vmax, points=pts, log=True,
                                  width_in=_TRUST_W_IN, dpi=_TRUST_DPI, outlines=outlines),
            "alt": f"projection uncertainty {key.replace('_', ' ')}",
            "caption": f"How much the fitted lens model itself may be off (worst-direction standard deviation, "
                       f"px; sigma {format_value(q.get('sigma_px'), 3)} px, {q.get('sigma_source', '?')}) for {far}; "
                       f"it is small where the board was seen (orange dots) and grows where it was not. "
                       f"{stats.replace('p95', '95th pct').capitalize()}{over}.",
        })
    if all(m is None for _, _, m in umaps):
        missing_what.setdefault(no_cov, []).append("projection-uncertainty maps")

    counts = cx.get("coverage_counts")
    frac = num(q.get("coverage"))
    if isinstance(counts, np.ndarray) and counts.ndim == 2 and counts.size:
        hull = cx.get("coverage_hull_px") if isinstance(cx.get("coverage_hull_px"), np.ndarray) else None
        hull_frac = num(q.get("coverage_hull"))
        figures.append({
            "src": plots.coverage_map(counts, hull, imagersize, frac, _TRUST_W_IN, _TRUST_DPI, outlines=outlines,
                                      in_roi=cx.get("coverage_in_roi")),
            "alt": "coverage map",
            "caption": f"Where in the image board corners were seen ({counts.shape[1]} x {counts.shape[0]} cells, "
                       f"darker = more corners; hatched red cells saw none)"
                       + (f": {100 * frac:.0f} % of the cells{' in the region of interest' if over else ''} "
                          "are covered" if frac is not None else "")
                       + (f", and the orange outline of all corners spans {100 * hull_frac:.0f} % of the image"
                          if hull_frac is not None else "")
                       + ". Put the board into the red areas in the next views.",
        })
    else:
        missing_what.setdefault("the assessment kept no per-cell corner counts", []).append("coverage map")

    nv = q.get("next_view") if isinstance(q.get("next_view"), Mapping) else {}
    guidance = None
    if nv.get("available"):
        quad = board_quad(nv.get("rt_cam_board"), board, lensmodel, intrinsics)
        guidance = next_view_text(nv, mpe, quad)
        cands = [c for c in (cx.get("next_view_candidates") or []) if isinstance(c, Mapping)]
        cell_mpe: dict[tuple[int, int], float] = {}
        for c in cands:
            cell, m = c.get("cell"), num(c.get("predicted_mpe_px"))
            if isinstance(cell, (list, tuple)) and len(cell) == 2 and m is not None:
                key = (int(cell[0]), int(cell[1]))
                cell_mpe[key] = min(m, cell_mpe.get(key, np.inf))
        cell = nv.get("cell")
        best_cell = (int(cell[0]), int(cell[1])) if isinstance(cell, (list, tuple)) and len(cell) == 2 else None
        if best_cell is not None and num(nv.get("predicted_mpe_px")) is not None:
            cell_mpe.setdefault(best_cell, float(nv["predicted_mpe_px"]))
        figures.append({
            "src": plots.next_view_map(imagersize, best_cell, cell_mpe, quad,
                                       num(nv.get("current_mpe_px")), _TRUST_W_IN - 0.4, _TRUST_DPI),
            "alt": "next view guidance",
            "caption": "Where to hold the board next: the green region is where one more view would lower the "
                       "worst-case error (MPE) most; the blue outline is where the board would appear (orange dot: "
                       "its first corner), and each region shows the MPE expected after one view there"
                       + (f" (now {format_value(nv.get('current_mpe_px'), 3)} px)." if num(nv.get("current_mpe_px")) else "."),
        })
    else:
        reason = no_cov if "covariance" in str(nv.get("reason", "covariance")) else str(nv["reason"])
        missing_what.setdefault(reason, []).append("next-view guidance")
    for reason, what in missing_what.items():
        hint = (" Calibrate with the mrcal backend to get them." if "optimization inputs" in reason
                or "covariance" in reason else "")
        missing.append(f"No {', '.join(what[:-1]) + ' or ' if len(what) > 1 else ''}{what[-1]}: {reason}.{hint}")
    vr = q.get("valid_intrinsics_region") if isinstance(q.get("valid_intrinsics_region"), Mapping) else {}
    region = {"roi": roi_words, "valid": vr.get("description") if isinstance(vr.get("description"), str) else None,
              "valid_roi_fraction": num(vr.get("valid_roi_fraction")), "method": vr.get("method")}
    return {"figures": figures, "missing": missing, "guidance": guidance, "confidence": conf, "region": region}


def verdict_outlines(q: Mapping[str, Any], imagersize: tuple[int, int]) -> list[plots.Outline]:
    """The ROI (dashed, when not the whole image) and mrcal's valid-intrinsics
    region (solid green) of a quality document, as outlines for the maps."""
    from calib.roi import roi_outline_px

    out: list[plots.Outline] = []
    roi = q.get("roi")
    if isinstance(roi, Mapping):
        try:
            line = roi_outline_px(roi, imagersize)
        except (KeyError, TypeError, ValueError):  # a malformed stored ROI: no outline, the rest still renders
            line = None
        if line is not None:
            out.append((line, "region of interest", "#e91e63", "--"))
    vr = q.get("valid_intrinsics_region")
    contour = vr.get("contour_px") if isinstance(vr, Mapping) else None
    if isinstance(contour, (list, tuple)) and len(contour) >= 3:
        out.append((np.asarray(contour, dtype=float), "valid-intrinsics region (mrcal)", "#00c853", "-"))
    return out


def cross_validation_text(cv: Any) -> tuple[str, bool | None] | None:
    """(sentence, pass or None when not available) for a quality.cross_validation
    document (calib.quality.cross_validation); None when the job did not ask."""
    if not isinstance(cv, Mapping):
        return None
    if not cv.get("available"):
        return f"Cross-validation not available: {cv.get('reason', 'no reason given')}.", None
    halves = cv.get("halves") or ["?", "?"]
    agreement = cv.get("agreement")
    diff = cv.get("diff_px") if isinstance(cv.get("diff_px"), Mapping) else {}
    bound = cv.get("bound_px") if isinstance(cv.get("bound_px"), Mapping) else {}
    dist = cv.get("distance_m")
    where = f"at {format_value(dist, 3)} m" if dist is not None else "at infinity"
    text = (f"Cross-validation: two interleaved halves ({halves[0]} and {halves[1]} views) calibrated "
            f"separately differ by at most {format_value(diff.get('max'), 3)} px (median "
            f"{format_value(diff.get('median'), 3)} px) {where} inside both valid-intrinsics regions; "
            f"the uncertainty bound ({format_value(100 * float(cv.get('confidence') or 0.95), 3)} %) has median "
            f"{format_value(bound.get('median'), 3)} px. {format_value(100 * float(agreement or 0.0), 3)} % of "
            f"{cv.get('points_compared', 0)} grid points are within it (target "
            f"{format_value(100 * float(cv.get('target') or 0.95), 3)} %).")
    return text, bool(cv.get("pass"))


def next_view_text(nv: Mapping[str, Any], mpe: float | None, quad: np.ndarray | None = None) -> str:
    """'capture the next view with the board in the top-left region, tilted
    35 deg about x (top edge nearer the camera); predicted MPE 22.7 -> 1.03
    px' from calib.quality's next_view. quad: (4, 2) px the board's outer
    corners (top-left, top-right, bottom-right, bottom-left of the board) at
    the recommended pose: the longer of two opposite edges is the nearer."""
    tilt = nv.get("tilt_deg") if isinstance(nv.get("tilt_deg"), Mapping) else {}
    parts = []
    for axis, (a, b, c, d, near) in (("about_x", (0, 1, 3, 2, ("top", "bottom"))),
                                     ("about_y", (0, 3, 1, 2, ("left", "right")))):
        deg = num(tilt.get(axis))
        if not deg:
            continue
        text = f"{abs(deg):g} deg about {axis[-1]}"
        if quad is not None:
            first = float(np.linalg.norm(quad[b] - quad[a]))
            second = float(np.linalg.norm(quad[d] - quad[c]))
            text += f" ({near[0] if first > second else near[1]} edge nearer the camera)"
        parts.append(text)
    how = f"tilted {' and '.join(parts)}" if parts else "facing the camera (not tilted)"
    dist = num(nv.get("distance_m"))
    text = f"capture the next view with the board in the {nv.get('region', '?')} region, {how}"
    if dist:
        text += f", about {dist:.2g} m from the camera"
    now, then = num(nv.get("current_mpe_px")), num(nv.get("predicted_mpe_px"))
    if then is not None:
        text += f"; predicted MPE {format_value(now if now is not None else mpe, 3)} -> {then:.3g} px"
    return text


def board_quad(rt: Any, board: str | None, lensmodel: str, intrinsics: np.ndarray) -> np.ndarray | None:
    """(4, 2) px image positions of the board's outer corners at pose rt
    (rt_cam_board, 6 floats), or None when anything is missing."""
    if not (isinstance(rt, (list, tuple)) and len(rt) == 6 and board):
        return None
    try:
        import mrcal

        from calib.boards import parse_board
        from calib.lens import project as lens_project

        b = parse_board(board)
        obj = np.asarray(b.object_points(), dtype=float).reshape(b.rows, b.cols, 3)
        outer = np.array([obj[0, 0], obj[0, -1], obj[-1, -1], obj[-1, 0]])
        p = mrcal.transform_point_rt(np.asarray(rt, dtype=float), outer)
        q = lens_project(p, lensmodel, intrinsics)
    except Exception:  # noqa: BLE001 - a picture aid only; the text says it all
        return None
    return q if np.all(np.isfinite(q)) else None
