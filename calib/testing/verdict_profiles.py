"""Candidate acceptance profiles for bench/bench_verdict.py and the figures each needs.

One pipeline run per capture; every candidate profile (ROI x gates) is then
judged from that run's quality grids restricted to the ROI, with the
project's gate evaluation (calib.quality.gates.evaluate_gates) and
plausibility verdict (calib.quality.solve_verdict), so a profile's verdict is
the job's verdict with that ROI and those gates.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

ROIS: dict[str, dict[str, Any]] = {
    "full": {"kind": "full"},
    "circle:0.9": {"kind": "circle", "radius_frac": 0.9},
    "circle:0.75": {"kind": "circle", "radius_frac": 0.75},
    "circle:0.6": {"kind": "circle", "radius_frac": 0.6},
    "circle:0.5": {"kind": "circle", "radius_frac": 0.5},
}


@dataclass(frozen=True)
class Candidate:
    """roi: a key of ROIS; gates: gate name -> threshold (calib.quality.gates);
    the truth threshold is the mpe_px gate's."""

    roi: str
    gates: dict[str, float] = field(default_factory=dict)

    @property
    def threshold(self) -> float:
        return float(self.gates["mpe_px"])

    @property
    def name(self) -> str:
        g = ",".join(f"{k.replace('uncertainty_px_at_working_distance', 'unc')}<={v:g}" if k != "coverage"
                     else f"coverage>={v:g}" for k, v in self.gates.items())
        return f"{self.roi} {g}"


def _candidates() -> list[Candidate]:
    out = [Candidate("full", {"mpe_px": 0.5, "uncertainty_px_at_working_distance": 0.3, "coverage": 0.9})]
    for roi in ROIS:
        for t in (0.5, 1.0, 1.5, 2.0):
            out.append(Candidate(roi, {"mpe_px": t}))
        out.append(Candidate(roi, {"mpe_px": 1.0, "uncertainty_px_at_working_distance": 0.25}))
        out.append(Candidate(roi, {"mpe_px": 1.0, "coverage": 0.5}))
    return out


CANDIDATES = _candidates()
DEFAULT_CANDIDATE = "circle:0.5 mpe_px<=1.5"  # the defaults in calib.config / calib.quality.gates


def roi_mask(q_px: np.ndarray, imagersize: tuple[int, int], roi: dict[str, Any]) -> np.ndarray:
    """(...) bool: pixels q_px (..., 2) inside the ROI (calib.roi.roi_mask, the one the quality figures use)."""
    from calib.roi import roi_mask as job_roi_mask

    return job_roi_mask(roi, imagersize, q_px)


def _coverage_in_roi(counts: np.ndarray, imagersize: tuple[int, int], roi: dict[str, Any]) -> float:
    ny, nx = counts.shape
    w, h = imagersize
    cx = (np.arange(nx) + 0.5) * w / nx - 0.5
    cy = (np.arange(ny) + 0.5) * h / ny - 0.5
    centres = np.stack(np.meshgrid(cx, cy), axis=-1)
    m = roi_mask(centres, imagersize, roi)
    return float(np.mean(counts[m] > 0)) if m.any() else 0.0


def capture_figures(result, truth, true_poses: dict[str, np.ndarray] | None,
                    rois: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Per ROI: the true max error (px, calib.testing.verdict_captures) at the
    quality's working distance on the MPE grid, and the gate values (MPE,
    max uncertainty at the working distance, coverage) over that ROI; the
    ROI-free gate values; the failed plausibility checks."""
    from calib.quality.solve_verdict import failed_checks
    from calib.testing.verdict_captures import fitted_roi_error, true_roi_error

    sol = result.cameras[0]
    cam = result.document["cameras"][0]
    q = cam["quality"]
    ex = result.extras
    size = tuple(sol.imagersize)
    wd = q["working_distance_m"]
    rec: dict[str, Any] = {"truth": {}, "truth_fitted": {}, "figures": {},
                           "common": {"p_value": q["p_value"], "reduced_chi2": q["reduced_chi2"],
                                      "rms_px": cam["rms_px"]},
                           "failed_checks": failed_checks(cam.get("solve_checks")),
                           "document_verdict": bool(q["verdict"]["pass"]), "document_mpe_px": q["mpe_px"],
                           "lensmodel": sol.lensmodel}
    if "prediction_surface" not in ex:
        return rec
    qg = ex["prediction_grid_px"]
    err = true_roi_error(truth, sol, true_poses, qg, wd) if truth is not None and true_poses else None
    ug = ex["uncertainty_grid_px"]
    for name, roi in (ROIS if rois is None else rois).items():
        m = roi_mask(qg, size, roi)
        mu = roi_mask(ug, size, roi)
        if not m.any() or not mu.any():
            continue
        if err is not None:
            rec["truth"][name] = float(np.max(err[m]))
            rec["truth_fitted"][name] = float(np.max(fitted_roi_error(truth, sol, qg[m], wd)))
        rec["figures"][name] = {
            "mpe_px": float(np.nanmax(ex["prediction_surface"][m])),
            "uncertainty_max_working_distance": float(np.nanmax(ex["uncertainty_working_distance"][mu])),
            "coverage": _coverage_in_roi(ex["coverage_counts"], size, roi),
        }
    return rec


def profile_verdict(rec: dict[str, Any], cand: Candidate) -> tuple[bool, float | None]:
    """(verdict pass, true max ROI error px or None when there is no calibration)."""
    from calib.quality.gates import evaluate_gates

    if "error" in rec or cand.roi not in rec.get("figures", {}):
        return False, None
    values = dict(rec["common"])
    values.update(rec["figures"][cand.roi])
    verdict = evaluate_gates(values, cand.gates)
    return bool(verdict["pass"] and not rec["failed_checks"]), rec["truth"].get(cand.roi)


def failing_gates(rec: dict[str, Any], cand: Candidate) -> list[dict[str, Any]]:
    """The gate rows (calib.quality.gates) that fail under a candidate, plus a
    solve_checks row when a plausibility check failed."""
    from calib.quality.gates import evaluate_gates

    if "error" in rec or cand.roi not in rec.get("figures", {}):
        return [{"name": "calibration", "value": None, "threshold": None, "pass": False}]
    values = dict(rec["common"])
    values.update(rec["figures"][cand.roi])
    rows = [g for g in evaluate_gates(values, cand.gates)["gates"] if not g["pass"]]
    if rec["failed_checks"]:
        rows.append({"name": "solve_checks", "value": rec["failed_checks"], "threshold": 0, "pass": False})
    return rows


def run_capture(spec_dict: dict[str, Any], config_overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """One capture through the job's pipeline; the figures every candidate
    profile needs (capture_figures)."""
    from calib.config import CalibrationConfig
    from calib.errors import CalibError
    from calib.pipeline import run_pipeline_from_observations
    from calib.testing.verdict_captures import BOARD, CaptureSpec, simulate_capture, truth_camera

    spec = CaptureSpec(**spec_dict)
    truth = truth_camera()
    views, poses, _board = simulate_capture(spec, truth)
    # the subset search cannot cold-start a splined model (it needs a seed
    # solution): a job asking for a splined model sets subset none
    subset = {"method": "none"} if "SPLINED" in spec.lensmodel else {}
    config = CalibrationConfig(board=BOARD, lensmodel=spec.lensmodel, subset=subset, **(config_overrides or {}))
    t0 = time.perf_counter()
    try:
        result = run_pipeline_from_observations(config, [views])
    except CalibError as e:  # no calibration at all: the station recaptures
        return {"spec": spec_dict, "error": f"{type(e).__name__}: {e}", "seconds": time.perf_counter() - t0}
    rec = capture_figures(result, truth, poses)
    rec.update(spec=spec_dict, seconds=time.perf_counter() - t0)
    return rec
