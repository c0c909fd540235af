"""Layer images of a volume stack: transmittance per channel as RGBA (DESIGN sections 3, 6).

A volume tile is a colour filter: lit from behind by white light it transmits ``T`` per
channel (linear, ``T = 10 ** -OD``). Its PNG holds ``T`` so that the image composited over
white *is* the filter: with ``t`` the sRGB encoding of ``T``,

    alpha = 1 - min(t_R, t_G, t_B),    colour = 1 - (1 - t) / alpha    (white where alpha = 0)

so that ``1 - alpha * (1 - colour) == t``. Clear glass is alpha 0, the darkest channel sets the
alpha, and any viewer that shows the PNG over white shows the tile on a light box. The flatbed
print planner renders a layer exactly this way (``1 - coverage * (1 - colour)``), so a volume
tile printed with no white ink reproduces ``t``. The manifest names this encoding
(:data:`ENCODING`).
"""

from __future__ import annotations

import numpy as np

from fab.colour import linear_to_srgb

__all__ = ["ENCODING", "transmittance_to_rgba", "rgba_to_transmittance", "optical_density_to_rgba",
           "OD_CEILING"]

#: How volume layer images are to be read; stored in the manifest.
ENCODING = {
    "name": "transmittance-over-white",
    "rgb": "sRGB colour, alpha = 1 - min over channels of sRGB-encoded transmittance",
    "decode": "t = 1 - alpha * (1 - rgb) (sRGB-encoded), T = sRGB-decoded t (linear transmittance)",
    "transmittance": "T = 10 ** -OD per channel, linear light, white backlight",
}


#: sRGB-encoded transmittance is carried between the steps as a 12-bit integer (16 times
#: finer than the 8-bit images), so that every step is a table look-up.
_T_BITS = 12
_T_MAX = (1 << _T_BITS) - 1
_IN_BINS = 1 << 16
#: Optical densities above this transmit less than 1e-4: black in 8-bit sRGB.
OD_CEILING = 4.0


def _build_tables():
    t = np.arange(_T_MAX + 1, dtype=np.float64) / _T_MAX
    alpha8 = np.rint((1.0 - t) * 255.0).astype(np.uint8)       # alpha from the darkest channel
    a = np.arange(256, dtype=np.float64)[:, None] / 255.0
    with np.errstate(divide="ignore", invalid="ignore"):
        colour = np.where(a > 0, 1.0 - (1.0 - t[None, :]) / a, 1.0)
    colour8 = np.clip(np.rint(colour * 255.0), 0, 255).astype(np.uint8)   # (256 alpha, 4096 t)
    x = np.arange(256, dtype=np.float64) / 255.0
    decoded = 1.0 - x[:, None] * (1.0 - x[None, :])                  # (alpha, colour) -> t
    linear = np.where(decoded <= 0.04045, decoded / 12.92, ((decoded + 0.055) / 1.055) ** 2.4)
    return alpha8, colour8, linear.astype(np.float32).ravel()


_ALPHA8, _COLOUR8, _DECODE = _build_tables()
_LINEAR_TO_T = np.rint(linear_to_srgb(np.arange(_IN_BINS, dtype=np.float32) / (_IN_BINS - 1))
                       * _T_MAX).astype(np.uint16)
_OD_TO_T = np.rint(linear_to_srgb(np.power(10.0, -np.arange(_IN_BINS) * (OD_CEILING / (_IN_BINS - 1)))
                                  .astype(np.float32)) * _T_MAX).astype(np.uint16)


def _encode_t(t12: list[np.ndarray]) -> np.ndarray:
    """Three (H, W) uint16 planes of 12-bit sRGB transmittance -> (H, W, 4) uint8 RGBA."""
    darkest = np.minimum(np.minimum(t12[0], t12[1]), t12[2])
    out = np.empty(darkest.shape + (4,), np.uint8)
    alpha8 = _ALPHA8[darkest]
    out[..., 3] = alpha8
    row = alpha8.astype(np.int32) * (_T_MAX + 1)
    table = _COLOUR8.ravel()
    for c in range(3):
        out[..., c] = table[row + t12[c]]
    return out


def _planes(values: np.ndarray, scale: float, table: np.ndarray) -> list[np.ndarray]:
    """Each channel plane through ``table`` after binning ``values * scale`` (any memory
    layout: a channel-planar view costs no reshuffle)."""
    values = np.asarray(values)
    if values.shape[-1] != 3:
        raise ValueError(f"expected (..., 3) values, got {values.shape}")
    out = []
    for c in range(3):
        x = np.multiply(values[..., c], np.float32(scale), dtype=np.float32)
        np.clip(x, 0.0, _IN_BINS - 1, out=x)
        x += np.float32(0.5)
        out.append(table[x.astype(np.int32)])
    return out


def transmittance_to_rgba(transmittance: np.ndarray) -> np.ndarray:
    """(H, W, 3) linear transmittance in [0, 1] -> (H, W, 4) uint8 layer image.

    The colour is computed from the quantised alpha, so decoding recovers the sRGB-encoded
    transmittance to within one 8-bit step.
    """
    return _encode_t(_planes(transmittance, _IN_BINS - 1, _LINEAR_TO_T))


def optical_density_to_rgba(optical_density: np.ndarray) -> np.ndarray:
    """(H, W, 3) decadic optical density (>= 0; above :data:`OD_CEILING` is black) -> (H, W, 4)
    uint8 layer image, as ``transmittance_to_rgba(10 ** -od)``.

    Only the bounding box of the pixels with ink is encoded; the rest is clear (white, alpha 0,
    which is what a density of 0 encodes to).
    """
    od = np.asarray(optical_density)
    if od.ndim != 3 or od.shape[-1] != 3:
        raise ValueError(f"expected (H, W, 3) optical density, got {od.shape}")
    hit = (od[..., 0] > 0) | (od[..., 1] > 0) | (od[..., 2] > 0)
    rows, cols = np.flatnonzero(hit.any(axis=1)), np.flatnonzero(hit.any(axis=0))
    out = np.empty(od.shape[:2] + (4,), np.uint8)
    out[..., :3] = 255
    out[..., 3] = 0
    if rows.size:
        box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        out[box] = _encode_t(_planes(od[box], (_IN_BINS - 1) / OD_CEILING, _OD_TO_T))
    return out


def rgba_to_transmittance(rgba: np.ndarray) -> np.ndarray:
    """(..., 4) uint8 layer image -> (..., 3) float32 linear transmittance (inverse of
    :func:`transmittance_to_rgba` to within 8-bit rounding)."""
    rgba = np.asarray(rgba)
    if rgba.shape[-1] != 4 or rgba.dtype != np.uint8:
        raise ValueError(f"expected (..., 4) uint8 RGBA, got {rgba.shape} {rgba.dtype}")
    row = rgba[..., 3].astype(np.int32) * 256
    out = np.empty(rgba.shape[:-1] + (3,), np.float32)
    for c in range(3):
        out[..., c] = _DECODE[row + rgba[..., c]]
    return out
