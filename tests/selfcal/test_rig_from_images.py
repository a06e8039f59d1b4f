"""selfcal_rig from raw image pairs: render a textured plane through a drifted
rig, rectify with the nominal models, extract, solve, recover the drift."""
from __future__ import annotations

import cv2
import mrcal
import numpy as np

from calib.selfcal.rig import selfcal_rig

W, H = 640, 480


def _render(model, rt_cam_ref, texture, z_plane=6.0, half_size_m=6.0):
    gx, gy = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    v = mrcal.unproject(np.stack([gx, gy], -1), *model.intrinsics(), normalize=True)
    rt_ref_cam = mrcal.invert_rt(rt_cam_ref)
    o = rt_ref_cam[3:]
    d = mrcal.rotate_point_r(rt_ref_cam[:3], v)
    t = (z_plane - o[2]) / d[..., 2]
    p = o + t[..., None] * d
    n = texture.shape[0]
    mx = ((p[..., 0] + half_size_m) / (2 * half_size_m) * (n - 1)).astype(np.float32)
    my = ((p[..., 1] + half_size_m) / (2 * half_size_m) * (n - 1)).astype(np.float32)
    return cv2.remap(texture, mx, my, cv2.INTER_CUBIC)


def test_recovers_drift_from_raw_image_pairs():
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (1500, 1500)).astype(np.uint8), (0, 0), 2.5)
    tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX)
    intr = np.array([500.0, 500.0, 319.5, 239.5, -0.05, 0.01, 0, 0])
    m0 = mrcal.cameramodel(intrinsics=("LENSMODEL_OPENCV4", intr), imagersize=(W, H), rt_cam_ref=np.zeros(6))
    rt10 = np.array([0.0, 0.0, 0.0, -0.25, 0.0, 0.0])
    m1 = mrcal.cameramodel(intrinsics=("LENSMODEL_OPENCV4", intr), imagersize=(W, H), rt_cam_ref=rt10)
    rt10_true = mrcal.compose_rt(np.r_[0.004, -0.002, 0.003, 0, 0, 0], rt10)
    left = _render(m0, np.zeros(6), tex)
    right = _render(m1, rt10_true, tex)
    doc, rt = selfcal_rig(m0, m1, [(left, right)], {"pairs_rectified": False})
    err_before = np.degrees(np.linalg.norm(mrcal.compose_r(rt10[:3], -rt10_true[:3])))
    err_after = np.degrees(np.linalg.norm(mrcal.compose_r(rt[:3], -rt10_true[:3])))
    assert doc["n_available"] > 200
    assert err_before > 0.25
    assert err_after < 0.02, (err_before, err_after, doc["phi_rad"])  # measured ~0.005 deg
    assert doc["rmse_px"] < 0.2
