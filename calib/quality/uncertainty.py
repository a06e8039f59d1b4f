"""Fast mrcal projection uncertainty over image grids.

mrcal's ``projection_uncertainty`` (method "mean-pcam") computes, per query
point, the full (2, Nstate) gradient dq/db and sandwiches it with the
solve's covariance through the sparse Jacobian. Here the covariance is
reduced once per model to a small dense block, so each query point costs a
(2, Ny) x (Ny, Ny) product with Ny = Nintrinsics_state + 6 + 12:

- the frame part of dq/db is linear in z = outer(g, [p_ref, 1]) (g = dq/dp_ref,
  2x3; p_ref the query point in the reference frame), because
  d(R_i p_frame_i)/dr_i = sum_k p_frame_k d(R_i e_k)/dr_i and
  p_frame_i = R_i^T (p_ref - t_i). So dq/db[frames] = z B with a fixed
  (12, 6 Nframes) matrix B, and P Sigma P^T collapses all frames to 12
  numbers per row (at infinity the homogeneous 1 becomes 0, which drops the
  translations exactly as mrcal does).
- the covariance is Var(b*) = inv(J*'J*) J*obs' J*obs inv(J*'J*) in mrcal's
  packed state (regularisation rows excluded from the noise), unpacked with
  the state scales D, exactly as mrcal states it.

Units: pixels for q, metres for p_cam, Var(q) in px^2 per (px of input noise)^2
until multiplied by sigma^2.
"""
from __future__ import annotations

from dataclasses import dataclass

import mrcal
import numpy as np


@dataclass
class UncertaintyContext:
    """Per-model precomputation (one optimizer_callback + one dense solve).

    sigma_r: (Ny, Ny) reduced covariance of y = [dq/dintrinsics_state,
             dq/dextrinsics (6, if optimized), z (12, if frames optimized)]
             per unit input pixel noise.
    cov_info_r: (Ny, Ny) P inv(J'J) P' (inverse information, regularisation
             rows included) for like-for-like what-if updates (guidance).
    observed_sigma_px: mrcal's own estimate of the input noise (sqrt of the
             variance of the board measurements), px.
    """

    lensmodel: str
    intrinsics: np.ndarray
    imagersize: tuple[int, int]
    rt_cam_ref: np.ndarray
    intr_cols: slice  # columns of mrcal.project's dq/dintrinsics in the state
    has_extrinsics: bool
    has_frames: bool
    sigma_r: np.ndarray
    cov_info_r: np.ndarray
    state_scale: np.ndarray
    istate_intrinsics: int | None
    istate_extrinsics: int | None
    observed_sigma_px: float
    nstate: int
    reduce: np.ndarray  # (Ny, Nstate) P: y-space <- state, sigma_r = P cov P'
    n_intr_state: int


def _camera_extrinsics_index(oi: dict, icam: int) -> int:
    ifcice = oi.get("indices_frame_camintrinsics_camextrinsics")
    ifcice = np.zeros((0, 3), np.int32) if ifcice is None else ifcice
    ie = np.unique(ifcice[ifcice[:, 1] == icam, 2])
    if ie.size != 1:
        raise ValueError(f"camera {icam}: expected one stationary extrinsics, got {ie.tolist()}")
    return int(ie[0])


def build_context(model: mrcal.cameramodel, optimization_inputs: dict | None = None) -> UncertaintyContext:
    """Precompute the reduced covariance for one mrcal model that carries
    optimization_inputs (stationary camera, board observations only).

    optimization_inputs: the already-decoded dict, if the caller has it
    (``model.optimization_inputs()`` base85-decodes on every call, which
    costs more than the whole uncertainty computation)."""
    oi = optimization_inputs if optimization_inputs is not None else model.optimization_inputs()
    if oi is None:
        raise ValueError("model has no optimization_inputs")
    icam = model.icam_intrinsics()
    _, x, J, F = mrcal.optimizer_callback(**oi)
    if F is None:
        raise ValueError("factorization of J'J failed")
    nstate = J.shape[1]
    nreg = mrcal.num_measurements_regularization(**oi)
    scale = np.ones(nstate)
    mrcal.unpack_state(scale, **oi)

    lensmodel = oi["lensmodel"]
    intrinsics = np.asarray(oi["intrinsics"][icam], float)
    ist_intr = mrcal.state_index_intrinsics(icam, **oi)
    n_intr_state = mrcal.num_intrinsics_optimization_params(**oi)
    has_core = mrcal.lensmodel_metadata_and_config(lensmodel)["has_core"]
    off = 4 if (not oi.get("do_optimize_intrinsics_core") and has_core) else 0
    intr_cols = slice(off, off + n_intr_state)

    ie = _camera_extrinsics_index(oi, icam)
    if ie < 0:
        rt_cam_ref = mrcal.identity_rt()
        ist_extr = None
    else:
        rt_cam_ref = np.asarray(oi["rt_cam_ref"][ie], float)
        ist_extr = mrcal.state_index_extrinsics(ie, **oi)
    ist_frames = mrcal.state_index_frames(0, **oi)
    rt_ref_frame = oi.get("rt_ref_frame")
    has_frames = ist_frames is not None and rt_ref_frame is not None and len(rt_ref_frame) > 0

    rows = []
    if ist_intr is not None:
        p = np.zeros((n_intr_state, nstate))
        p[np.arange(n_intr_state), ist_intr + np.arange(n_intr_state)] = 1
        rows.append(p)
    if ist_extr is not None:
        p = np.zeros((6, nstate))
        p[np.arange(6), ist_extr + np.arange(6)] = 1
        rows.append(p)
    if has_frames:
        assert ist_frames is not None and rt_ref_frame is not None  # has_frames says so
        nf = len(rt_ref_frame)
        p = np.zeros((12, nstate))
        p[:, ist_frames : ist_frames + 6 * nf] = _frames_basis(rt_ref_frame)
        rows.append(p)
    pm = np.concatenate(rows, axis=0)
    # Only P Var(b) P' is needed: solve J*'J* X' = D P' for the Ny rows at once
    # instead of forming the dense Nstate x Nstate covariance.
    pd = pm * scale[None, :]
    xp = F.solve_xt_JtJ_bt(np.ascontiguousarray(pd))  # (Ny, Nstate) = P D inv(J*'J*)
    cov_info_r = xp @ pd.T  # P D inv(J*'J*) D P': inverse-information covariance
    if nreg:
        y = J[: J.shape[0] - nreg] @ xp.T  # (Nobs, Ny)
        sigma_r = y.T @ y
    else:
        sigma_r = cov_info_r
    sigma_r = 0.5 * (sigma_r + sigma_r.T)

    meas = mrcal.measurements_board(oi, x=x).ravel()
    observed = float(np.sqrt(np.var(meas))) if meas.size else float("nan")
    return UncertaintyContext(
        lensmodel=lensmodel,
        intrinsics=intrinsics,
        imagersize=(int(model.imagersize()[0]), int(model.imagersize()[1])),
        rt_cam_ref=rt_cam_ref,
        intr_cols=intr_cols if ist_intr is not None else slice(0, 0),
        has_extrinsics=ist_extr is not None,
        has_frames=bool(has_frames),
        sigma_r=sigma_r,
        cov_info_r=0.5 * (cov_info_r + cov_info_r.T),
        state_scale=scale,
        istate_intrinsics=ist_intr,
        istate_extrinsics=ist_extr,
        observed_sigma_px=observed,
        nstate=nstate,
        reduce=pm,
        n_intr_state=n_intr_state if ist_intr is not None else 0,
    )


def _frames_basis(rt_ref_frame: np.ndarray) -> np.ndarray:
    """(12, 6 Nframes) B with dq/db[frames] = z B, z = vec(outer(g, ph)),
    g (2x3 rows) = dq/dp_ref, ph = [p_ref, 1] (finite) or [p_ref, 0] (infinity)."""
    rt = np.asarray(rt_ref_frame, float)
    nf = len(rt)
    eye = np.eye(3)
    # d_dr[i, k, a, m] = d(R_i e_k)_a / dr_m
    _, d_dr, _ = mrcal.rotate_point_r(rt[:, None, :3], eye[None], get_gradients=True)
    rmat = mrcal.R_from_r(rt[:, :3])
    hom = np.concatenate([np.broadcast_to(eye, (nf, 3, 3)), -rt[:, 3:, None]], axis=2)  # (nf, 3, 4)
    q = np.swapaxes(rmat, -1, -2) @ hom  # (nf, 3 k, 4 b): p_frame = q @ ph
    b = np.zeros((3, 4, nf, 6))
    b[:, :, :, :3] = np.einsum("ikb,ikam->abim", q, d_dr)
    b[np.arange(3), 3, :, 3 + np.arange(3)] = 1.0
    return b.reshape(12, 6 * nf) / nf


def query_gradients(ctx: UncertaintyContext, p_cam: np.ndarray, atinfinity: bool) -> np.ndarray:
    """(..., 2, Ny) reduced gradients y for camera-frame points p_cam (..., 3) m."""
    p_cam = np.asarray(p_cam, float)
    _, dq_dp, dq_di = mrcal.project(p_cam, ctx.lensmodel, ctx.intrinsics, get_gradients=True)
    parts = [dq_di[..., ctx.intr_cols]]
    rt_ref_cam = mrcal.invert_rt(ctx.rt_cam_ref)
    if atinfinity:
        p_ref = mrcal.rotate_point_r(rt_ref_cam[:3], p_cam)
        _, dpc_dr, dpc_dpref = mrcal.rotate_point_r(ctx.rt_cam_ref[:3], p_ref, get_gradients=True)
    else:
        p_ref = mrcal.transform_point_rt(rt_ref_cam, p_cam)
        _, dpc_drt, dpc_dpref = mrcal.transform_point_rt(ctx.rt_cam_ref, p_ref, get_gradients=True)
    if ctx.has_extrinsics:
        ge = np.zeros(p_cam.shape[:-1] + (2, 6))
        if atinfinity:
            ge[..., :3] = dq_dp @ dpc_dr
        else:
            ge = dq_dp @ dpc_drt
        parts.append(ge)
    if ctx.has_frames:
        g = dq_dp @ dpc_dpref  # (..., 2, 3)
        ph = np.concatenate([p_ref, np.full(p_ref.shape[:-1] + (1,), 0.0 if atinfinity else 1.0)], axis=-1)
        z = g[..., :, :, None] * ph[..., None, None, :]  # (..., 2, 3, 4)
        parts.append(z.reshape(z.shape[:-2] + (12,)))
    return np.concatenate(parts, axis=-1)


def projection_covariance(ctx: UncertaintyContext, p_cam: np.ndarray, atinfinity: bool,
                          sigma_px: float, sigma_r: np.ndarray | None = None) -> np.ndarray:
    """(..., 2, 2) Var(q) in px^2 for camera-frame points p_cam (..., 3), input
    pixel noise sigma_px (per coordinate). sigma_r overrides the reduced
    covariance (e.g. after a hypothetical extra view)."""
    y = query_gradients(ctx, p_cam, atinfinity)
    t = y @ (ctx.sigma_r if sigma_r is None else sigma_r)
    return (t @ np.swapaxes(y, -1, -2)) * sigma_px**2


def worst_direction_stdev(cov: np.ndarray) -> np.ndarray:
    """(...) sqrt of the largest eigenvalue of (..., 2, 2) covariances."""
    a, b, c = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    return np.sqrt((a + c) / 2 + np.sqrt((a - c) ** 2 / 4 + b * b))


def image_grid(imagersize: tuple[int, int], nx: int, ny: int) -> np.ndarray:
    """(ny, nx, 2) pixel grid spanning the whole imager, corner pixel to corner pixel."""
    w, h = imagersize
    gx, gy = np.meshgrid(np.linspace(0, w - 1, nx), np.linspace(0, h - 1, ny))
    return np.stack([gx, gy], axis=-1)


def grid_points(ctx: UncertaintyContext, q: np.ndarray, distance_m: float | None) -> np.ndarray:
    """Camera-frame points (..., 3) observed at pixels q (..., 2); distance_m
    None means at infinity (unit vectors)."""
    v = mrcal.unproject(np.ascontiguousarray(q, float), ctx.lensmodel, ctx.intrinsics, normalize=True)
    return v if distance_m is None else v * distance_m


def uncertainty_grid(ctx: UncertaintyContext, sigma_px: float, distance_m: float | None,
                     nx: int = 60, ny: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Worst-direction projection stdev (ny, nx) in px over the imager at
    distance_m (None: infinity), and the pixel grid (ny, nx, 2)."""
    q = image_grid(ctx.imagersize, nx, ny)
    p = grid_points(ctx, q, distance_m)
    cov = projection_covariance(ctx, p, distance_m is None, sigma_px)
    return worst_direction_stdev(cov), q


def grid_stats(values: np.ndarray, mask: np.ndarray | None = None) -> dict[str, float | None]:
    """{"max", "p95", "median"} of finite grid values (px), only where mask
    (same shape, bool; None: everywhere) is set; all None when no value is finite."""
    v = values if mask is None else values[mask]
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"max": None, "p95": None, "median": None}
    return {"max": float(v.max()), "p95": float(np.percentile(v, 95)), "median": float(np.median(v))}
