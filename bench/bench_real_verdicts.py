"""Every real set in the datasets folder: cross-validation and verdicts.

Per set (mono; camera 0 of a stereo set) one job-path calibration
(calib.pipeline with the default config and ``cross_validate`` on) prints:
views used, RMS, the cross-validation of two interleaved halves
(calib.quality.cross_validation: share of grid points inside both valid
regions whose difference is within the predicted bound, target >= 95 %), and
the verdict under the previous defaults, the default profile, and a profile
whose ROI is the region the views cover (the convex hull of the corners),
with the failing gates.

Run: nice -n 10 .venv/bin/python bench/bench_real_verdicts.py [--sets a,b] [--json out.json]
     nice -n 10 .venv/bin/python bench/bench_real_verdicts.py --from-json out.json
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import datasets_root
from calib.testing.verdict_profiles import (
    DEFAULT_CANDIDATE,
    ROIS,
    Candidate,
    capture_figures,
    failing_gates,
    profile_verdict,
)

# label -> (folder, glob, board): one camera per real set of the datasets folder
REAL_SETS: dict[str, tuple[str, str, str]] = {
    "boofcv_fisheye": ("boofcv_fisheye_chessboard_4x6", "*.jpg", "chessboard:4x6:0.03"),
    "boofcv_sony": ("boofcv_sony_dsc_hx5v_chessboard_4x6", "*.jpg", "chessboard:4x6:0.03"),
    "opencv_charuco_tutorial": ("opencv_charuco_tutorial_5x7", "*.jpg", "charuco:5x7:0.04:0.02:DICT_6X6_250"),
    "opencv_stereo_left": ("opencv_samples_stereo_9x6", "left*.jpg", "chessboard:9x6:0.025"),
    "photonvision_gloworm": ("photonvision_gloworm_chessboard_8x6/960_720_1", "*.*", "chessboard:8x6:0.0254"),
    "photonvision_lifecam_charuco": ("photonvision_lifecam_charuco_8x8/2024-05-07_lifecam_1280", "*.jpg",
                                     "charuco:8x8:0.0254:0.01905:DICT_4X4_1000"),
    "photonvision_lifecam_chessboard": ("photonvision_lifecam_chessboard_10x10/2024-01-02_lifecam_480", "*.*",
                                        "chessboard:10x10:0.0254"),
    "photonvision_picam_640": ("photonvision_picam_chessboard_7x7/640_480_1", "*.*", "chessboard:7x7:0.0254"),
    "photonvision_picam_960": ("photonvision_picam_chessboard_7x7/960_720_1", "*.jpg", "chessboard:7x7:0.0254"),
    "sourishg_stereo_left": ("sourishg_stereo_webcam_9x6/1", "left*.jpg", "chessboard:9x6:0.02423"),
    "udacity_gopro_wide": ("udacity_gopro_wide_8x6", "GOPR*.jpg", "chessboard:8x6:0.025"),
    "xinningshen_fisheye": ("xinningshen_fisheye_9x6", "*.jpg", "chessboard:9x6:0.025"),
}
_IMAGE_EXT = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff"}
PREVIOUS_DEFAULT = Candidate("full", {"mpe_px": 0.5, "uncertainty_px_at_working_distance": 0.3, "coverage": 0.9})
GATE_WORDS = {
    "mpe_px": "the predicted max error {v:.2f} px exceeds {t:g} px",
    "uncertainty_px_at_working_distance": "the uncertainty {v:.2f} px exceeds {t:g} px",
    "coverage": "corners in {v:.0%} of the ROI's cells, under {t:.0%}",
    "solve_checks": "implausible solution ({v})",
    "calibration": "no calibration",
}


def run_set(label: str) -> dict[str, Any]:
    """One set through the job path; its figures for every candidate ROI."""
    from calib.config import CalibrationConfig
    from calib.pipeline import run_pipeline_from_observations
    from calib.testing.datasets import detect_cached, read_gray

    folder, pattern, board_str = REAL_SETS[label]
    files = sorted(p for p in (datasets_root() / folder).glob(pattern) if p.suffix.lower() in _IMAGE_EXT)
    t0 = time.perf_counter()
    from calib.boards import parse_board

    obs = detect_cached([(p.name, read_gray(p)) for p in files], parse_board(board_str))
    result = run_pipeline_from_observations(CalibrationConfig(board=board_str, cross_validate=True), [obs])
    cam = result.document["cameras"][0]
    hull = result.extras.get("coverage_hull_px")
    rois = dict(ROIS)
    if hull is not None and len(hull) >= 3:
        rois["covered"] = {"kind": "polygon", "points_px": [[float(x), float(y)] for x, y in hull]}
    rec = capture_figures(result, None, None, rois)
    rec.update(label=label, images=len(files), used=len(cam["images_used"]), rms_px=cam["rms_px"],
               cross_validation=cam["quality"].get("cross_validation"), seconds=time.perf_counter() - t0,
               imagersize=cam["imagersize"])
    return rec


def gates_in_words(rows: list[dict[str, Any]]) -> str:
    out = []
    for g in rows:
        fmt = GATE_WORDS.get(g["name"], g["name"] + " {v} vs {t}")
        v = g["value"] if g["value"] is not None else float("nan")
        out.append(fmt.format(v=v, t=g["threshold"]) if g["name"] != "calibration" else fmt)
    return "; ".join(out) or "-"


def markdown(records: list[dict[str, Any]], default: Candidate) -> None:
    """The README table: per set the cross-validation and the verdicts, failing gates in words."""
    covered = Candidate("covered", dict(default.gates))
    print("| set | views used | RMS px | cross-validation: points within the bound | default profile | "
          "ROI = covered region | failing gates (default profile; covered region) |")
    print("|---|---|---|---|---|---|---|")
    for r in records:
        cv = r.get("cross_validation") or {}
        xv = (f"{cv['agreement']:.0%} of {cv['points_compared']}" if cv.get("available") and
              cv.get("agreement") is not None else "n/a: " + str(cv.get("reason", "-")))
        d, c = profile_verdict(r, default)[0], profile_verdict(r, covered)[0]
        why_d, why_c = gates_in_words(failing_gates(r, default)), gates_in_words(failing_gates(r, covered))
        print(f"| {r['label']} | {r.get('used', 0)}/{r.get('images', 0)} | {r.get('rms_px') or 0:.3f} | {xv} | "
              f"{'pass' if d else 'fail'} | {'pass' if c else 'fail'} | {why_d}; {why_c} |")


def report(records: list[dict[str, Any]], default: Candidate) -> None:
    covered = Candidate("covered", dict(default.gates))
    print(f"{'set':32s} {'used':>7s} {'rms px':>6s} {'xval points':>11s} {'agree':>6s} {'xval':>5s}  "
          f"{'previous':8s} {'default':8s} {'covered':8s}  failing gates (default profile)")
    for r in records:
        cv = r.get("cross_validation") or {}
        agree = cv.get("agreement")
        xv = "-" if not cv.get("available") else ("pass" if cv.get("pass") else "FAIL")
        cells = ["pass" if profile_verdict(r, c)[0] else "fail" for c in (PREVIOUS_DEFAULT, default, covered)]
        print(f"{r['label']:32s} {r.get('used', 0):3d}/{r.get('images', 0):<3d} {r.get('rms_px') or 0:6.3f} "
              f"{cv.get('points_compared', 0):11d} {'-' if agree is None else f'{agree:.0%}':>6s} {xv:>5s}  "
              f"{cells[0]:8s} {cells[1]:8s} {cells[2]:8s}  {gates_in_words(failing_gates(r, default))}")
    n = len(records)
    for c, name in ((PREVIOUS_DEFAULT, "previous defaults"), (default, "default profile"), (covered, "covered ROI")):
        print(f"  pass under {name} ({c.name}): {sum(profile_verdict(r, c)[0] for r in records)}/{n}")
    ok = [r for r in records if (r.get("cross_validation") or {}).get("available")]
    print(f"  cross-validation within the bound at >= 95 % of points: {sum(bool(r['cross_validation']['pass']) for r in ok)}"
          f"/{len(ok)} sets with a comparison")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default=",".join(REAL_SETS))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--from-json", type=Path, default=None)
    ap.add_argument("--profile", default=DEFAULT_CANDIDATE, help="candidate name from calib.testing.verdict_profiles")
    ap.add_argument("--markdown", action="store_true", help="with --from-json: the README table")
    args = ap.parse_args(argv)
    from calib.testing.verdict_profiles import CANDIDATES

    default = next(c for c in CANDIDATES if c.name == args.profile)
    if args.from_json:
        (markdown if args.markdown else report)(json.loads(args.from_json.read_text()), default)
        return 0
    t0 = time.perf_counter()
    records = []
    for label in args.sets.split(","):
        rec = run_set(label)
        print(f"  ... {label}: {rec['seconds']:.0f} s", file=sys.stderr, flush=True)
        records.append(rec)
    print(f"bench_real_verdicts: {len(records)} sets in {time.perf_counter() - t0:.0f} s")
    report(records, default)
    if args.json:
        args.json.write_text(json.dumps(records, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
