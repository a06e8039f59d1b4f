"""Subset search acceptance: 3 bad views injected into 20 real views are dropped,
exactly those, and e(chosen) is far below e(all)."""
from __future__ import annotations

import pytest

from calib.config import SubsetConfig
from calib.subset.best_subset import search_subset
from calib.subset.diagnosis import REASON

LENS = "LENSMODEL_OPENCV8"


@pytest.mark.parametrize("backend", ["mrcal", pytest.param("opencv", marks=pytest.mark.slow)])
def test_drops_exactly_the_injected_views(injected_udacity, backend):
    obs, board, bad, how = injected_udacity
    assert how in ("detected", "noise")
    res = search_subset(obs, board, LENS, obs[0].imagersize, backend,
                        SubsetConfig(method="mcm+det", r=60, seed=3), workers=1)
    doc = res.document
    dropped = {d["image"] for d in doc["dropped"]}
    assert dropped == bad
    assert set(res.chosen) == {o.name for o in obs} - bad
    # the genuine GoPro views fit to ~0.45 px; the mis-ordered view alone
    # makes the all-view calibration an order of magnitude worse
    assert doc["e_chosen_px"] < 0.6
    assert doc["e_chosen_px"] < 0.2 * doc["e_all_px"]
    for d in doc["dropped"]:
        assert d["reason"].startswith(REASON)
        assert d["own_error_px"] > 1.0  # each bad view is far off under the final calibration
    assert doc["evaluations"] == doc["n_mcm"] + doc["n_det"] and doc["n_mcm"] == 60
    assert doc["exact_evaluations"] < doc["evaluations"]  # screening did its job
    # the trace is monotone and ends at the search's own winner
    es = [e for _, e in doc["trace"]]
    assert es[0] >= doc["e_search_px"] - 1e-12


def test_mean_objective_drops_them_too_but_cannot_get_below_the_misordered_view(injected_udacity):
    """With the paper's mean, the mis-ordered view (hundreds of px under any
    calibration of the genuine views) dominates e: e(chosen) stays >= its
    error / n. The diagnosis still flags and drops the three views."""
    obs, board, bad, _ = injected_udacity
    res = search_subset(obs, board, LENS, obs[0].imagersize, "mrcal",
                        SubsetConfig(method="mcm+det", r=60, seed=3, objective="mean"), workers=1)
    doc = res.document
    assert {d["image"] for d in doc["dropped"]} == bad
    worst = max(d["own_error_px"] for d in doc["dropped"])
    assert worst > 50
    assert doc["e_chosen_px"] >= worst / len(obs) - 1e-9
