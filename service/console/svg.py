"""Small inline SVG plots for the console (no script, no external asset):
a time series of one figure, and box plots of one figure per group."""
from __future__ import annotations

import datetime as dt
from html import escape

import numpy as np

W, H, PAD_L, PAD_B, PAD_T, PAD_R = 420, 170, 58, 28, 22, 10


def _ticks(lo: float, hi: float) -> list[float]:
    if not np.isfinite(lo) or not np.isfinite(hi):
        return []
    if hi - lo < 1e-12:
        return [lo]
    return [float(x) for x in np.linspace(lo, hi, 4)]


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def time_series(title: str, times: list[float], values: list[float | None], unit: str = "px",
                marks: list[str] | None = None) -> str:
    """An SVG line plot of ``values`` (None: missing) over ``times`` (Unix s),
    points coloured by ``marks`` ("pass" / "fail" / None)."""
    pts = [(t, v, (marks or [None] * len(times))[i]) for i, (t, v) in enumerate(zip(times, values, strict=True))
           if v is not None]
    out = [f'<svg class="plot" viewBox="0 0 {W} {H}" role="img" aria-label="{escape(title)}" '
           f'data-points="{len(pts)}"><title>{escape(title)}</title>',
           f'<text x="{PAD_L}" y="14" class="pt">{escape(title)} ({escape(unit)})</text>']
    if not pts:
        out.append(f'<text x="{W / 2}" y="{H / 2}" text-anchor="middle">no data</text></svg>')
        return "".join(out)
    ts = np.array([p[0] for p in pts])
    vs = np.array([p[1] for p in pts], dtype=float)
    t0, t1 = float(ts.min()), float(ts.max())
    v0, v1 = float(vs.min()), float(vs.max())
    if v1 - v0 < 1e-9:
        v0, v1 = v0 - 0.5, v1 + 0.5
    pad = 0.08 * (v1 - v0)
    v0, v1 = v0 - pad, v1 + pad

    def x(t: float) -> float:
        return PAD_L + (0.5 if t1 == t0 else (t - t0) / (t1 - t0)) * (W - PAD_L - PAD_R)

    def y(v: float) -> float:
        return H - PAD_B - (v - v0) / (v1 - v0) * (H - PAD_B - PAD_T)

    out.append(f'<line x1="{PAD_L}" y1="{H - PAD_B}" x2="{W - PAD_R}" y2="{H - PAD_B}" class="ax"/>'
               f'<line x1="{PAD_L}" y1="{PAD_T}" x2="{PAD_L}" y2="{H - PAD_B}" class="ax"/>')
    for tv in _ticks(v0 + pad, v1 - pad):
        out.append(f'<text x="{PAD_L - 4}" y="{y(tv) + 4:.1f}" text-anchor="end" class="tk">{_fmt(tv)}</text>')
    for tt in {t0, t1}:
        label = dt.datetime.fromtimestamp(tt, dt.UTC).strftime("%Y-%m-%d %H:%M")
        out.append(f'<text x="{x(tt):.1f}" y="{H - 8}" text-anchor="middle" class="tk">{label}</text>')
    order = np.argsort(ts)
    line = " ".join(f"{x(float(ts[i])):.1f},{y(float(vs[i])):.1f}" for i in order)
    out.append(f'<polyline points="{line}" class="ln"/>')
    for i in order:
        cls = {"pass": "ok", "fail": "bad"}.get(pts[i][2] or "", "na")
        out.append(f'<circle cx="{x(float(ts[i])):.1f}" cy="{y(float(vs[i])):.1f}" r="3.5" class="{cls}">'
                   f'<title>{_fmt(float(vs[i]))} {escape(unit)}</title></circle>')
    out.append("</svg>")
    return "".join(out)


def box_plots(title: str, groups: list[tuple[str, list[float]]], unit: str = "px") -> str:
    """Horizontal box plots (median, quartiles, 1.5 IQR whiskers, outlier
    dots) of one figure per group, one row per group."""
    groups = [(k, [v for v in vals if v is not None and np.isfinite(v)]) for k, vals in groups]
    groups = [(k, v) for k, v in groups if v]
    row = 18
    h = PAD_T + PAD_B + row * max(1, len(groups))
    out = [f'<svg class="plot" viewBox="0 0 {W} {h}" role="img" aria-label="{escape(title)}">'
           f'<title>{escape(title)}</title><text x="{PAD_L}" y="14" class="pt">{escape(title)} ({escape(unit)})</text>']
    if not groups:
        out.append(f'<text x="{W / 2}" y="{h / 2}" text-anchor="middle">no data</text></svg>')
        return "".join(out)
    allv = np.concatenate([np.asarray(v, float) for _, v in groups])
    lo, hi = np.percentile(allv, [0.5, 99.5])
    if hi - lo < 1e-9:
        lo, hi = lo - 0.5, hi + 0.5

    def x(v: float) -> float:
        return PAD_L + (min(max(v, lo), hi) - lo) / (hi - lo) * (W - PAD_L - PAD_R)

    for i, (k, vals) in enumerate(groups):
        a = np.asarray(vals, float)
        q1, med, q3 = np.percentile(a, [25, 50, 75])
        iqr = q3 - q1
        wl, wh = a[a >= q1 - 1.5 * iqr].min(), a[a <= q3 + 1.5 * iqr].max()
        yc = PAD_T + row * i + row / 2
        out.append(f'<text x="{PAD_L - 4}" y="{yc + 4:.1f}" text-anchor="end" class="tk">{escape(k[:10])}</text>'
                   f'<line x1="{x(wl):.1f}" y1="{yc}" x2="{x(wh):.1f}" y2="{yc}" class="ax"/>'
                   f'<rect x="{x(q1):.1f}" y="{yc - 6}" width="{max(1.0, x(q3) - x(q1)):.1f}" height="12" class="bx">'
                   f'<title>{escape(k)}: median {_fmt(med)}, IQR {_fmt(q1)}..{_fmt(q3)} (n={len(a)})</title></rect>'
                   f'<line x1="{x(med):.1f}" y1="{yc - 6}" x2="{x(med):.1f}" y2="{yc + 6}" class="md"/>')
        for v in a[(a < wl) | (a > wh)][:20]:
            out.append(f'<circle cx="{x(float(v)):.1f}" cy="{yc}" r="2.5" class="bad"/>')
    out.append(f'<text x="{PAD_L}" y="{h - 8}" class="tk">{_fmt(lo)}</text>'
               f'<text x="{W - PAD_R}" y="{h - 8}" text-anchor="end" class="tk">{_fmt(hi)}</text></svg>')
    return "".join(out)
