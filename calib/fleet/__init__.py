"""Fleet figures: what one calibration result says about each camera in a
few numbers (store.figures), robust group statistics over many of
them (calib.fleet.stats), and the drift between two calibrations of one
camera (calib.fleet.drift)."""
