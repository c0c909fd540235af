"""Area-averaging resampling of images whose pixels are little squares (any factor, up or down).

Each output cell is the overlap-weighted mean of the input samples it covers, which is exact for
a signal constant on each sample whatever the (non-integer) ratio of the two grids. Used for
dry-run pictures of printed tiles (printer dots to stack pixels) and for the volume preview
(print-size layers to preview size).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

__all__ = ["area_weights", "area_resample", "area_resize", "BandedAreaResize"]


def area_weights(n: int, n_out: int) -> sparse.csr_matrix:
    """(n_out, n) sparse float32: the fraction of output cell o covered by input sample i, for
    ``n`` samples of width 1 spread evenly over ``n_out`` cells (each row sums to 1)."""
    f = n / n_out                                    # samples per cell
    i = np.arange(n)
    first = np.floor(i / f).astype(np.int64)
    span = int(np.ceil(1.0 / f)) + 1
    cells = first[:, None] + np.arange(span)[None, :]
    overlap = (np.minimum(i[:, None] + 1.0, (cells + 1) * f)
               - np.maximum(i[:, None].astype(float), cells * f)) / f
    keep = (cells < n_out) & (overlap > 0)
    rows = np.broadcast_to(i[:, None], cells.shape)
    return sparse.csr_matrix((overlap[keep].astype(np.float32), (cells[keep], rows[keep])),
                             shape=(n_out, n))


def area_resample(x: np.ndarray, n_out: int, axis: int) -> np.ndarray:
    """Mean of a piecewise-constant signal over ``n_out`` equal cells along ``axis`` (float32)."""
    x = np.moveaxis(np.asarray(x, np.float32), axis, 0)
    n = x.shape[0]
    out = area_weights(n, int(n_out)) @ x.reshape(n, -1)
    return np.moveaxis(np.asarray(out, np.float32).reshape((int(n_out),) + x.shape[1:]), 0, axis)


def area_resize(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """An (H, W, ...) image area-averaged to (height, width, ...), float32."""
    image = np.asarray(image, np.float32)
    if image.shape[:2] == (height, width):
        return image.copy()
    return area_resample(area_resample(image, int(height), 0), int(width), 1)


class BandedAreaResize:
    """:func:`area_resize` of an (H, W, C) image given a band of rows at a time, so that the
    whole image is never in memory: ``add(r0, band)`` for rows ``r0 : r0 + n`` in any order,
    then ``result`` is the (height, width, C) float32 average (the same weights).
    """

    def __init__(self, rows: int, cols: int, height: int, width: int, channels: int):
        self._wy = area_weights(int(rows), int(height)).tocsc()
        self._wx = area_weights(int(cols), int(width))   # made once, not per band
        self._shape = (int(height), int(width), int(channels))
        self._sum = np.zeros((int(height), int(width) * int(channels)), np.float32)

    def add(self, r0: int, band: np.ndarray) -> None:
        """Rows ``r0 : r0 + n`` of the image, (n, W, C) float."""
        band = np.asarray(band, np.float32)
        n, cols, c = band.shape
        across = self._wx @ np.moveaxis(band, 1, 0).reshape(cols, n * c)   # (width, n * C)
        across = np.moveaxis(np.asarray(across, np.float32).reshape(-1, n, c), 0, 1).reshape(n, -1)
        self._sum += np.asarray(self._wy[:, r0:r0 + n] @ across, np.float32)

    @property
    def result(self) -> np.ndarray:
        return self._sum.reshape(self._shape)
