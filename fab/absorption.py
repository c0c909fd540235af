"""Light absorbed and scattered by the medium: the airlight model and gamut compression (4.6).

An opaque pixel of linear colour K seen through depth d of medium looks like::

    K' = K exp(-sigma d) + A (1 - exp(-beta d))          per channel, d in mm

so at depth d the printable range of apparent colours is ``[lo(d), hi(d)]`` with
``lo = A (1 - exp(-beta d))`` and ``hi = exp(-sigma d) + lo``. Following the paper, the wanted
colours are compressed linearly into the range visible at the reference depth (the
``compress_layers``-th layer behind the front, the paper's fourth layer for 3), and for each layer
the K that produces that apparent colour is solved for and clipped to [0, 1]. Layers in front of
the reference reach their target exactly; deeper layers come as close as their range allows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["AirlightModel", "apparent_colour", "visible_range", "compensate_absorption"]


@dataclass(frozen=True)
class AirlightModel:
    """Per-channel airlight parameters (linear RGB).

    Attributes
    ----------
    A : (3,) float
        Airlight colour in [0, 1].
    sigma_per_mm, beta_per_mm : (3,) float
        Attenuation and in-scattering coefficients, 1/mm, >= 0.
    """

    A: np.ndarray
    sigma_per_mm: np.ndarray
    beta_per_mm: np.ndarray

    @classmethod
    def from_profile(cls, airlight) -> "AirlightModel":
        """From a profile's airlight record (any object with A, sigma_per_mm, beta_per_mm)."""
        return cls(np.asarray(airlight.A, np.float64), np.asarray(airlight.sigma_per_mm, np.float64),
                   np.asarray(airlight.beta_per_mm, np.float64))

    def with_surround(self, surround: float) -> "AirlightModel":
        """The same medium in a room whose mirrored surround is ``surround`` times as bright.

        The airlight is the room mirrored by the faces of the stack (DESIGN 4.8), so it scales
        with the brightness of what the glass mirrors relative to the light falling on the stack.
        The tile's A is for a surround of 1 (a uniformly lit white room, or the calibration's
        room for a calibrated tile); attenuation does not change.
        """
        s = float(surround)
        if not (np.isfinite(s) and s >= 0.0):
            raise ValueError(f"surround must be a finite number >= 0, got {surround!r}")
        return AirlightModel(np.asarray(self.A, np.float64) * s, self.sigma_per_mm, self.beta_per_mm)


def apparent_colour(model: AirlightModel, K: np.ndarray, depth_mm: float | np.ndarray) -> np.ndarray:
    """Forward model: apparent linear colour of printed colour ``K`` (..., 3) at ``depth_mm``."""
    d = np.asarray(depth_mm, np.float64)[..., None]
    return np.asarray(K) * np.exp(-model.sigma_per_mm * d) + model.A * (1 - np.exp(-model.beta_per_mm * d))


def visible_range(model: AirlightModel, depth_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``, each (3,): apparent colours of K = 0 and K = 1 at ``depth_mm``."""
    lo = apparent_colour(model, np.zeros(3), depth_mm)
    hi = apparent_colour(model, np.ones(3), depth_mm)
    return lo, hi


def compensate_absorption(colour: np.ndarray, depth_mm: float, model: AirlightModel,
                          reference_depth_mm: float) -> np.ndarray:
    """The colour to print so a layer at ``depth_mm`` looks like ``colour`` compressed into the
    range visible at ``reference_depth_mm``.

    Parameters
    ----------
    colour : (..., 3) float
        Wanted apparent colour, linear RGB in [0, 1].
    depth_mm : float
        Medium between the viewer and this layer.
    model : AirlightModel
    reference_depth_mm : float
        Depth whose visible range every layer is compressed into.

    Returns
    -------
    (..., 3) float32
        Linear RGB to print, in [0, 1].
    """
    lo_ref, hi_ref = visible_range(model, reference_depth_mm)
    lo, hi = visible_range(model, depth_mm)
    # K = (lo_ref + C (hi_ref - lo_ref) - lo) / (hi - lo): one scale and offset per channel
    gain = ((hi_ref - lo_ref) / (hi - lo)).astype(np.float32)
    offset = ((lo_ref - lo) / (hi - lo)).astype(np.float32)
    K = np.asarray(colour, np.float32) * gain + offset
    return np.clip(K, 0.0, 1.0, out=K)
