"""Calibration of the medium's airlight model from scans of a printed chart seen through 0..n
tiles. Not written yet; the model it fits is :mod:`fab.absorption`, and its results go into the
tile profiles (:mod:`profiles`)."""
