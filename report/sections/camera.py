"""Per camera: key figures, residual plots, uncertainty and pinhole-departure maps, the
per-image table with thumbnails, the quality rows."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from calib.types import CameraSolution, ViewObservation
from report import maps, plots
from report.sections.common import format_value
from report.sections.trust import cross_validation_text, trust_context
from report.solve_checks import solve_checks_context
from report.thumbnails import thumbnail

_OPENCV_NAMES = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y"]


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


def camera_context(icam: int, cdoc: Mapping[str, Any], sol: CameraSolution,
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
    trust = trust_context(qd, cx, imagersize, P, lensmodel, intr, config.get("board"))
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
