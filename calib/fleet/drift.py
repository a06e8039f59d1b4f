"""Drift between two calibrations of one camera (or rig).

For each camera: the projection difference of ``mrcal.projection_diff``
(:func:`projection_difference`: the same computation with a converging
solver for the implied transform) of the two models on a grid over the
imager (the implied rotation/translation between them fitted with the
models' uncertainties, as mrcal recommends), evaluated at the working
distance, and the two models' projection uncertainties at the same grid
points (``mrcal.projection_uncertainty``, worst-direction 1-sigma px). The
comparison mrcal's documentation recommends: a difference is real only
where it is larger than the two calibrations' combined uncertainty
``sqrt(sigma_0^2 + sigma_1^2)``. ``significant`` is true when the median,
over the region of interest, of ``difference / combined uncertainty``
exceeds ``SIGNIFICANCE_RATIO`` = 2 (the typical difference is beyond two
combined standard deviations, about the 95 % level of a Gaussian). On the
opencv_samples_stereo_9x6 left camera (no subset search), 13 views vs 7
of them gives a ratio of 1.06 and the right camera under the same serial
3.5 (2.1 from the 7-view version), at the 0.31 m board distance; with
mrcal's own implied-transform solver, which stops short of the minimum
(:func:`implied_Rt10`), these were 1.4, 7.6 and 5.6.

Region of interest: the calibration's ``config.roi`` (calib.roi); a whole
image ROI (the default) is taken as the imager's inscribed disc, radius
min(W, H) / 2: the corners hold no board observation in most calibrations
and their extrapolated difference says nothing about the module.
For rigs also the change of the extrinsics between the two versions:
baseline (mm) and relative rotation (deg).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

SIGNIFICANCE_RATIO = 2.0
# grid points across the imager (mrcal's default is 60): 16 x 12 points resolve
# the difference map and the median / p95 over the ROI well past the 2x
# significance decision; the cost is in the uncertainty evaluations (a fixed
# cost per model), not in the points
GRID_WIDTH = 16
# mrcal.implied_Rt10__from_unprojections' robust cost: huber with this scale
# on the weighted squared angle (rad^2)
_F_SCALE = (5.0 * np.pi / 180.0) ** 2


@dataclass
class CameraDrift:
    """Figures in px; ``difference`` / ``uncertainty`` (gh, gw) grids at
    ``grid_px`` (gh, gw, 2) pixel positions of the first model."""

    median_px: float
    p95_px: float
    max_px: float
    uncertainty_median_px: float | None
    ratio_median: float | None
    significant: bool
    distance_m: float | None
    difference: np.ndarray
    uncertainty: np.ndarray | None
    grid_px: np.ndarray
    roi: np.ndarray
    region: dict[str, Any] | None = None

    def document(self) -> dict[str, Any]:
        return {"median_px": self.median_px, "p95_px": self.p95_px, "max_px": self.max_px,
                "combined_uncertainty_median_px": self.uncertainty_median_px, "ratio_median": self.ratio_median,
                "significance_ratio": SIGNIFICANCE_RATIO, "significant": self.significant,
                "distance_m": self.distance_m, "roi": self.region,
                "grid_points_in_roi": int(self.roi.sum())}


def inscribed_disc(imagersize: tuple[int, int]) -> dict[str, Any]:
    """The ROI used when a calibration names none: the imager's inscribed
    disc (radius min(W, H) / 2, as a calib.roi circle of the half-diagonal)."""
    w, h = imagersize
    return {"kind": "circle", "radius_frac": min(1.0, min(w, h) / float(np.hypot(w, h)))}


def _uncertainty(model: Any, points: np.ndarray, at_infinity: bool) -> np.ndarray | None:
    import mrcal

    if model.optimization_inputs() is None:
        return None
    try:
        return mrcal.projection_uncertainty(points, model=model, atinfinity=at_infinity,
                                            what="worstdirection-stdev")
    except Exception:  # noqa: BLE001 - a model whose uncertainty cannot be computed: compare without it
        return None


def implied_Rt10(p0: np.ndarray, v1: np.ndarray, weights: np.ndarray | None, at_infinity: bool) -> np.ndarray:
    """The transform (Rt, (4, 3)) from camera 0 to camera 1 that best maps
    points ``p0`` (N, 3; camera 0, at the working distance, or unit vectors at
    infinity) onto the unit observation directions ``v1`` (N, 3) of camera 1:
    the cost of mrcal.implied_Rt10__from_unprojections (weighted squared
    angles, huber loss of scale 5 deg^2; a rotation only at infinity)
    minimised from the identity (deterministic) by scipy's trust-region
    least squares with an analytic, vectorised Jacobian, at most 200
    evaluations (~40 ms). mrcal's own solver (dogbox from a random start,
    gradient test disabled, numpysane per evaluation) runs to its
    600-evaluation limit, was ~90 % of a drift's CPU time (~0.4 s), and stops
    at a higher cost: on the opencv_samples_stereo_9x6 pairs at the 0.31 m
    board distance this fit's cost is ~3.5x lower (rotation and translation
    nearly trade off at that distance, so both solvers creep), which leaves
    less of the difference unexplained; see the module docstring for the
    figures."""
    import mrcal
    import scipy.optimize

    p0 = p0.reshape(-1, 3)
    v1 = v1.reshape(-1, 3)
    w = np.ones(len(p0)) if weights is None else np.array(weights, float).ravel()
    keep = np.isfinite(w) & np.isfinite(p0).all(axis=1) & np.isfinite(v1).all(axis=1) & (w != 0)
    p0, v1, w = p0[keep], v1[keep], w[keep]
    if len(p0) < 3:
        raise ValueError("too few grid points where both calibrations project")

    def rotation(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rp0, drp0_dr, _ = mrcal.rotate_point_r(r, p0, get_gradients=True)
        inner = np.einsum("ni,ni->n", rp0, v1)
        return 2.0 * (1.0 - inner) * w, -2.0 * np.einsum("ni,nij->nj", v1, drp0_dr) * w[:, None]

    def motion(rt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q, dq_drt, _ = mrcal.transform_point_rt(rt, p0, get_gradients=True)
        mag = np.linalg.norm(q, axis=1)
        inner = np.einsum("ni,ni->n", q, v1)
        dmag = np.einsum("ni,nij->nj", q, dq_drt) / mag[:, None]
        dinner = np.einsum("ni,nij->nj", v1, dq_drt)
        jac = 2.0 * (inner[:, None] * dmag - mag[:, None] * dinner) / (mag * mag)[:, None] * w[:, None]
        return 2.0 * (1.0 - inner / mag) * w, jac

    residual_jacobian = rotation if at_infinity else motion
    x0 = np.zeros(3 if at_infinity else 6)

    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def evaluate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = x.tobytes()
        if k not in cache:
            cache.clear()
            cache[k] = residual_jacobian(x)
        return cache[k]

    res = scipy.optimize.least_squares(lambda x: evaluate(x)[0], x0, jac=lambda x: evaluate(x)[1], method="trf",
                                       loss="huber", f_scale=_F_SCALE, x_scale="jac", ftol=1e-12, xtol=1e-12,
                                       gtol=1e-12, max_nfev=200)
    if at_infinity:
        rt = np.zeros((4, 3))
        rt[:3, :] = mrcal.R_from_r(res.x)
        return rt
    return np.asarray(mrcal.Rt_from_rt(res.x))


def projection_difference(model0: Any, model1: Any, grid_width: int, distance_m: float | None,
                          use_uncertainties: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """mrcal.projection_diff of two models (its defaults: the whole imager,
    the implied transform weighted by 1 / (sigma_0 sigma_1)^2, or without
    uncertainties the central disc of radius min(W, H) / 6), with
    :func:`implied_Rt10` as the solver. Returns (difflen (gh, gw) px,
    q0 (gh, gw, 2) px, Rt10 (4, 3), sigma_0 (gh, gw) px of model0 at the
    grid points or None), sigma_0 being what the significance test needs."""
    import mrcal

    w, h = (int(x) for x in model0.imagersize())
    at_inf = distance_m is None
    dist = 1.0 if distance_m is None else float(distance_m)
    v, q0 = mrcal.sample_imager_unproject(grid_width, None, w, h, [model0.intrinsics()[0], model1.intrinsics()[0]],
                                          [model0.intrinsics()[1], model1.intrinsics()[1]], normalize=True)
    sigma = None
    if use_uncertainties:
        s0, s1 = _uncertainty(model0, v[0] * dist, at_inf), _uncertainty(model1, v[1] * dist, at_inf)
        if s0 is not None and s1 is not None:
            sigma = (s0, s1)
    p0 = v[0] * dist
    if sigma is not None:
        with np.errstate(all="ignore"):
            weights = (1.0 / (sigma[0] * sigma[1])) ** 2
        rt10 = implied_Rt10(p0, v[1], weights, at_inf)
    else:
        inside = np.hypot(q0[..., 0] - (w - 1) / 2.0, q0[..., 1] - (h - 1) / 2.0) < min(w, h) / 6.0
        rt10 = implied_Rt10(p0[inside], v[1][inside], None, at_inf)
    q1 = mrcal.project(mrcal.transform_point_Rt(rt10, p0), *model1.intrinsics())
    return np.linalg.norm(q1 - q0, axis=-1), q0, rt10, (sigma[0] if sigma is not None else None)


def camera_drift(model0: Any, model1: Any, distance_m: float | None, grid_width: int = GRID_WIDTH,
                 roi: Any = None) -> CameraDrift:
    """Drift of one camera from ``model0`` to ``model1`` (mrcal.cameramodel
    of the same imager size) at ``distance_m`` (None: at infinity), over
    ``roi`` (a calib.roi region; None or the whole image: the inscribed disc,
    the image corners being where neither calibration has data)."""
    import mrcal

    from calib.roi import roi_dict, roi_mask

    w, h = (int(x) for x in model0.imagersize())
    if tuple(int(x) for x in model1.imagersize()) != (w, h):
        raise ValueError(f"the two calibrations have different imager sizes: {model0.imagersize()} vs "
                         f"{model1.imagersize()}")
    both = model0.optimization_inputs() is not None and model1.optimization_inputs() is not None
    difflen, q0, rt10, sigma0 = projection_difference(model0, model1, grid_width, distance_m, both)
    region = roi_dict(roi) if roi is not None else {"kind": "full"}
    if region.get("kind", "full") == "full":
        region = inscribed_disc((w, h))
    inside = roi_mask(region, (w, h), q0) & np.isfinite(difflen)
    roi_grid = inside
    roi = roi_grid
    d = difflen[roi]
    v0 = mrcal.unproject(q0, *model0.intrinsics(), normalize=True)
    if distance_m is not None:
        v0 = v0 * distance_m
        v1 = mrcal.transform_point_Rt(rt10, v0)
    else:
        v1 = mrcal.rotate_point_R(rt10[:3, :], v0)
    # model0's uncertainty at v0 was evaluated for the fit; model1's at the points it maps them to
    s0 = sigma0[roi] if sigma0 is not None else None
    s1 = _uncertainty(model1, v1[roi], distance_m is None) if s0 is not None else None
    unc = None
    unc_med = ratio = None
    significant = False
    if s0 is not None and s1 is not None and d.size:
        u = np.sqrt(s0 ** 2 + s1 ** 2)
        unc = np.full(difflen.shape, np.nan)
        unc[roi] = u
        unc_med = float(np.median(u))
        ratio = float(np.median(d / np.maximum(u, 1e-9)))
        significant = ratio > SIGNIFICANCE_RATIO
    return CameraDrift(median_px=float(np.median(d)) if d.size else float("nan"),
                       p95_px=float(np.percentile(d, 95)) if d.size else float("nan"),
                       max_px=float(np.max(d)) if d.size else float("nan"),
                       uncertainty_median_px=unc_med, ratio_median=ratio, significant=significant,
                       distance_m=distance_m, difference=difflen, uncertainty=unc, grid_px=q0, roi=roi,
                       region=region)


def rig_change(rt_a: list[float] | None, rt_b: list[float] | None) -> dict[str, float] | None:
    """Change of a rig's extrinsics (rt_cam1_cam0: r rad, t m) from a to b:
    baseline change (mm, |t_b| - |t_a|), translation change (mm, |t_b - t_a|)
    and relative rotation (deg, angle of R_a^T R_b)."""
    import mrcal

    if rt_a is None or rt_b is None or len(rt_a) != 6 or len(rt_b) != 6:
        return None
    a, b = np.asarray(rt_a, float), np.asarray(rt_b, float)
    ra, rb = mrcal.R_from_r(a[:3]), mrcal.R_from_r(b[:3])
    rel = mrcal.r_from_R(ra.T @ rb)
    return {"baseline_change_mm": float((np.linalg.norm(b[3:]) - np.linalg.norm(a[3:])) * 1000.0),
            "translation_change_mm": float(np.linalg.norm(b[3:] - a[3:]) * 1000.0),
            "rotation_change_deg": float(np.degrees(np.linalg.norm(rel)))}


def difference_map_png(drift: CameraDrift, scale_px: float | None = None, width: int = 480) -> bytes:
    """A colour PNG of the difference grid (turbo colour map, 0 .. scale_px
    px, default the p95 over the ROI or 1 px), the ROI outlined, and the
    scale written on it."""
    import cv2

    d = np.nan_to_num(drift.difference, nan=0.0)
    top = scale_px or (drift.p95_px if np.isfinite(drift.p95_px) and drift.p95_px > 0 else 1.0)
    gh, gw = d.shape
    height = max(1, int(round(width * gh / gw)))
    img = cv2.resize(np.clip(d / top, 0, 1).astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
    rgb = cv2.applyColorMap((img * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    roi = cv2.resize(drift.roi.astype(np.uint8) * 255, (width, height), interpolation=cv2.INTER_NEAREST)
    contours, _ = cv2.findContours(roi, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(rgb, contours, -1, (255, 255, 255), 1)
    label = f"0 .. {top:.3g} px   median {drift.median_px:.3g}  max {drift.max_px:.3g}"
    cv2.putText(rgb, label, (6, height - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    ok, buf = cv2.imencode(".png", rgb)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()
