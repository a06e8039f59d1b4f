"""The measured error rate of the verdict: synthetic captures with known truth.

Each simulated capture (calib.testing.verdict_captures: 4-30 views, board
held from the centre only to the whole image, tilt, distance, noise
0.1-0.5 px, solved with LENSMODEL_OPENCV8 or a splined model) goes through
the job's code path, ``calib.pipeline.run_pipeline_from_observations``
(subset search, re-seeding, quality). Its *true* maximum projection error over
the ROI is measured against the true camera at the working distance the
quality figures use (calib.testing.verdict_captures.true_roi_error: the
transform implied by the true and solved board poses, as mrcal's uncertainty
defines it; no refit).

Printed: per candidate profile (ROI x gates) the confusion matrix of the
verdict against "true max ROI error <= the mpe_px threshold", the share of
passed captures that are truly within the threshold (target >= 95 %) and the
share of captures with a true error below half the threshold that pass
(target >= 90 %); timing.

Run: nice -n 10 .venv/bin/python bench/bench_verdict.py [--captures 300] [--workers 2]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from calib.testing.verdict_profiles import CANDIDATES, DEFAULT_CANDIDATE, Candidate, profile_verdict, run_capture

FALSE_ACCEPT_TARGET = 0.95  # passed captures truly within the threshold
OVERCAUTION_TARGET = 0.90  # captures under half the threshold that pass


def confusion(records: list[dict[str, Any]], cand: Candidate) -> dict[str, Any]:
    """Counts of verdict x truth for one candidate profile, and the two rates."""
    tp = fp = fn = tn = 0
    half_total = half_pass = 0
    for rec in records:
        passed, true_err = profile_verdict(rec, cand)
        good = true_err is not None and true_err <= cand.threshold
        if passed and good:
            tp += 1
        elif passed:
            fp += 1
        elif good:
            fn += 1
        else:
            tn += 1
        if true_err is not None and true_err < cand.threshold / 2:
            half_total += 1
            half_pass += passed
    precision = tp / (tp + fp) if tp + fp else float("nan")
    recall_half = half_pass / half_total if half_total else float("nan")
    return {"candidate": cand.name, "pass_good": tp, "pass_bad": fp, "fail_good": fn, "fail_bad": tn,
            "passed_truly_within": precision, "half_threshold_captures": half_total,
            "half_threshold_passed": recall_half,
            "meets_targets": bool(precision >= FALSE_ACCEPT_TARGET and recall_half >= OVERCAUTION_TARGET)}


def print_matrix(c: dict[str, Any], threshold: float) -> None:
    print(f"  confusion matrix, profile {c['candidate']} (truth: true max ROI error <= {threshold:g} px)")
    print(f"  {'':16s} {'truly within':>13s} {'truly beyond':>13s}")
    print(f"  {'verdict pass':16s} {c['pass_good']:13d} {c['pass_bad']:13d}")
    print(f"  {'verdict fail':16s} {c['fail_good']:13d} {c['fail_bad']:13d}")
    print(f"  passed captures truly within: {c['passed_truly_within']:.1%} (target >= {FALSE_ACCEPT_TARGET:.0%})")
    print(f"  captures under half the threshold that pass: {c['half_threshold_passed']:.1%} of "
          f"{c['half_threshold_captures']} (target >= {OVERCAUTION_TARGET:.0%})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--captures", type=int, default=300)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="write every capture's figures here")
    ap.add_argument("--from-json", type=Path, default=None,
                    help="judge the candidate profiles on the captures a previous --json run wrote")
    args = ap.parse_args(argv)
    if args.from_json:
        saved = json.loads(args.from_json.read_text())
        report(saved["records"], saved.get("wall_s", float("nan")), saved.get("workers", 0), saved.get("seed"))
        return 0

    from calib.testing.verdict_captures import random_spec

    rng = np.random.default_rng(args.seed)
    specs = [random_spec(rng, args.seed * 100_000 + i).as_dict() for i in range(args.captures)]
    t0 = time.perf_counter()
    records = []
    with ProcessPoolExecutor(max(1, args.workers)) as ex:
        for rec in ex.map(run_capture, specs, chunksize=1):
            records.append(rec)
            if len(records) % 25 == 0:
                print(f"  ... {len(records)}/{len(specs)} captures, {time.perf_counter() - t0:.0f} s", file=sys.stderr,
                      flush=True)
    wall = time.perf_counter() - t0
    rows = report(records, wall, args.workers, args.seed)
    if args.json:
        args.json.write_text(json.dumps({"records": records, "candidates": rows, "wall_s": wall,
                                         "workers": args.workers, "seed": args.seed}, indent=1, default=float))
    return 0


def report(records: list[dict[str, Any]], wall: float, workers: int, seed: int | None) -> list[dict[str, Any]]:
    """Print timing, the candidates' table and the default's confusion matrix."""
    from calib.versions import versions

    v = versions()
    print(f"bench_verdict: {len(records)} captures, seed {seed}, {workers} worker(s), "
          f"mrcal {v.get('mrcal')}, opencv {v.get('opencv')}")
    secs = np.array([r["seconds"] for r in records])
    print(f"  wall {wall:.1f} s; per capture median {np.median(secs):.2f} s, max {secs.max():.2f} s")
    errors = [r for r in records if "error" in r]
    print(f"  captures without a calibration (verdict fail, truth unknown): {len(errors)}")
    ok = [r for r in records if "error" not in r]
    te = np.array([r["truth"]["full"] for r in ok])
    print(f"  true max error over the full image: median {np.median(te):.2f} px, "
          f"share <= 1 px {np.mean(te <= 1):.0%}")

    rows = [confusion(records, c) for c in CANDIDATES]
    print("\n  candidate profiles (truth threshold = the mpe_px gate):")
    print(f"  {'profile':52s} {'P&in':>5s} {'P&out':>5s} {'F&in':>5s} {'F&out':>5s} {'pass in':>8s} "
          f"{'half pass':>9s}  targets")
    for r in rows:
        print(f"  {r['candidate']:52s} {r['pass_good']:5d} {r['pass_bad']:5d} {r['fail_good']:5d} "
              f"{r['fail_bad']:5d} {r['passed_truly_within']:8.1%} {r['half_threshold_passed']:9.1%}  "
              f"{'met' if r['meets_targets'] else 'MISSED'}")
    default = next(c for c in CANDIDATES if c.name == DEFAULT_CANDIDATE)
    print()
    print_matrix(next(r for r in rows if r["candidate"] == DEFAULT_CANDIDATE), default.threshold)
    return rows


if __name__ == "__main__":
    raise SystemExit(main())
