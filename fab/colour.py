"""sRGB transfer function and colour-difference helpers (vectorised over any shape).

The pipeline works in linear RGB; layer images are stored as 8-bit sRGB. The transfer function is
the IEC 61966-2-1 piecewise curve, written out here because it sits on every hot path (the
colour-science equivalent is used by the tests as the independent reference).
"""

from __future__ import annotations

import numpy as np

__all__ = ["srgb_to_linear", "linear_to_srgb", "linear_to_srgb_in_place", "to_uint8", "from_uint8",
           "delta_e_2000", "srgb8_to_linear", "srgb_decode_exact", "linear_to_lab", "srgb_to_lab", "xyz_to_lab", "delta_e_2000_lab", "SRGB_TO_XYZ",
           "D65_WHITE_XYZ"]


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


#: sRGB (IEC 61966-2-1) linear RGB -> CIE XYZ (D65, Y of white = 1), the standard's 4-digit matrix.
SRGB_TO_XYZ = np.array([[0.4124, 0.3576, 0.1805],
                        [0.2126, 0.7152, 0.0722],
                        [0.0193, 0.1192, 0.9505]])
#: The D65 white of CIE Lab (xy 0.3127, 0.3290, Y = 1).
D65_WHITE_XYZ = np.array([0.3127 / 0.3290, 1.0, (1.0 - 0.3127 - 0.3290) / 0.3290])


def srgb_decode_exact(srgb: np.ndarray) -> np.ndarray:
    """The exact sRGB decoding (float64, not :func:`srgb_to_linear`'s float32) of encoded
    values (...)."""
    c = np.asarray(srgb, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_lab(linear: np.ndarray) -> np.ndarray:
    """CIE L*a*b* (D65) of linear sRGB-primaries colours (..., 3) (negative values taken as 0),
    float64."""
    return xyz_to_lab(np.maximum(np.asarray(linear, np.float64), 0.0) @ SRGB_TO_XYZ.T)


def srgb_to_lab(srgb: np.ndarray) -> np.ndarray:
    """CIE L*a*b* (D65) of sRGB-encoded colours in [0, 1], (..., 3) -> (..., 3) float64.

    :func:`srgb_decode_exact`, then :data:`SRGB_TO_XYZ` and CIE 1976 Lab with the CIE's exact
    constants (216/24389, 24389/27); the tests check it against colour-science's
    ``XYZ_to_Lab(sRGB_to_XYZ(.))``.
    """
    return linear_to_lab(srgb_decode_exact(srgb))


def xyz_to_lab(xyz: np.ndarray) -> np.ndarray:
    """CIE L*a*b* of XYZ (..., 3) relative to the D65 white :data:`D65_WHITE_XYZ` (float64)."""
    t = np.asarray(xyz, np.float64) / D65_WHITE_XYZ
    eps, kappa = 216.0 / 24389.0, 24389.0 / 27.0
    f = np.where(t > eps, np.cbrt(t), (kappa * t + 16.0) / 116.0)
    return np.stack([116.0 * f[..., 1] - 16.0, 500.0 * (f[..., 0] - f[..., 1]),
                     200.0 * (f[..., 1] - f[..., 2])], axis=-1)


def delta_e_2000_lab(lab_1: np.ndarray, lab_2: np.ndarray) -> np.ndarray:
    """CIEDE2000 colour difference of two Lab arrays (..., 3) -> (...) (kL = kC = kH = 1).

    The formula as Sharma, Wu and Dalal (2005) state it, including their rules for the hue
    difference and mean when a chroma is zero; the tests check it against colour-science.
    """
    l1, a1, b1 = np.moveaxis(np.asarray(lab_1, np.float64), -1, 0)
    l2, a2, b2 = np.moveaxis(np.asarray(lab_2, np.float64), -1, 0)
    c_mean7 = ((np.hypot(a1, b1) + np.hypot(a2, b2)) / 2.0) ** 7
    g = 0.5 * (1.0 - np.sqrt(c_mean7 / (c_mean7 + 25.0 ** 7)))
    a1p, a2p = (1.0 + g) * a1, (1.0 + g) * a2
    c1p, c2p = np.hypot(a1p, b1), np.hypot(a2p, b2)
    h1p = np.degrees(np.arctan2(b1, a1p)) % 360.0
    h2p = np.degrees(np.arctan2(b2, a2p)) % 360.0
    chroma = c1p * c2p != 0
    dh = h2p - h1p
    dh = np.where(dh > 180.0, dh - 360.0, np.where(dh < -180.0, dh + 360.0, dh))
    dh = np.where(chroma, dh, 0.0)
    d_l, d_c = l2 - l1, c2p - c1p
    d_h = 2.0 * np.sqrt(c1p * c2p) * np.sin(np.radians(dh) / 2.0)
    l_mean, c_mean = (l1 + l2) / 2.0, (c1p + c2p) / 2.0
    h_sum = h1p + h2p
    h_mean = np.where(np.abs(h1p - h2p) <= 180.0, h_sum / 2.0,
                      np.where(h_sum < 360.0, (h_sum + 360.0) / 2.0, (h_sum - 360.0) / 2.0))
    h_mean = np.where(chroma, h_mean, h_sum)
    hr = np.radians(h_mean)
    t = (1.0 - 0.17 * np.cos(hr - np.radians(30.0)) + 0.24 * np.cos(2.0 * hr)
         + 0.32 * np.cos(3.0 * hr + np.radians(6.0)) - 0.20 * np.cos(4.0 * hr - np.radians(63.0)))
    d_theta = 30.0 * np.exp(-(((h_mean - 275.0) / 25.0) ** 2))
    c_mean7p = c_mean ** 7
    r_c = 2.0 * np.sqrt(c_mean7p / (c_mean7p + 25.0 ** 7))
    l50 = (l_mean - 50.0) ** 2
    s_l = 1.0 + 0.015 * l50 / np.sqrt(20.0 + l50)
    s_c = 1.0 + 0.045 * c_mean
    s_h = 1.0 + 0.015 * c_mean * t
    r_t = -np.sin(np.radians(2.0 * d_theta)) * r_c
    el, ec, eh = d_l / s_l, d_c / s_c, d_h / s_h
    return np.sqrt(np.maximum(el * el + ec * ec + eh * eh + r_t * ec * eh, 0.0))


def delta_e_2000(srgb_a: np.ndarray, srgb_b: np.ndarray) -> np.ndarray:
    """CIEDE2000 between two sRGB-encoded colour arrays of shape (..., 3) in [0, 1] (D65):
    :func:`delta_e_2000_lab` of :func:`srgb_to_lab` of each."""
    return delta_e_2000_lab(srgb_to_lab(srgb_a), srgb_to_lab(srgb_b))
