"""Foreign views: two views of 'another camera' (the OpenCV sample left
views zoomed 1.3x about an off-centre point) among 11 genuine ones."""
from __future__ import annotations

import numpy as np
import pytest

from calib.config import SubsetConfig
from calib.subset.best_subset import search_subset
from calib.subset.diagnosis import REASON
from calib.subset.objective import evaluate
from calib.subset.problem import Problem
from calib.subset.views import stack_views

LENS = "LENSMODEL_OPENCV5"


def _genuine_level(obs, board, backend):
    """Per-view errors of the genuine views under the 11-genuine-view calibration."""
    vs = stack_views(obs, board, (640, 480))
    pb = Problem([vs], LENS, backend, "mean", 2, vs.n)
    all_sol = pb.all_views()
    genuine = np.array([not o.name.startswith("zoom") for o in obs])
    sol = evaluate(vs, LENS, backend, genuine, all_sol.cams[0])
    return dict(zip(vs.names, sol.errors, strict=False)), genuine, all_sol


@pytest.mark.parametrize("backend", ["opencv", "mrcal"])
def test_robust_objective_drops_the_foreign_views(foreign_opencv_left, backend):
    obs, board, foreign = foreign_opencv_left
    level, genuine, all_sol = _genuine_level(obs, board, backend)
    res = search_subset(obs, board, LENS, (640, 480), backend,
                        SubsetConfig(method="exhaustive"), workers=1)
    doc = res.document
    assert doc["objective"] == "robust"
    assert not set(doc["search_chosen"]) & foreign  # the objective alone rejects them
    assert {d["image"] for d in doc["dropped"]} == foreign
    for d in doc["dropped"]:
        assert d["reason"].startswith(REASON)
    diag = {d["image"]: d for d in doc["diagnosis"]}
    assert {n for n, d in diag.items() if d["flagged"]} == foreign
    for name, e11 in level.items():
        if name in foreign:
            continue
        # genuine views stay at their 11-view level (within 2 %) ...
        assert diag[name]["error_px"] == pytest.approx(e11, rel=0.02)
    # ... while all 13 views bend the model: the genuine views get >= 30 % worse
    g_all = all_sol.errors[genuine].mean()
    assert g_all > 1.3 * np.mean([level[n] for n in level if n not in foreign])


def test_mean_objective_reproduces_the_papers_preference(foreign_opencv_left):
    """The foreign-views table (docs/subset_search.md): under the paper's mean, 11 genuine + 1 foreign view
    score lower than the 11 genuine views, although every genuine view is
    worse under that calibration; the robust objective ranks them the other
    way round."""
    obs, board, foreign = foreign_opencv_left
    vs = stack_views(obs, board, (640, 480))
    genuine = np.array([n not in foreign for n in vs.names])
    plus_one = genuine.copy()
    plus_one[vs.names.index("zoom01.jpg")] = True
    for objective in ("mean", "robust"):
        pb = Problem([vs], LENS, "opencv", objective, 2, vs.n)
        g11, g12 = pb.exact(np.array([genuine, plus_one]), pb.all_views())
        if objective == "mean":
            assert g12.e < g11.e  # the mean prefers bending toward the foreign view
            worse = g12.errors[genuine] > g11.errors[genuine]
            assert worse.mean() >= 0.7
            assert g12.errors[genuine].mean() > 1.05 * g11.errors[genuine].mean()  # 0.205 vs 0.188 px
        else:
            assert g11.e < g12.e
    # the mean's own optimum (exhaustive) and the result after the diagnosis
    res = search_subset(obs, board, LENS, (640, 480), "opencv",
                        SubsetConfig(method="exhaustive", objective="mean"), workers=1)
    doc = res.document
    assert {d["image"] for d in doc["dropped"] if d["flagged"]} == foreign
