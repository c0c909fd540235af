"""Where layer boundaries cut salient features, seen straight on (the min-cut's yardstick).

Straight on, each pixel shows the first layer that covers it. A *seam pixel* is a covered pixel
whose 4-neighbour shows a different layer; a *salient seam pixel* is a seam pixel where the
saliency of the straight-on image (the same difference of Gaussians the min-cut uses) is in the
top ``1 - quantile`` of the object's pixels. The min-cut exists to make that count small.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fab.surface.graphcut import saliency

__all__ = ["SeamScore", "salient_seams", "front_layer_index"]


@dataclass(frozen=True)
class SeamScore:
    """Counts over the straight-on image.

    Attributes
    ----------
    object_px : int
        Covered pixels.
    seam_px : int
        Covered pixels next to a pixel shown by another layer.
    salient_px : int
        Covered pixels with saliency at or above the threshold.
    salient_seam_px : int
        Both.
    threshold : float
        The saliency threshold used.
    """

    object_px: int
    seam_px: int
    salient_px: int
    salient_seam_px: int
    threshold: float


def front_layer_index(alpha: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """(H, W) int: index of the first layer with alpha >= threshold, -1 where none."""
    covered = np.asarray(alpha) >= threshold
    first = np.argmax(covered, axis=0)
    return np.where(covered.any(axis=0), first, -1)


def salient_seams(alpha: np.ndarray, srgb: np.ndarray, quantile: float = 0.9,
                  threshold: float | None = None, sigmas: tuple[float, float] = (5.0, 1.0)) -> SeamScore:
    """Count salient seam pixels.

    Parameters
    ----------
    alpha : (L, H, W) float
        Layer coverage.
    srgb : (H, W, 3) float
        Straight-on colour of the object (e.g. the mesh rendered straight on), sRGB [0, 1].
    quantile : float
        Saliency quantile over the object's pixels that counts as salient (ignored when
        ``threshold`` is given: pass the same threshold to compare two stacks fairly).
    """
    index = front_layer_index(alpha)
    covered = index >= 0
    seam = np.zeros_like(covered)
    for axis in (0, 1):
        a = index
        diff = (np.diff(a, axis=axis) != 0) & (np.diff(covered.astype(int), axis=axis) == 0) & \
            np.take(covered, range(a.shape[axis] - 1), axis=axis)
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        seam[tuple(lo)] |= diff
        seam[tuple(hi)] |= diff
    sal = saliency(np.asarray(srgb, np.float32), covered, sigmas)
    if threshold is None:
        threshold = float(np.quantile(sal[covered], quantile)) if covered.any() else 0.0
    salient = covered & (sal >= threshold)
    return SeamScore(int(covered.sum()), int((seam & covered).sum()), int(salient.sum()),
                     int((seam & salient).sum()), float(threshold))
