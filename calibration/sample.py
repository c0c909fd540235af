"""Sampling the chart's patches in a located scan, and the diagnostic overlay.

Each patch is read inside its rectangle shrunk by ``shrink`` of its size on every side (Argyll's
BOX_SHRINK), through the homography: a grid of points over the shrunken rectangle in chart mm is
mapped into the scan and looked up bilinearly in linear light. The robust mean is a trimmed mean
(the lowest and highest 10% of samples dropped, per channel) and the spread a MAD-based std, so
dust, scratches and a stray edge pixel do not move the result.
"""

from __future__ import annotations

import numpy as np

from .detect import Located, apply_homography, local_scale_px_per_mm

__all__ = ["sample_patches", "overlay", "patch_sample_points", "TRIM"]

TRIM = 0.10  # fraction discarded at each end (20% in all)


def _shrunk(rect, shrink: float):
    x0, y0, x1, y1 = (float(v) for v in rect)
    dx, dy = shrink * (x1 - x0), shrink * (y1 - y0)
    return x0 + dx, y0 + dy, x1 - dx, y1 - dy


def patch_sample_points(located: Located, rect, shrink: float = 0.3) -> np.ndarray:
    """Scan-pixel positions (k, 2) (col, row) sampling one patch's shrunken rectangle, about one
    point per scan pixel (between 5 x 5 and 40 x 40)."""
    if not 0 <= shrink < 0.5:
        raise ValueError(f"shrink must be in [0, 0.5), got {shrink}")
    x0, y0, x1, y1 = _shrunk(rect, shrink)
    s = local_scale_px_per_mm(located.homography, ((x0 + x1) / 2, (y0 + y1) / 2))
    nx = int(np.clip(np.ceil((x1 - x0) * s), 5, 40))
    ny = int(np.clip(np.ceil((y1 - y0) * s), 5, 40))
    gx = x0 + (np.arange(nx) + 0.5) / nx * (x1 - x0)
    gy = y0 + (np.arange(ny) + 0.5) / ny * (y1 - y0)
    xs, ys = np.meshgrid(gx, gy)
    return apply_homography(located.homography, np.stack([xs.ravel(), ys.ravel()], 1))


def _robust(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trimmed mean and 1.4826 MAD per column of (k, 3)."""
    v = np.sort(v, axis=0)
    k = len(v)
    t = int(np.floor(TRIM * k))
    mean = v[t:k - t].mean(axis=0) if k - 2 * t > 0 else v.mean(axis=0)
    med = np.median(v, axis=0)
    spread = 1.4826 * np.median(np.abs(v - med), axis=0)
    return mean, spread


def sample_patches(scan: np.ndarray, located: Located, layout: dict,
                   shrink: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Robust mean colour of every patch, in layout order, in LINEAR light.

    Returns
    -------
    means, spread : (N, 3) float64
        Trimmed mean and robust std of the linear samples. A patch whose box falls partly outside
        the scan gets NaN.
    """
    from scipy import ndimage

    from fab.colour import srgb_to_linear

    scan = np.asarray(scan, np.float32)
    H, W = scan.shape[:2]
    lin = srgb_to_linear(scan[..., :3])
    n = len(layout["patches"])
    means = np.full((n, 3), np.nan)
    spread = np.full((n, 3), np.nan)
    for i, p in enumerate(layout["patches"]):
        pts = patch_sample_points(located, p["rect_mm"], shrink)
        cols, rows = pts[:, 0], pts[:, 1]
        if not ((cols >= 0) & (cols <= W - 1) & (rows >= 0) & (rows <= H - 1)).all():
            continue
        v = np.stack([ndimage.map_coordinates(lin[..., c], [rows, cols], order=1)
                      for c in range(3)], axis=1).astype(np.float64)
        means[i], spread[i] = _robust(v)
    return means, spread


FITTED_BOX = (255, 255, 255)   # inner line of a fitted patch's sample box (outer line black)
HELD_OUT_BOX = (255, 0, 255)   # inner line and cross of a held-out patch's box (outer line black)


def _stroke(draw, pts, colour, lw: int) -> None:
    """A line that shows on any background: black, with a thinner ``colour`` line on top."""
    draw.line(pts, fill=(0, 0, 0), width=3 * lw)
    draw.line(pts, fill=colour, width=lw)


def overlay(scan, located: Located, layout: dict, shrink: float = 0.3,
            holdout=None) -> np.ndarray:
    """Diagnostic image (H, W, 3) uint8 of where every patch was sampled.

    Each sampled box is outlined with a black line under a white one (so it shows on every
    patch colour, green included), with its patch id; the boxes of held-out patches (``holdout``,
    (N,) bool, as chosen by the fit) are magenta on black with a cross through them and the id
    followed by "H". Also the chart outline (blue) and the fiducials (red circle at the radius the
    homography predicts, red cross at the found centre, yellow cross at the reprojected one), and
    a key in the top-left corner.
    """
    from PIL import Image, ImageDraw

    scan = np.asarray(scan, np.float32)
    img = Image.fromarray(np.clip(np.rint(scan[..., :3] * 255), 0, 255).astype(np.uint8), "RGB")
    draw = ImageDraw.Draw(img)
    Hm = located.homography
    lw = max(1, int(round(min(scan.shape[:2]) / 900)))
    n = len(layout["patches"])
    held = np.zeros(n, bool) if holdout is None else np.asarray(holdout, bool)
    w, h = layout["size_mm"]
    edge = apply_homography(Hm, np.array([[0, 0], [w, 0], [w, h], [0, h], [0, 0]]))
    draw.line([tuple(p) for p in edge], fill=(0, 90, 255), width=lw)
    for i, p in enumerate(layout["patches"]):
        x0, y0, x1, y1 = _shrunk(p["rect_mm"], shrink)
        q = apply_homography(Hm, np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]))
        colour = HELD_OUT_BOX if held[i] else FITTED_BOX
        _stroke(draw, [tuple(t) for t in q], colour, lw)
        if held[i]:
            _stroke(draw, [tuple(q[0]), tuple(q[2])], colour, lw)
            _stroke(draw, [tuple(q[1]), tuple(q[3])], colour, lw)
        label = f"{p['id']}{' H' if held[i] else ''}"
        draw.text(tuple(q[0] + 2 * lw + 1), label, fill=colour, stroke_width=1, stroke_fill=(0, 0, 0))
    for f, c in zip(layout["fiducials"], np.asarray(located.fiducials_px)):
        r = f["radius_mm"] * local_scale_px_per_mm(Hm, f["centre_mm"])
        draw.ellipse([c[0] - r, c[1] - r, c[0] + r, c[1] + r], outline=(255, 0, 0), width=lw)
        for pt, col in ((c, (255, 0, 0)), (apply_homography(Hm, f["centre_mm"]), (255, 255, 0))):
            k = max(3.0, r / 4)
            draw.line([(pt[0] - k, pt[1]), (pt[0] + k, pt[1])], fill=col, width=lw)
            draw.line([(pt[0], pt[1] - k), (pt[0], pt[1] + k)], fill=col, width=lw)
    key = ["box: sampled area, patch id", "magenta box with X, 'H': held out of the fit"
           if held.any() else "(no patch held out)", "red: fiducials found; yellow: reprojected"]
    y = 4
    for line in key:
        draw.text((4, y), line, fill=(255, 255, 255), stroke_width=2, stroke_fill=(0, 0, 0))
        y += 14
    return np.asarray(img, np.uint8).copy()
