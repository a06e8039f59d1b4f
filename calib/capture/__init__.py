"""Live capture sessions: frame checks, warm incremental solves, next pose."""
