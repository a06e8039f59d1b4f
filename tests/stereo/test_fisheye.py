"""Fisheye lenses: mrcal (OPENCV8 / splined) and OpenCV's Kannala-Brandt
model (lensmodel "OPENCV_FISHEYE", calib.mono.opencv_fisheye)."""
from __future__ import annotations

from pathlib import Path

import mrcal
import numpy as np
import pytest
import yaml

from calib.boards import BoardSpec, parse_board
from calib.detect import detect_images
from calib.mono.mrcal_solve import calibrate_mrcal
from calib.mono.opencv_fisheye import calibrate_fisheye, kb_project
from calib.stereo.opencv_stereo import solve_stereo_opencv
from calib.testing.stereo_synthetic import extrinsics_error
from calib.types import ImageInput, ViewObservation

SPLINED = "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=12_Ny=12_fov_x_deg=200"


def _detect(folder: Path, board: BoardSpec) -> list[ViewObservation]:
    files = sorted(folder.glob("*.jpg"))
    return detect_images([ImageInput(p.name, p.read_bytes()) for p in files], board)


@pytest.fixture(scope="module")
def boofcv(datasets: Path):
    b = parse_board("chessboard:4x6:0.03")
    return b, _detect(datasets / "boofcv_fisheye_chessboard_4x6", b)


@pytest.fixture(scope="module")
def xinningshen(datasets: Path):
    b = parse_board("chessboard:9x6:0.025")  # square size not stated: intrinsics only
    return b, _detect(datasets / "xinningshen_fisheye_9x6", b)


def _mei_project(v: np.ndarray, ref: dict) -> np.ndarray:
    """BoofCV's unified (Mei) model: the reference fisheye.yaml."""
    xs = v / np.linalg.norm(v, axis=-1, keepdims=True)
    z = xs[:, 2] + ref["mirror_offset"]
    m = xs[:, :2] / z[:, None]
    r2 = np.sum(m * m, axis=1)
    k = ref["radial"] + [0.0, 0.0]
    m = m * (1 + k[0] * r2 + k[1] * r2 * r2)[:, None]
    return np.column_stack((ref["fx"] * m[:, 0] + ref["cx"], ref["fy"] * m[:, 1] + ref["cy"]))


@pytest.mark.slow
def test_boofcv_circular_fisheye_splined_matches_reference(boofcv, datasets: Path) -> None:
    """A >180 degree circular fisheye: OPENCV8 cannot hold it (x/z
    projection), the splined stereographic model can. Compared with BoofCV's
    own Mei-model calibration (0.35 px on these corners) through projections
    of rays up to 80 degrees off-axis."""
    board, obs = boofcv
    assert sum(v.usable for v in obs) == 26
    spl = calibrate_mrcal(obs, board, SPLINED, (640, 720))
    o8 = calibrate_mrcal(obs, board, "LENSMODEL_OPENCV8", (640, 720))
    assert spl.rms_px < 0.35
    text = (datasets / "boofcv_fisheye_chessboard_4x6" / "fisheye.yaml").read_text()
    ref_doc = yaml.safe_load(text.split("\n", 1)[1] if text.startswith("%YAML") else text)
    p = ref_doc.get("pinhole", ref_doc)
    ref = {
        "fx": p["fx"], "fy": p["fy"], "cx": p["cx"], "cy": p["cy"],
        "mirror_offset": ref_doc["mirror_offset"], "radial": list(ref_doc["radial_tangential"]["radial"]),
    }
    th, ph = np.meshgrid(np.radians(np.linspace(0, 80, 9)), np.linspace(0, 2 * np.pi, 16, endpoint=False))
    v = np.stack((np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)), -1).reshape(-1, 3)
    # the two calibrations' camera frames differ by a small rotation: align
    # it (as mrcal-show-projection-diff does) before comparing pixels
    q_ref = _mei_project(v, ref)

    def against_reference(model: mrcal.cameramodel) -> np.ndarray:
        v_ours = mrcal.unproject(q_ref, *model.intrinsics(), normalize=True)
        ok = np.isfinite(v_ours).all(axis=1)
        R = mrcal.align_procrustes_vectors_R01(v_ours[ok], v[ok])
        with np.errstate(all="ignore"):
            e = np.linalg.norm(mrcal.project(v @ R.T, *model.intrinsics()) - q_ref, axis=1)
        return np.where(np.isfinite(e), e, np.inf)

    err = against_reference(spl.model)
    assert np.median(err) < 2.0 and err.max() < 6.0, (np.median(err), err.max())
    # OPENCV8 is the wrong model for this lens, measurably: its RMS on the
    # corners is no guide (its solve on this set swings between 0.26 and 3.3 px
    # for 1e-5 px corner changes: docs/detection.md), its projection away from
    # the corners is
    err8 = against_reference(o8.model)
    print(f"\nagainst BoofCV's model, rays <= 80 deg: splined median {np.median(err):.2f} max {err.max():.2f} px; "
          f"OPENCV8 median {np.median(err8):.2f} max {err8.max():.2f} px (corner RMS {spl.rms_px:.3f} / {o8.rms_px:.3f})")
    wide = np.array([[np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)]
                     for a in np.radians([92.0, 95.0]) for b in np.linspace(0, 2 * np.pi, 8, endpoint=False)])
    with np.errstate(all="ignore"):
        q_spl, q_o8 = (mrcal.project(wide, *m.intrinsics()) for m in (spl.model, o8.model))
    print("rays 92-95 deg off-axis: splined", np.round(q_spl[:3], 1).tolist(), "OPENCV8", np.round(q_o8[:3], 1).tolist())
    # past 90 degrees (inside this lens's field of view) the x/z projection
    # mirrors a ray to the other side of the principal point; the splined
    # model keeps it on its own side
    side_spl = np.sum((q_spl - spl.intrinsics[2:4]) * wide[:, :2], axis=1)
    side_o8 = np.sum((q_o8 - o8.intrinsics[2:4]) * wide[:, :2], axis=1)
    assert np.all(side_spl > 0) and np.all(side_o8 < 0), (side_spl, side_o8)


@pytest.mark.slow
def test_xinningshen_fisheye_both_backends(xinningshen) -> None:
    board, obs = xinningshen
    assert sum(v.usable for v in obs) == 15
    kb = calibrate_fisheye(obs, board, (640, 640))
    m8 = calibrate_mrcal(obs, board, "LENSMODEL_OPENCV8", (640, 640))
    assert kb.lensmodel == "OPENCV_FISHEYE" and kb.intrinsics.shape == (8,)
    assert kb.rms_px < 0.4 and m8.rms_px < 0.4
    assert abs(kb.intrinsics[0] - m8.intrinsics[0]) / m8.intrinsics[0] < 0.03
    assert np.allclose(kb.intrinsics[2:4], m8.intrinsics[2:4], atol=4.0)
    # the mrcal approximation carried by the solution reproduces the KB projection
    approx = kb.extra["mrcal_approximation"]
    assert approx["lensmodel"] == "LENSMODEL_OPENCV8" and approx["fit_rms_px"] < 0.25
    assert kb.model.intrinsics()[0] == "LENSMODEL_OPENCV8"


def _kb_rig(seed: int = 0, n: int = 30, noise: float = 0.3):
    """Synthetic Kannala-Brandt stereo pair (baseline 100 mm)."""
    rng = np.random.default_rng(seed)
    board = BoardSpec("chessboard", 9, 6, 0.05)
    intr = [np.array([300.0, 300.5, 639.5, 479.5, 0.02, -0.01, 0.004, -0.001]),
            np.array([302.0, 301.5, 641.0, 478.0, 0.015, -0.008, 0.003, -0.001])]
    rt10 = np.array([0.01, -0.03, 0.005, -0.10, 0.002, 0.001])
    pts = board.object_points() - board.object_points().mean(axis=0)
    obs = [[], []]
    for k in range(n):
        r = rng.normal(0, 0.5, 3)
        z = rng.uniform(0.25, 0.5)
        t = np.array([rng.uniform(-1.0, 1.0) * z, rng.uniform(-0.8, 0.8) * z, z])
        p0 = mrcal.transform_point_rt(np.concatenate((r, t)), pts)
        p1 = mrcal.transform_point_rt(rt10, p0)
        for cam, p in ((0, p0), (1, p1)):
            q = kb_project(p, intr[cam]) + rng.normal(0, noise, (len(p), 2))
            # canonical board frame = pts shifted back to corner 0
            obs[cam].append(ViewObservation(f"c{cam}_{k}", (1280, 960), q, None, "synthetic"))
    return board, obs, rt10


def test_opencv_fisheye_stereo_on_synthetic_truth() -> None:
    board, obs, rt10 = _kb_rig()
    js = solve_stereo_opencv(obs[0], obs[1], board, "OPENCV_FISHEYE")
    db, drot = extrinsics_error(js.rt_cam1_cam0, rt10)
    # two-stage (mono intrinsics fixed, then extrinsics): ~0.15 deg measured
    assert abs(db) < 1e-3 and drot < 0.25, (db, drot)
    assert js.rms_px < 0.6
    assert js.cameras[0].lensmodel == "OPENCV_FISHEYE"


def test_opencv_fisheye_stereo_through_calibrate_stereo() -> None:
    """The whole stereo entry point with lensmodel OPENCV_FISHEYE (config
    built with model_construct until calib/config.py accepts that name)."""
    from calib.config import CalibrationConfig
    from calib.stereo.rig import calibrate_stereo

    board, obs, rt10 = _kb_rig(seed=1)
    cfg = CalibrationConfig.model_construct(
        mode="stereo", board=str(board), lensmodel="OPENCV_FISHEYE", backend="opencv", seed=0, imagersize=None
    )
    cams, doc, extras = calibrate_stereo(cfg, obs[0], obs[1])
    assert abs(doc["baseline_m"] - 0.10) < 1e-3
    assert [c.lensmodel for c in cams] == ["OPENCV_FISHEYE"] * 2
    # rectification runs on the mrcal approximations: rows still line up
    assert abs(doc["rectification"]["mean_px"]) < 0.2 and doc["rectification"]["std_px"] < 1.0
