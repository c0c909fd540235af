"""Shadow correction (paper 3.1.4, DESIGN 4.5): brighten each pixel by its ambient occlusion.

Under a constant environment the light reaching a layer is the cosine-weighted fraction of the
front hemisphere not blocked by the layers in front, ``AO`` (:meth:`fab.surface.OcclusionPlan.
ambient_occlusion`). Printing ``K / AO`` makes the lit pixel look like ``K``. Where AO is tiny the
correction cannot be met; ``min_ao`` bounds the gain, and a colour pushed past 1 is scaled back
as a whole (keeping its hue) rather than clipped per channel, which would turn a dark brown red.
"""

from __future__ import annotations

import numpy as np

__all__ = ["correct_shadow"]


def correct_shadow(colour: np.ndarray, ao: np.ndarray, min_ao: float = 0.25) -> np.ndarray:
    """Divide linear colour by ambient occlusion.

    Parameters
    ----------
    colour : (H, W, 3) float
        Linear RGB in [0, 1].
    ao : (H, W) float
        Ambient occlusion in [0, 1] (1: unshadowed).
    min_ao : float
        Floor on AO, so the gain is at most ``1 / min_ao``.

    Returns
    -------
    (H, W, 3) float32
    """
    gain = 1.0 / np.maximum(np.asarray(ao, np.float32), min_ao)
    out = np.asarray(colour, np.float32) * gain[..., None]
    peak = out.max(axis=-1, keepdims=True)
    out /= np.maximum(peak, 1.0)
    return np.clip(out, 0.0, 1.0)
