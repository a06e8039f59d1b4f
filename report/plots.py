"""Figures for the HTML report, rendered with matplotlib's Agg backend and
returned as ``data:image/png;base64,...`` URIs (the report embeds every
picture: factory networks are offline, so nothing may be fetched).

All pixel quantities are in pixels of the full-resolution imager; image
coordinates have x to the right and y down (origin at the top-left pixel
centre), so every imager plot inverts its y axis.
"""
from __future__ import annotations

import base64
import io
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

# matplotlib is imported on the first figure (_load_matplotlib): importing it
# costs ~0.3 s of CPU, which every worker process and API server paid at
# start although most never draw (the report is rendered on its first GET)
matplotlib: Any = None
plt: Any = None


def _load_matplotlib() -> None:
    global matplotlib, plt
    if plt is not None:
        return
    import matplotlib as mpl

    mpl.use("Agg")
    import matplotlib.colors
    import matplotlib.patches
    import matplotlib.pyplot as pyplot
    import matplotlib.ticker  # the submodules the figures use: loaded here, once

    matplotlib, plt = mpl, pyplot

# one palette for the whole report (matches the CSS in templates/report.html)
INK = "#1f2933"
ACCENT = "#1565c0"
BAD = "#c62828"
GOOD = "#2e7d32"
MUTED = "#9aa5b1"

_RC = {
    "font.size": 9,
    "axes.edgecolor": MUTED,
    "axes.labelcolor": INK,
    "axes.titlesize": 10,
    "axes.titleweight": "bold",
    "xtick.color": INK,
    "ytick.color": INK,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "figure.dpi": 100,
}


def new_figure(width_in: float, height_in: float,
            margins_in: tuple[float, float, float, float] = (0.75, 0.15, 0.5, 0.3)) -> tuple[Figure, Any]:
    """A one-axes figure with fixed margins (left, right, bottom, top) in
    inches: matplotlib's automatic layouts cost more than the drawing."""
    _load_matplotlib()
    from matplotlib.figure import Figure

    with plt.rc_context(_RC):
        fig = Figure(figsize=(width_in, height_in))
        l, r, b, t = margins_in
        fig.subplots_adjust(left=l / width_in, right=1 - r / width_in, bottom=b / height_in, top=1 - t / height_in)
        ax = fig.add_subplot()
    return fig, ax


def figure_to_data_uri(fig: Figure, dpi: int = 110) -> str:
    """Render a figure to a PNG data URI (str, ``data:image/png;base64,...``)."""
    buf = io.BytesIO()
    with plt.rc_context(_RC):
        # zlib level 1: ~40 % faster encoding for ~10 % larger PNGs
        fig.savefig(buf, format="png", dpi=dpi, pil_kwargs={"compress_level": 1})
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def nice_scale(target: float) -> float:
    """The largest of 1, 2, 5 x 10^k not above ``target`` (>= 1e-3)."""
    if not (target > 0 and math.isfinite(target)):
        return 1.0
    k = math.floor(math.log10(target))
    for m in (5, 2, 1):
        if m * 10**k <= target:
            return float(max(m * 10**k, 1e-3))
    return float(10**k)


def _imager_axes(ax: Any, imagersize: tuple[int, int]) -> None:
    w, h = imagersize
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    # few ticks: creating tick artists is most of a small figure's cost
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(5))
    ax.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(4))
    ax.add_patch(matplotlib.patches.Rectangle((0, 0), w, h, fill=False, ec=MUTED, lw=0.8))


# (points (K, 2) px, label, colour, line style): closed outlines drawn on a map
Outline = tuple[np.ndarray, str, str, str]


def draw_outlines(ax: Any, outlines: Sequence[Outline] | None) -> None:
    """Draw each outline (the ROI, the valid-intrinsics region) with a legend."""
    drawn = False
    for pts, label, colour, style in outlines or []:
        p = np.asarray(pts, dtype=float).reshape(-1, 2)
        if len(p) < 3 or not np.all(np.isfinite(p)):
            continue
        ax.plot(np.r_[p[:, 0], p[:1, 0]], np.r_[p[:, 1], p[:1, 1]], color=colour, ls=style, lw=1.6, label=label)
        drawn = True
    if drawn:
        ax.legend(frameon=True, loc="lower right", fontsize=7, framealpha=0.85)


def residual_histogram(inlier_residuals: np.ndarray, outlier_residuals: np.ndarray) -> str:
    """Histogram of per-corner reprojection error magnitudes.

    inlier_residuals, outlier_residuals: (N, 2) / (M, 2) residuals in px
    (observed - projected); NaN rows are ignored.
    """
    fig, ax = new_figure(5.6, 3.4)
    inl = np.linalg.norm(inlier_residuals, axis=1)
    inl = inl[np.isfinite(inl)]
    out = np.linalg.norm(outlier_residuals, axis=1) if len(outlier_residuals) else np.zeros(0)
    out = out[np.isfinite(out)]
    # the range follows the inliers; outliers beyond it pile up in the last bin
    hi = 1.5 * float(np.percentile(inl, 99.5)) if len(inl) else (float(out.max()) if len(out) else 1.0)
    bins = np.linspace(0.0, max(hi, 1e-6), 40)
    ax.hist(np.clip(inl, 0, hi), bins=bins, color=ACCENT, alpha=0.85, label=f"inliers ({len(inl)})")
    if len(out):
        ax.hist(np.clip(out, 0, hi), bins=bins, color=BAD, alpha=0.85, label=f"outliers ({len(out)})")
    if len(inl):
        rms = float(np.sqrt(np.mean(inl**2)))
        ax.axvline(rms, color=INK, lw=1, ls="--", label=f"RMS {rms:.3f} px")
    ax.set_xlabel("|residual| (px)  (last bin holds everything beyond)")
    ax.set_ylabel("corners")
    ax.set_title("Reprojection error per corner")
    ax.legend(frameon=False)
    return figure_to_data_uri(fig)


def residual_histogram_1d(values: np.ndarray, title: str, xlabel: str) -> str:
    """Histogram of signed scalar errors (px), e.g. epipolar row differences."""
    fig, ax = new_figure(5.2, 2.8, (0.75, 0.15, 0.5, 0.5))
    v = values[np.isfinite(values)]
    lim = 1.5 * float(np.percentile(np.abs(v), 99.5)) if v.size else 1.0
    ax.hist(np.clip(v, -lim, lim), bins=41, range=(-lim, lim), color=ACCENT, alpha=0.85)
    if v.size:
        ax.axvline(0, color=INK, lw=0.8)
        ax.set_title(f"{title}\n(RMS {np.sqrt(np.mean(v ** 2)):.3f} px, {v.size} points)")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("count")
    return figure_to_data_uri(fig)


def residual_vector_field(
    points: np.ndarray,
    residuals: np.ndarray,
    outliers: np.ndarray,
    imagersize: tuple[int, int],
) -> tuple[str, float]:
    """Residual vectors at every observed corner over the imager.

    points: (N, 2) observed corners, px; residuals: (N, 2) observed - projected,
    px; outliers: (N,) bool. Returns (data URI, arrow scale factor used).
    """
    w, h = imagersize
    fig, ax = new_figure(5.6, 5.0 * h / w + 0.8, (0.7, 0.25, 0.5, 0.3))
    _imager_axes(ax, imagersize)
    mag = np.linalg.norm(residuals, axis=1)
    ok = np.isfinite(mag)
    p95 = float(np.percentile(mag[ok & ~outliers], 95)) if np.any(ok & ~outliers) else 1.0
    # arrows of the 95th-percentile error drawn ~4 % of the imager width long
    scale = nice_scale(0.04 * w / max(p95, 1e-9))
    inl = ok & ~outliers
    ax.scatter(points[inl, 0], points[inl, 1], s=2, color=MUTED, lw=0)
    ax.quiver(points[inl, 0], points[inl, 1], residuals[inl, 0] * scale, residuals[inl, 1] * scale,
              angles="xy", scale_units="xy", scale=1, color=ACCENT, width=0.0025, headwidth=3)
    bad = ok & outliers
    if np.any(bad):
        ax.scatter(points[bad, 0], points[bad, 1], s=14, marker="x", color=BAD, lw=1,
                   label=f"outliers ({int(bad.sum())})")
        ax.legend(frameon=False, loc="lower right", fontsize=8)
    ax.set_title(f"Residual vectors, x{scale:g}")
    return figure_to_data_uri(fig), scale


def per_image_rms_bars(names: Sequence[str], rms: Sequence[float | None], overall: float) -> str:
    """Bar chart of per-image RMS (px); None (rejected image) shown as a gap."""
    n = len(names)
    fig, ax = new_figure(5.6, 3.4, (0.75, 0.15, 0.95, 0.3))
    vals = np.array([np.nan if v is None else v for v in rms], dtype=float)
    finite = np.isfinite(vals)
    colors = [BAD if (v > 2 * overall) else ACCENT for v in np.nan_to_num(vals)]
    ax.bar(np.arange(n)[finite], vals[finite], color=np.array(colors)[finite] if n else None)
    for i in np.flatnonzero(~finite):
        ax.text(i, 0, "x", ha="center", va="bottom", color=BAD, fontsize=8)
    ax.axhline(overall, color=INK, lw=1, ls="--", label=f"overall {overall:.3f} px")
    ax.set_xticks(np.arange(n))
    ax.set_xticklabels(names, rotation=60, ha="right", fontsize=7 if n <= 30 else 5)
    ax.set_ylabel("RMS (px)")
    ax.set_title("Per-image RMS (red: > 2x overall, x: not used)")
    ax.legend(frameon=False, loc="upper right")
    return figure_to_data_uri(fig)


def heat_map(
    grid_x: np.ndarray,
    grid_y: np.ndarray,
    values: np.ndarray,
    imagersize: tuple[int, int],
    title: str,
    colorbar_label: str,
    vmax: float | None = None,
    points: np.ndarray | None = None,
    log: bool = False,
    mark: tuple[float, float, str] | None = None,
    width_in: float = 5.6,
    dpi: int = 110,
    outlines: Sequence[Outline] | None = None,
) -> str:
    """Filled-contour map of a scalar over the imager, with labelled iso-curves.

    grid_x, grid_y: (Nx,), (Ny,) px sample positions; values: (Ny, Nx).
    vmax: top of the colour scale (values above are drawn in the top colour).
    points: optional (N, 2) px observed corners drawn on top (coverage).
    log: geometric colour levels (for quantities spanning decades, such as
    the projection uncertainty from the well-covered centre to the corners).
    mark: optional (x px, y px, label): a point marked with a star and its
    label (e.g. the MPE at the prediction surface's maximum).
    width_in, dpi: figure size (inches) and resolution of the PNG.
    outlines: closed outlines drawn on top (``draw_outlines``).
    """
    w, h = imagersize
    fig, ax = new_figure(width_in, (width_in - 1.3) * h / w + 0.8, (0.7, 0.7, 0.5, 0.3))
    _imager_axes(ax, imagersize)
    v = np.asarray(values, dtype=float)
    finite = v[np.isfinite(v)]
    if vmax is None:
        vmax = float(np.percentile(finite, 98)) if finite.size else 1.0
    vmax = max(vmax, 1e-9)
    if log and finite.size and finite.min() > 0:
        vmin = max(float(finite.min()), vmax * 1e-3)
        levels = np.geomspace(vmin, vmax, 13)
        norm = matplotlib.colors.LogNorm(vmin, vmax)
        vals = np.clip(v, vmin, vmax)
    else:
        levels = np.linspace(0.0, vmax, 13)
        norm = None
        vals = np.clip(v, 0, vmax)
    cs = ax.contourf(grid_x, grid_y, vals, levels=levels, cmap="viridis", norm=norm, extend="max")
    iso = ax.contour(grid_x, grid_y, v, levels=levels[2::2], colors="white", linewidths=0.6)
    ax.clabel(iso, fmt="%.2g", fontsize=7)
    if points is not None and len(points):
        ax.scatter(points[:, 0], points[:, 1], s=1.5, color="#ff7043", lw=0, alpha=0.6)
    if mark is not None:
        mx, my, label = mark
        ax.plot([mx], [my], marker="*", ms=13, color=BAD, mec="white", mew=0.8, clip_on=False, zorder=5)
        if label:
            ax.annotate(label, (mx, my), xytext=(0.5 * w, 0.5 * h), textcoords="data", ha="center", va="center",
                        fontsize=8, fontweight="bold", color=INK, zorder=6,
                        bbox=dict(boxstyle="round,pad=0.25", fc="white", ec=BAD, lw=0.8, alpha=0.9),
                        arrowprops=dict(arrowstyle="->", color=BAD, lw=1))
    draw_outlines(ax, outlines)
    fig.colorbar(cs, ax=ax, label=colorbar_label, shrink=0.9, format="%.2g", ticks=levels[::2], fraction=0.05, pad=0.03)
    ax.set_title(title)
    return figure_to_data_uri(fig, dpi)


def coverage_map(counts: np.ndarray, hull_px: np.ndarray | None, imagersize: tuple[int, int],
                 fraction: float | None, width_in: float = 4.4, dpi: int = 90,
                 outlines: Sequence[Outline] | None = None, in_roi: np.ndarray | None = None) -> str:
    """Observed corners per cell of a grid over the imager (darker: more),
    cells without any corner hatched red, the convex hull of all corners
    outlined.

    counts: (ny, nx) corners per cell, row 0 = top of the image.
    hull_px: (K, 2) hull vertices, px (None / fewer than 3: not drawn).
    fraction: covered cells / cells in the ROI (0..1), shown in the title.
    outlines: drawn on top (``draw_outlines``); in_roi: (ny, nx) bool, the
    cells the fraction counts (empty cells outside it are not hatched).
    """
    w, h = imagersize
    c = np.asarray(counts, dtype=float)
    fig, ax = new_figure(width_in, (width_in - 1.3) * h / w + 0.8, (0.7, 0.7, 0.5, 0.3))
    _imager_axes(ax, imagersize)
    vmax = max(float(np.percentile(c[c > 0], 95)) if (c > 0).any() else 1.0, 1.0)
    im = ax.imshow(np.where(c > 0, c, np.nan), extent=(0, w, h, 0), cmap="Blues", vmin=0, vmax=vmax,
                   interpolation="nearest", aspect="equal")
    ny, nx = c.shape
    empty = (c == 0) if in_roi is None or np.shape(in_roi) != c.shape else (c == 0) & np.asarray(in_roi, bool)
    for iy, ix in zip(*np.nonzero(empty), strict=False):
        ax.add_patch(matplotlib.patches.Rectangle((ix * w / nx, iy * h / ny), w / nx, h / ny, fc=BAD,
                                                  alpha=0.18, ec=BAD, lw=0.3, hatch="//"))
    lines: list[Outline] = []
    if hull_px is not None and len(hull_px) >= 3:
        lines.append((np.asarray(hull_px, dtype=float), "outline of all corners", "#ff7043", "-"))
    draw_outlines(ax, lines + list(outlines or []))
    fig.colorbar(im, ax=ax, label="corners per cell", shrink=0.9, fraction=0.05, pad=0.03,
                 ticks=matplotlib.ticker.MaxNLocator(4))
    frac = "" if fraction is None else f": {100 * fraction:.0f} % of cells"
    ax.set_title(f"Coverage{frac}")
    return figure_to_data_uri(fig, dpi)


def next_view_map(imagersize: tuple[int, int], best_cell: tuple[int, int] | None,
                  cell_mpe: dict[tuple[int, int], float], board_quad_px: np.ndarray | None,
                  current_mpe: float | None, width_in: float = 4.0, dpi: int = 90) -> str:
    """The imager split into 3 x 3 regions, the recommended one highlighted,
    each region labelled with the best predicted MPE (px) of a view there,
    and the recommended board drawn where it would appear in the image.

    best_cell: (ix, iy) of the recommended region (0..2, iy = 0 the top row).
    cell_mpe: (ix, iy) -> predicted MPE (px) of the best view in that region.
    board_quad_px: (4, 2) the board's outer corners in the image, px, in order
    around the board (None: not drawn). current_mpe: MPE now (px), in the title.
    """
    w, h = imagersize
    fig, ax = new_figure(width_in, (width_in - 0.4) * h / w + 0.5, (0.2, 0.2, 0.2, 0.3))
    ax.set_xlim(-0.01 * w, 1.01 * w)
    ax.set_ylim(1.01 * h, -0.01 * h)
    ax.set_aspect("equal")
    ax.set_axis_off()
    imager = matplotlib.patches.Rectangle((0, 0), w, h, fill=True, fc="#f5f7fa", ec=INK, lw=1.5)
    ax.add_patch(imager)
    for k in (1, 2):
        ax.plot([k * w / 3] * 2, [0, h], color=MUTED, lw=0.6, ls=":")
        ax.plot([0, w], [k * h / 3] * 2, color=MUTED, lw=0.6, ls=":")
    if best_cell is not None:
        ix, iy = best_cell
        ax.add_patch(matplotlib.patches.Rectangle((ix * w / 3, iy * h / 3), w / 3, h / 3, fc=GOOD, alpha=0.25,
                                                  ec=GOOD, lw=2))
    if board_quad_px is not None and len(board_quad_px) == 4 and np.all(np.isfinite(board_quad_px)):
        bq = np.asarray(board_quad_px, dtype=float)
        for poly in ax.fill(bq[:, 0], bq[:, 1], fc="none", ec=ACCENT, lw=1.8, hatch="...", alpha=0.8):
            poly.set_clip_path(imager)  # the part of the board outside the image is not seen
        ax.plot(bq[:1, 0], bq[:1, 1], "o", color="#ff8c00", ms=4)
    for (ix, iy), m in cell_mpe.items():
        best = best_cell is not None and (ix, iy) == tuple(best_cell)
        ax.text((ix + 0.5) * w / 3, (iy + 0.5) * h / 3, f"{m:.3g} px", ha="center", va="center",
                fontsize=11 if best else 9, color=GOOD if best else INK, fontweight="bold" if best else "normal",
                bbox=dict(boxstyle="round,pad=0.2", fc="white", ec=GOOD if best else "none", alpha=0.9))
    now = "" if current_mpe is None else f" (now {current_mpe:.3g} px)"
    ax.set_title(f"Next view: MPE after it{now}")
    return figure_to_data_uri(fig, dpi)


def corner_coverage(points_per_view: Sequence[np.ndarray], imagersize: tuple[int, int]) -> str:
    """Every observed corner over the imager, one colour per view, each
    view's corner hull outlined: where the board has been (and where not).

    points_per_view: per view (N_i, 2) px observed corners (NaN-free).
    """
    w, h = imagersize
    fig, ax = new_figure(5.6, 5.0 * h / w + 0.8, (0.7, 0.25, 0.5, 0.3))
    _imager_axes(ax, imagersize)
    cmap = matplotlib.colormaps["tab20"]
    for i, p in enumerate(points_per_view):
        if len(p) < 3:
            continue
        c = cmap(i % 20)
        ax.scatter(p[:, 0], p[:, 1], s=3, color=c, lw=0)
        hull = _hull(p)
        ax.fill(hull[:, 0], hull[:, 1], color=c, alpha=0.08, lw=0)
        ax.plot(np.r_[hull[:, 0], hull[:1, 0]], np.r_[hull[:, 1], hull[:1, 1]], color=c, lw=0.8)
    ax.set_title(f"Board coverage ({len(points_per_view)} views)")
    return figure_to_data_uri(fig)


def _hull(p: np.ndarray) -> np.ndarray:
    """Convex hull (M, 2) of points (N, 2), counter-clockwise (monotone chain)."""
    pts = sorted(set(map(tuple, np.round(p, 3))))
    if len(pts) < 3:
        return np.array(pts)

    def half(seq):
        out: list = []
        for q in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.array(lower[:-1] + upper[:-1])


def subset_trace(trace: Any) -> str | None:
    """Best objective e vs evaluations of the subset search.

    trace: a list of best-e values (one per evaluation), of (evaluation, e)
    pairs, or of dicts with "evaluations"/"evaluation"/"n" and "e"/"best_e"
    keys; anything else returns None.
    """
    xs, ys = _trace_xy(trace)
    if xs is None or len(xs) == 0:
        return None
    fig, ax = new_figure(5.2, 2.8)
    ax.step(xs, ys, where="post", color=ACCENT)
    ax.scatter(xs[-1:], ys[-1:], color=GOOD, zorder=3, label=f"final best {ys[-1]:.4g} px")
    if np.all(ys > 0) and ys.max() / max(ys.min(), 1e-12) > 20:
        ax.set_yscale("log")
    ax.set_xlabel("evaluations")
    ax.set_ylabel("best e (px)")
    ax.set_title("Subset search: best objective so far")
    ax.legend(frameon=False)
    return figure_to_data_uri(fig)


def _trace_xy(trace: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
    if trace is None:
        return None, None
    if isinstance(trace, dict):
        for kx, ky in (("evaluations", "best_e"), ("evaluations", "e"), ("n", "e")):
            if kx in trace and ky in trace:
                return np.asarray(trace[kx], float), np.asarray(trace[ky], float)
        return None, None
    items = list(trace)
    if not items:
        return None, None
    first = items[0]
    try:
        if isinstance(first, dict):
            kx = next((k for k in ("evaluations", "evaluation", "n", "i") if k in first), None)
            ky = next((k for k in ("best_e", "e", "best") if k in first), None)
            if ky is None:
                return None, None
            ys = np.array([float(d[ky]) for d in items])
            xs = np.array([float(d[kx]) for d in items]) if kx else np.arange(1, len(ys) + 1, dtype=float)
            return xs, ys
        if np.ndim(first) == 1 and len(first) >= 2:
            arr = np.asarray(items, dtype=float)
            return arr[:, 0], arr[:, 1]
        ys = np.asarray(items, dtype=float)
        return np.arange(1, len(ys) + 1, dtype=float), np.minimum.accumulate(ys)
    except (TypeError, ValueError, KeyError):
        return None, None


def bars(labels: Sequence[str], values: Sequence[float], title: str, ylabel: str,
         colors: Sequence[str] | None = None) -> str:
    """A small labelled bar chart (e.g. e(all) vs e(chosen))."""
    fig, ax = new_figure(3.4, 2.6, (0.75, 0.1, 0.35, 0.3))
    x = np.arange(len(labels))
    ax.bar(x, values, color=list(colors) if colors else ACCENT, width=0.55)
    for xi, v in zip(x, values, strict=False):
        ax.text(xi, v, f"{v:.4g}", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x)
    ax.set_xticklabels(labels)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.margins(y=0.15)
    return figure_to_data_uri(fig)


def rig_top_view(t_cam1_in_cam0: np.ndarray, r_cam1_cam0: np.ndarray) -> str:
    """Top view (x-z plane of camera 0) of a stereo rig.

    t_cam1_in_cam0: (3,) position of camera 1's centre in camera-0
    coordinates, metres; r_cam1_cam0: (3, 3) rotation taking camera-1 vectors
    to camera-0 vectors. Each camera is drawn with its optical axis.
    """
    fig, ax = new_figure(4.4, 3.0, (0.7, 0.15, 0.5, 0.3))
    t_cam1_in_cam0 = np.asarray(t_cam1_in_cam0, dtype=float) * 1000.0  # drawn in mm
    base = float(np.linalg.norm(t_cam1_in_cam0)) or 1.0
    axis_len = 0.6 * base
    for c, R, name, col in ((np.zeros(3), np.eye(3), "cam0", ACCENT),
                            (t_cam1_in_cam0, r_cam1_cam0, "cam1", GOOD)):
        z = R @ np.array([0.0, 0.0, 1.0])
        x = R @ np.array([1.0, 0.0, 0.0])
        ax.plot([c[0]], [c[2]], "o", color=col)
        ax.annotate("", xy=(c[0] + axis_len * z[0], c[2] + axis_len * z[2]), xytext=(c[0], c[2]),
                    arrowprops=dict(arrowstyle="->", color=col))
        ax.plot([c[0] - 0.15 * base * x[0], c[0] + 0.15 * base * x[0]],
                [c[2] - 0.15 * base * x[2], c[2] + 0.15 * base * x[2]], color=col, lw=3)
        ax.text(c[0], c[2] - 0.12 * base, name, ha="center", va="top", color=col)
    ax.plot([0, t_cam1_in_cam0[0]], [0, t_cam1_in_cam0[2]], color=MUTED, ls=":")
    # annotate() arrows do not take part in autoscaling: set the view explicitly
    xs = [0.0, float(t_cam1_in_cam0[0])]
    zs = [0.0, float(t_cam1_in_cam0[2])]
    pad = 0.35 * base
    ax.set_xlim(min(xs) - pad, max(xs) + pad)
    ax.set_ylim(min(zs) - pad, max(zs) + axis_len + 0.15 * base)
    ax.set_aspect("equal")
    ax.set_xlabel("x in cam0 (mm)")
    ax.set_ylabel("z in cam0 (mm)")
    ax.set_title(f"Top view, baseline {base:.1f} mm")
    return figure_to_data_uri(fig)
