"""sRGB transfer function and colour-difference helpers (vectorised over any shape).

The pipeline works in linear RGB; layer images are stored as 8-bit sRGB. The transfer function is
the IEC 61966-2-1 piecewise curve, written out here because it sits on every hot path (the
colour-science equivalent is used by the tests as the independent reference).
"""

from __future__ import annotations

import numpy as np

__all__ = ["srgb_to_linear", "linear_to_srgb", "linear_to_srgb_in_place", "to_uint8", "from_uint8",
           "delta_e_2000", "srgb8_to_linear"]


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] to linear light in [0, 1] (any shape, float32 out)."""
    c = np.asarray(c, dtype=np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


_CODES = np.arange(256, dtype=np.float64) / 255.0
_SRGB8_LINEAR = np.where(_CODES <= 0.04045, _CODES / 12.92, ((_CODES + 0.055) / 1.055) ** 2.4).astype(np.float32)


def srgb8_to_linear(codes: np.ndarray) -> np.ndarray:
    """8-bit sRGB codes (uint8, any shape) to linear light, float32: a 256-entry table, the same
    values as :func:`srgb_to_linear` of ``codes / 255``, many times faster on large images."""
    return _SRGB8_LINEAR[np.asarray(codes, np.uint8)]


_LUT_SIZE = 1 << 14
_LUT_X = np.linspace(0.0, 1.0, _LUT_SIZE, dtype=np.float64)
_LUT = np.where(_LUT_X <= 0.0031308, _LUT_X * 12.92, 1.055 * _LUT_X ** (1 / 2.4) - 0.055).astype(np.float32)


#: Arrays of at least this many values are converted through the table.
_TABLE_FROM = 4096


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear light in [0, 1] to sRGB-encoded values in [0, 1] (clipped, float32 out).

    Exact formula for small arrays; a 16384-entry table with linear interpolation for large ones
    (error below 2e-4 near black, far below an 8-bit step elsewhere).
    """
    c = np.asarray(c, dtype=np.float32)
    if c.size < _TABLE_FROM:
        c = np.clip(c, 0.0, 1.0)
        return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055).astype(np.float32)
    return _linear_to_srgb_table(c)


def linear_to_srgb_in_place(c: np.ndarray, band_rows: int = 512) -> np.ndarray:
    """:func:`linear_to_srgb` of a float32 array, written over it ``band_rows`` rows (axis 0)
    at a time: the same values, with the temporaries of one band instead of the whole array.

    Parameters
    ----------
    c : (n, ...) float32, writeable
        Linear light; overwritten.
    band_rows : int
        Rows converted at once.

    Returns
    -------
    (n, ...) float32
        ``c`` itself (or, for an array too small for the table, a new one).
    """
    if c.size < _TABLE_FROM:
        return linear_to_srgb(c)
    for top in range(0, c.shape[0], band_rows):
        c[top:top + band_rows] = _linear_to_srgb_table(c[top:top + band_rows])
    return c


def _linear_to_srgb_table(c: np.ndarray) -> np.ndarray:
    """The table form of :func:`linear_to_srgb` (elementwise: any part of an array converts to
    that part of the whole's result)."""
    x = np.clip(c, 0.0, 1.0) * np.float32(_LUT_SIZE - 1)
    i = np.minimum(x.astype(np.int32), _LUT_SIZE - 2)
    f = x - i.astype(np.float32)
    lo = _LUT[i]
    return lo + (_LUT[i + 1] - lo) * f


def to_uint8(c: np.ndarray) -> np.ndarray:
    """[0, 1] floats to uint8 with rounding."""
    return np.clip(np.rint(np.asarray(c) * 255.0), 0, 255).astype(np.uint8)


def from_uint8(c: np.ndarray) -> np.ndarray:
    """uint8 to [0, 1] float32."""
    return np.asarray(c, dtype=np.float32) / 255.0


def _colour_science():
    """colour-science, imported on first use (it is slow to import) without its notice that the
    optional plotting support (matplotlib) is absent."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Matplotlib.*")
        import colour
    return colour


def delta_e_2000(srgb_a: np.ndarray, srgb_b: np.ndarray) -> np.ndarray:
    """CIEDE2000 between two sRGB-encoded colour arrays of shape (..., 3) in [0, 1].

    Uses colour-science for the conversions (sRGB, D65) and the difference formula.
    """
    colour = _colour_science()

    lab_a = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(np.asarray(srgb_a, dtype=np.float64)))
    lab_b = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(np.asarray(srgb_b, dtype=np.float64)))
    return colour.delta_E(lab_a, lab_b, method="CIE 2000")
