"""Judging a look against the mesh albedo (DESIGN 4.8): CIEDE2000 raw and under two adaptations,
the contrast kept, the structural similarity of lightness, and the hue error.

*Raw* compares the look with the albedo as they are. The two adaptations first allow the whole
view to be uniformly different, fitted per channel in linear RGB by least squares over the pixels
both cover:

* *adapted* (a gain and an offset): ``albedo ~ gain * look + offset``. It forgives an object that
  is uniformly duller, tinted *and* milkier. It also stretches any lost contrast back and removes
  any veil, which the eye does not do, so it is never reported alone;
* *von Kries* (a gain alone): ``albedo ~ gain * look``, the eye's adaptation to the colour and
  level of the light. A veil is not forgiven.

What the adaptations forgive is reported beside them, with nothing fitted:

* *contrast kept*: the spread of the look's CIE L* (95th less 5th percentile over the judged
  pixels) over the same spread of the albedo's. 1 keeps the object's contrast; a veil or a dimmed
  object lowers it;
* *SSIM of lightness*: the structural similarity (Wang et al. 2004, with Gaussian weights of
  sigma 1.5 px, as scikit-image's ``structural_similarity`` makes it) of the look's L* against the
  albedo's, averaged over the judged pixels. It sees lost local contrast and a lifted mean as well
  as structure that disagrees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fab.colour import delta_e_2000, linear_to_srgb, srgb_to_lab

__all__ = ["fit_gain_offset", "fit_gain", "adapt", "LookErrors", "look_errors", "hue_difference_deg", "lab",
           "lightness", "contrast_spread", "contrast_kept", "lightness_ssim", "ssim_map_gaussian",
           "ADAPTATIONS"]

#: What each adapted figure allows, as reported beside it (``scores.json``, ``stack.json``).
ADAPTATIONS = {
    "adapted": "per-channel gain and offset (linear RGB, least squares) fitted over the view: "
               "forgives a duller, tinted and milkier object, stretches lost contrast back",
    "von_kries": "per-channel gain alone (linear RGB, least squares) fitted over the view: "
                 "forgives a duller or tinted object, not a veil",
}
#: Percentiles of L* whose difference is the contrast (the spread of the object's lightness).
CONTRAST_PERCENTILES = (5.0, 95.0)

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


def fit_gain(look: np.ndarray, albedo: np.ndarray) -> np.ndarray:
    """Per channel, the gain alone (von Kries) that brings ``look`` closest to ``albedo`` (least
    squares): ``albedo ~ gain * look``.

    Parameters
    ----------
    look, albedo : (N, 3) float
        Linear RGB of the same pixels.

    Returns
    -------
    gain : (3,) float64
        1 where the look is black in a channel.
    """
    look = np.asarray(look, np.float64)
    albedo = np.asarray(albedo, np.float64)
    gain = np.ones(3)
    for c in range(3):
        xx = float(np.dot(look[:, c], look[:, c]))
        if xx > 1e-12:
            gain[c] = float(np.dot(look[:, c], albedo[:, c])) / xx
    return gain


def lightness(linear_rgb: np.ndarray) -> np.ndarray:
    """CIE L* (0-100, white Y = 1) of linear sRGB-primaries colours, (..., 3) -> (...).

    Y is the sRGB luminance row (Rec. 709 primaries, D65), so this equals the L of :func:`lab`.
    """
    rgb = np.asarray(linear_rgb, np.float64)
    y = np.clip(rgb[..., 0] * 0.2126729 + rgb[..., 1] * 0.7151522 + rgb[..., 2] * 0.0721750, 0.0, None)
    eps, kappa = 216.0 / 24389.0, 24389.0 / 27.0
    return np.where(y > eps, 116.0 * np.cbrt(y) - 16.0, kappa * y)


def contrast_spread(l_star: np.ndarray) -> float:
    """The spread of lightness: 95th less 5th percentile of L* values (NaN when empty)."""
    v = np.asarray(l_star, np.float64).ravel()
    if v.size == 0:
        return float("nan")
    lo, hi = np.percentile(v, CONTRAST_PERCENTILES)
    return float(hi - lo)


#: Albedo lightness spread (L*) below which an object has no contrast to keep.
MIN_CONTRAST_SPREAD = 2.0


def contrast_kept(look_l: np.ndarray, albedo_l: np.ndarray) -> float:
    """The look's lightness spread over the albedo's (:func:`contrast_spread`) on the same pixels;
    NaN when the albedo's spread is under :data:`MIN_CONTRAST_SPREAD` (a flat object keeps no
    contrast to speak of)."""
    ref = contrast_spread(albedo_l)
    if not ref >= MIN_CONTRAST_SPREAD:
        return float("nan")
    return contrast_spread(look_l) / ref


def lightness_ssim(look_l: np.ndarray, albedo_l: np.ndarray, mask: np.ndarray, sigma_px: float = 1.5) -> float:
    """Structural similarity of two L* images, averaged over ``mask``.

    Parameters
    ----------
    look_l, albedo_l : (H, W) float
        CIE L* images (0-100).
    mask : (H, W) bool
        Pixels judged. Outside it each image is set to its own mean over the mask, so that the
        silhouette, where both images end, adds no structure of its own.
    sigma_px : float
        Gaussian window (Wang et al.'s 1.5 px).

    Returns
    -------
    float in [-1, 1]; NaN when no pixel is judged.
    """
    mask = np.asarray(mask, bool)
    if not mask.any():
        return float("nan")
    a = np.where(mask, look_l, float(np.mean(look_l[mask]))).astype(np.float64)
    b = np.where(mask, albedo_l, float(np.mean(albedo_l[mask]))).astype(np.float64)
    if min(mask.shape) < 7:
        return float("nan")
    ssim_map = ssim_map_gaussian(a, b, 100.0, sigma_px)
    return float(np.mean(ssim_map[mask]))


def ssim_map_gaussian(a: np.ndarray, b: np.ndarray, data_range: float, sigma_px: float = 1.5) -> np.ndarray:
    """Wang et al.'s (2004) structural similarity map with Gaussian weights.

    Local means, variances and covariance under a Gaussian window (``sigma_px``, truncated at
    3.5 sigma, mirrored at the edges), population statistics, ``C1 = (0.01 R)^2`` and
    ``C2 = (0.03 R)^2``: scikit-image's ``structural_similarity(gaussian_weights=True,
    use_sample_covariance=False, full=True)`` map, which the tests compare it with.

    Parameters
    ----------
    a, b : (H, W) float
    data_range : float
        R, the range of the values (100 for L*).
    sigma_px : float

    Returns
    -------
    (H, W) float64
    """
    from scipy.ndimage import gaussian_filter

    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)

    def local(x: np.ndarray) -> np.ndarray:
        return gaussian_filter(x, sigma_px, mode="reflect", truncate=3.5)

    ua, ub = local(a), local(b)
    va, vb, cov = local(a * a) - ua * ua, local(b * b) - ub * ub, local(a * b) - ua * ub
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    return ((2 * ua * ub + c1) * (2 * cov + c2)) / ((ua * ua + ub * ub + c1) * (va + vb + c2))


def adapt(look: np.ndarray, gain: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Apply the adaptation: ``gain * look + offset``, clipped to [0, 1]."""
    return np.clip(np.asarray(look, np.float64) * gain + offset, 0.0, 1.0)


def lab(linear_rgb: np.ndarray) -> np.ndarray:
    """CIE Lab (D65) of linear sRGB-primaries colours, (..., 3)."""
    return srgb_to_lab(linear_to_srgb(np.asarray(linear_rgb, np.float32)).astype(np.float64))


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
    """CIEDE2000 of a look against the albedo over the pixels both cover, and what the
    adaptations forgive.

    Attributes
    ----------
    pixels : int
    raw_mean, raw_median, raw_p95 : float
    adapted_mean, adapted_median, adapted_p95 : float
        After a per-channel gain and offset (:data:`ADAPTATIONS`).
    gain, offset : list of 3 float
        That adaptation (linear RGB).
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
    von_kries_mean: float = float("nan")
    von_kries_p95: float = float("nan")
    von_kries_gain: list | None = None
    contrast_kept: float = float("nan")
    contrast_look: float = float("nan")
    contrast_albedo: float = float("nan")
    ssim_lightness: float = float("nan")


def look_errors(look: np.ndarray, albedo: np.ndarray, mask: np.ndarray,
                chroma_min: float = 10.0, hue: bool = True, raw: bool = True) -> tuple[LookErrors, dict]:
    """Raw and adapted CIEDE2000 of a look against the albedo where ``mask`` holds, the contrast
    kept and the SSIM of lightness.

    Parameters
    ----------
    look, albedo : (H, W, 3) float
        Linear RGB.
    mask : (H, W) bool
        Pixels to judge (both the mesh and the stack cover).
    chroma_min : float
        Albedo chroma (CIE LCh) above which the hue error is counted.
    hue, raw : bool
        Measure the hue error and the raw and von Kries errors (False leaves them NaN, and is
        faster). The contrast kept and the SSIM of lightness are always measured.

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
    measure_raw = bool(raw)
    if not measure_raw:
        raw = np.full(a.shape[0], np.nan, np.float32)
    elif a.size:
        raw = np.asarray(delta_e_2000(linear_to_srgb(seen), srgb_a), np.float32)
    else:
        raw = np.zeros(0, np.float32)
    ad = np.asarray(delta_e_2000(linear_to_srgb(adapted), srgb_a), np.float32) if a.size else np.zeros(0, np.float32)
    vk_mean = vk_p95 = float("nan")
    vk_gain = None
    if measure_raw and a.size:
        gain_vk = fit_gain(seen, a)
        vk = np.asarray(delta_e_2000(linear_to_srgb(np.clip(seen * gain_vk, 0.0, 1.0)), srgb_a), np.float32)
        vk_mean, vk_p95, vk_gain = float(np.mean(vk)), float(np.percentile(vk, 95)), gain_vk.tolist()
    look_l, albedo_l = lightness(look), lightness(albedo)
    spread_look, spread_albedo = contrast_spread(look_l[mask]), contrast_spread(albedo_l[mask])
    kept = contrast_kept(look_l[mask], albedo_l[mask]) if a.size else float("nan")
    ssim = lightness_ssim(look_l, albedo_l, mask) if a.size else float("nan")
    hue_p99, n_chroma = float("nan"), 0
    if a.size and hue:
        lab_a, lab_s = lab(a), lab(adapted)
        chromatic = np.hypot(lab_a[:, 1], lab_a[:, 2]) > chroma_min
        n_chroma = int(chromatic.sum())
        if n_chroma:
            hue_p99 = float(np.percentile(hue_difference_deg(lab_s[chromatic], lab_a[chromatic]), 99))
    errors = LookErrors(int(mask.sum()), *_stats(raw), *_stats(ad), gain.tolist(), offset.tolist(),
                        hue_p99, n_chroma, vk_mean, vk_p95, vk_gain, kept, spread_look, spread_albedo, ssim)
    maps = {"raw": np.full((h, w), np.nan, np.float32), "adapted": np.full((h, w), np.nan, np.float32),
            "adapted_look": np.zeros((h, w, 3), np.float32)}
    maps["raw"][mask] = raw
    maps["adapted"][mask] = ad
    maps["adapted_look"][mask] = adapted
    return errors, maps
