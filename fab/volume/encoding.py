"""Layer images of a volume stack: transmittance per channel as RGBA (DESIGN sections 3, 6).

A volume tile is a colour filter: lit from behind by white light it transmits ``T`` per
channel (linear, ``T = 10 ** -OD``). Its PNG holds ``T`` so that the image composited over
white *is* the filter: with ``t`` the sRGB encoding of ``T``,

    alpha = 1 - min(t_R, t_G, t_B),    colour = 1 - (1 - t) / alpha    (white where alpha = 0)

so that ``1 - alpha * (1 - colour) == t``. Clear glass is alpha 0, the darkest channel sets the
alpha (rounded *up* to 8 bits, so that the darkest channel can still reach its value: rounded
down, it could not, and faint ink would vanish), every colour is rounded to nearest, and any
viewer that shows the PNG over white shows the tile on a light box. The flatbed
print planner renders a layer exactly this way (``1 - coverage * (1 - colour)``), so a volume
tile printed with no white ink reproduces ``t``. The manifest names this encoding
(:data:`ENCODING`).

Precision: optical density is binned to within 0.05 % of itself and carried as 16-bit ``t``
until the 8-bit rounding, which leaves each channel's ``t`` within ``alpha / 510``. On the
example volumes the total optical density of a stack comes back within 5e-5 of the float
projection, 95 % of the layer pixels that absorb at least 1 % of the light within 0.3 % and
95 % of the straight-on rays within 0.4 % (``tests/fab/test_volume_encoding.py``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ENCODING", "transmittance_to_rgba", "rgba_to_transmittance", "optical_density_to_rgba",
           "OD_CEILING"]

#: How volume layer images are to be read; stored in the manifest.
ENCODING = {
    "name": "transmittance-over-white",
    "rgb": "sRGB colour, alpha = 1 - min over channels of sRGB-encoded transmittance, rounded up",
    "decode": "t = 1 - alpha * (1 - rgb) (sRGB-encoded), T = sRGB-decoded t (linear transmittance)",
    "transmittance": "T = 10 ** -OD per channel, linear light, white backlight",
}


#: sRGB-encoded transmittance is carried between the steps as a 16-bit integer ``t16``
#: (``t = t16 / 65535``), 257 times finer than the 8-bit images, so that the faintest ink keeps
#: its value until the last rounding.
_T_BITS = 16
_T_MAX = (1 << _T_BITS) - 1
#: Bins of the linear-transmittance input of :func:`transmittance_to_rgba`.
_IN_BINS = 1 << 16
#: Optical densities above this transmit less than 1e-4: black in 8-bit sRGB.
OD_CEILING = 4.0
#: Optical density is looked up by its float32 bit pattern with this many mantissa bits kept
#: (rounded): a relative step of 2^-10, so every density is binned to within 0.05 % of itself,
#: from the faintest to the darkest.
_OD_MANTISSA_BITS = 10
_OD_SHIFT = 23 - _OD_MANTISSA_BITS


def _srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 encoding in float64 (exact: the tables below are built once)."""
    c = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def _srgb_decode(encoded: np.ndarray) -> np.ndarray:
    c = np.asarray(encoded, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _to_t16(linear: np.ndarray) -> np.ndarray:
    return np.rint(_srgb_encode(linear) * _T_MAX).astype(np.uint16)


def _build_tables():
    deficit = _T_MAX - np.arange(_T_MAX + 1, dtype=np.int64)          # 65535 * (1 - t)
    # alpha is rounded UP from the darkest channel's 1 - t, so that the darkest channel can
    # still reach its value (colour 0) and no pixel loses absorbance to the rounding
    alpha8 = ((deficit * 255 + _T_MAX - 1) // _T_MAX).astype(np.uint8)
    # colour8 = 255 - deficit * (65025 / 65535) / alpha8: this factor per alpha (0: no ink)
    a = np.arange(256, dtype=np.float64)
    with np.errstate(divide="ignore"):
        per_alpha = np.where(a > 0, (255.0 * 255.0 / _T_MAX) / a, 0.0).astype(np.float32)
    x = np.arange(256, dtype=np.float64) / 255.0
    decoded = 1.0 - x[:, None] * (1.0 - x[None, :])                  # (alpha, colour) -> t
    linear = _srgb_decode(decoded).astype(np.float32).ravel()
    top = int(np.float32(OD_CEILING).view(np.uint32)) + (1 << (_OD_SHIFT - 1))
    bits = (np.arange((top >> _OD_SHIFT) + 1, dtype=np.uint32) << np.uint32(_OD_SHIFT))
    od_to_t = _to_t16(np.power(10.0, -bits.view(np.float32).astype(np.float64)))
    linear_to_t = _to_t16(np.arange(_IN_BINS, dtype=np.float64) / (_IN_BINS - 1))
    return alpha8, per_alpha, linear, od_to_t, linear_to_t


_ALPHA8, _PER_ALPHA, _DECODE, _OD_TO_T, _LINEAR_TO_T = _build_tables()


def _encode_t(t16: list[np.ndarray]) -> np.ndarray:
    """Three (H, W) uint16 planes of 16-bit sRGB transmittance -> (H, W, 4) uint8 RGBA.

    ``alpha = ceil(255 (1 - min t))``; each channel's colour is rounded to nearest, so decoding
    gives every channel's ``t`` to within ``alpha / 510``.
    """
    darkest = np.minimum(np.minimum(t16[0], t16[1]), t16[2])
    out = np.empty(darkest.shape + (4,), np.uint8)
    alpha8 = _ALPHA8[darkest]
    out[..., 3] = alpha8
    scale = _PER_ALPHA[alpha8]
    for c in range(3):
        x = np.subtract(np.float32(_T_MAX), t16[c], dtype=np.float32)
        x *= scale
        np.subtract(np.float32(255.5), x, out=x)   # x <= 255: alpha covers every channel
        out[..., c] = x                       # truncation of x + 0.5: nearest
    return out


def _planes(values: np.ndarray, scale: float, table: np.ndarray) -> list[np.ndarray]:
    """Each channel plane of linear transmittance through ``table`` after binning
    ``values * scale`` (any memory layout: a channel-planar view costs no reshuffle)."""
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


def _od_planes(od: np.ndarray) -> list[np.ndarray]:
    """Each channel plane of optical density through :data:`_OD_TO_T`, indexed by the float32
    bits of the density (negative and NaN taken as 0, above :data:`OD_CEILING` as the ceiling)."""
    out = []
    for c in range(3):
        x = np.fmax(od[..., c], np.float32(0.0), dtype=np.float32)
        np.fmin(x, np.float32(OD_CEILING), out=x)
        bits = x.view(np.uint32)
        bits += np.uint32(1 << (_OD_SHIFT - 1))
        bits >>= np.uint32(_OD_SHIFT)
        out.append(_OD_TO_T[bits])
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
        out[box] = _encode_t(_od_planes(od[box]))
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
