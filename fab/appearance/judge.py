"""Judging a look against the mesh albedo: raw and adapted CIEDE2000, and hue error (DESIGN 4.8).

*Raw* compares the look with the albedo as they are. *Adapted* first allows the whole view to be
uniformly duller or tinted: per channel, the gain and offset that bring the look closest to the
albedo in the least-squares sense over the pixels both cover, ``albedo ~ gain * look + offset``,
are applied to the look before comparing.
The eye forgives that (a stack seen through glass is darker and a little milky all over); it does
not forgive parts that disagree, such as bands along layer boundaries, and those remain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fab.colour import _colour_science, delta_e_2000, linear_to_srgb

__all__ = ["fit_gain_offset", "adapt", "LookErrors", "look_errors", "hue_difference_deg", "lab"]

def fit_gain_offset(look: np.ndarray, albedo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per channel, the gain and offset that bring ``look`` closest to ``albedo`` (least
    squares): ``albedo ~ gain * look + offset``.

    Parameters
    ----------
    look, albedo : (N, 3) float
        Linear RGB of the same pixels.

    Returns
    -------
    gain, offset : (3,) float64
        Where the look does not vary in a channel the gain is 1 and the offset the mean
        difference.
    """
    look = np.asarray(look, np.float64)
    albedo = np.asarray(albedo, np.float64)
    gain, offset = np.ones(3), np.zeros(3)
    if look.shape[0] == 0:
        return gain, offset
    for c in range(3):
        x, y = look[:, c], albedo[:, c]
        vx = float(np.var(x))
        if vx < 1e-12:
            offset[c] = float(np.mean(y - x))
            continue
        gain[c] = float(np.mean((x - x.mean()) * (y - y.mean()))) / vx
        offset[c] = float(y.mean() - gain[c] * x.mean())
    return gain, offset


def adapt(look: np.ndarray, gain: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Apply the adaptation: ``gain * look + offset``, clipped to [0, 1]."""
    return np.clip(np.asarray(look, np.float64) * gain + offset, 0.0, 1.0)


def lab(linear_rgb: np.ndarray) -> np.ndarray:
    """CIE Lab (D65) of linear sRGB-primaries colours, (..., 3)."""
    colour = _colour_science()
    srgb = linear_to_srgb(np.asarray(linear_rgb, np.float32)).astype(np.float64)
    return colour.XYZ_to_Lab(colour.sRGB_to_XYZ(srgb))


def hue_difference_deg(lab_a: np.ndarray, lab_b: np.ndarray) -> np.ndarray:
    """|hue angle difference| in degrees (0..180) between two Lab arrays (CIE LCh hue)."""
    ha = np.degrees(np.arctan2(lab_a[..., 2], lab_a[..., 1]))
    hb = np.degrees(np.arctan2(lab_b[..., 2], lab_b[..., 1]))
    d = np.abs(ha - hb) % 360.0
    return np.minimum(d, 360.0 - d)


def _stats(values: np.ndarray) -> tuple[float, float, float]:
    if values.size == 0:
        return (float("nan"),) * 3
    return float(np.mean(values)), float(np.median(values)), float(np.percentile(values, 95))


@dataclass
class LookErrors:
    """CIEDE2000 of a look against the albedo over the pixels both cover.

    Attributes
    ----------
    pixels : int
    raw_mean, raw_median, raw_p95 : float
    adapted_mean, adapted_median, adapted_p95 : float
    gain, offset : list of 3 float
        The adaptation (linear RGB).
    hue_p99_deg : float
        99th percentile of the adapted look's hue error over pixels whose albedo chroma is above
        ``chroma_min`` (NaN when there are none).
    chroma_pixels : int
        How many pixels that percentile is over.
    """

    pixels: int
    raw_mean: float
    raw_median: float
    raw_p95: float
    adapted_mean: float
    adapted_median: float
    adapted_p95: float
    gain: list
    offset: list
    hue_p99_deg: float
    chroma_pixels: int


def look_errors(look: np.ndarray, albedo: np.ndarray, mask: np.ndarray,
                chroma_min: float = 10.0, hue: bool = True, raw: bool = True) -> tuple[LookErrors, dict]:
    """Raw and adapted CIEDE2000 of a look against the albedo where ``mask`` holds.

    Parameters
    ----------
    look, albedo : (H, W, 3) float
        Linear RGB.
    mask : (H, W) bool
        Pixels to judge (both the mesh and the stack cover).
    chroma_min : float
        Albedo chroma (CIE LCh) above which the hue error is counted.
    hue, raw : bool
        Measure the hue error and the raw error (False leaves them NaN, and is faster).

    Returns
    -------
    errors : LookErrors
    maps : dict
        ``"raw"``, ``"adapted"`` (H, W) float32 CIEDE2000 maps (NaN outside ``mask``);
        ``"adapted_look"`` (H, W, 3) float32 linear RGB of the adapted look (0 outside).
    """
    mask = np.asarray(mask, bool)
    h, w = mask.shape
    a = np.asarray(albedo, np.float32)[mask]
    seen = np.asarray(look, np.float32)[mask]
    gain, offset = fit_gain_offset(seen, a)
    adapted = adapt(seen, gain, offset).astype(np.float32)
    srgb_a = linear_to_srgb(a)
    if not raw:
        raw = np.full(a.shape[0], np.nan, np.float32)
    elif a.size:
        raw = np.asarray(delta_e_2000(linear_to_srgb(seen), srgb_a), np.float32)
    else:
        raw = np.zeros(0, np.float32)
    ad = np.asarray(delta_e_2000(linear_to_srgb(adapted), srgb_a), np.float32) if a.size else np.zeros(0, np.float32)
    hue_p99, n_chroma = float("nan"), 0
    if a.size and hue:
        lab_a, lab_s = lab(a), lab(adapted)
        chromatic = np.hypot(lab_a[:, 1], lab_a[:, 2]) > chroma_min
        n_chroma = int(chromatic.sum())
        if n_chroma:
            hue_p99 = float(np.percentile(hue_difference_deg(lab_s[chromatic], lab_a[chromatic]), 99))
    errors = LookErrors(int(mask.sum()), *_stats(raw), *_stats(ad), gain.tolist(), offset.tolist(),
                        hue_p99, n_chroma)
    maps = {"raw": np.full((h, w), np.nan, np.float32), "adapted": np.full((h, w), np.nan, np.float32),
            "adapted_look": np.zeros((h, w, 3), np.float32)}
    maps["raw"][mask] = raw
    maps["adapted"][mask] = ad
    maps["adapted_look"][mask] = adapted
    return errors, maps
