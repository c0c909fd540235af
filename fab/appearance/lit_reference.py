"""Brute-force lit fraction, pixel by pixel: the reference :mod:`fab.appearance.lit` is checked on.

For each requested pixel and each of many stratified, jittered directions in the critical cone
(:func:`fab.appearance.cone.jittered_offsets`), the line towards the room is followed through
every layer in front at that layer's own distance, and the printed pixel it crosses there (the
layers are piecewise constant on pixel squares, as printed) lets through ``1 - alpha``. The lit
fraction is the mean over directions of the product over layers. Nothing is shared with the fast
model: no working grid, no sheared frame, no interpolation, no spiral.
"""

from __future__ import annotations

import numpy as np

from fab.appearance.cone import jittered_offsets

__all__ = ["lit_fraction_reference"]


def lit_fraction_reference(alpha: np.ndarray, z_mm, pitch_mm: float, cone_rad: float, layer: int,
                           rows: np.ndarray, cols: np.ndarray, per_side: int = 64,
                           seed: int = 0, chunk: int = 256) -> np.ndarray:
    """Lit fraction of layer ``layer`` at the given pixels, by direct integration.

    Parameters
    ----------
    alpha : (L, H, W) float in [0, 1]
        Ink coverage per layer, front to back.
    z_mm : (L,) float
        Depth of each layer's ink plane, mm.
    pitch_mm : float
        Pixel size, mm.
    cone_rad : float
        Light cone half angle inside the medium, radians.
    layer : int
        The layer whose light is measured.
    rows, cols : (P,) int
        Pixels to evaluate.
    per_side : int
        Strata per side: ``per_side**2`` directions.
    seed : int
        Seed of the jitter.
    chunk : int
        Pixels evaluated at once (memory: chunk x directions floats).

    Returns
    -------
    (P,) float64 in [0, 1]
    """
    alpha = np.asarray(alpha, np.float64)
    L, H, W = alpha.shape
    z = np.asarray(z_mm, np.float64)
    rows = np.asarray(rows, np.int64)
    cols = np.asarray(cols, np.int64)
    offsets = jittered_offsets(int(per_side), float(cone_rad), np.random.default_rng(seed))  # (N, 2)
    out = np.empty(rows.size, np.float64)
    for start in range(0, rows.size, chunk):
        r = rows[start:start + chunk]
        c = cols[start:start + chunk]
        x = (c + 0.5)[:, None] * pitch_mm  # pixel centres, mm
        y = (r + 0.5)[:, None] * pitch_mm
        through = np.ones((r.size, offsets.shape[0]))
        for j in range(layer):
            distance = z[layer] - z[j]
            xj = x - distance * offsets[None, :, 0]
            yj = y - distance * offsets[None, :, 1]
            cj = np.floor(xj / pitch_mm).astype(np.int64)
            rj = np.floor(yj / pitch_mm).astype(np.int64)
            inside = (cj >= 0) & (cj < W) & (rj >= 0) & (rj < H)
            a = np.zeros_like(through)
            a[inside] = alpha[j][rj[inside], cj[inside]]
            through *= 1.0 - a
        out[start:start + chunk] = through.mean(axis=1)
    return out
