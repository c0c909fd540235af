"""Synthetic scans of the printed chart seen through tiles (tests and demos).

An honest simulation, in this order: the chart image (sRGB) to linear light; the airlight model
``K' = K exp(-sigma d) + A (1 - exp(-beta d))`` per channel at depth d (from
:mod:`fab.absorption`); uneven light (a multiplicative linear ramp over the chart,
:func:`light_field`); warped by a homography (rotation, perspective, scale) into a canvas with a
grey background; Gaussian blur (in linear light, as optics blur); encoded to sRGB; additive
Gaussian noise; quantised to 8-bit steps and clipped to [0, 1].
"""

from __future__ import annotations

import math

import numpy as np

from fab.absorption import AirlightModel, apparent_colour

__all__ = ["airlight_apparent", "light_field", "synthetic_scan", "BACKGROUND_LINEAR"]

BACKGROUND_LINEAR = 0.18  # the scanner bed / table around the chart, linear grey


def airlight_apparent(K_linear, A, sigma_per_mm, beta_per_mm, depth_mm):
    """Apparent linear colour of printed linear colour ``K_linear`` (..., 3) at ``depth_mm``."""
    model = AirlightModel(np.broadcast_to(np.asarray(A, np.float64), (3,)),
                          np.broadcast_to(np.asarray(sigma_per_mm, np.float64), (3,)),
                          np.broadcast_to(np.asarray(beta_per_mm, np.float64), (3,)))
    return apparent_colour(model, np.asarray(K_linear, np.float64), depth_mm)


def light_field(xy_mm, size_mm, light_gradient: float) -> np.ndarray:
    """Illumination factor at chart points ``xy_mm`` (..., 2): ``1 - g (0.6 x / w + 0.4 y / h)``,
    so 1 at the top-left corner and ``1 - g`` at the bottom-right."""
    xy = np.asarray(xy_mm, np.float64)
    w, h = size_mm
    return 1.0 - light_gradient * (0.6 * xy[..., 0] / w + 0.4 * xy[..., 1] / h)


def _true_homography(size_mm, dpi, angle_deg, perspective, scale, rng) -> np.ndarray:
    w, h = size_mm
    s = scale * dpi / 25.4  # px per mm at the chart centre
    C = np.array([[1, 0, -w / 2], [0, 1, -h / 2], [0, 0, 1]], np.float64)
    phi = rng.uniform(0, 2 * np.pi) if perspective else 0.0
    P = np.array([[1, 0, 0], [0, 1, 0],
                  [perspective * math.cos(phi) / (w / 2), perspective * math.sin(phi) / (h / 2), 1]])
    a = math.radians(angle_deg)
    R = np.array([[s * math.cos(a), -s * math.sin(a), 0], [s * math.sin(a), s * math.cos(a), 0],
                  [0, 0, 1]])
    return R @ P @ C


def synthetic_scan(chart, *, A, sigma_per_mm, beta_per_mm, depth_mm: float,
                   rng: np.random.Generator, angle_deg=0.0, perspective=0.0, blur_px=0.0,
                   noise=0.0, light_gradient=0.0, scale=1.0, canvas=None):
    """Simulate scanning ``chart`` printed and seen through ``depth_mm`` of medium.

    Parameters
    ----------
    chart : Chart
    A, sigma_per_mm, beta_per_mm : float or (3,)
        Airlight model, linear RGB.
    depth_mm : float
    rng : numpy Generator (perspective direction, noise)
    angle_deg : rotation (counter-clockwise on screen is negative: image rows grow downwards)
    perspective : relative change of scale from the chart centre to its edge (0.1 = 10%)
    blur_px : Gaussian sigma, scan pixels
    noise : std of additive Gaussian noise on the sRGB-encoded [0, 1] values
    light_gradient : illumination falls from 1 to ``1 - light_gradient`` across the chart
    scale : scan pixels per chart pixel at the chart centre
    canvas : (H, W) or None (fit the warped chart with a margin of 12% of its size)

    Returns
    -------
    image, H_true : (H, W, 3) float32 sRGB in [0, 1] (8-bit steps), (3, 3) chart mm -> scan px
    """
    from scipy import ndimage

    from fab.colour import linear_to_srgb, srgb_to_linear

    layout = chart.layout
    w, h = layout["size_mm"]
    dpi = chart.dpi
    px_mm = 25.4 / dpi
    K = srgb_to_linear(chart.image[..., :3].astype(np.float32) / 255.0)
    Kp = airlight_apparent(K, A, sigma_per_mm, beta_per_mm, depth_mm)
    hc, wc = Kp.shape[:2]
    xs = (np.arange(wc) + 0.5) * px_mm
    ys = (np.arange(hc) + 0.5) * px_mm
    gx, gy = np.meshgrid(xs, ys)
    Kp = Kp * light_field(np.stack([gx, gy], -1), (w, h), light_gradient)[..., None]

    Ht = _true_homography((w, h), dpi, angle_deg, perspective, scale, rng)
    corners = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], np.float64) @ Ht.T
    corners = corners[:, :2] / corners[:, 2:3]
    if canvas is None:
        lo, hi = corners.min(0), corners.max(0)
        margin = 0.12 * (hi - lo)
        Wd, Hd = (np.ceil(hi - lo + 2 * margin)).astype(int)
        shift = -lo + margin
    else:
        Hd, Wd = int(canvas[0]), int(canvas[1])
        shift = np.array([(Wd - 1) / 2, (Hd - 1) / 2]) - corners.mean(0)
    Ht = np.array([[1, 0, shift[0]], [0, 1, shift[1]], [0, 0, 1]]) @ Ht
    Ht = Ht / Ht[2, 2]

    # inverse-map every canvas pixel to chart pixel coordinates
    rr, cc = np.mgrid[0:Hd, 0:Wd].astype(np.float64)
    q = np.stack([cc, rr, np.ones_like(cc)], -1) @ np.linalg.inv(Ht).T
    mx, my = q[..., 0] / q[..., 2], q[..., 1] / q[..., 2]
    ccol, crow = mx / px_mm - 0.5, my / px_mm - 0.5
    inside = (mx >= 0) & (mx <= w) & (my >= 0) & (my <= h)
    # canvas px per chart px (smallest over the chart) -> anti-alias before down-sampling
    s_min = min(np.hypot(*(corners[1] - corners[0])) / wc, np.hypot(*(corners[3] - corners[0])) / hc)
    if s_min < 1:
        Kp = ndimage.gaussian_filter(Kp, (0.45 / s_min, 0.45 / s_min, 0))
    bg = BACKGROUND_LINEAR * light_field(np.stack([mx, my], -1), (w, h), light_gradient)
    out = np.empty((Hd, Wd, 3), np.float32)
    for c in range(3):
        v = ndimage.map_coordinates(Kp[..., c], [crow, ccol], order=1, mode="nearest")
        out[..., c] = np.where(inside, v, np.clip(bg, 0, 1))
    if blur_px > 0:
        out = ndimage.gaussian_filter(out, (blur_px, blur_px, 0))
    img = linear_to_srgb(np.clip(out, 0, 1))
    if noise > 0:
        img = img + rng.normal(0.0, noise, img.shape).astype(np.float32)
    img = np.clip(np.round(img * 255.0) / 255.0, 0.0, 1.0).astype(np.float32)
    return img, Ht
