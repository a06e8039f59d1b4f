"""Rectified-stereo vertical-residual model (papers.md part A, eq. 9-10).

Both rectified cameras share the pinhole intrinsics (f, cx, cy) (mrcal's
rectified_system gives them identical intrinsics). The right camera's
residual misalignment is a rotation R(phi) = Rz(phi3) Ry(phi2) Rx(phi1)
(XYZ fixed axes) about its own centre, baseline fixed along x. A left pixel
(u_l, v_l) with disparity u_d = u_l - u_r is the 3-D point Z [(u_l-cx)/f,
(v_l-cy)/f, 1]; seen from the right camera it is Z [(u_r-cx)/f, (v_l-cy)/f, 1]
before the misalignment, so the predicted right row is

    f(u_l, v_l, u_d; phi) = f (R m)_y / (R m)_z + cy,  m = [(u_r - cx)/f, (v_l - cy)/f, 1]

(the depth and the baseline length cancel). Residual r = v_r - f(...), px.
Every function broadcasts over leading batch dimensions (runs, points).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RectifiedGeometry:
    """f (= fx), cx, cy in px of the rectified pinhole cameras, fy when it
    differs from fx; imagersize (w, h) px."""

    f: float
    cx: float
    cy: float
    imagersize: tuple[int, int]
    fy: float | None = None

    @property
    def f_y(self) -> float:
        return self.f if self.fy is None else self.fy


def _axis_rotations(phi: np.ndarray):
    a, b, c = phi[..., 0], phi[..., 1], phi[..., 2]
    z, o = np.zeros_like(a), np.ones_like(a)

    def mat(rows):
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)

    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    rx = mat([[o, z, z], [z, ca, -sa], [z, sa, ca]])
    ry = mat([[cb, z, sb], [z, o, z], [-sb, z, cb]])
    rz = mat([[cc, -sc, z], [sc, cc, z], [z, z, o]])
    drx = mat([[z, z, z], [z, -sa, -ca], [z, ca, -sa]])
    dry = mat([[-sb, z, cb], [z, z, z], [-cb, z, -sb]])
    drz = mat([[-sc, -cc, z], [cc, -sc, z], [z, z, z]])
    return rx, ry, rz, drx, dry, drz


def rotation_xyz(phi: np.ndarray) -> np.ndarray:
    """(..., 3, 3) R = Rz(phi3) Ry(phi2) Rx(phi1) for phi (..., 3) rad."""
    rx, ry, rz, *_ = _axis_rotations(np.asarray(phi, float))
    return rz @ ry @ rx


def predict_vr(geom: RectifiedGeometry, phi: np.ndarray, ul: np.ndarray, vl: np.ndarray, ur: np.ndarray,
               with_jacobian: bool = False):
    """Predicted right rows (..., N) px for phi (..., 3) rad and pixel arrays
    (..., N); with_jacobian also returns d vr_hat / d phi (..., N, 3) px/rad.
    (u_d = ul - ur; only ur enters, see the module docstring.)"""
    phi = np.asarray(phi, float)
    rx, ry, rz, drx, dry, drz = _axis_rotations(phi)
    fy = geom.f_y
    m = np.stack([(ur - geom.cx) / geom.f, (vl - geom.cy) / fy, np.ones_like(np.asarray(vl, float))], axis=-1)
    r = rz @ ry @ rx
    rm = m @ np.swapaxes(r, -1, -2)
    vr = fy * rm[..., 1] / rm[..., 2] + geom.cy
    if not with_jacobian:
        return vr
    jac = np.empty(vr.shape + (3,))
    for j, dr in enumerate((rz @ ry @ drx, rz @ dry @ rx, drz @ ry @ rx)):
        drm = m @ np.swapaxes(dr, -1, -2)
        jac[..., j] = fy * (drm[..., 1] * rm[..., 2] - rm[..., 1] * drm[..., 2]) / rm[..., 2] ** 2
    return vr, jac
