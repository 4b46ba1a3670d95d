"""calibration part of nlk."""
