"""Best image subset search (papers.md part B) and per-view diagnosis (docs/subset_search.md).

Entry point: ``calib.subset.best_subset.search_subset``.
"""
