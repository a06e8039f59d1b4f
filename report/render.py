"""The self-contained HTML calibration report.

``render_report(result, images)`` turns a :class:`calib.pipeline.PipelineResult`
into one HTML page with every picture embedded as a data URI (no external
assets, no scripts: stations are often offline). Sections, in order:
summary (verdict first; then a warning card listing the views the subset
diagnosis flagged as not belonging with the others, and the views the search
left out, with thumbnails (issue 7); per camera the key figures, the gates
and a "Trust" block (issue 5: prediction surface with the MPE, projection
uncertainty at the working distance and at infinity, coverage map, next-view
guidance)), stereo and subset search (when the document holds them), per
camera (figures, maps, per-image table with dropped views marked), then any
extra sections (``render_section``) passed by the caller.

Every optional part of the document is read defensively: a key another
feature has not written yet simply leaves its section out.
"""
from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from jinja2 import Environment, FileSystemLoader, select_autoescape
from markupsafe import Markup

from calib.pipeline import PipelineResult
from calib.types import CameraSolution, ViewObservation
from report import maps, plots
from report.solve_checks import solve_checks_context
from report.thumbnails import THUMB_WIDTH_PX, thumbnail

_TEMPLATES = Path(__file__).resolve().parent / "templates"
_ENV = Environment(
    loader=FileSystemLoader(str(_TEMPLATES)),
    autoescape=select_autoescape(["html"]),
    trim_blocks=True,
    lstrip_blocks=True,
)

_OPENCV_NAMES = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y"]


def format_value(v: Any, digits: int = 4) -> str:
    """A number, flag or text as the report shows it ("-" for None)."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):  # never "nan" / "inf" on a page a person reads
            return "-"
        return f"{float(v):.{digits}g}" if abs(v) >= 1e-3 or v == 0 else f"{float(v):.3e}"
    return str(v)


_ENV.filters["fmt"] = format_value


def render_section(title: str, html_body: str) -> str:
    """One report section (a card with a heading) around trusted HTML.

    html_body is inserted as is (the caller escapes any user text in it,
    e.g. with markupsafe.escape); figures in it must be data URIs.
    Returns the section's HTML, to pass to ``render_report(extra_sections=)``.
    """
    return _ENV.get_template("section.html").render(title=title, body=Markup(html_body))


def render_report(
    result: PipelineResult,
    images: Mapping[tuple[int, str], bytes],
    extra_sections: Sequence[str] = (),
    title: str | None = None,
) -> str:
    """The report page (str, UTF-8 HTML).

    images: (camera index, image name) -> encoded image bytes, for the
    thumbnails; a missing entry just shows no thumbnail.
    extra_sections: HTML from ``render_section`` appended after the built-in
    sections.
    """
    t0 = time.perf_counter()
    doc = result.document or {}
    cam_docs = list(doc.get("cameras") or [])
    config = doc.get("config") or {}
    cameras = [
        _camera_context(i, cam_docs[i] if i < len(cam_docs) else {}, sol,
                        result.observations[i] if i < len(result.observations) else [],
                        images, config, camera_extras(result.extras, i, len(result.cameras)))
        for i, sol in enumerate(result.cameras)
    ]
    flagged = flagged_views(doc.get("subset"), cameras)
    verdicts = [c["verdict"] for c in cameras if c["verdict"] is not None]
    if not verdicts:
        overall = {"state": "none", "label": "no gates configured"}
    elif all(v["pass"] for v in verdicts):
        overall = {"state": "pass", "label": "PASS"}
    else:
        overall = {"state": "fail", "label": "FAIL"}
    ctx = {
        "title": title or "Calibration report",
        "overall": overall,
        "flagged": flagged,
        "cameras": cameras,
        "config": _flat_config(config),
        "versions": doc.get("versions") or {},
        "subset": _subset_context(doc.get("subset"), result.extras),
        "stereo": _stereo_context(doc.get("stereo"), result.extras),
        "extra_sections": [Markup(s) for s in extra_sections],
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "thumb_width": THUMB_WIDTH_PX,
    }
    ctx["render_s"] = time.perf_counter() - t0
    return _ENV.get_template("report.html").render(**ctx)


def _param_names(lensmodel: str, n: int) -> list[str]:
    names = ["fx", "fy", "cx", "cy"]
    if lensmodel.startswith("LENSMODEL_OPENCV"):
        names += _OPENCV_NAMES[: n - 4]
    names += [f"d{i}" for i in range(n - len(names))]
    return names[:n]


def camera_extras(extras: Mapping[str, Any], icam: int, n_cameras: int) -> Mapping[str, Any]:
    """The report extras of one camera: ``extras["cameras"][icam]`` when the
    pipeline keeps them per camera, else (mono) the flat extras."""
    per = extras.get("cameras")
    if isinstance(per, Sequence) and not isinstance(per, (str, bytes)) and icam < len(per) \
            and isinstance(per[icam], Mapping):
        return per[icam]
    return extras if n_cameras == 1 else {}


def _uncertainty_from_extras(cx: Mapping[str, Any]) -> maps.ImagerMap | None:
    """calib.quality's working-distance uncertainty grid, when present:
    values (Ny, Nx) px at pixel positions (Ny, Nx, 2)."""
    u, qg = cx.get("uncertainty_working_distance"), cx.get("uncertainty_grid_px")
    if not (isinstance(u, np.ndarray) and isinstance(qg, np.ndarray)):
        return None
    if u.ndim != 2 or qg.shape != (*u.shape, 2):
        return None
    return maps.ImagerMap(qg[0, :, 0].astype(float), qg[:, 0, 1].astype(float), u.astype(float))


def _camera_context(icam: int, cdoc: Mapping[str, Any], sol: CameraSolution,
                    obs: Sequence[ViewObservation], images: Mapping[tuple[int, str], bytes],
                    config: Mapping[str, Any], cx: Mapping[str, Any]) -> dict[str, Any]:
    lensmodel = cdoc.get("lensmodel", sol.lensmodel)
    intr = np.asarray(cdoc.get("intrinsics", sol.intrinsics), dtype=float)
    imagersize = tuple(int(x) for x in (cdoc.get("imagersize") or sol.imagersize))
    rms = float(cdoc.get("rms_px", sol.rms_px))
    names = _param_names(lensmodel, len(intr))
    splined = "SPLINED" in lensmodel
    core = list(zip(names[:4], intr[:4], strict=False))
    dist = [] if splined else list(zip(names[4:], intr[4:], strict=False))

    # all observed corners and their residuals, for the whole-camera plots
    pts, res, out = [], [], []
    for o in obs:
        if o.corners is None or o.name not in sol.residuals:
            continue
        r = np.asarray(sol.residuals[o.name], dtype=float)
        m = np.asarray(sol.outlier_mask.get(o.name, np.zeros(len(r), bool)), dtype=bool)
        seen = np.isfinite(o.corners[:, 0]) & np.isfinite(r[:, 0])
        pts.append(o.corners[seen])
        res.append(r[seen])
        out.append(m[seen])
    P = np.concatenate(pts) if pts else np.zeros((0, 2))
    R = np.concatenate(res) if res else np.zeros((0, 2))
    O = np.concatenate(out) if out else np.zeros(0, bool)

    figures: list[dict[str, Any]] = []
    scale = thumb_scale = 1.0
    if len(P):
        figures.append({"src": plots.residual_histogram(R[~O], R[O]),
                        "caption": "Distribution of the reprojection error magnitude over all corners; "
                        "outliers beyond the axis are counted in the last bin."})
        src, scale = plots.residual_vector_field(P, R, O, imagersize)
        figures.append({"src": src, "caption": f"Residual vectors (observed - projected) drawn {scale:g} times "
                        "their length at each corner; red crosses are corners the solver rejected. Structure "
                        "(swirls, radial patterns) means the lens model does not fit; random directions "
                        "mean noise."})
        thumb_scale = plots.nice_scale(0.06 * imagersize[0] / max(_p95(R[~O]), 1e-9))

    per_image_rms = cdoc.get("per_image_rms_px") or sol.per_view_rms_px
    used = set(cdoc.get("images_used") or sol.per_view_rms_px.keys())
    reasons = {r.get("image"): r.get("reason") for r in (cdoc.get("images_rejected") or [])
               if isinstance(r, Mapping)}
    rows = []
    for o in obs:
        r = sol.residuals.get(o.name) if o.name in used else None
        m = sol.outlier_mask.get(o.name) if o.name in used else None
        rows.append({
            "name": o.name,
            "detected": o.corners is not None,
            "used": o.name in used,
            "reason": reasons.get(o.name) or o.reason or ("" if o.name in used else "not used by the solve"),
            "detector": o.detector,
            "n_corners": int(np.isfinite(o.corners[:, 0]).sum()) if o.corners is not None else 0,
            "rms": per_image_rms.get(o.name) if o.name in used else None,
            "outliers": int(np.sum(m)) if m is not None else None,
            "dropped": None,  # set by flagged_views: why the subset search left it out
            "flagged": False,
            "thumb": thumbnail(images.get((icam, o.name)), o.imagersize or imagersize,
                               o.corners, r, m, thumb_scale),
        })
    if rows:
        figures.insert(1, {"src": plots.per_image_rms_bars([r["name"] for r in rows],
                                                            [r["rms"] for r in rows], rms),
                           "caption": "Per-image RMS; an image far above the others is worth a look."})

    qd = cdoc.get("quality") if isinstance(cdoc.get("quality"), Mapping) else {}
    wd = config.get("working_distance_m") or qd.get("working_distance_m")
    umap_fig, umap_stats, umap_note = None, None, None
    um = _uncertainty_from_extras(cx) if qd.get("working_distance_m") else None
    if um is not None:
        wd = qd["working_distance_m"]
        how = (f"calib.quality's grid (mrcal's uncertainty propagation, sigma {format_value(qd.get('sigma_px'))} px "
               f"{qd.get('sigma_source', '')})")
    else:
        how = "mrcal.projection_uncertainty (sigma estimated by mrcal from the residuals)"
        try:
            um = maps.projection_uncertainty_map(sol.model, wd)
        except Exception as e:  # noqa: BLE001 - a degenerate solve must not take the report down
            um, umap_note = None, f"Projection uncertainty could not be computed: {e}"
    trust = _trust_context(qd, cx, imagersize, P, lensmodel, intr, config.get("board"))
    in_trust = trust is not None and any(f["alt"].startswith("projection uncertainty") for f in trust["figures"])
    if um is not None and in_trust:
        umap_stats = um.stats()
        umap_note = ("The projection-uncertainty maps (at the working distance and at infinity) are in the "
                     "summary's Trust block.")
    elif um is not None:
        where = f"at {wd:g} m" if wd else "at infinity"
        umap_stats = um.stats()
        umap_fig = plots.heat_map(um.grid_x, um.grid_y, um.values, imagersize,
                                  f"Projection uncertainty {where}",
                                  "px (log scale)", vmax=umap_stats.get("max", 1.0), points=P, log=True)
        umap_note = (f"Projection uncertainty {where}: worst-direction standard deviation in px, from {how}; "
                     "orange dots are the observed corners. Uncertainty grows where there were no "
                     "observations: cover those areas to shrink it.")
    elif umap_note is None:
        umap_note = ("No projection-uncertainty map: this model has no mrcal optimization inputs "
                     f"(backend {sol.backend}); solve with the mrcal backend to get one.")

    dep = maps.pinhole_departure_map(lensmodel, intr, imagersize)
    dep_stats = dep.stats()
    dep_fig = plots.heat_map(dep.grid_x, dep.grid_y, dep.values, imagersize,
                             "Departure from pinhole", "px",
                             vmax=float(np.nanpercentile(dep.values, 98)) if np.isfinite(dep.values).any() else 1.0,
                             points=P)

    q = cdoc.get("quality") if isinstance(cdoc.get("quality"), Mapping) else None
    verdict = q.get("verdict") if q and isinstance(q.get("verdict"), Mapping) else None
    quality_rows = []
    if q:
        for k, v in q.items():
            if k in ("verdict", "cross_validation"):  # cross_validation: its own sentence
                continue
            if isinstance(v, Mapping):
                for k2, v2 in v.items():
                    if isinstance(v2, (list, tuple)):
                        continue
                    if isinstance(v2, Mapping):
                        quality_rows.append((f"{k}.{k2}", ", ".join(f"{a} {format_value(b)}" for a, b in v2.items())))
                    else:
                        quality_rows.append((f"{k}.{k2}", format_value(v2)))
            elif not isinstance(v, (list, tuple)):
                quality_rows.append((k, format_value(v)))
    n_total = int(sum(int(np.isfinite(o.corners[:, 0]).sum()) for o in obs
                      if o.corners is not None and o.name in used))
    cover = [o.corners[np.isfinite(o.corners[:, 0])] for o in obs if o.corners is not None and o.name in used]
    coverage_fig = plots.corner_coverage(cover, imagersize) if cover else None
    return {
        "index": icam,
        "coverage": coverage_fig,
        "lensmodel": lensmodel,
        "backend": cdoc.get("backend", sol.backend),
        "imagersize": imagersize,
        "rms": rms,
        "outliers": int(cdoc.get("outliers", sol.outliers)),
        "n_corners": n_total,
        "n_used": len(used),
        "n_images": len(obs),
        "core": core,
        "dist": dist,
        "splined_params": len(intr) - 4 if splined else 0,
        "verdict": {"pass": bool(verdict.get("pass")), "gates": list(verdict.get("gates") or [])}
        if verdict is not None else None,
        "quality": quality_rows,
        "mpe": q.get("mpe_px") if q and isinstance(q.get("mpe_px"), (int, float)) else None,
        "quality_notes": [str(n) for n in (q or {}).get("notes") or [] if isinstance(n, str)],
        "cross_validation": cross_validation_text(q.get("cross_validation") if q else None),
        "figures": figures,
        "residual_scale": scale,
        "thumb_scale": thumb_scale,
        "uncertainty": {"src": umap_fig, "stats": umap_stats, "note": umap_note},
        "trust": trust,
        "departure": {"src": dep_fig, "stats": dep_stats},
        "rows": rows,
        "solve_checks": solve_checks_context(cdoc),
    }


def _p95(r: np.ndarray) -> float:
    m = np.linalg.norm(r, axis=1) if len(r) else np.zeros(0)
    m = m[np.isfinite(m)]
    return float(np.percentile(m, 95)) if m.size else 1.0


def _flat_config(config: Mapping[str, Any]) -> list[tuple[str, str]]:
    out = []
    for k, v in config.items():
        if v is None or v == {} or v == []:
            continue
        if isinstance(v, Mapping):
            v = ", ".join(f"{a}={b}" for a, b in v.items() if b is not None)
        out.append((k, str(v)))
    return out


def _subset_context(sub: Any, extras: Mapping[str, Any]) -> dict[str, Any] | None:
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


def _stereo_context(st: Any, extras: Mapping[str, Any]) -> dict[str, Any] | None:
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


def grid_map(values: Any, grid: Any) -> maps.ImagerMap | None:
    """An ImagerMap from calib.quality's (Ny, Nx) values at (Ny, Nx, 2) pixel
    positions (a regular grid); None when either is missing or misshapen."""
    if not (isinstance(values, np.ndarray) and isinstance(grid, np.ndarray)):
        return None
    if values.ndim != 2 or grid.shape != (*values.shape, 2) or not np.isfinite(values).any():
        return None
    return maps.ImagerMap(grid[0, :, 0].astype(float), grid[:, 0, 1].astype(float), values.astype(float))


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) \
        and np.isfinite(v) else None


# the small trust figures: ~0.06 s each at this size and resolution
_TRUST_W_IN = 4.2
_TRUST_DPI = 90


def _trust_context(q: Mapping[str, Any], cx: Mapping[str, Any], imagersize: tuple[int, int],
                   corners: np.ndarray, lensmodel: str, intrinsics: np.ndarray,
                   board: str | None) -> dict[str, Any] | None:
    """The summary's per-camera "Trust" block (issue 5) from the quality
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
    alpha = _num(q.get("alpha")) or 0.05
    conf = f"{100 * (1 - alpha):g} %"
    mpe = _num(q.get("mpe_px"))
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
    wd = _num(q.get("working_distance_m"))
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
    frac = _num(q.get("coverage"))
    if isinstance(counts, np.ndarray) and counts.ndim == 2 and counts.size:
        hull = cx.get("coverage_hull_px") if isinstance(cx.get("coverage_hull_px"), np.ndarray) else None
        hull_frac = _num(q.get("coverage_hull"))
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
            cell, m = c.get("cell"), _num(c.get("predicted_mpe_px"))
            if isinstance(cell, (list, tuple)) and len(cell) == 2 and m is not None:
                key = (int(cell[0]), int(cell[1]))
                cell_mpe[key] = min(m, cell_mpe.get(key, np.inf))
        cell = nv.get("cell")
        best_cell = (int(cell[0]), int(cell[1])) if isinstance(cell, (list, tuple)) and len(cell) == 2 else None
        if best_cell is not None and _num(nv.get("predicted_mpe_px")) is not None:
            cell_mpe.setdefault(best_cell, float(nv["predicted_mpe_px"]))
        figures.append({
            "src": plots.next_view_map(imagersize, best_cell, cell_mpe, quad,
                                       _num(nv.get("current_mpe_px")), _TRUST_W_IN - 0.4, _TRUST_DPI),
            "alt": "next view guidance",
            "caption": "Where to hold the board next: the green region is where one more view would lower the "
                       "worst-case error (MPE) most; the blue outline is where the board would appear (orange dot: "
                       "its first corner), and each region shows the MPE expected after one view there"
                       + (f" (now {format_value(nv.get('current_mpe_px'), 3)} px)." if _num(nv.get("current_mpe_px")) else "."),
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
              "valid_roi_fraction": _num(vr.get("valid_roi_fraction")), "method": vr.get("method")}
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
        deg = _num(tilt.get(axis))
        if not deg:
            continue
        text = f"{abs(deg):g} deg about {axis[-1]}"
        if quad is not None:
            first = float(np.linalg.norm(quad[b] - quad[a]))
            second = float(np.linalg.norm(quad[d] - quad[c]))
            text += f" ({near[0] if first > second else near[1]} edge nearer the camera)"
        parts.append(text)
    how = f"tilted {' and '.join(parts)}" if parts else "facing the camera (not tilted)"
    dist = _num(nv.get("distance_m"))
    text = f"capture the next view with the board in the {nv.get('region', '?')} region, {how}"
    if dist:
        text += f", about {dist:.2g} m from the camera"
    now, then = _num(nv.get("current_mpe_px")), _num(nv.get("predicted_mpe_px"))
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


def flagged_views(sub: Any, cameras: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The summary's warning card (issue 7): views the subset diagnosis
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
        err, loo = _num(dg.get("error_px", e.get("own_error_px"))), _num(dg.get("loo_error_px"))
        if e.get("dropped", True) or (loo is not None and err is not None and abs(loo - err) <= 1e-9):
            # calibrated without it already: one error says it all
            err_rows = [("its error under the calibration (made without it)", loo if loo is not None else err)]
        else:
            err_rows = [("error under the final calibration", err), ("error when calibrated without it", loo)]
        figures = [(label, v) for label, v in (
            *err_rows,
            ("robust z-score vs the other views", _num(dg.get("z"))),
            ("change of the objective e if added back", _num(e.get("effect_on_e_px"))))]
        views.append({"image": e["image"], "names": list(names), "flagged": is_flagged,
                      "kept": not e.get("dropped", True), "reason": e.get("reason") or dg.get("reason") or "",
                      "figures": [(lab, v) for lab, v in figures if v is not None], "thumbs": thumbs})
    views.sort(key=lambda v: not v["flagged"])  # flagged first (stable: the document's order otherwise)
    errs = [_num(d.get("error_px")) for n, d in diag.items() if not d.get("flagged") and d.get("in_subset")]
    errs = [x for x in errs if x is not None]
    typical = float(np.median(errs)) if errs else None
    for v in views:
        top = v["figures"][0][1] if v["figures"] and "error" in v["figures"][0][0] else None
        v["times_typical"] = top / typical if typical and top is not None else None
    return {"views": views, "n_flagged": sum(v["flagged"] for v in views), "typical_error": typical}
