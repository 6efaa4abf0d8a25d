"""Model vs measurement: residuals, calibration, candidate extensions, report."""
