"""Read a physical X-Rite ColorChecker Classic (4 x 6 patches) from a photo or scan.

The four outer corners come from :func:`calibration.colorchecker_find.find_colorchecker` or from
the user, who gives the four outer corners of the *patch grid* in pixels: the outer corner of the
dark-skin patch (top-left), of bluish green (top-right), of black (bottom-right) and of white
(bottom-left), in that order, with the chart the right way up (dark skin top-left). A
homography from the chart's geometry to the image places every patch; the centre of each patch
(``shrink`` of its side cut off all round) is sampled on a dense grid with bilinear
interpolation and reduced with a robust (sigma-clipped) mean, as Argyll's scanin does.

Geometry: patch pitch 1 in both directions, patch side ``PATCH`` = 0.88 of the pitch (the black
gaps are ~12 % of the pitch on the Classic: measured on the CC0 scan in the tests as ~180 px
patches on a ~204 px pitch), so the grid is 5.88 x 3.88 pitch units.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from calibration.detect import apply_homography, fit_homography

__all__ = ["REFERENCE", "read_colorchecker", "reference_names", "reference_srgb", "robust_mean",
           "check_corners", "MIN_GRID_PX"]

REFERENCE = "ColorChecker24 - After November 2014"
ROWS, COLS = 4, 6
PATCH = 0.88
GRID_W, GRID_H = (COLS - 1) + PATCH, (ROWS - 1) + PATCH
MIN_GRID_PX = 24.0   # the patch grid must span at least this on its shortest side (4 px a patch)


def reference_names() -> list[str]:
    """The 24 patch names in colour-science's reference order (row by row from dark skin)."""
    from fab.colour import _colour_science

    return list(_colour_science().CCS_COLOURCHECKERS[REFERENCE].data.keys())


def reference_srgb() -> np.ndarray:
    """(24, 3) sRGB-encoded reference colours, adapted from the data's illuminant (D50) to D65."""
    from fab.colour import _colour_science

    colour = _colour_science()
    cc = colour.CCS_COLOURCHECKERS[REFERENCE]
    xyY = np.array(list(cc.data.values()), float)
    XYZ = colour.xyY_to_XYZ(xyY)
    rgb = colour.XYZ_to_sRGB(XYZ, illuminant=cc.illuminant, chromatic_adaptation_transform="CAT02",
                             apply_cctf_encoding=True)
    return np.clip(rgb, 0.0, 1.0)


def _bilinear(img: np.ndarray, xy: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    x = np.clip(xy[:, 0] - 0.5, 0, w - 1.001)  # pixel centres at +0.5
    y = np.clip(xy[:, 1] - 0.5, 0, h - 1.001)
    x0, y0 = x.astype(int), y.astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    return (img[y0, x0] * (1 - fx) * (1 - fy) + img[y0, x0 + 1] * fx * (1 - fy)
            + img[y0 + 1, x0] * (1 - fx) * fy + img[y0 + 1, x0 + 1] * fx * fy)


def robust_mean(samples: np.ndarray, k: float = 2.5, iters: int = 3) -> np.ndarray:
    """Mean of (n, 3) samples after dropping those farther than ``k`` robust sigmas (MAD) from
    the median in any channel (dust, scratches, specks), repeated ``iters`` times."""
    s = np.asarray(samples, float)
    keep = np.ones(len(s), bool)
    for _ in range(iters):
        med = np.median(s[keep], axis=0)
        mad = 1.4826 * np.median(np.abs(s[keep] - med), axis=0)
        new = (np.abs(s - med) <= k * np.maximum(mad, 1e-4)).all(axis=1)
        if new.sum() < max(5, 0.2 * len(s)) or (new == keep).all():
            break
        keep = new
    return s[keep].mean(axis=0)


def check_corners(corners_px, width: int, height: int) -> np.ndarray:
    """Validate four corners of the patch grid in a ``width`` x ``height`` image.

    Returns them as a (4, 2) float array; raises ValueError with a message saying what is wrong:
    not four (x, y) pairs, a coordinate that is not a finite number, a corner outside the image,
    two corners on top of each other, corners that do not make a convex quadrilateral (crossed,
    or three in a line), given anticlockwise, or a grid too small to sample
    (under :data:`MIN_GRID_PX` on a side).
    """
    try:
        corners = np.asarray(corners_px, float)
    except (TypeError, ValueError):
        raise ValueError(f"corners must be 4 (x, y) points, got {corners_px!r}") from None
    if corners.shape != (4, 2):
        raise ValueError(f"corners must be 4 (x, y) points, got {np.shape(corners_px)}")
    names = ("top-left", "top-right", "bottom-right", "bottom-left")
    for name, p in zip(names, corners):
        if not np.isfinite(p).all():
            raise ValueError(f"the {name} corner ({p[0]:g}, {p[1]:g}) is not a finite number")
    if (corners < -1).any() or (corners[:, 0] > width + 1).any() or (corners[:, 1] > height + 1).any():
        raise ValueError(f"corners {corners.tolist()} lie outside the {width} x {height} image")
    for i in range(4):
        for j in range(i + 1, 4):
            if np.hypot(*(corners[i] - corners[j])) < MIN_GRID_PX / 2:
                raise ValueError(f"the {names[i]} and {names[j]} corners are (almost) the same "
                                 f"point: {corners[i].tolist()} and {corners[j].tolist()}")
    edges = np.roll(corners, -1, axis=0) - corners
    turn = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    scale = np.hypot(*edges.T).max() ** 2
    if not ((turn > 1e-3 * scale).all() or (turn < -1e-3 * scale).all()):
        raise ValueError("the four corners do not make a convex quadrilateral (two edges cross, "
                         "or three corners are in a line): give top-left, top-right, "
                         "bottom-right, bottom-left")
    if (turn < 0).all():
        raise ValueError("corners must be given clockwise as seen in the image: top-left, "
                         "top-right, bottom-right, bottom-left (dark skin at top-left)")
    sides = np.hypot(*edges.T)
    if sides.min() < MIN_GRID_PX:
        raise ValueError(f"the patch grid is only {sides.min():.0f} px on its shortest side; at "
                         f"least {MIN_GRID_PX:.0f} px are needed to sample 4 x 6 patches")
    return corners


def read_colorchecker(image: np.ndarray, corners_px: Sequence[Sequence[float]], *,
                      shrink: float = 0.25, samples: int = 24) -> tuple[np.ndarray, list[str]]:
    """Sample a ColorChecker Classic's 24 patches.

    Parameters
    ----------
    image : (H, W, 3) float sRGB in [0, 1] or uint8
    corners_px : 4 x (x, y)
        Outer corners of the patch grid: top-left (dark skin), top-right (bluish green),
        bottom-right (black), bottom-left (white); x to the right, y down, pixel units with
        (0, 0) the outer corner of the first pixel.
    shrink : float
        Fraction of the patch side cut off on every side before sampling (0.25: the central
        half of the patch is sampled).
    samples : int
        Sample points per side of that central box (bilinear interpolation).

    Returns
    -------
    (24, 3) float sRGB as found in the image, and the 24 names in :data:`REFERENCE` order.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ValueError(f"image must be (H, W, 3), got {img.shape}")
    img = img[..., :3].astype(np.float64) / (255.0 if img.dtype == np.uint8 else 1.0)
    if not 0 <= shrink < 0.5:
        raise ValueError(f"shrink must be in [0, 0.5), got {shrink}")
    h, w = img.shape[:2]
    corners = check_corners(corners_px, w, h)
    H = fit_homography(np.array([[0, 0], [GRID_W, 0], [GRID_W, GRID_H], [0, GRID_H]]), corners)
    t = (np.arange(samples) + 0.5) / samples
    uu, vv = np.meshgrid(t, t)
    box = np.c_[uu.ravel(), vv.ravel()] * PATCH * (1 - 2 * shrink) + PATCH * shrink
    out = np.zeros((ROWS * COLS, 3))
    for r in range(ROWS):
        for c in range(COLS):
            pts = apply_homography(H, box + [c, r])
            out[r * COLS + c] = robust_mean(_bilinear(img, pts))
    return out, reference_names()
