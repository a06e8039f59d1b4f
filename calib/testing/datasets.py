"""Loading real dataset folders as ViewObservations for the subset tests and
benchmarks (detection with the shared ``calib.detect``), cached by file
content so repeated runs skip detection. The cache lives outside the checkout
(CALSVC_CACHE, default ~/.cache/calsvc/subset)."""
from __future__ import annotations

import hashlib
import os
import pickle
from pathlib import Path

import cv2
import numpy as np

from calib.boards import BoardSpec
from calib.detect import DETECTOR_VERSION, detect_images
from calib.types import ImageInput, ViewObservation

# (folder relative to the datasets root, glob, board string) of the real sets
# used by the subset tests and benches.
SETS: dict[str, tuple[str, str, str]] = {
    "udacity": ("udacity_gopro_wide_8x6", "GOPR*.jpg", "chessboard:8x6:0.025"),
    "opencv_left": ("opencv_samples_stereo_9x6", "left*.jpg", "chessboard:9x6:0.025"),
    "opencv_right": ("opencv_samples_stereo_9x6", "right*.jpg", "chessboard:9x6:0.025"),
    "sony": ("boofcv_sony_dsc_hx5v_chessboard_4x6", "*.jpg", "chessboard:4x6:0.03"),
    "picam960": ("photonvision_picam_chessboard_7x7/960_720_1", "*.jpg", "chessboard:7x7:0.0254"),
    "picam640": ("photonvision_picam_chessboard_7x7/640_480_1", "*.*", "chessboard:7x7:0.0254"),
    "lifecam480": ("photonvision_lifecam_chessboard_10x10/2024-01-02_lifecam_480", "*.*", "chessboard:10x10:0.0254"),
    "gloworm": ("photonvision_gloworm_chessboard_8x6/960_720_1", "*.*", "chessboard:8x6:0.0254"),
    "sourishg_left": ("sourishg_stereo_webcam_9x6/1", "left*.jpg", "chessboard:9x6:0.02423"),
    "xinningshen": ("xinningshen_fisheye_9x6", "*.jpg", "chessboard:9x6:0.025"),
    "boofcv_fisheye": ("boofcv_fisheye_chessboard_4x6", "*.jpg", "chessboard:4x6:0.03"),
    "charuco_tutorial": ("opencv_charuco_tutorial_5x7", "*.jpg", "charuco:5x7:0.04:0.02:DICT_6X6_250"),
}

_IMAGE_EXT = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff"}


def cache_dir() -> Path:
    d = Path(os.environ.get("CALSVC_CACHE", Path.home() / ".cache" / "calsvc" / "subset"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def image_files(root: Path, key: str) -> list[Path]:
    folder, pattern, _ = SETS[key]
    files = sorted(p for p in (root / folder).glob(pattern) if p.suffix.lower() in _IMAGE_EXT)
    return files


def read_gray(path: Path) -> np.ndarray:
    g = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if g is None:
        raise FileNotFoundError(path)
    return g


def detect_cached(images: list[tuple[str, np.ndarray]], board: BoardSpec) -> list[ViewObservation]:
    """detect_images on (name, grey (H, W) uint8) images, cached by content
    and calib.detect.DETECTOR_VERSION (a new detector never reads old corners)."""
    h = hashlib.sha256(f"{board}|detector {DETECTOR_VERSION}".encode())
    for name, g in images:
        h.update(name.encode())
        h.update(np.ascontiguousarray(g).tobytes())
    path = cache_dir() / f"{h.hexdigest()[:32]}.pkl"
    if path.exists():
        with open(path, "rb") as f:
            return pickle.load(f)
    obs = detect_images([ImageInput(n, pixels=g) for n, g in images], board)
    # written whole then renamed: parallel test processes may fill the same entry
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        pickle.dump(obs, f)
    os.replace(tmp, path)
    return obs


def load_set(root: Path, key: str, limit: int | None = None) -> tuple[list[ViewObservation], BoardSpec,
                                                                      dict[str, np.ndarray]]:
    """(usable observations (at most ``limit``, in file order), board, grey
    images by name) of a real set."""
    from calib.boards import parse_board

    board = parse_board(SETS[key][2])
    files = image_files(root, key)
    images = [(p.name, read_gray(p)) for p in files]
    obs = [o for o in detect_cached(images, board) if o.usable]
    if limit is not None:
        obs = obs[:limit]
    keep = {o.name for o in obs}
    return obs, board, {n: g for n, g in images if n in keep}
