"""Uneven light in a scan, measured on the chart's unprinted white and divided out.

A scanner or a copy stand never lights a chart quite evenly, and 0.2% of fall-off across the
chart already moves A and beta by several percent (they trade off against each other over
0-8 tiles). The white gutters between the patches span the whole chart, so a plane fitted to
them describes the light over every patch without extrapolation.

Scale. The plane's *shape* is divided out of every scan (the gain is 1 on average over the
patches, never "1 at the brightest corner": a corner lies outside the gutters, so its value is
an extrapolation, and the largest of four noisy corners is biased high, which left A about 1-2%
off). The *level* of the whole set of scans is then set once, from the scan with no tile over the
chart: its mean white is the unit, because the printing model (:mod:`fab.absorption`) measures
colour in units of the printed white (K = 1 is the white underbase). Scans under tiles keep their
level relative to that scan, so their attenuation is measured, not normalised away.
"""

from __future__ import annotations

import numpy as np

__all__ = ["white_samples", "fit_light_plane", "flat_field", "patch_centres"]


def patch_centres(layout: dict) -> np.ndarray:
    """Centres (N, 2) of the layout's patches, chart mm."""
    r = np.array([p["rect_mm"] for p in layout["patches"]], float)
    return np.c_[(r[:, 0] + r[:, 2]) / 2, (r[:, 1] + r[:, 3]) / 2]


def white_samples(scan: np.ndarray, located, layout: dict, step_mm: float = 0.5
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Points of unprinted (white) chart between the patches, and their linear scan values.

    Sampled along the middle of the white gutters right of and below every patch, every
    ``step_mm``, away from the fiducial discs and the chart edge; points that fall outside the
    scan are dropped.

    Parameters
    ----------
    scan : (H, W, 3) float sRGB in [0, 1]
    located : :class:`calibration.detect.Located`
    layout : dict (chart.json)

    Returns
    -------
    xy_mm : (k, 2) float
        Chart positions, mm.
    values : (k, 3) float
        Linear scan values there.
    """
    from scipy import ndimage

    from fab.colour import srgb_to_linear

    from .detect import apply_homography

    g = float(layout.get("gutter_mm", 0.0))
    w, h = layout["size_mm"]
    rects = np.array([p["rect_mm"] for p in layout["patches"]], float)
    if g <= 0:
        return np.zeros((0, 2)), np.zeros((0, 3))
    pts = []
    for x0, y0, x1, y1 in rects:
        t = np.arange(x0 + 0.25 * g, x1 - 0.25 * g, step_mm)
        pts.append(np.c_[t, np.full_like(t, y1 + g / 2)])
        t = np.arange(y0 + 0.25 * g, y1 - 0.25 * g, step_mm)
        pts.append(np.c_[np.full_like(t, x1 + g / 2), t])
    xy = np.concatenate(pts)
    keep = (xy[:, 0] > g / 2) & (xy[:, 0] < w - g / 2) & (xy[:, 1] > g / 2) & (xy[:, 1] < h - g / 2)
    for f in layout["fiducials"]:
        keep &= np.hypot(*(xy - f["centre_mm"]).T) > 1.6 * f["radius_mm"] + g
    for x0, y0, x1, y1 in rects:  # never inside a patch (guards against odd layouts)
        keep &= ~((xy[:, 0] > x0 - g / 4) & (xy[:, 0] < x1 + g / 4)
                  & (xy[:, 1] > y0 - g / 4) & (xy[:, 1] < y1 + g / 4))
    xy = xy[keep]
    scan = np.asarray(scan, np.float32)
    H, W = scan.shape[:2]
    px = apply_homography(located.homography, xy)
    inside = (px[:, 0] >= 0) & (px[:, 0] <= W - 1) & (px[:, 1] >= 0) & (px[:, 1] <= H - 1)
    xy, px = xy[inside], px[inside]
    vals = np.stack([ndimage.map_coordinates(scan[..., c], [px[:, 1], px[:, 0]], order=1)
                     for c in range(3)], 1)
    return xy, srgb_to_linear(vals).astype(np.float64)


def _design(xy: np.ndarray, size_mm) -> np.ndarray:
    w, h = size_mm
    return np.c_[np.ones(len(xy)), xy[:, 0] / w - 0.5, xy[:, 1] / h - 0.5]


def fit_light_plane(xy_mm: np.ndarray, values: np.ndarray, size_mm) -> np.ndarray | None:
    """Per-channel plane ``g(x, y) = a + b (x / w - 1/2) + c (y / h - 1/2)`` through white samples.

    Least squares, repeated up to three times without the samples more than 4 robust sigmas
    (MAD) off (dust, a stray dark pixel at a gutter's edge).

    Parameters
    ----------
    xy_mm : (k, 2) chart positions, mm
    values : (k, 3) linear values
    size_mm : (w, h) of the chart

    Returns
    -------
    (3, 3) float or None
        Row c holds channel c's (a, b, c); None with fewer than 4 samples.
    """
    X = _design(np.asarray(xy_mm, float), size_mm)
    values = np.asarray(values, float)
    if len(X) < 4:
        return None
    coefs = np.zeros((3, 3))
    for c in range(3):
        v = values[:, c]
        keep = np.isfinite(v)
        coef = np.zeros(3)
        for _ in range(3):
            coef, *_ = np.linalg.lstsq(X[keep], v[keep], rcond=None)
            r = v - X @ coef
            mad = 1.4826 * np.median(np.abs(r[keep])) + 1e-9
            new = np.isfinite(v) & (np.abs(r) < 4 * mad)
            if new.sum() < 4 or (new == keep).all():
                break
            keep = new
        coefs[c] = coef
    return coefs


def flat_field(means: np.ndarray, layout: dict,
               samples: tuple[np.ndarray, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Divide the shape of the light field out of one scan's patch means.

    Parameters
    ----------
    means : (N, 3) linear patch means, layout order
    layout : dict (chart.json)
    samples : (xy_mm (k, 2), values (k, 3)), optional
        White samples (from :func:`white_samples`); default: the means of the ``white`` patches.

    Returns
    -------
    corrected : (N, 3)
        ``means / gain``.
    gain : (N, 3)
        The fitted plane at every patch divided by its mean over the patches (so 1 on average:
        the scan's level is kept).
    white : (3,)
        The scan's mean white level: the plane's mean over the patches, linear. Fewer than 4
        samples: gain 1 and white NaN.
    """
    means = np.asarray(means, float)
    centres = patch_centres(layout)
    if samples is None:
        kinds = np.array([p["kind"] for p in layout["patches"]])
        ok = (kinds == "white") & np.isfinite(means).all(1)
        samples = (centres[ok], means[ok])
    coefs = fit_light_plane(samples[0], samples[1], layout["size_mm"])
    gain = np.ones_like(means)
    white = np.full(3, np.nan)
    if coefs is None:
        return means, gain, white
    plane = _design(centres, layout["size_mm"]) @ coefs.T      # (N, 3)
    level = plane.mean(axis=0)
    good = level > 1e-6
    gain[:, good] = plane[:, good] / level[good]
    white[good] = level[good]
    return means / gain, gain, white
