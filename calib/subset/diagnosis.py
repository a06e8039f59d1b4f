"""Per-view diagnosis: which views do not belong with the others.

For every view: its error under the final calibration, and under the
calibration WITHOUT it (leave-one-out; for a view outside the chosen subset
that is the final calibration itself). The leave-one-out errors of views in
the subset are predicted by the linearised update (screening.py) and
re-solved exactly for every view whose prediction comes anywhere near the
flag threshold, so a flag always rests on an exact re-solve.

A robust z-score compares each view's leave-one-out error with the others:
z = (e_loo - median) / (1.4826 MAD), the MAD floored at 10 % of the median so
a set of near-identical views does not turn 0.02 px differences into large z.
A view is flagged when z > Z_FLAG and e_loo > RATIO_FLAG * median: it is far
outside the spread of the others AND several times the typical error.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.subset.problem import MultiSolution, Problem

Z_FLAG = 5.0
RATIO_FLAG = 3.0
REASON = "inconsistent with the other views: likely another camera, board or a mis-detection"


@dataclass
class ViewDiagnosis:
    image: str
    in_subset: bool
    error_px: float          # mean corner error under the final calibration
    loo_error_px: float      # ... under the calibration without this view
    loo_exact: bool          # loo_error_px from a real re-solve (else linearised)
    z: float
    flagged: bool
    reason: str | None

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def robust_z(x: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(z (n,), median, sigma) with sigma = max(1.4826 MAD, 0.1 median)."""
    med = float(np.median(x))
    sigma = max(1.4826 * float(np.median(np.abs(x - med))), 0.1 * med, 1e-9)
    return (x - med) / sigma, med, sigma


def diagnose(problem: Problem, final: MultiSolution, names: list[str]) -> list[ViewDiagnosis]:
    """Diagnose every view of ``problem`` under ``final`` (names: (n,))."""
    n = problem.n
    loo = final.errors.copy()
    exact = ~final.mask.copy()
    idx_in = np.flatnonzero(final.mask)
    if len(idx_in) > problem.n_min or len(idx_in) > 2:
        masks = np.repeat(final.mask[None], len(idx_in), axis=0)
        masks[np.arange(len(idx_in)), idx_in] = False
        pred, _ = problem.predict(problem.linearise(final), masks)
        loo[idx_in] = pred[np.arange(len(idx_in)), idx_in]
        # verify exactly every view the prediction puts near a flag
        z, med, sigma = robust_z(loo)
        near = (z > 0.5 * Z_FLAG) | (loo > 0.5 * RATIO_FLAG * med)
        ver = [j for j, i in enumerate(idx_in) if near[i]]
        if ver:
            sols = problem.exact(masks[ver], final)
            for j, s in zip(ver, sols, strict=False):
                i = idx_in[j]
                loo[i], exact[i] = s.errors[i], True
    z, med, _ = robust_z(loo)
    flagged = (z > Z_FLAG) & (loo > RATIO_FLAG * med)
    return [ViewDiagnosis(names[i], bool(final.mask[i]), float(final.errors[i]), float(loo[i]),
                          bool(exact[i]), float(z[i]), bool(flagged[i]), REASON if flagged[i] else None)
            for i in range(n)]
