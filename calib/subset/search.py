"""Subset search strategies (papers.md part B): Monte-Carlo (Algorithm 1), the
deterministic add-one/remove-one extension, exhaustive, none.

With ``problem.screen`` every candidate is first scored by the linearised
model (screening.py) and only the promising ones are re-solved exactly:
those ranked best by the prediction, plus every one whose prediction lies
within the screen's measured error (``margin``) of the best exact value. The
margin is re-measured on each batch (|predicted - exact| on the candidates
just solved), so where the screen disagrees with real solves more candidates
go to exact evaluation; the model is re-linearised at each new best. The
value returned is always an exact e(s).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from math import comb

import numpy as np

from calib.subset.problem import MultiSolution, Problem

MAX_EXHAUSTIVE = 1 << 18  # ~30 s of solves on 2 cores: bounds one job's CPU (docs/hardening.md)
K_EXPLORE = 32
POOL_MIN = 20_000


@dataclass
class SearchOutcome:
    best: MultiSolution
    n_mcm: int = 0
    n_det: int = 0
    iterations: int = 0
    trace: list[tuple[int, float]] = field(default_factory=list)
    starts: list[MultiSolution] = field(default_factory=list)  # best distinct MC subsets


def draw_subsets(rng: np.random.Generator, n: int, r: int, n_min: int, n_max: int) -> np.ndarray:
    """r distinct random subsets (r, n) bool; each size uniform in [n_min, n_max].

    r is capped at the number of subsets there are.
    """
    total = sum(comb(n, k) for k in range(n_min, n_max + 1))
    r = min(r, total)
    seen: set[bytes] = set()
    out = np.zeros((r, n), dtype=bool)
    i = 0
    while i < r:
        k = int(rng.integers(n_min, n_max + 1))
        mk = np.zeros(n, dtype=bool)
        mk[rng.choice(n, size=k, replace=False)] = True
        kb = mk.tobytes()
        if kb in seen:
            continue
        seen.add(kb)
        out[i] = mk
        i += 1
    return out


def _screened_best(problem: Problem, masks: np.ndarray, base: MultiSolution, k_first: int,
                   relinearise: bool, max_rounds: int = 12) -> tuple[MultiSolution | None, np.ndarray]:
    """Best exact solution among ``masks`` using screening + verification.

    Returns (best or None when nothing was solved, final scores (B,): exact
    where solved, screened otherwise).
    """
    B = len(masks)
    solved = np.zeros(B, dtype=bool)
    exact = np.full(B, np.inf)
    best: MultiSolution | None = None
    lin_at = base
    lms = problem.linearise(lin_at)
    # while the linearisation point is still moving, solve only a few per
    # round; the full k_first once it has settled
    k = min(k_first, K_EXPLORE)
    full_done = k == k_first
    pred = problem.predict(lms, masks)[1]
    n_lin = 0
    for _ in range(max_rounds):
        order = np.argsort(pred, kind="stable")
        cand = order[~solved[order]][:k]
        if len(cand) == 0:
            break
        sols = problem.exact(masks[cand], lin_at)
        e = np.array([s.e for s in sols])
        exact[cand], solved[cand] = e, True
        # ranking needs only relative accuracy: remove the screen's common
        # offset on this batch, keep 1.5x its worst remaining disagreement
        # measured on the better half of the batch (the candidates that could
        # matter; degenerate tiny subsets disagree wildly and are never near
        # the best)
        ok = np.isfinite(e) & (e < 1e5)
        if ok.sum() >= 4:
            ok &= e <= np.median(e[ok])
        dis = (e - pred[cand])[ok]
        offset = float(np.median(dis)) if len(dis) else 0.0
        margin = 1.5 * float(np.max(np.abs(dis - offset), initial=0.0))
        i_best = int(np.argmin(exact))
        new_best = problem.exact(masks[i_best: i_best + 1], lin_at)[0]
        improved = best is None or new_best.e < best.e
        best = new_best
        if improved and relinearise and best is not lin_at and best.e < lin_at.e:
            lin_at = best
            lms = problem.linearise(lin_at)
            n_lin += 1
            if n_lin >= 2 and B > 20 * POOL_MIN:
                # the point moved only a little since the last full pass:
                # re-screen just the front of the ranking (5 %, >= 20000)
                size = max(POOL_MIN, B // 20)
                pool = np.argpartition(pred, size - 1)[:size]
                pred = pred.copy()
                pred[pool] = problem.predict(lms, masks[pool])[1]
            else:
                pred = problem.predict(lms, masks)[1]
            k = min(k_first, K_EXPLORE)
            full_done = k == k_first
            continue
        if not full_done:
            k, full_done = k_first, True
            continue
        # could an unsolved candidate still beat the best?
        open_ = (~solved) & (pred + offset < best.e + margin)
        if not open_.any():
            break
        k = min(int(open_.sum()), 2 * k, 2 * k_first)
    scores = np.where(solved, exact, pred)
    return best, scores


def run_none(problem: Problem, all_sol: MultiSolution) -> SearchOutcome:
    return SearchOutcome(all_sol, trace=[(1, all_sol.e)])


def run_mcm(problem: Problem, r: int, rng: np.random.Generator, all_sol: MultiSolution) -> SearchOutcome:
    """Algorithm 1: the best of r distinct random subsets (exact e)."""
    masks = draw_subsets(rng, problem.n, r, problem.n_min, problem.n_max)
    if problem.screen:
        best, scores = _screened_best(problem, masks, all_sol, max(4, int(np.ceil(0.02 * len(masks)))),
                                      relinearise=True)
    else:
        sols = problem.exact(masks, all_sol)
        scores = np.array([s.e for s in sols])
        best = sols[int(np.argmin(scores))]
    assert best is not None
    run = np.minimum.accumulate(np.maximum(scores, best.e))
    trace = [(i + 1, float(v)) for i, v in enumerate(run) if i == 0 or v < run[i - 1]]
    if trace[-1][0] != len(masks):
        trace.append((len(masks), float(run[-1])))
    solved = [problem.cache[problem.key(m)] for m in masks if problem.key(m) in problem.cache]
    starts = sorted(solved, key=lambda s: s.e)[:8]
    return SearchOutcome(best, n_mcm=len(masks), trace=trace, starts=starts)


def neighbours(mask: np.ndarray, n_min: int, n_max: int, swaps: bool = False) -> np.ndarray:
    """The add-one (size < n_max) and remove-one (size > n_min) subsets (B, n);
    with ``swaps``, at a size bound (n_min or n_max) also the exchanges of one
    image for another: the paper's moves cannot leave a subset at the bound
    except by passing through a worse size, so the optimum at n_min (frequent:
    the objective slightly favours fewer solved views) was otherwise often
    missed by 0.3-0.5 %."""
    k = int(mask.sum())
    out = []
    if swaps and (k == n_min or k == n_max):
        for i in np.flatnonzero(mask).tolist():
            for j in np.flatnonzero(~mask).tolist():
                nb = mask.copy()
                nb[i], nb[j] = False, True
                out.append(nb)
    for i in range(len(mask)):
        if mask[i] and k > n_min:
            nb = mask.copy()
            nb[i] = False
            out.append(nb)
        elif not mask[i] and k < n_max:
            nb = mask.copy()
            nb[i] = True
            out.append(nb)
    return np.array(out, dtype=bool).reshape(-1, len(mask))


def run_det(problem: Problem, start: SearchOutcome, max_iterations: int = 1000,
            swaps: bool = True, n_starts: int = 6) -> SearchOutcome:
    """The deterministic extension until no neighbour improves, from the MC
    winner and (n_starts > 1) the next best MC subsets too, keeping the best
    end point. swaps=False, n_starts=1 is the paper's algorithm exactly; the
    defaults escape the near-equal local optima that clean views produce
    (measured: bench_subset.py, 'mcm+det finds the exhaustive optimum')."""
    out = SearchOutcome(start.best, start.n_mcm, 0, 0, list(start.trace))
    firsts = [start.best] + [s for s in start.starts if s is not start.best]
    evals = start.n_mcm
    best = start.best
    for j, s0 in enumerate(firsts[: max(1, n_starts)]):
        if j > 0 and problem.screen:
            # a cheap screened descent first; solve its end point exactly and
            # descend exactly from there only if it beats the best so far
            end_mask, n_nb = _screened_chain(problem, s0, max_iterations, swaps)
            out.n_det += n_nb
            evals += n_nb
            s0 = problem.exact(end_mask[None], s0)[0]
            if not s0.e < best.e:
                continue
        end, evals = _det_chain(problem, s0, out, evals, max_iterations, swaps, best)
        if end.e < best.e:
            best = end
    out.best = best
    if not out.trace or out.trace[-1][0] != evals:
        out.trace.append((evals, best.e))
    return out


def _screened_chain(problem: Problem, start: MultiSolution, max_iterations: int, swaps: bool
                    ) -> tuple[np.ndarray, int]:
    """Greedy add/remove(/swap) descent on the screened objective, linearised
    once at ``start``. Returns (end mask (n,), neighbours screened)."""
    lms = problem.linearise(start)
    mask = start.mask.copy()
    cur = float(problem.predict(lms, mask[None])[1][0])
    count = 0
    for _ in range(max_iterations):
        nb = neighbours(mask, problem.n_min, problem.n_max, swaps)
        if len(nb) == 0:
            break
        count += len(nb)
        pred = problem.predict(lms, nb)[1]
        i = int(np.argmin(pred))
        if not pred[i] < cur - 1e-12:
            break
        mask, cur = nb[i], float(pred[i])
    return mask, count


def _det_chain(problem: Problem, cur: MultiSolution, out: SearchOutcome, evals: int,
               max_iterations: int, swaps: bool, best_so_far: MultiSolution
               ) -> tuple[MultiSolution, int]:
    """One add/remove(/swap) descent from cur; counts into out."""
    for _ in range(max_iterations):
        nb = neighbours(cur.mask, problem.n_min, problem.n_max, swaps)
        if len(nb) == 0:
            break
        out.iterations += 1
        out.n_det += len(nb)
        evals += len(nb)
        if problem.screen:
            best, _ = _screened_best(problem, nb, cur, 2, relinearise=False)
        else:
            sols = problem.exact(nb, cur)
            best = min(sols, key=lambda s: s.e)
        if best is None or not best.e < cur.e - 1e-12:
            break
        cur = best
        if cur.e < best_so_far.e:
            best_so_far = cur
            out.trace.append((evals, cur.e))
    return cur, evals


def count_subsets(n: int, n_min: int, n_max: int) -> int:
    return sum(comb(n, k) for k in range(n_min, n_max + 1))


def all_masks(n: int, n_min: int, n_max: int) -> np.ndarray:
    """Every subset with size in [n_min, n_max], (count, n) bool."""
    codes = np.arange(1 << n, dtype=np.int64)
    bits = ((codes[:, None] >> np.arange(n)) & 1).astype(bool)
    size = bits.sum(axis=1)
    return bits[(size >= n_min) & (size <= n_max)]


def default_top(count: int) -> int:
    """Exact re-solves per screening round of the exhaustive search: 2 % of
    the subsets, at least 32, at most 1000."""
    return int(min(1000, max(32, np.ceil(0.02 * count))))


def run_exhaustive(problem: Problem, all_sol: MultiSolution, top: int | None = None) -> SearchOutcome:
    """Every subset: screened, with the best ``top`` per round (and any the
    screen cannot rule out) re-solved exactly; without screening all exact."""
    total = count_subsets(problem.n, problem.n_min, problem.n_max)
    if total > MAX_EXHAUSTIVE:
        raise ValueError(f"exhaustive search over {total} subsets is beyond {MAX_EXHAUSTIVE}")
    masks = all_masks(problem.n, problem.n_min, problem.n_max)
    top = default_top(len(masks)) if top is None else top
    if problem.screen:
        best, _ = _screened_best(problem, masks, all_sol, min(top, len(masks)), relinearise=True)
    else:
        sols = problem.exact(masks, all_sol)
        best = min(sols, key=lambda s: s.e)
    assert best is not None
    return SearchOutcome(best, n_mcm=len(masks), trace=[(len(masks), best.e)])
