"""The report's sections, one module each: summary, camera, trust, subset,
stereo, and derived (the sections of follow-up jobs: re-run comparison,
stereo error model, self-calibration). ``report.render`` composes them."""
