"""The known-truth generators themselves: seeded, geometrically right."""
from __future__ import annotations

import mrcal
import numpy as np

from calib.boards import parse_board
from calib.testing.synthetic import (
    board_box,
    board_poses,
    project_corners,
    ray_grid,
    render_view,
    synthetic_views,
    truth_model,
)

BOARD = parse_board("chessboard:7x5:0.05")
SIZE = (800, 600)


def test_seeded_and_reproducible() -> None:
    m = truth_model("LENSMODEL_OPENCV8", SIZE)
    a, ra = synthetic_views(m, BOARD, 6, seed=4)
    b, rb = synthetic_views(m, BOARD, 6, seed=4)
    c, _ = synthetic_views(m, BOARD, 6, seed=5)
    np.testing.assert_array_equal(ra, rb)
    np.testing.assert_array_equal(a[3].corners, b[3].corners)
    assert not np.allclose(a[3].corners, c[3].corners)
    # the global numpy RNG is left as it was
    np.random.seed(123)
    x = np.random.random()
    np.random.seed(123)
    synthetic_views(m, BOARD, 2, seed=1)
    assert np.random.random() == x


def test_poses_keep_board_and_margin_in_view() -> None:
    m = truth_model("LENSMODEL_OPENCV8", SIZE)
    rt = board_poses(m, BOARD, 10, seed=2)
    q = project_corners(m, BOARD, rt)
    assert q.shape == (10, BOARD.n_corners, 2)
    assert np.all(q >= 0) and np.all(q[..., 0] < SIZE[0]) and np.all(q[..., 1] < SIZE[1])
    # corner (0,0) projects where the pose says: R*0 + t = t
    np.testing.assert_allclose(q[:, 0], mrcal.project(rt[:, 3:], *m.intrinsics()), atol=1e-9)


def test_noise_has_the_stated_sigma() -> None:
    m = truth_model("LENSMODEL_STEREOGRAPHIC", SIZE)
    noisy, rt = synthetic_views(m, BOARD, 40, seed=3, noise_px=0.5)
    exact = project_corners(m, BOARD, rt)
    d = np.concatenate([v.corners for v in noisy]) - exact.reshape(-1, 2)
    assert abs(np.std(d) - 0.5) < 0.03 and abs(np.mean(d)) < 0.03


def test_render_puts_corners_at_their_projections() -> None:
    """A rendered corner is a saddle of the image at the projected point:
    the 4 quadrants around it alternate dark/light."""
    m = truth_model("LENSMODEL_OPENCV8", SIZE)
    rt = board_poses(m, BOARD, 1, seed=7)[0]
    img, q = render_view(m, BOARD, rt, seed=1, noise_grey=0.0, blur_sigma_px=0.0)
    assert img.shape == (SIZE[1], SIZE[0]) and img.dtype == np.uint8
    for x, y in q[[0, 8, 20, -1]]:
        xi, yi = int(round(x)), int(round(y))
        tl, tr = img[yi - 3, xi - 3], img[yi - 3, xi + 3]
        bl, br = img[yi + 3, xi - 3], img[yi + 3, xi + 3]
        assert abs(int(tl) - int(br)) < 30 and abs(int(tr) - int(bl)) < 30
        assert abs(int(tl) - int(tr)) > 120


def test_cropped_render_is_the_whole_frame_render() -> None:
    """render_view computes only the board's box when it can: the image is
    the same, bit for bit, for ordinary poses and for poses crossing the
    frame's edge or seen at grazing angles (where it renders the whole frame)."""
    m = truth_model("LENSMODEL_OPENCV8", (640, 400))
    rays = ray_grid(m)
    rng = np.random.default_rng(5)
    boxed = 0
    for i, base in enumerate(board_poses(m, BOARD, 4, 1)):
        for k in range(4):
            rt = base.copy()
            if k:  # shifted over the frame's edge, tilted hard
                rt[3:] += rng.normal(0, 0.15, 3) * np.array([1, 1, 0.5])
                rt[:3] += rng.normal(0, 0.5, 3)
                rt[5] = max(rt[5], 0.05)
            whole, q_whole = render_view(m, BOARD, rt, 7 + i, rays=rays, crop=False)
            cropped, q = render_view(m, BOARD, rt, 7 + i, rays=rays)
            assert np.array_equal(whole, cropped) and np.array_equal(q_whole, q, equal_nan=True), (i, k)
            boxed += board_box(m, BOARD, rt, whole.shape, rays) is not None
    assert boxed >= 2  # the box was taken (3 of these 16 poses: the others fall back)
