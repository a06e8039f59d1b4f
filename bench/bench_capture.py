"""Live capture sessions (calib.capture): how many frames until the verdict
passes, how good the result is, and what a frame answer costs.

1. Simulated operator, known camera (calib.testing.synthetic truth model,
   corner observations with Gaussian noise, no images): the operator shows
   the board where the session's ``next_pose`` says (with hand jitter),
   vs. random poses, vs. a fixed 20-pose script (repeated with jitter past
   20). Prints frames needed until ``done`` (median, 90th percentile; a run
   that never passes within --max-frames counts as that cap and is
   reported) and the true error of the result over the ROI.
2. Real replay: each real set in CALSVC_DATASETS streamed frame by frame in
   file order; the frame at which the session said done (or never), and
   whether the calibration from the frames up to done agrees with the one
   from all frames within their combined uncertainty
   (mrcal.projection_diff over the ROI vs the two uncertainties).
3. Latency: per-frame answer p50/p95 at 10 and 30 accepted views for
   rendered 640x480 and 1920x1080 frames, with the detection time apart.

Usage: python bench/bench_capture.py [--runs 50] [--part sim,replay,latency]
"""
from __future__ import annotations

import argparse
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import mrcal
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import datasets_root
from calib.boards import parse_board
from calib.capture.session import CaptureSession
from calib.config import CalibrationConfig
from calib.quality.gates import DEFAULT_GATES
from calib.quality.guidance import REGION_NAMES  # noqa: F401
from calib.testing.synthetic import project_corners, ray_grid, render_view, truth_model
from calib.types import ViewObservation
from calib.versions import versions

BOARD = "chessboard:10x7:0.03"
IMAGER = (640, 480)
LENSMODEL = "LENSMODEL_OPENCV4"
NOISE_PX = 0.1
# the board (0.27 m wide) fills ~22 % of the width here: fully in view at
# every 3 x 3 region the guidance proposes
WORKING_DISTANCE_M = 1.0
# stricter than the default gates (MPE 1.5 px): over the default ROI (a disc
# of half the half-diagonal) these pass at ~10-30 views with 0.1 px noise
SIM_GATES = {"mpe_px": 0.5, "alpha": 0.05, "uncertainty_px_at_working_distance": 0.3, "coverage": 0.9}
JITTER_CENTRE = 0.03  # hand jitter: board centre, fraction of the width (stdev)
JITTER_TILT_DEG = 5.0
JITTER_DIST = 0.05


def pose_at(model: mrcal.cameramodel, board, q_centre, distance_m: float, tx_deg: float, ty_deg: float) -> np.ndarray:
    """(6,) rt_cam_board: board centre on pixel q_centre at distance_m, tilted about x then y."""
    lm, intr = model.intrinsics()
    v = mrcal.unproject(np.asarray(q_centre, float), lm, intr, normalize=True)
    r = mrcal.r_from_R(mrcal.R_from_r(np.array([0.0, np.radians(ty_deg), 0.0]))
                       @ mrcal.R_from_r(np.array([np.radians(tx_deg), 0.0, 0.0])))
    local = np.array([(board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0.0])
    return np.r_[r, v * distance_m - mrcal.rotate_point_r(r, local)]


def jitter(model, board, rt: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The pose a person actually holds when asked for ``rt``: the board
    turned by a random rotation (JITTER_TILT_DEG stdev per axis) about its
    centre, the centre moved sideways (JITTER_CENTRE of the width, in
    pixels at its depth) and in depth (JITTER_DIST)."""
    w, _h = IMAGER
    _lm, intr = model.intrinsics()
    local = np.array([(board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0.0])
    R = mrcal.R_from_r(rt[:3])
    c = mrcal.transform_point_rt(rt, local)
    R2 = mrcal.R_from_r(np.radians(rng.normal(0, JITTER_TILT_DEG, 3))) @ R
    side = rng.normal(0, JITTER_CENTRE * w, 2) / intr[0] * c[2]
    c2 = (c + np.r_[side, 0.0]) * (1 + rng.normal(0, JITTER_DIST))
    return np.r_[mrcal.r_from_R(R2), c2 - R2 @ local]


def match_outline(model, board, outline_px: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The pose a person holds to match the board outline drawn on the
    imager: the true camera's pose whose outer corners land on the outline
    (PnP through the true lens), then hand jitter."""
    import cv2

    lm, intr = model.intrinsics()
    pb = board.object_points().reshape(board.rows, board.cols, 3)
    quad = np.array([pb[0, 0], pb[0, -1], pb[-1, -1], pb[-1, 0]])
    v = mrcal.unproject(np.asarray(outline_px, float), lm, intr)
    m = v[:, :2] / v[:, 2:3]
    ok, rvec, tvec = cv2.solvePnP(quad, m, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
    rt = np.r_[rvec.ravel(), tvec.ravel()]
    assert ok and rt[5] > 0, (outline_px, rt)
    return jitter(model, board, rt, rng)


def observe(model, board, rt: np.ndarray, rng: np.random.Generator, name: str) -> ViewObservation:
    """Corner observation of a pose: NaN-free (a chessboard is seen whole or
    not at all), noise NOISE_PX; 'board not detected' if any corner leaves
    the image or the board faces away."""
    q = project_corners(model, board, rt)
    w, h = IMAGER
    p = mrcal.transform_point_rt(rt, board.object_points())
    normal = mrcal.rotate_point_r(rt[:3], np.array([0.0, 0.0, 1.0]))
    facing = abs(float(normal @ (p.mean(axis=0) / np.linalg.norm(p.mean(axis=0))))) > 0.26  # < 75 deg
    if (not facing or np.any(p[:, 2] <= 0) or np.any(q < 1) or np.any(q[:, 0] > w - 2)
            or np.any(q[:, 1] > h - 2)):
        return ViewObservation(name, IMAGER, None, "board not detected")
    return ViewObservation(name, IMAGER, q + rng.normal(0, NOISE_PX, q.shape), None, "synthetic")


def script_poses(model, board) -> list[np.ndarray]:
    """The fixed 20-pose script: 3 x 3 grid facing the camera (9), the
    centre tilted +-35 deg about x and y (4), the four corners tilted 30
    deg towards the centre (4), the centre nearer / farther / tilted both (3)."""
    w, h = IMAGER
    out = []
    cells = [((2 * ix + 1) / 6 * (w - 1), (2 * iy + 1) / 6 * (h - 1)) for iy in range(3) for ix in range(3)]
    d = WORKING_DISTANCE_M
    for q in cells:
        out.append(pose_at(model, board, q, d, 0, 0))
    c = ((w - 1) / 2, (h - 1) / 2)
    for tx, ty in ((35, 0), (-35, 0), (0, 35), (0, -35)):
        out.append(pose_at(model, board, c, d, tx, ty))
    for q, tx, ty in ((cells[0], -30, 30), (cells[2], -30, -30), (cells[6], 30, 30), (cells[8], 30, -30)):
        out.append(pose_at(model, board, q, d, tx, ty))
    out += [pose_at(model, board, c, 0.8 * d, 0, 0), pose_at(model, board, c, 1.3 * d, 0, 0),
            pose_at(model, board, c, d, 25, 25)]
    return out


def random_pose(model, board, rng: np.random.Generator) -> np.ndarray:
    w, h = IMAGER
    q = (rng.uniform(0, w - 1), rng.uniform(0, h - 1))
    return pose_at(model, board, q, WORKING_DISTANCE_M * rng.uniform(0.75, 1.35), rng.uniform(-40, 40),
                   rng.uniform(-40, 40))


def true_error_px(model, est: mrcal.cameramodel, roi) -> tuple[float, float]:
    """(RMS, max) px of mrcal.projection_diff(estimate, truth) over the
    points of a 32-wide grid of the imager inside the config's ROI, at the
    working distance (the implied rotation fitted over the ROI, as mrcal
    compares models: a principal-point shift a rotation of the camera
    explains is no error)."""
    from calib.roi import roi_mask

    truth = mrcal.cameramodel(intrinsics=model.intrinsics(), imagersize=model.imagersize())
    est = mrcal.cameramodel(intrinsics=est.intrinsics(), imagersize=est.imagersize())
    _d, _diff, q, _rt = mrcal.projection_diff([est, truth], gridn_width=32, distance=WORKING_DISTANCE_M,
                                      use_uncertainties=False)
    inside = roi_mask(roi, IMAGER, q)
    # fit the rotation over the ROI only (focus_center/radius: the ROI's disc)
    w, h = IMAGER
    r = float(np.max(np.linalg.norm(q[inside] - np.array([(w - 1) / 2, (h - 1) / 2]), axis=-1)))
    difflen, *_ = mrcal.projection_diff([est, truth], gridn_width=32, distance=WORKING_DISTANCE_M,
                                        use_uncertainties=False, focus_center=np.array([(w - 1) / 2, (h - 1) / 2]),
                                        focus_radius=r)
    d = difflen[inside]
    return float(np.sqrt(np.mean(d ** 2))), float(np.max(d))


def run_sim(strategy: str, seed: int, max_frames: int) -> dict:
    model = truth_model(LENSMODEL, IMAGER)
    board = parse_board(BOARD)
    cfg = CalibrationConfig(board=BOARD, lensmodel=LENSMODEL, working_distance_m=WORKING_DISTANCE_M, seed=seed,
                            gates=SIM_GATES)
    s = CaptureSession(cfg)
    rng = np.random.default_rng(seed)
    script = script_poses(model, board)
    state = s.state()
    for k in range(max_frames):
        if strategy == "guided" and state["next_pose"] is None:  # nothing seen yet: the centre
            rt = jitter(model, board, pose_at(model, board, (IMAGER[0] / 2, IMAGER[1] / 2), WORKING_DISTANCE_M, 0, 0),
                        rng)
        elif strategy == "guided":
            rt = match_outline(model, board, np.array(state["next_pose"]["outline_px"]), rng)
        elif strategy == "random":
            rt = random_pose(model, board, rng)
        else:
            rt = script[k] if k < len(script) else jitter(model, board, script[k % len(script)], rng)
        s.add_views([observe(model, board, rt, rng, f"{strategy}-{k:03d}")])
        state = s.state()
        if state["done"]:
            sol = s.cameras[0].solution
            assert sol is not None
            rms_e, max_e = true_error_px(model, sol.model, cfg.roi)
            return {"frames": k + 1, "views": s.views, "done": True, "err_rms": rms_e, "err_max": max_e}
    sol = s.cameras[0].solution
    rms_e, max_e = true_error_px(model, sol.model, cfg.roi) if sol is not None else (np.nan, np.nan)
    return {"frames": max_frames, "views": s.views, "done": False, "err_rms": rms_e, "err_max": max_e}


def part_sim(runs: int, max_frames: int, procs: int) -> None:
    roi = CalibrationConfig(board=BOARD).roi
    print(f"== simulated operator: truth {LENSMODEL} {IMAGER[0]}x{IMAGER[1]}, board {BOARD}, noise {NOISE_PX} px, "
          f"gates {SIM_GATES}, ROI {roi.model_dump()}, working distance {WORKING_DISTANCE_M} m, {runs} runs each "
          f"(seeds 1000..{999 + runs}), cap {max_frames} frames; true error = projection_diff against the truth "
          "over the ROI")
    summary: dict[str, dict[str, float]] = {}
    for strategy in ("guided", "random", "script"):
        t0 = time.perf_counter()
        with Pool(procs) as pool:
            res = pool.starmap(run_sim, [(strategy, 1000 + i, max_frames) for i in range(runs)])
        frames = np.array([r["frames"] for r in res], float)
        ok = [r for r in res if r["done"]]
        err_max = np.array([r["err_max"] for r in ok]) if ok else np.array([np.nan])
        err_rms = np.array([r["err_rms"] for r in ok]) if ok else np.array([np.nan])
        summary[strategy] = {"median": float(np.median(frames)), "p90": float(np.percentile(frames, 90)),
                             "err_rms": float(np.median(err_rms)), "err_max": float(np.median(err_max))}
        print(f"{strategy:7s} frames to done median {np.median(frames):5.1f}  p90 {np.percentile(frames, 90):5.1f}  "
              f"passed {len(ok)}/{runs}  views held at done median {np.median([r['views'] for r in ok] or [0]):.0f}  "
              f"true error over the ROI (passed runs) RMS median {np.median(err_rms):.3f} px (p90 "
              f"{np.percentile(err_rms, 90):.3f}), max median {np.median(err_max):.3f} px (p90 "
              f"{np.percentile(err_max, 90):.3f})  [{time.perf_counter() - t0:.0f} s]", flush=True)
    g, r = summary["guided"], summary["random"]
    ratio = g["median"] / r["median"]
    ok = ratio <= 0.60 and g["err_rms"] <= r["err_rms"]
    print(f"guided / random frames: median {ratio:.2f}, p90 {g['p90'] / r['p90']:.2f} (target median <= 0.60); "
          f"guided / script median {g['median'] / summary['script']['median']:.2f}; true RMS error guided "
          f"{g['err_rms']:.3f} vs random {r['err_rms']:.3f} px (target same or lower): "
          f"{'target met' if ok else 'target NOT met'}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--max-frames", type=int, default=80)
    ap.add_argument("--part", default="sim,replay,latency")
    ap.add_argument("--procs", type=int, default=2, help="processes for the simulated runs")
    ap.add_argument("--sets", default="", help="replay only these sets (comma-separated keys; default all)")
    a = ap.parse_args()
    parts = set(a.part.split(","))
    print("versions", versions())
    if "sim" in parts:
        part_sim(a.runs, a.max_frames, a.procs)
    if "replay" in parts:
        part_replay([k for k in a.sets.split(",") if k])
    if "latency" in parts:
        part_latency()


REPLAY_CONFIGS = {
    "default gates": {},
    # the simulated operator's gates: a stricter stop than the default
    "strict gates": {"gates": SIM_GATES},
}


def agreement(m_done: mrcal.cameramodel, m_all: mrcal.cameramodel, distance_m: float,
              roi) -> tuple[float, float, float]:
    """(fraction of the points of a 16-wide grid inside the ROI where
    |projection_diff| <= 2 x the combined worst-direction stdev, median diff
    px, median combined stdev px) at distance_m; the implied rotation is
    fitted over the ROI's extent (focus_center / focus_radius)."""
    from calib.roi import roi_mask

    w, h = m_all.imagersize()
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    grid = np.stack(np.meshgrid(np.linspace(0, w - 1, 16), np.linspace(0, h - 1, 12)), axis=-1)
    inside0 = roi_mask(roi, (w, h), grid)
    radius = float(np.max(np.linalg.norm(grid[inside0] - centre, axis=-1))) if inside0.any() else -1.0
    difflen, _diff, q, _rt = mrcal.projection_diff([m_done, m_all], gridn_width=16, distance=distance_m,
                                                   use_uncertainties=True, focus_center=centre,
                                                   focus_radius=radius)
    inside = roi_mask(roi, (w, h), q)
    comb = np.zeros_like(difflen)
    for m in (m_done, m_all):
        v = mrcal.unproject(q, *m.intrinsics(), normalize=True) * distance_m
        comb = comb + mrcal.projection_uncertainty(v, m, what="worstdirection-stdev") ** 2
    comb = np.sqrt(comb)
    d, c = difflen[inside], comb[inside]
    return float(np.mean(d <= 2 * c)), float(np.median(d)), float(np.median(c))


def part_replay(only: list[str] | None = None) -> None:
    from calib.mono.mrcal_solve import calibrate_mrcal
    from calib.testing.datasets import SETS, image_files, load_set, read_gray

    root = datasets_root()
    print(f"== real replay: each set of {root} frame by frame in file order (mrcal, LENSMODEL_OPENCV8); "
          "done = the session's verdict passed; agreement of the calibration from the frames up to done with "
          "the one from all frames: share of the ROI where |projection_diff| <= 2 x combined stdev")
    for label, extra in REPLAY_CONFIGS.items():
        c0 = CalibrationConfig(board="chessboard:9x6:0.025", **extra)
        print(f"-- {label}: gates {c0.gates or DEFAULT_GATES}, ROI {c0.roi.model_dump()}")
        for key, (_folder, _glob, board_s) in SETS.items():
            if only and key not in only:
                continue
            t0 = time.perf_counter()
            try:
                obs, board, grays = load_set(root, key)
            except FileNotFoundError:
                print(f"{key:17s} missing")
                continue
            by_name = {o.name: o for o in obs}
            cfg = CalibrationConfig(board=board_s, **extra)
            s = CaptureSession(cfg)
            files = image_files(root, key)
            done_at = None
            for k, p in enumerate(files, start=1):
                v = by_name.get(p.name)
                if v is None:  # not detected: the session sees a frame without a board
                    g = read_gray(p)
                    s.add_views([ViewObservation(p.name, (g.shape[1], g.shape[0]), None, "board not detected")])
                else:
                    s.add_views([v], [grays[p.name]])
                if s.done:
                    done_at = k
                    break
            st = s.state()
            cam = s.cameras[0]
            line = (f"{key:17s} {len(files):3d} frames: "
                    + (f"done at frame {done_at} ({st['views']} views)" if done_at else
                       f"never done ({st['views']} views; MPE {st['mpe_px'] or float('nan'):.2f} px, "
                       f"uncertainty {st['uncertainty_px'] or float('nan'):.2f} px, coverage "
                       f"{st['coverage'] or 0:.2f})"))
            if done_at and cam.solution is not None and cam.imagersize is not None:
                try:
                    sol_all = calibrate_mrcal(obs, board, cfg.lensmodel, cam.imagersize)
                    wd = cam.quality["working_distance_m"] if cam.quality else 1.0
                    frac, med_d, med_u = agreement(cam.solution.model, sol_all.model, wd, cfg.roi)
                    line += (f"; vs all {len(obs)} views: within 2 sigma on {frac:.0%} of the ROI "
                             f"(median diff {med_d:.3f} px, combined stdev {med_u:.3f} px)")
                except Exception as e:  # noqa: BLE001 - a bench line, not a failure of the run
                    line += f"; comparison failed: {e}"
            print(line + f"  [{time.perf_counter() - t0:.0f} s]", flush=True)


def part_latency() -> None:
    import copy
    import json

    from calib.quality.assess import assess_camera
    from calib.testing.synthetic import board_poses

    print("== latency: per-frame answer (detection + checks + warm solve + assessment + next pose), rendered "
          f"frames of a known {LENSMODEL.replace('OPENCV4', 'OPENCV8')} camera, board {BOARD}; 12 trial frames "
          "at each point, each answered from the same held views")
    board = parse_board(BOARD)
    for size in ((640, 480), (1920, 1080)):
        model = truth_model("LENSMODEL_OPENCV8", size)
        rt = board_poses(model, board, 60, seed=7)
        rays = ray_grid(model)
        frames = [render_view(model, board, rt[i], 100 + i, rays=rays)[0] for i in range(len(rt))]
        s = CaptureSession(CalibrationConfig(board=BOARD))
        it = iter(range(len(frames)))
        for target in (10, 30):
            for i in it:
                s.add_frame([f"f{i:03d}.png"], [frames[i]])
                if s.views >= target:
                    break
            trials = [j for j in range(len(frames) - 12, len(frames))]
            answer, detect, solve, parts, job_assess = [], [], [], [], []
            for j in trials:
                s2 = copy.deepcopy(s)
                t0 = time.perf_counter()
                a = s2.add_frame([f"t{j:03d}.png"], [frames[j]])
                t1 = time.perf_counter()
                st = s2.state()
                t2 = time.perf_counter()
                json.dumps(st)  # what the service stores and answers
                answer.append(1e3 * (time.perf_counter() - t0))
                cam = s2.cameras[0]
                detect.append(cam.timings_ms.get("detect", np.nan))
                if a.accepted:
                    solve.append(answer[-1] - detect[-1])
                    parts.append([a.timings_ms["detect_check"] - detect[-1], cam.timings_ms["solve"],
                                  cam.timings_ms["assess"], 1e3 * (t2 - t1), 1e3 * (time.perf_counter() - t2)])
                    assert cam.solution is not None
                    t3 = time.perf_counter()
                    assess_camera(cam.solution, cam.views, board, s2.config)
                    job_assess.append(1e3 * (time.perf_counter() - t3))
            solve_a = np.array(solve) if solve else np.array([np.nan])
            pm = np.median(np.array(parts), axis=0) if parts else np.full(5, np.nan)
            print(f"{size[0]}x{size[1]} at {s.views} views: answer p50 {np.percentile(answer, 50):.0f} ms, "
                  f"p95 {np.percentile(answer, 95):.0f} ms; detection p50 {np.nanpercentile(detect, 50):.0f} ms, "
                  f"p95 {np.nanpercentile(detect, 95):.0f} ms; answer minus detection (accepted frames, "
                  f"{len(solve)}) p50 {np.percentile(solve_a, 50):.0f} ms, p95 {np.percentile(solve_a, 95):.0f} ms "
                  "(target p95 < 150 ms)", flush=True)
            print(f"    where it goes (medians, ms): checks {pm[0]:.1f}, warm solve {pm[1]:.1f}, live assessment "
                  f"{pm[2]:.1f} (the job's full assessment of the same views, valid-intrinsics region, 60 x 40 "
                  f"grid and guidance: {np.median(job_assess) if job_assess else np.nan:.1f}), next pose "
                  f"{pm[3]:.1f}, state JSON {pm[4]:.1f}", flush=True)


if __name__ == "__main__":
    main()
