"""Corner detection on large station images: time and accuracy per variant.

Renders N (default 20) 4000x3000 chessboard images seen by a known
LENSMODEL_OPENCV8 camera (calib.testing.synthetic; cached as PNG under the system
temp dir), then runs, in the same process and run:

- baseline: findChessboardCornersSB with ACCURACY at full resolution
  (~12 s/image, so by default on the first 3 images, extrapolated to N);
- classic: findChessboardCorners + cornerSubPix (11x11) at full resolution;
- fast path: calib.detect.detect_images (search a reduced copy, refine at
  full resolution), with the worker threads given (default 2), on decoded
  pixels and separately from PNG and JPEG (q95) bytes (decode included).

Prints wall time (total for N images) and corner error (RMS and max over
all corners, px, against the exact projections). Target (README, Measured figures): fast
path < 3 s for 20 images on 2 cores, error no worse than the baseline's.

    .venv/bin/python bench/bench_detect.py [--n 20] [--baseline-n 3] [--workers 2]

With --real (or --real-only): every real set in ../shared/datasets
(chessboard and ChArUco) and a degraded render set (distortion, blur, noise,
vignetting, perspective, JPEG), per detector variant (ours, classic +
cornerSubPix, SB, SB + ACCURACY) on one thread: ms/image, images found and
the mrcal LENSMODEL_OPENCV8 calibration RMS from those corners, with ours
against the best OpenCV variant (bench/bench_detect_real.py).

    .venv/bin/python bench/bench_detect.py --real-only [--sets picam320,sony]

With --real-only --interleaved R: the time of ours against classic +
cornerSubPix per chessboard set, per image the min of R runs with the two
interleaved (the less noisy timing on a shared machine).
"""
from __future__ import annotations

import argparse
import hashlib
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from calib.boards import parse_board
from calib.detect import canonical_order, detect_images
from calib.testing.synthetic import board_poses, project_corners, ray_grid, render_view, truth_model
from calib.types import ImageInput

BOARD = parse_board("chessboard:9x6:0.03")
SIZE = (4000, 3000)
SEED = 1


def rendered_set(n: int) -> tuple[list[Path], np.ndarray]:
    """Render (or reuse) n images; returns (PNG paths, truth (n, N, 2))."""
    model = truth_model("LENSMODEL_OPENCV8", SIZE)
    key = hashlib.sha1(f"{BOARD}-{SIZE}-{SEED}-{n}-v1".encode()).hexdigest()[:12]
    cache = Path(tempfile.gettempdir()) / f"calsvc-bench-detect-{key}"
    cache.mkdir(exist_ok=True)
    rt = board_poses(model, BOARD, n, SEED)
    truth = project_corners(model, BOARD, rt)
    paths = [cache / f"render-{i:03d}.png" for i in range(n)]
    missing = [i for i, p in enumerate(paths) if not p.exists()]
    if missing:
        t0 = time.perf_counter()
        rays = ray_grid(model)
        for i in missing:
            img, _ = render_view(model, BOARD, rt[i], SEED + 1000 + i, rays=rays)
            cv2.imwrite(str(paths[i]), img)
        print(f"rendered {len(missing)} images in {time.perf_counter() - t0:.1f} s -> {cache}")
    return paths, truth


def errors(found: list[np.ndarray | None], truth: np.ndarray) -> tuple[float, float, int]:
    """(RMS px, max px, number found) over the found boards' corners."""
    d = [np.linalg.norm(c - q, axis=-1) for c, q in zip(found, truth, strict=False) if c is not None]
    if not d:
        return float("nan"), float("nan"), 0
    a = np.concatenate(d)
    return float(np.sqrt(np.mean(a**2))), float(a.max()), len(d)


def sb_accuracy(gray: np.ndarray) -> np.ndarray | None:
    ok, c = cv2.findChessboardCornersSB(gray, (BOARD.cols, BOARD.rows), flags=cv2.CALIB_CB_ACCURACY)
    return canonical_order(c.reshape(-1, 2), BOARD) if ok else None


def classic(gray: np.ndarray) -> np.ndarray | None:
    ok, c = cv2.findChessboardCorners(
        gray, (BOARD.cols, BOARD.rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    if not ok:
        return None
    cv2.cornerSubPix(gray, c, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4))
    return canonical_order(c.reshape(-1, 2), BOARD)


def row(name: str, seconds: float, n: int, err: tuple[float, float, int], note: str = "") -> None:
    rms, mx, found = err
    print(f"{name:<34} {seconds:8.2f} s {seconds / n * 1000:8.0f} ms/img  found {found:2d}/{n:<2d}"
          f"  rms {rms:.4f} px  max {mx:.4f} px  {note}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--baseline-n", type=int, default=3, help="images for the slow SB+ACCURACY baseline")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--real", action="store_true", help="also every real set and the degraded renders")
    ap.add_argument("--real-only", action="store_true", help="only the real sets and the degraded renders")
    ap.add_argument("--sets", default="", help="comma-separated real set names (default: all)")
    ap.add_argument("--interleaved", type=int, default=0, metavar="R",
                    help="with --real-only: instead of the tables, time ours against classic + cornerSubPix "
                         "per chessboard set (per image the min of R runs, the two interleaved; one thread)")
    args = ap.parse_args()
    if args.interleaved and args.real_only:
        interleaved_main(args.sets, args.interleaved)
        return
    if not args.real_only:
        rendered_main(args)
    if args.real or args.real_only:
        real_main(args.sets)


def _one_thread_sets(sets: str) -> tuple[Path, set[str]]:
    """OpenCV on one thread; (datasets root, the set names asked for: empty = all)."""
    from bench.common import datasets_root

    cv2.setNumThreads(1)
    return datasets_root(), {s for s in sets.split(",") if s}


def interleaved_main(sets: str, repeats: int) -> None:
    """Print ours / classic + cornerSubPix per chessboard set (min of repeats, interleaved)."""
    import os

    from bench.bench_detect_real import REAL_SETS, interleaved_times

    root, wanted = _one_thread_sets(sets)
    print(f"\none thread, cv2 {cv2.__version__}; per image the min of {repeats} runs, ours and classic + "
          "cornerSubPix 11 interleaved")
    print("| set | ours ms/img | classic + cornerSubPix ms/img | ours / classic | load |\n|---|---|---|---|---|")
    for name, folder, pattern, board in REAL_SETS:
        if (wanted and name not in wanted) or not board.startswith("chessboard"):
            continue
        ours, classic = interleaved_times(root, folder, pattern, board, repeats)
        print(f"| {name} | {ours:.2f} | {classic:.2f} | {ours / classic:.2f}x | {os.getloadavg()[0]:.1f} |", flush=True)


def real_main(sets: str) -> None:
    """Print the real-set table and the degraded-render table (one thread)."""
    from bench.bench_detect_real import BEFORE, EXPERIMENTAL, NOT_BASELINES, REAL_SETS, run_rendered, run_set

    root, wanted = _one_thread_sets(sets)
    print(f"\nreal sets under {root}, one thread, cv2 {cv2.__version__}; RMS: mrcal LENSMODEL_OPENCV8 from each "
          "variant's corners; ratios: ours / best OpenCV variant (RMS), ours / classic+cornerSubPix (time)")
    print("| set | size | variant | ms/img | found | RMS px | RMS px, images all found |\n|---|---|---|---|---|---|---|")
    verdicts = []
    for name, folder, pattern, board in REAL_SETS:
        if wanted and name not in wanted:
            continue
        rows = run_set(root, name, folder, pattern, board)
        for r in rows:
            print(f"| {name} | {r['size'][0]}x{r['size'][1]} | {r['variant']} | {r['ms']:.1f} | {r['found']}/{r['n']} "
                  f"| {r['rms']:.4f} | {r['rms_common']:.4f} ({r['n_common']}) |", flush=True)
        ours = rows[0]
        before = next((r for r in rows if r["variant"] == BEFORE), ours)
        base = [r for r in rows if r["variant"] not in NOT_BASELINES]
        exp = next((r["rms"] for r in rows if r["variant"] == EXPERIMENTAL), float("nan"))
        common = [r["rms_common"] for r in base if np.isfinite(r["rms_common"])]
        rr_common = ours["rms_common"] / min(common) if common else float("nan")
        best_rms = min(r["rms"] for r in base if np.isfinite(r["rms"]))
        best_found = max(r["found"] for r in base)
        classic = next((r for r in base if r["variant"] == "classic+cornerSubPix"), None)
        t_ratio = ours["ms"] / classic["ms"] if classic else float("nan")
        verdicts.append((name, ours["found"], best_found, ours["rms"] / best_rms, rr_common, t_ratio,
                         exp / best_rms, before["found"], ours["rms"] / before["rms"], ours["ms"] / before["ms"]))
    print("\n| set | views ours/best | RMS ours/best | same images | time ours/classic | acceptance "
          "| experimental RMS/best | views ours/before | RMS ours/before | time ours/before |"
          "\n|---|---|---|---|---|---|---|---|---|---|")
    for name, f, bf, rr, rc, tr, er, fb, rb, tb in verdicts:
        ok = f >= bf and rr <= 1.01 and (not np.isfinite(tr) or tr <= 1.5)
        print(f"| {name} | {f}/{bf} | {rr:.3f}x | {rc:.3f}x | {tr:.2f}x | {'met' if ok else 'NOT met'} | {er:.3f}x "
              f"| {f}/{fb} | {rb:.3f}x | {tb:.2f}x |", flush=True)
    rows = run_rendered()
    print("\ndegraded renders 1280x960 (OPENCV8 distortion, 45 deg tilt, blur 1.3 px, noise 5, vignetting, JPEG 85)")
    print("| variant | ms/img | found | corner error RMS px | same-images RMS px |\n|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['ms']:.1f} | {r['found']}/{r['n']} | {r['err']:.4f} | "
              f"{r['err_common']:.4f} ({r['n_common']} images) |", flush=True)


def rendered_main(args: argparse.Namespace) -> None:
    paths, truth = rendered_set(args.n)
    grays = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
    data = [p.read_bytes() for p in paths]
    jpegs = [cv2.imencode(".jpg", g, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes() for g in grays]
    print(f"{args.n} images {SIZE[0]}x{SIZE[1]}, board {BOARD}, cv2 {cv2.__version__}, "
          f"cv2 threads {cv2.getNumThreads()}, detect workers {args.workers}")

    nb = min(args.baseline_n, args.n)
    t0 = time.perf_counter()
    base = [sb_accuracy(g) for g in grays[:nb]]
    t_base = time.perf_counter() - t0
    e_base = errors(base, truth[:nb])
    row("SB+ACCURACY full res (baseline)", t_base, nb, e_base,
        f"-> {t_base / nb * args.n:.1f} s for {args.n} (extrapolated)")

    t0 = time.perf_counter()
    cl = [classic(g) for g in grays]
    row("classic+cornerSubPix full res", time.perf_counter() - t0, args.n, errors(cl, truth))

    t0 = time.perf_counter()
    views = detect_images([ImageInput(p.name, pixels=g) for p, g in zip(paths, grays, strict=False)], BOARD, workers=args.workers)
    t_fast = time.perf_counter() - t0
    e_fast = errors([v.corners for v in views], truth)
    row("fast path (pixels)", t_fast, args.n, e_fast, f"detectors {sorted({v.detector for v in views})}")
    e_fast_b = errors([v.corners for v in views[:nb]], truth[:nb])
    row(f"  same, on the baseline's {nb} images", t_fast * nb / args.n, nb, e_fast_b, "(time pro rata)")

    t0 = time.perf_counter()
    views = detect_images([ImageInput(p.name, d) for p, d in zip(paths, data, strict=False)], BOARD, workers=args.workers)
    t_png = time.perf_counter() - t0
    row("fast path (PNG bytes, decode incl.)", t_png, args.n, errors([v.corners for v in views], truth))

    t0 = time.perf_counter()
    views = detect_images([ImageInput(p.name, d) for p, d in zip(paths, jpegs, strict=False)], BOARD, workers=args.workers)
    row("fast path (JPEG q95, decode incl.)", time.perf_counter() - t0, args.n, errors([v.corners for v in views], truth))

    speedup = (t_base / nb * args.n) / t_fast
    print(f"\nfast path vs baseline: {speedup:.0f}x faster; error rms on the same {nb} images "
          f"{e_fast_b[0]:.4f} vs {e_base[0]:.4f} px ({'not worse' if e_fast_b[0] <= e_base[0] else 'WORSE'}); "
          f"target < 3 s for 20: {'met' if t_fast * 20 / args.n < 3 else 'NOT met'} ({t_fast:.2f} s)")


if __name__ == "__main__":
    main()
