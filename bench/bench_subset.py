"""Subset-search benchmarks (speed targets, Table I, 100-run success: docs/subset_search.md).

    .venv/bin/python bench/bench_subset.py [speed] [exhaustive] [table] [success]

(no argument: all four; ~5-8 minutes on 2 idle cores). Prints its figures.
Real data: 20 views of udacity_gopro_wide_8x6 (48 corners each), 3 of them
made bad (mis-ordered, 2 px corner noise standing in for an undetectable
blur, 1.5 px noise) for 'speed' and 'exhaustive'; the clean 20 views for
'table'; 12 OpenCV sample left views (2 made bad) for 'success'.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import datasets_root
from calib.config import SubsetConfig
from calib.subset.best_subset import search_subset
from calib.subset.objective import cold_solve, evaluate
from calib.subset.parallel import default_workers, get_pool, shutdown_pool
from calib.subset.problem import Problem
from calib.subset.screening import linearise, predict_errors
from calib.subset.search import count_subsets, draw_subsets, neighbours, run_det, run_exhaustive, run_mcm
from calib.subset.views import stack_views
from calib.testing import inject
from calib.testing.datasets import load_set

LENS = "LENSMODEL_OPENCV8"
PAPER_TABLE_I = {  # r: (t_MCM s, t_enhanced s, N, N_det, iterations)
    10: (1.06, 11.32, 86.8, 76.8, 4.0), 25: (2.40, 11.68, 87.4, 62.4, 3.2),
    50: (5.33, 13.88, 110.5, 60.5, 3.1), 100: (10.48, 18.70, 159.0, 59.0, 3.0),
    250: (63.36, 81.36, 300.9, 50.9, 2.6), 500: (123.27, 140.00, 549.0, 49, 2.5),
    1000: (259.15, 272.34, 1036.2, 36.2, 1.8),
}


def injected_udacity():
    obs, board, imgs = load_set(datasets_root(), "udacity", limit=20)
    rng = np.random.default_rng(7)
    obs = list(obs)
    obs[3] = inject.misordered(obs[3], board)
    obs[7], how = inject.blurred_view(obs[7], imgs[obs[7].name], board, 8.0, rng)
    obs[11] = inject.noisy(obs[11], 1.5, rng)
    return obs, board, {obs[3].name, obs[7].name, obs[11].name}, how


def bench_speed() -> None:
    obs, board, bad, how = injected_udacity()
    print(f"== speed: 20 udacity views x {obs[0].corners.shape[0]} corners, {LENS}, mrcal; "
          f"injected {sorted(bad)} (blur: {how})")
    vs = stack_views(obs, board, obs[0].imagersize)
    rng = np.random.default_rng(0)
    masks = draw_subsets(rng, 20, 40, 10, 20)
    t = time.perf_counter()
    for mk in masks[:15]:
        cold_solve(vs, LENS, "mrcal", mk)
    cold_rate = 15 / (time.perf_counter() - t)
    pb = Problem([vs], LENS, "mrcal", "robust", 10, 20)
    all_sol = pb.all_views()
    clean = np.array([o.name not in bad for o in obs])
    good = pb.exact(clean[None], all_sol)[0]
    t = time.perf_counter()
    for mk in masks[15:40]:
        evaluate(vs, LENS, "mrcal", mk, good.cams[0])
    warm_rate = 25 / (time.perf_counter() - t)
    workers = default_workers()
    get_pool(workers)
    pb2 = Problem([vs], LENS, "mrcal", "robust", 10, 20, workers=workers)
    pm = draw_subsets(np.random.default_rng(1), 20, 120, 10, 20)
    t = time.perf_counter()
    pb2.exact(pm, good)
    par_rate = 120 / (time.perf_counter() - t)
    lm = linearise(vs, LENS, good.cams[0])
    big = draw_subsets(np.random.default_rng(2), 20, 100_000, 2, 20)
    t = time.perf_counter()
    predict_errors(lm, big)
    scr_rate = 100_000 / (time.perf_counter() - t)
    print(f"cold-start exact e(s):   {cold_rate:8.1f} /s  ({1e3 / cold_rate:.1f} ms each)")
    print(f"warm exact e(s), 1 proc: {warm_rate:8.1f} /s  ({1e3 / warm_rate:.1f} ms each)  x{warm_rate / cold_rate:.1f} vs cold")
    print(f"warm exact, {workers} procs:     {par_rate:8.1f} /s  x{par_rate / cold_rate:.1f} vs cold")
    print(f"screened (linearised):   {scr_rate:8.0f} /s  ({1e6 / scr_rate:.1f} us each)  x{scr_rate / cold_rate:.0f} vs cold")
    for w in (1, workers):
        times, docs = [], []
        for seed in range(5):
            t = time.perf_counter()
            res = search_subset(obs, board, LENS, obs[0].imagersize, "mrcal",
                                SubsetConfig(method="mcm+det", r=250, seed=seed), workers=w)
            times.append(time.perf_counter() - t)
            docs.append(res.document)
        d = docs[0]
        n_eval = np.mean([x["evaluations"] for x in docs])
        print(f"mcm+det r=250, {w} proc(s): wall {np.median(times):.2f} s median of 5 "
              f"(min {min(times):.2f}); N={n_eval:.0f}, exact {np.mean([x['exact_evaluations'] for x in docs]):.0f}, "
              f"screened {np.mean([x['screened_evaluations'] for x in docs]):.0f}; dropped "
              f"{sorted(x['image'] for x in d['dropped'])}; e_all {d['e_all_px']:.3f} -> e_chosen {d['e_chosen_px']:.3f} px; "
              f"a cold loop over the same N would take {n_eval / cold_rate:.1f} s (x{n_eval / cold_rate / np.median(times):.0f})")


def bench_exhaustive() -> None:
    obs, board, bad, _ = injected_udacity()
    vs = stack_views(obs, board, obs[0].imagersize)
    workers = default_workers()
    get_pool(workers)
    pb = Problem([vs], LENS, "mrcal", "robust", 2, 20, workers=workers)
    total = count_subsets(20, 2, 20)
    print(f"== exhaustive: all {total} = 2^20 - 21 subsets, screened, best 1000 per round exact")
    t = time.perf_counter()
    all_sol = pb.all_views()
    out = run_exhaustive(pb, all_sol, top=1000)
    wall = time.perf_counter() - t
    best = out.best
    print(f"wall {wall:.1f} s; exact {pb.exact_evaluations}, screened {pb.screened_evaluations} "
          f"({pb.screened_evaluations / total:.1f} passes); optimum e = {best.e:.5f} px, "
          f"{int(best.mask.sum())} views, excludes {sorted(set(vs.names) - {vs.names[i] for i in np.flatnonzero(best.mask)})}")
    # verification by exact evaluation: the optimum is a local optimum of the
    # exact objective (every add/remove/swap neighbour solved exactly) and no
    # exactly-solved subset is better
    nb = neighbours(best.mask, 2, 20, swaps=True)
    ex = Problem([vs], LENS, "mrcal", "robust", 2, 20, workers=workers, screen=False)
    ex_all = ex.all_views()
    sols = ex.exact(nb, best)
    e_nb = min(s.e for s in sols)
    print(f"exact check: {len(nb)} neighbours (add/remove/swap) of the optimum solved exactly: "
          f"best {e_nb:.5f} px ({'none better' if e_nb >= best.e - 1e-12 else 'BETTER ONE FOUND'}); "
          f"min over the {len(pb.cache)} exactly solved subsets {min(s.e for s in pb.cache.values()):.5f}")
    res = [run_det(ex, run_mcm(ex, 250, np.random.default_rng(s), ex_all)).best.e for s in range(3)]
    print(f"exact-only mcm+det r=250 (3 seeds) reaches {np.round(res, 5)} px")


def bench_table() -> None:
    obs, board, _ = load_set(datasets_root(), "udacity", limit=20)
    vs = stack_views(obs, board, obs[0].imagersize)
    runs = 20
    print(f"== Table I shape: 20 clean udacity views, objective 'mean' (the paper's), n in [10, 20], "
          f"paper's det (no swaps, one start), screening on, 1 process; mean of {runs} seeded runs")
    print(f"{'r':>5} | {'t_MCM':>7} {'t_enh':>7} {'N':>7} {'N_det':>6} {'iter':>5} {'e px':>9} "
          f"{'exact':>6} || paper: {'t_MCM':>7} {'t_enh':>7} {'N':>7} {'N_det':>6} {'iter':>5}")
    for r in (10, 25, 50, 100, 250, 500, 1000):
        rows = []
        for seed in range(runs):
            pb = Problem([vs], LENS, "mrcal", "mean", 10, 20)
            all_sol = pb.all_views()
            t0 = time.perf_counter()
            mc = run_mcm(pb, r, np.random.default_rng(seed), all_sol)
            t1 = time.perf_counter()
            out = run_det(pb, mc, swaps=False, n_starts=1)
            t2 = time.perf_counter()
            rows.append((t1 - t0, t2 - t0, out.n_mcm + out.n_det, out.n_det, out.iterations, out.best.e,
                         pb.exact_evaluations))
        m = np.mean(rows, axis=0)
        p = PAPER_TABLE_I[r]
        print(f"{r:5d} | {m[0]:7.2f} {m[1]:7.2f} {m[2]:7.1f} {m[3]:6.1f} {m[4]:5.1f} {m[5]:9.5f} {m[6]:6.0f} "
              f"|| paper: {p[0]:7.2f} {p[1]:7.2f} {p[2]:7.1f} {p[3]:6.1f} {p[4]:5.1f}")


def bench_success() -> None:
    obs, board, _ = load_set(datasets_root(), "opencv_left", limit=12)
    rng = np.random.default_rng(11)
    obs = list(obs)
    obs[2] = inject.noisy(obs[2], 1.5, rng)
    obs[9] = inject.misordered(obs[9], board)
    vs = stack_views(obs, board, (640, 480))
    lens = "LENSMODEL_OPENCV5"
    ex = Problem([vs], lens, "mrcal", "robust", 6, 12, screen=False, workers=default_workers())
    t = time.perf_counter()
    opt = run_exhaustive(ex, ex.all_views()).best
    print(f"== success: 12 OpenCV left views (1 noisy, 1 mis-ordered), {lens}, robust, n in [6, 12]: "
          f"exact exhaustive over {count_subsets(12, 6, 12)} subsets in {time.perf_counter() - t:.1f} s: "
          f"optimum e = {opt.e:.6f} px")
    for label, kw in (("default det (swaps at the size bounds, 6 starts)", {}),
                      ("paper's det (no swaps, 1 start)", {"swaps": False, "n_starts": 1})):
        exact_hits = near = 0
        t = time.perf_counter()
        pb = Problem([vs], lens, "mrcal", "robust", 6, 12)
        all_sol = pb.all_views()
        for seed in range(100):
            out = run_det(pb, run_mcm(pb, 250, np.random.default_rng(seed), all_sol), **kw)
            exact_hits += bool(np.array_equal(out.best.mask, opt.mask))
            near += out.best.e <= opt.e * 1.001
        print(f"mcm+det r=250, {label}: exhaustive optimum found exactly in {exact_hits}/100, "
              f"within 0.1 % in {near}/100 ({(time.perf_counter() - t) / 100:.2f} s per run, shared cache)")


def main() -> None:
    which = sys.argv[1:] or ["speed", "exhaustive", "table", "success"]
    try:
        for w in which:
            {"speed": bench_speed, "exhaustive": bench_exhaustive, "table": bench_table,
             "success": bench_success}[w]()
            sys.stdout.flush()
    finally:
        shutdown_pool()


if __name__ == "__main__":
    main()
