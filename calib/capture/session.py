"""A live capture session: frames arrive one by one; each is detected,
checked (calib.capture.frame_checks), and when accepted the camera is
re-solved warm from the previous solution (the earlier views keep their
board poses, the new view's pose comes from a PnP fit through the current
model; one optimisation, the board warp warm-started too), then assessed
with the same quality code as a job (calib.quality.assess: MPE,
uncertainty, coverage, gates), made cheaper for a live answer: the
uncertainty map on a LIVE_GRID grid instead of 60 x 40 (the MPE grid is the
job's), and mrcal's valid-intrinsics region only when a gate
(``valid_roi_fraction``) asks for it. The finished job assesses in full.

``CaptureCamera`` is one camera; ``CaptureSession`` is one (mono) or two
(stereo) of them fed together. A stereo pair is accepted only when both
cameras accept their image; its verdict is the two cameras' verdicts (the
final job solves the rig jointly). Nothing here knows about HTTP or SQL.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import mrcal
import numpy as np

from calib.boards import BoardSpec
from calib.capture.candidates import best_candidate
from calib.capture.frame_checks import FrameLimits, edge_blur_px, pose_change, seen_fraction
from calib.capture.next_pose import choose, from_coverage, from_guidance
from calib.config import CalibrationConfig
from calib.detect import detect_view
from calib.errors import CalibError
from calib.mono.mrcal_solve import calibrate_mrcal, estimate_focal_px, observations_array, refine_mrcal, solution_from_inputs
from calib.quality.assess import assess_camera
from calib.quality.gates import DEFAULT_GATES
from calib.types import CameraSolution, ViewObservation

MIN_SOLVE_VIEWS = 3
# the live state's uncertainty map (nx, ny); the job's assessment uses 60 x 40
LIVE_GRID = (30, 20)
# the warm solve starts with the last solve's outliers rejected while they
# are at most this fraction of the corners
MAX_CARRIED_OUTLIERS = 0.02

# rejection reasons (the frame answer's ``reason``)
NO_BOARD = "no_board"
BLURRED = "blurred"
PARTIAL = "partial"
TOO_CLOSE = "too_close"
SOLVE_FAILED = "solve_failed"


@dataclass
class FrameCheck:
    """The fate of one camera's image before solving: reason None = acceptable.
    corners: (N, 2) px or None; blur_px, seen: the measured figures."""

    view: ViewObservation
    reason: str | None
    message: str | None = None
    blur_px: float | None = None
    seen: float | None = None
    pose_change: float | None = None


@dataclass
class CaptureCamera:
    """One camera's accepted views and its current solution."""

    board: BoardSpec
    config: CalibrationConfig
    limits: FrameLimits = field(default_factory=FrameLimits)
    imagersize: tuple[int, int] | None = None
    views: list[ViewObservation] = field(default_factory=list)
    solution: CameraSolution | None = None
    quality: dict[str, Any] | None = None
    extras: dict[str, Any] | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)
    _next_pose: dict[str, Any] | None = field(default=None, repr=False)
    _next_pose_key: tuple | None = field(default=None, repr=False)

    def check(self, name: str, gray: np.ndarray) -> FrameCheck:
        """Detect and check one image (uint8 (H, W)); does not change the camera."""
        t0 = time.perf_counter()
        view = detect_view(name, gray, self.board)
        self.timings_ms["detect"] = 1e3 * (time.perf_counter() - t0)
        return self.check_view(view, gray)

    def check_view(self, view: ViewObservation, gray: np.ndarray | None = None) -> FrameCheck:
        """Check a detected view (the blur check needs its image ``gray``;
        corner-only input, e.g. simulated observations, skips it)."""
        if not view.usable:
            return FrameCheck(view, NO_BOARD, "board not detected")
        corners = view.corners_px
        seen = seen_fraction(corners, self.board)
        if seen < self.limits.min_corner_fraction:
            return FrameCheck(view, PARTIAL, f"only {seen:.0%} of the board's corners seen "
                              f"(minimum {self.limits.min_corner_fraction:.0%})", seen=seen)
        blur = None
        if gray is not None:
            blur = edge_blur_px(gray, corners)
            if blur > self.limits.max_blur_px:
                return FrameCheck(view, BLURRED, f"edges blurred over {blur:.1f} px "
                                  f"(maximum {self.limits.max_blur_px:.1f} px)", blur_px=blur, seen=seen)
        assert view.imagersize is not None
        size = view.imagersize
        change = pose_change(corners, [v.corners_px for v in self.views], size)
        if change < self.limits.min_pose_change:
            return FrameCheck(view, TOO_CLOSE, f"pose too close to one already held (corners moved "
                              f"{change:.1%} of the diagonal, minimum {self.limits.min_pose_change:.1%})",
                              blur_px=blur, seen=seen, pose_change=change)
        return FrameCheck(view, None, None, blur, seen, None if not np.isfinite(change) else change)

    def accept(self, view: ViewObservation) -> str | None:
        """Add a checked view and re-solve; None, or SOLVE_FAILED's message
        (then the view is not kept and the previous solution stays)."""
        assert view.imagersize is not None
        self.imagersize = self.imagersize or view.imagersize
        self.views.append(view)
        if len(self.views) < MIN_SOLVE_VIEWS:
            return None
        try:
            self._solve()
        except CalibError as e:
            self.views.pop()
            return str(e)
        return None

    def _solve(self) -> None:
        assert self.imagersize is not None
        t0 = time.perf_counter()
        sol = None
        if self.solution is not None:
            try:
                sol = self._warm_solve()
            except CalibError:
                sol = None
            # a warm solve that landed far worse than the last one: start cold
            if sol is not None and not (sol.rms_px < max(3 * self.solution.rms_px, 1.0)):
                sol = None
        if sol is None:
            sol = calibrate_mrcal(self.views, self.board, self.config.lensmodel, self.imagersize,
                                  seed=self.config.seed)
        t1 = time.perf_counter()
        self.solution = sol
        gates = self.config.gates or DEFAULT_GATES
        # the live state skips what its gates do not ask for (module docstring)
        self.quality, self.extras = assess_camera(sol, self.views, self.board, self.config, guidance=False,
                                                  valid_region="valid_roi_fraction" in gates, grid=LIVE_GRID)
        t2 = time.perf_counter()
        self.timings_ms.update(solve=1e3 * (t1 - t0), assess=1e3 * (t2 - t1))

    def _warm_solve(self) -> CameraSolution:
        """Re-solve from the previous intrinsics and board poses; the new
        view's pose from PnP on its corners unprojected by the current model."""
        prev = self.solution
        assert prev is not None and self.imagersize is not None
        rts = []
        for v in self.views:
            rt = prev.rt_cam_board.get(v.name)
            rts.append(np.asarray(rt, float) if rt is not None else self._pnp(v, prev))
        warp = prev.extra.get("calobject_warp_m")
        n = self.board.n_corners
        outl = np.array([np.asarray(prev.outlier_mask.get(v.name, np.zeros(n, bool)), bool).reshape(n)
                         for v in self.views])
        # a solve that threw out many corners may have thrown out good ones
        # (a poor early model): then rejection starts afresh
        seen = np.array([np.isfinite(v.corners_px[:, 0]) for v in self.views])
        carried = outl if outl.sum() <= MAX_CARRIED_OUTLIERS * max(int(seen.sum()), 1) else None
        inputs, weights = refine_mrcal(self.views, self.board, self.imagersize, prev.intrinsics, np.array(rts),
                                       [prev.lensmodel], seed=self.config.seed,
                                       calobject_warp0=None if warp is None else np.array(warp, float),
                                       outliers0=carried)
        sol = solution_from_inputs(inputs, weights, self.views, self.board, self.imagersize)
        sol.extra["optimization_inputs"] = inputs  # spares assess_camera decoding the model's copy
        return sol

    def _pnp(self, view: ViewObservation, sol: CameraSolution) -> np.ndarray:
        """(6,) rt_cam_board of a view through the solution's lens model."""
        c = view.corners_px
        ok = np.isfinite(c[:, 0])
        v = mrcal.unproject(c[ok], sol.lensmodel, sol.intrinsics)
        m = v[:, :2] / v[:, 2:3]
        obj = self.board.object_points()[ok]
        good, rvec, tvec = cv2.solvePnP(obj.astype(np.float64), m.astype(np.float64), np.eye(3), None)
        if not good:
            raise CalibError(f"{view.name}: no board pose through the current model")
        return np.r_[rvec.ravel(), tvec.ravel()]

    # ------------------------------------------------------------ state
    def passed(self) -> bool:
        return bool(self.quality is not None and self.quality["verdict"]["pass"])

    def state(self) -> dict[str, Any]:
        """This camera's part of the session state (JSON-able)."""
        q = self.quality
        corners = (np.concatenate([v.corners_px for v in self.views]) if self.views else np.zeros((0, 2)))
        counts = None
        if self.extras is not None:
            counts = np.asarray(self.extras["coverage_counts"]).tolist()
        elif self.imagersize is not None:
            from calib.quality.coverage import coverage_from_corners

            counts = coverage_from_corners(corners, self.imagersize).counts.tolist()
        return {
            "views": len(self.views),
            "imagersize": list(self.imagersize) if self.imagersize else None,
            "coverage": None if q is None else q["coverage"],
            "coverage_counts": counts,
            "mpe_px": None if q is None else q["mpe_px"],
            "uncertainty_px": None if q is None or q["uncertainty_px"] is None
            else q["uncertainty_px"]["working_distance"]["max"],
            "rms_px": None if self.solution is None else float(self.solution.rms_px),
            "intrinsics": None if self.solution is None else [float(x) for x in self.solution.intrinsics],
            "lensmodel": self.config.lensmodel,
            "verdict": None if q is None else q["verdict"],
            "passed": self.passed(),
            "next_pose": self.next_pose(corners),
        }

    def next_pose(self, corners: np.ndarray) -> dict[str, Any] | None:
        """The pose to ask for next (calib.capture.next_pose), cached until
        the held views or the solution change."""
        key = (len(self.views), id(self.solution), self.imagersize)
        if self._next_pose_key != key:
            self._next_pose, self._next_pose_key = self._compute_next_pose(corners), key
        return self._next_pose

    def _compute_next_pose(self, corners: np.ndarray) -> dict[str, Any] | None:
        if self.imagersize is None:
            return None
        q = self.quality
        if q is not None and self.extras is not None and self.solution is not None:
            gate = (self.config.gates or DEFAULT_GATES).get("coverage")
            need_cov = gate is not None and q["coverage"] < gate
            held = [v.corners_px for v in self.views]
            counts = np.asarray(self.extras["coverage_counts"])
            ctx = self.extras.get("uncertainty_context")
            best = None
            if ctx is not None:
                best = best_candidate(ctx, self.board, float(q["s_px"]) ** 2, int(q["nu"]), q["working_distance_m"],
                                      float(q["alpha"]), held, 1.5 * self.limits.min_pose_change, counts, need_cov,
                                      self.config.roi)
            if best is None:
                best = choose(self.extras.get("next_view_candidates") or [], self.solution.lensmodel,
                              self.solution.intrinsics, self.board, self.imagersize, counts, need_cov,
                              held, 1.5 * self.limits.min_pose_change)
            if best is not None:
                return from_guidance(best, self.solution.lensmodel, self.solution.intrinsics, self.board)
        # one view cannot fix a focal length: a ~64 deg lens until two can
        f = (estimate_focal_px(observations_array(self.views, self.board), self.board, self.imagersize)
             if len(self.views) >= 2 else 0.8 * self.imagersize[0])
        widths = [float(np.linalg.norm(v.corners_px[self.board.cols - 1] - v.corners_px[0])) for v in self.views
                  if np.all(np.isfinite(v.corners_px[[0, self.board.cols - 1]]))]
        return from_coverage(corners, len(self.views), self.imagersize, self.board, f,
                             float(np.median(widths)) if widths else None)


@dataclass
class FrameAnswer:
    """accepted, reason (None when accepted), message, per camera checks."""

    accepted: bool
    reason: str | None
    message: str | None
    checks: list[FrameCheck]
    timings_ms: dict[str, float]


class CaptureSession:
    """One or two cameras fed frame by frame (module docstring)."""

    def __init__(self, config: CalibrationConfig, limits: FrameLimits | None = None) -> None:
        self.config = config
        self.board = config.board_spec
        n = 2 if config.mode == "stereo" else 1
        self.cameras = [CaptureCamera(self.board, config, limits or FrameLimits()) for _ in range(n)]
        self.frames = 0
        self.rejected: dict[str, int] = {}
        # (width, height) of each camera's first frame: every later one must match
        self.frame_sizes: list[tuple[int, int] | None] = [None] * n

    def add_frame(self, names: list[str], grays: list[np.ndarray]) -> FrameAnswer:
        """One frame: an image per camera (uint8 (H, W) each)."""
        if len(grays) != len(self.cameras):
            raise ValueError(f"expected {len(self.cameras)} image(s), got {len(grays)}")
        t0 = time.perf_counter()
        checks = [cam.check(n, g) for cam, n, g in zip(self.cameras, names, grays, strict=True)]
        return self._decide(checks, t0)

    def add_views(self, views: list[ViewObservation], grays: list[np.ndarray] | None = None) -> FrameAnswer:
        """One frame given as detected views (one per camera); the blur check
        runs when their images ``grays`` are given."""
        if len(views) != len(self.cameras):
            raise ValueError(f"expected {len(self.cameras)} view(s), got {len(views)}")
        t0 = time.perf_counter()
        gs: list[np.ndarray | None] = list(grays) if grays is not None else [None] * len(views)
        return self._decide([cam.check_view(v, g) for cam, v, g in zip(self.cameras, views, gs, strict=True)], t0)

    def _decide(self, checks: list[FrameCheck], t0: float) -> FrameAnswer:
        self.frames += 1
        for cam, c in zip(self.cameras, checks, strict=True):
            cam.imagersize = cam.imagersize or c.view.imagersize  # the next pose can be drawn from frame 1 on
        t1 = time.perf_counter()
        bad = next((c for c in checks if c.reason is not None), None)
        if bad is None:
            for i, (cam, c) in enumerate(zip(self.cameras, checks, strict=True)):
                msg = cam.accept(c.view)
                if msg is not None:
                    for other in self.cameras[:i]:  # keep the cameras' views paired
                        other.views.pop()
                    bad = FrameCheck(c.view, SOLVE_FAILED, msg)
                    break
        t2 = time.perf_counter()
        timings = {"detect_check": 1e3 * (t1 - t0), "solve_assess": 1e3 * (t2 - t1)}
        if bad is not None:
            self.rejected[bad.reason or ""] = self.rejected.get(bad.reason or "", 0) + 1
            return FrameAnswer(False, bad.reason, bad.message, checks, timings)
        return FrameAnswer(True, None, None, checks, timings)

    def restore(self, views: list[list[ViewObservation]], frames: int, rejected: dict[str, int]) -> None:
        """Rebuild from stored accepted views (per camera, in order) with one
        cold solve per camera (after a server restart)."""
        for cam, vs in zip(self.cameras, views, strict=True):
            cam.views = list(vs)
            if vs:
                cam.imagersize = vs[0].imagersize
            if len(vs) >= MIN_SOLVE_VIEWS:
                cam._solve()
        self.frames, self.rejected = frames, dict(rejected)

    @property
    def views(self) -> int:
        return len(self.cameras[0].views)

    @property
    def done(self) -> bool:
        return all(c.passed() for c in self.cameras)

    def state(self) -> dict[str, Any]:
        """{"views", "frames", "rejected", "done", "coverage", "mpe_px",
        "uncertainty_px", "verdict", "next_pose", "cameras": [...]}; the
        top-level figures are those of the camera furthest from passing
        (mono: the camera)."""
        cams = [c.state() for c in self.cameras]
        lead = next((s for s in cams if not s["passed"]), cams[0])
        return {"views": self.views, "frames": self.frames, "rejected": dict(self.rejected), "done": self.done,
                "coverage": lead["coverage"], "mpe_px": lead["mpe_px"], "uncertainty_px": lead["uncertainty_px"],
                "verdict": lead["verdict"], "next_pose": lead["next_pose"], "cameras": cams}
