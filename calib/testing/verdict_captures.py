"""Simulated captures of one known camera for measuring the verdict's error
rate (bench/bench_verdict.py, tests/quality).

A capture is what a station operator produces: N views of a chessboard held
somewhere in the image, tilted, at some distance, detected with some pixel
noise. :func:`random_spec` draws the knobs from a seeded generator,
:func:`simulate_capture` turns a spec into corner observations with
``mrcal.synthesize_board_observations`` (the true board poses are kept) and
:func:`true_roi_error` measures how wrong a solved model really is.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import mrcal
import numpy as np

from calib.boards import BoardSpec, parse_board
from calib.testing.synthetic import truth_model
from calib.types import CameraSolution, ViewObservation

IMAGERSIZE = (1280, 800)
BOARD = "chessboard:10x7:0.04"
# the solve models a capture uses: the truth is always the OPENCV8 camera of
# truth_model(); the splined model covers its ~64 deg field with margin
SPLINED = "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=8_Ny=5_fov_x_deg=80"
LENSMODELS = ("LENSMODEL_OPENCV8", SPLINED)


@dataclass(frozen=True)
class CaptureSpec:
    """One simulated capture.

    n_views: board views (4-30); spread: where the board is held, as the
    fraction of the half-field the board centre wanders over (0.05 = always
    in the centre, 1 = the whole image); tilt_deg: tilt noise radius about x
    and y (roll a third of it); distance_m: nominal camera-board distance;
    noise_px: per-coordinate Gaussian corner noise; lensmodel: the model the
    calibration solves for; seed: the pose and noise draws.
    """

    n_views: int
    spread: float
    tilt_deg: float
    distance_m: float
    noise_px: float
    lensmodel: str
    seed: int

    def as_dict(self) -> dict:
        return asdict(self)


def random_spec(rng: np.random.Generator, seed: int) -> CaptureSpec:
    """A capture drawn uniformly over the bench's ranges (module docstring)."""
    return CaptureSpec(
        n_views=int(rng.integers(4, 31)),
        spread=float(rng.choice([0.05, 0.25, 0.5, 0.75, 1.0])),
        tilt_deg=float(rng.uniform(5.0, 45.0)),
        distance_m=float(rng.uniform(0.5, 1.6)),
        noise_px=float(rng.uniform(0.1, 0.5)),
        lensmodel=str(rng.choice(LENSMODELS)),
        seed=int(seed),
    )


def truth_camera() -> mrcal.cameramodel:
    """The one known camera every capture sees (OPENCV8, 1280x800, f = 1024 px)."""
    return truth_model("LENSMODEL_OPENCV8", IMAGERSIZE)


def simulate_capture(spec: CaptureSpec, truth: mrcal.cameramodel | None = None
                     ) -> tuple[list[ViewObservation], dict[str, np.ndarray], BoardSpec]:
    """(views named "view-NNN.png", true rt_cam_board (6,) by view name, board).

    The board is always fully in view (mrcal's rejection sampling); its centre
    wanders over ``spread`` of the half-field at the nominal distance.
    """
    truth = truth or truth_camera()
    board = parse_board(BOARD)
    w, h = truth.imagersize()
    fx, fy = truth.intrinsics()[1][:2]
    d = spec.distance_m
    half_x, half_y = d * (w / 2) / fx, d * (h / 2) / fy
    t = np.radians(spec.tilt_deg)
    state = np.random.get_state()
    np.random.seed(spec.seed)  # synthesize_board_observations draws from numpy's global RNG
    try:
        q, Rt = mrcal.synthesize_board_observations(
            [truth], object_width_n=board.cols, object_height_n=board.rows, object_spacing=board.square_m,
            calobject_warp=None, rt_ref_boardcenter=np.array([0.0, 0.0, 0.0, 0.0, 0.0, d]),
            rt_ref_boardcenter__noiseradius=np.array([t, t, t / 3, spec.spread * half_x, spec.spread * half_y,
                                                       0.2 * d]),
            Nframes=spec.n_views, which="all-cameras-must-see-full-board")
    finally:
        np.random.set_state(state)
    rng = np.random.default_rng(spec.seed + 7919)
    q = q[:, 0] + rng.normal(0.0, spec.noise_px, q[:, 0].shape)
    rt = mrcal.rt_from_Rt(Rt)
    views, poses = [], {}
    for i in range(spec.n_views):
        name = f"view-{i:03d}.png"
        views.append(ViewObservation(name, (int(w), int(h)), q[i].reshape(-1, 2), None, "synthetic"))
        poses[name] = rt[i]
    return views, poses, board


def true_roi_error(truth: mrcal.cameramodel, solution: CameraSolution, true_poses: dict[str, np.ndarray],
                   q_px: np.ndarray, distance_m: float | None) -> np.ndarray:
    """True projection error (px) of a solved mono model at pixels q_px (..., 2).

    A point seen by the true camera at pixel q and distance_m (None: at
    infinity) is carried into each used view's board frame with the true pose,
    back into the solved camera frame with the solved pose, averaged over the
    views, and projected with the solved intrinsics; the error is the distance
    to q. This is the implied transform mrcal's projection uncertainty
    (method "mean-pcam") describes, so the error is exactly what the MPE and
    uncertainty figures predict, with no refit that could hide an error.
    """
    names = [n for n in solution.rt_cam_board if n in true_poses]
    if not names:
        raise ValueError("the solution shares no view with the truth")
    v = mrcal.unproject(np.ascontiguousarray(q_px, float), *truth.intrinsics(), normalize=True)
    rt_true = np.array([true_poses[n] for n in names])  # camera <- board, truth
    rt_solved = np.array([np.asarray(solution.rt_cam_board[n], float) for n in names])
    if distance_m is None:
        # directions: rotations only
        r_true_inv = -rt_true[:, :3]
        pb = mrcal.rotate_point_r(r_true_inv[:, None, :], v.reshape(-1, 3)[None])
        pc = mrcal.rotate_point_r(rt_solved[:, None, :3], pb).mean(axis=0)
    else:
        p = v.reshape(-1, 3) * distance_m
        pb = mrcal.transform_point_rt(mrcal.invert_rt(rt_true)[:, None, :], p[None])
        pc = mrcal.transform_point_rt(rt_solved[:, None, :], pb).mean(axis=0)
    q_solved = mrcal.project(pc, solution.lensmodel, np.asarray(solution.intrinsics, float))
    return np.linalg.norm(q_solved - np.asarray(q_px, float).reshape(-1, 2), axis=-1).reshape(np.shape(q_px)[:-1])


def fitted_roi_error(truth: mrcal.cameramodel, solution: CameraSolution, q_px: np.ndarray,
                     distance_m: float | None) -> np.ndarray:
    """The same error after the rotation/translation that best aligns the two
    models over q_px (mrcal.implied_Rt10__from_unprojections, as
    mrcal.projection_diff fits it): a lower bound of :func:`true_roi_error`,
    reported beside it in the bench."""
    q = np.ascontiguousarray(np.asarray(q_px, float).reshape(-1, 2))
    v0 = mrcal.unproject(q, *truth.intrinsics(), normalize=True)
    v1 = mrcal.unproject(q, solution.lensmodel, np.asarray(solution.intrinsics, float), normalize=True)
    d = 1.0 if distance_m is None else distance_m
    rt10 = mrcal.implied_Rt10__from_unprojections(q, v0 * d, v1 * d, atinfinity=distance_m is None,
                                                  focus_radius=1e9)
    p1 = mrcal.transform_point_Rt(rt10, v0 * d) if distance_m is not None else mrcal.rotate_point_R(rt10[:3], v0)
    q1 = mrcal.project(p1, solution.lensmodel, np.asarray(solution.intrinsics, float))
    return np.linalg.norm(q1 - q, axis=-1).reshape(np.shape(q_px)[:-1])
