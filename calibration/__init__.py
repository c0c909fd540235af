"""Calibration of the medium's airlight model: a chart with geometric fiducials, reading scans of
it under 0..n tiles, the bounded least-squares fit, and storing the result with the tile profile
(docs/calibration.md)."""
