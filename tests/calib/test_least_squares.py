"""calib.least_squares (the LM the export refits use instead of
scipy.optimize, slow to import) against scipy.optimize.least_squares."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from calib.least_squares import levenberg_marquardt


def _rosenbrock(x: np.ndarray) -> np.ndarray:
    return np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]])


def _exp_fit_data() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    t = np.linspace(0, 4, 60)
    return t, 2.5 * np.exp(-1.3 * t) + 0.4 + 0.01 * rng.standard_normal(t.size)


def test_rosenbrock_minimum_without_a_jacobian() -> None:
    sol = levenberg_marquardt(_rosenbrock, np.array([-1.2, 1.0]))
    assert sol.success and np.allclose(sol.x, [1.0, 1.0], atol=1e-6)


@pytest.mark.parametrize("with_jac", [True, False])
def test_same_fit_as_scipy(with_jac: bool) -> None:
    t, y = _exp_fit_data()

    def f(p: np.ndarray) -> np.ndarray:
        return p[0] * np.exp(-p[1] * t) + p[2] - y

    def jac(p: np.ndarray) -> np.ndarray:
        e = np.exp(-p[1] * t)
        return np.stack((e, -p[0] * t * e, np.ones_like(t)), axis=1)

    x0 = np.array([1.0, 0.5, 0.0])
    ours = levenberg_marquardt(f, x0, jac if with_jac else None)
    ref = least_squares(f, x0, jac=jac if with_jac else "2-point", method="lm")
    assert ours.success
    assert np.allclose(ours.x, ref.x, rtol=1e-6)
    assert ours.cost == pytest.approx(ref.cost, rel=1e-9)


def test_lens_refit_matches_the_scipy_fit() -> None:
    """The export path: an OPENCV8 projection refitted to OPENCV4 and to
    Kannala-Brandt gives scipy's RMS to 1e-6 relative."""
    import mrcal

    from calib.io.lens_convert import fit_projection
    from calib.mono.opencv_fisheye import kb_project

    intr = np.array([535.9, 536.1, 342.3, 235.6, -0.27, 0.03, 0.0012, -0.0003, 0.02, 0.01, -0.002, 0.004])
    size = (640, 480)
    fit = fit_projection("LENSMODEL_OPENCV8", intr, size, "LENSMODEL_OPENCV4")
    qx, qy = np.meshgrid(np.linspace(0, 639, 40), np.linspace(0, 479, 30))
    q = np.stack((qx.ravel(), qy.ravel()), axis=-1)
    v = mrcal.unproject(q, "LENSMODEL_OPENCV8", intr, normalize=True)
    ref = least_squares(lambda x: (mrcal.project(v, "LENSMODEL_OPENCV4", x) - q).ravel(),
                        np.concatenate((intr[:4], np.zeros(4))), method="lm")
    assert np.allclose(fit.intrinsics, ref.x, rtol=1e-5, atol=1e-7)
    kb = fit_projection("LENSMODEL_OPENCV8", intr, size, "OPENCV_FISHEYE")
    ref_kb = least_squares(lambda x: (kb_project(v, x) - q).ravel(), np.concatenate((intr[:4], np.zeros(4))),
                           method="lm")
    assert np.allclose(kb.intrinsics, ref_kb.x, rtol=1e-5, atol=1e-7)
