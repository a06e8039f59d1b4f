"""Best image subset search (papers.md part B) and per-view diagnosis (issue 7).

Entry point: ``calib.subset.api.search_subset``.
"""
