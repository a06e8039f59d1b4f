"""Report sections of follow-up jobs (re-runs, stereo error models, self-calibration), as HTML fragments with
every figure an inline PNG (matplotlib Agg):

- re-run: what changed in the config, the parent's and the child's results
  side by side, and mrcal.projection_diff between their models as a map;
- stereo error model: maps F, M, the misalignment field before/after
  compensation, the predicted disparity and range error, and their figures;
- stereo self-calibration: the fit, the angles, the new version.

``standalone_page`` wraps sections into a page for a follow-up job's own
report.
"""
from __future__ import annotations

import html as _html
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from report import plots
from report.maps import ImagerMap
from report.sections.common import format_value, render_section

# projection-diff grid: 40 columns costs ~0.1 s per camera pair
DIFF_GRID_NX = 40
# error maps are decimated to at most this many columns before drawing
MAP_MAX_COLS = 320


# ----------------------------------------------------------------- re-run
def config_changes(before: Mapping[str, Any], after: Mapping[str, Any], prefix: str = "") -> list[dict[str, Any]]:
    """The keys whose value differs, as [{"key": dotted path, "before",
    "after"}] (nested dicts are compared key by key; a missing key is None)."""
    out: list[dict[str, Any]] = []
    for k in sorted(set(before) | set(after)):
        a, b = before.get(k), after.get(k)
        path = f"{prefix}{k}"
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += config_changes(a, b, path + ".")
        elif a != b:
            out.append({"key": path, "before": a, "after": b})
    return out


def projection_diff_map(model_a: Any, model_b: Any, gridn_width: int = DIFF_GRID_NX) -> ImagerMap:
    """mrcal.projection_diff between two models of one camera, px per grid cell.

    Both models must have the same imager size. The implied rotation between
    the two is fitted by mrcal (near the centre, or weighted by the
    projection uncertainty when both models carry optimization inputs).
    Returns an ImagerMap (values (Ny, Nx) px at pixel positions grid_x, grid_y).
    """
    import mrcal

    use_unc = model_a.optimization_inputs() is not None and model_b.optimization_inputs() is not None
    difflen, _, q0, _ = mrcal.projection_diff([model_a, model_b], gridn_width=gridn_width,
                                              use_uncertainties=use_unc)
    return ImagerMap(np.asarray(q0[0, :, 0], float), np.asarray(q0[:, 0, 1], float), np.asarray(difflen, float))


def _cell(v: Any) -> str:
    if isinstance(v, (list, tuple)) and len(v) > 6:
        v = list(v[:6]) + ["..."]
    if isinstance(v, (list, tuple)):
        return _html.escape("[" + ", ".join(format_value(x) if not isinstance(x, str) else x for x in v) + "]")
    return _html.escape(format_value(v))


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], cls: str = "") -> str:
    head = "".join(f"<th>{_html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_cell(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table class='{cls}'><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def rerun_section(parent_id: str, parent_doc: Mapping[str, Any], child_doc: Mapping[str, Any],
                  changes: list[dict[str, Any]], diff_maps: Sequence[ImagerMap | None],
                  corners_source: str | None) -> str:
    """The child report's comparison card: config diff, per camera the two
    results side by side and the projection difference map."""
    parts = [f"<p id='rerun-parent'>Re-run of calibration <a href='/reports/{_html.escape(parent_id)}'>"
             f"{_html.escape(parent_id)}</a>; corners: {_html.escape(corners_source or '-')}.</p>"]
    parts.append("<h3>What changed</h3>")
    if changes:
        parts.append(_table(["config key", "parent", "this run"],
                            [(c["key"], c["before"], c["after"]) for c in changes], "rerun-changes"))
    else:
        parts.append("<p>Nothing: the same config (a reproduction run).</p>")
    pc, cc = parent_doc.get("cameras") or [], child_doc.get("cameras") or []
    for i, (a, b) in enumerate(zip(pc, cc, strict=False)):
        parts.append(f"<h3>Camera {i}: parent vs this run</h3>")
        rows = [("lens model", a.get("lensmodel"), b.get("lensmodel")),
                ("backend", a.get("backend"), b.get("backend")),
                ("RMS (px)", a.get("rms_px"), b.get("rms_px")),
                ("outliers", a.get("outliers"), b.get("outliers")),
                ("images used", len(a.get("images_used") or []), len(b.get("images_used") or []))]
        for j, name in enumerate(("fx", "fy", "cx", "cy")):
            ia, ib = a.get("intrinsics") or [], b.get("intrinsics") or []
            rows.append((name, ia[j] if j < len(ia) else None, ib[j] if j < len(ib) else None))
        qa, qb = a.get("quality") or {}, b.get("quality") or {}
        if qa or qb:
            rows.append(("MPE (px)", qa.get("mpe_px"), qb.get("mpe_px")))
        parts.append(_table(["", "parent", "this run"], rows, "rerun-side-by-side"))
        m = diff_maps[i] if i < len(diff_maps) else None
        if m is not None:
            st = m.stats()
            parts.append(f"<p>mrcal.projection_diff parent -> this run: max {format_value(st.get('max'))} px, "
                         f"p95 {format_value(st.get('p95'))} px, median {format_value(st.get('median'))} px.</p>")
            w = int(round(m.grid_x[-1] + 1))
            h = int(round(m.grid_y[-1] + 1))
            uri = plots.heat_map(m.grid_x, m.grid_y, m.values, (w, h),
                                 f"camera {i}: projection difference", "px")
            parts.append(f"<img class='projection-diff' alt='projection difference camera {i}' src='{uri}'>")
    return render_section("Re-run: what changed", "\n".join(parts))


def rerun_link_section(child_id: str, changes: list[dict[str, Any]], child_doc: Mapping[str, Any]) -> str:
    """The card added to the PARENT's report: a link to a re-run and what it changed."""
    what = ", ".join(f"{c['key']} = {c['after']}" for c in changes) or "the same config"
    rms = [cam.get("rms_px") for cam in child_doc.get("cameras") or []]
    return render_section(f"Re-run {child_id[:8]}", f"<p class='rerun-link'>Re-run <a href='/reports/"
                          f"{_html.escape(child_id)}'>{_html.escape(child_id)}</a> with "
                          f"{_html.escape(what)}: RMS {_html.escape(', '.join(format_value(r) for r in rms))} px.</p>")


# ------------------------------------------------------- stereo error model
def array_map(values: np.ndarray, title: str, label: str, symmetric: bool = False, from_zero: bool = True,
              extent_wh: tuple[int, int] | None = None) -> str:
    """An (H, W) float map (NaN = no data) drawn as an image with a colour
    bar, decimated to at most MAP_MAX_COLS columns; a data URI.
    symmetric: a diverging scale centred on 0 (signed fields);
    from_zero: the scale starts at 0 (else at the 1st percentile);
    extent_wh: the image size in px the map covers (default: its shape)."""
    v = np.asarray(values, dtype=float)
    step = max(1, int(np.ceil(v.shape[1] / MAP_MAX_COLS)))
    v = v[::step, ::step]
    finite = v[np.isfinite(v)]
    w, h = extent_wh or (values.shape[1], values.shape[0])
    fig, ax = plots.new_figure(5.6, 4.3 * h / w + 0.8, (0.6, 1.0, 0.5, 0.3))
    if symmetric:
        lim = float(np.percentile(np.abs(finite), 99)) if finite.size else 1.0
        kw = {"cmap": "RdBu_r", "vmin": -max(lim, 1e-9), "vmax": max(lim, 1e-9)}
    else:
        top = float(np.percentile(finite, 99)) if finite.size else 1.0
        if not finite.size:
            low = 0.0
        elif from_zero and finite.min() >= 0:
            low = 0.0
        else:
            low = float(np.percentile(finite, 1))
        kw = {"cmap": "viridis", "vmin": low, "vmax": max(top, low + 1e-9)}
    im = ax.imshow(v, extent=(0, w, h, 0), interpolation="nearest", **kw)
    fig.colorbar(im, ax=ax, label=label, shrink=0.9, fraction=0.05, pad=0.03)
    ax.set_title(title)
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    return plots.figure_to_data_uri(fig)


_ERROR_MAPS = (
    ("foreshortening_sensitivity", "F: foreshortening sensitivity", "px per unit gradient", False),
    ("misalignment_sensitivity", "M: misalignment sensitivity", "px / px", False),
    ("misalignment_field", "misalignment field (before)", "px", True),
    ("misalignment_field_after", "misalignment field after compensation", "px", True),
    ("predicted_disparity_error_px", "predicted disparity error", "px", False),
    ("predicted_range_error_m", "predicted range error", "m", False),
)


def stereo_errors_section(doc: Mapping[str, Any], maps: Mapping[str, np.ndarray], job_id: str) -> str:
    """The stereo-errors card: headline figures and the six maps."""
    mf = doc.get("misalignment_field") or {}
    after = mf.get("after_compensation") or {}
    sens = doc.get("sensitivity") or {}
    pde = doc.get("predicted_disparity_error_px") or {}
    rig = doc.get("rig") or {}
    rows = [
        ("misalignment field RMS (px)", mf.get("rms_px"), after.get("rms_px")),
        ("misalignment field max |.| (px)", mf.get("max_abs_px"), after.get("max_abs_px")),
        ("predicted disparity error mean (px)", (pde.get("uncorrected") or {}).get("mean"),
         (pde.get("corrected") or {}).get("mean")),
        ("predicted disparity error p95 (px)", (pde.get("uncorrected") or {}).get("p95"),
         (pde.get("corrected") or {}).get("p95")),
    ]
    parts = [f"<p id='stereo-error-model'>Error model job {_html.escape(job_id)}: {rig.get('n_pairs', '?')} scene "
             f"pair(s), rectified f = {format_value(rig.get('focal_px'))} px, "
             f"baseline = {format_value(rig.get('baseline_m'))} m. "
             f"F mean {format_value((sens.get('foreshortening') or {}).get('mean'))}, "
             f"M mean {format_value((sens.get('misalignment') or {}).get('mean'))}.</p>",
             _table(["", "uncorrected", "after compensation / pre-warp"], rows, "stereo-errors")]
    for key, title, label, sym in _ERROR_MAPS:
        if key in maps:
            uri = array_map(maps[key], title, label, sym)
            parts.append(f"<img class='stereo-error-map' data-map='{key}' alt='{_html.escape(title)}' src='{uri}'>")
    return render_section("Stereo error model", "\n".join(parts))


# ------------------------------------------------------- stereo self-calibration
def selfcal_section(doc: Mapping[str, Any], job_id: str, parent_id: str) -> str:
    """The self-calibration card: fit statistics, angles, prediction surface."""
    phi = doc.get("phi_rad") or [0, 0, 0]
    rows = [("correspondences used / available", f"{doc.get('n_used')} / {doc.get('n_available')}"),
            ("strategy", doc.get("strategy")),
            ("phi (mrad) x, y, z", ", ".join(f"{1e3 * float(p):.4f}" for p in phi)),
            ("rotation change (deg)", doc.get("rotation_change_deg")),
            ("chi2 / nu", f"{format_value(doc.get('chi2'))} / {doc.get('nu')}"),
            ("reduced chi2", doc.get("reduced_chi2")), ("p-value C", doc.get("p_value")),
            ("MPE (px)", doc.get("mpe_px")), ("RMSE (px)", doc.get("rmse_px")),
            ("calibrated (C >= alpha and MPE <= target)", doc.get("calibrated"))]
    parts = [f"<p id='selfcal'>Self-calibration job <a href='/reports/{_html.escape(job_id)}'>"
             f"{_html.escape(job_id)}</a> of calibration {_html.escape(parent_id)}: its models are a new "
             "calibration version of the rig (the parent's are kept).</p>",
             _table(["", "value"], rows, "selfcal")]
    surf = np.asarray(doc.get("prediction_surface") or [], dtype=float)
    size = doc.get("rectified_imagersize")
    if surf.ndim == 2 and surf.size and size:
        uri = array_map(surf, "prediction surface (rectified left image)", "px", from_zero=False,
                        extent_wh=(int(size[0]), int(size[1])))
        parts.append(f"<img class='selfcal-surface' alt='prediction surface' src='{uri}'>")
    return render_section("Stereo self-calibration", "\n".join(parts))


def standalone_page(title: str, sections: Sequence[str]) -> str:
    """A minimal self-contained HTML page around rendered sections."""
    return ("<!doctype html><html><head><meta charset='utf-8'><title>" + _html.escape(title) + "</title>"
            "<style>body{font-family:sans-serif;margin:2em;color:#1f2933}.card{border:1px solid #ddd;"
            "padding:1em;margin:1em 0}table{border-collapse:collapse}td,th{border:1px solid #ddd;"
            "padding:2px 6px}img{max-width:100%}</style></head><body><h1>" + _html.escape(title) + "</h1>"
            + "".join(sections) + "</body></html>")
