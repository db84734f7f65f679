"""lrbo: marker-less hand-eye calibration."""
