"""Reading scans and photos of the printed chart, and checking they are usable.

A scan is returned as (H, W, 3) float32 sRGB-encoded values in [0, 1]; the maths downstream
converts to linear light itself (:func:`fab.colour.srgb_to_linear`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import ScanError

__all__ = ["ScanError", "read_scan", "check_scan", "MIN_SCAN_SIDE_PX"]

MIN_SCAN_SIDE_PX = 64
CLIP_HI = 254.5 / 255.0
CLIP_LO = 0.5 / 255.0


_SINGLE_CHANNEL = ("1", "L", "LA", "I", "I;16", "I;16B", "I;16L", "I;16N", "F")


def read_scan(path) -> np.ndarray:
    """Read an image file as (H, W, 3) float32 sRGB in [0, 1].

    8- and 16-bit RGB and RGBA (alpha dropped) are accepted (16-bit through tifffile for TIFF,
    Pillow otherwise); the EXIF orientation of phone photos is applied. A single-channel TIFF
    that declares a colour filter array (a raw Bayer mosaic) is demosaiced
    (:mod:`calibration.raw`); any other single-channel image is refused, since the calibration
    measures three channels and a greyscale (or undeclared raw) image has one.

    Raises
    ------
    ScanError
        Naming the file: missing, unreadable, not an image, single-channel, or smaller than
        ``MIN_SCAN_SIDE_PX`` on a side.
    """
    from PIL import Image, ImageOps, UnidentifiedImageError

    path = Path(path)
    try:
        with Image.open(path) as im:
            fmt = im.format
            mode = im.mode
            if mode in _SINGLE_CHANNEL:
                a = _single_channel(path, fmt)
            else:
                im.load()
                try:
                    im = ImageOps.exif_transpose(im)
                except Exception:  # a broken EXIF block is not a reason to refuse the pixels
                    pass
                a = np.asarray(im.convert("RGB"), dtype=np.float64) / 255.0
    except FileNotFoundError:
        raise ScanError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ScanError(f"{path}: is a folder, not an image") from None
    except UnidentifiedImageError:
        a = _tiff_rgb(path)  # 16-bit RGB TIFF: Pillow cannot open it, tifffile can
        if a is None:
            raise ScanError(f"{path}: not an image (or a format Pillow cannot read)") from None
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError) as e:
        if isinstance(e, ScanError):
            raise
        raise ScanError(f"{path}: unreadable image: {e}") from None
    if a.ndim != 3 or min(a.shape[:2]) < MIN_SCAN_SIDE_PX:
        raise ScanError(f"{path}: image is {a.shape[1]} x {a.shape[0]} px, too small "
                        f"(at least {MIN_SCAN_SIDE_PX} px a side)")
    if not np.isfinite(a).all():
        raise ScanError(f"{path}: image holds non-finite values")
    return np.clip(a, 0.0, 1.0).astype(np.float32)


def _single_channel(path: Path, fmt: str | None) -> np.ndarray:
    """A demosaiced raw TIFF, or ScanError: one channel cannot calibrate colour."""
    from .raw import read_cfa_tiff

    if fmt == "TIFF":
        rgb = read_cfa_tiff(path)
        if rgb is not None:
            return rgb.astype(np.float64)
    raise ScanError(f"{path}: one channel only: a greyscale image, or raw sensor (Bayer) data "
                    "without a colour filter pattern tag; the calibration needs colour: scan in "
                    "RGB colour, or convert the raw file to RGB first")


def _tiff_rgb(path: Path) -> np.ndarray | None:
    """(H, W, 3) in [0, 1] from an RGB(A) TIFF Pillow cannot open, or None."""
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            data = tif.pages[0].asarray()
    except Exception:  # not a TIFF tifffile reads either: the caller says "not an image"
        return None
    if data.ndim == 2 or (data.ndim == 3 and data.shape[2] == 1):
        return _single_channel(path, "TIFF")
    if data.ndim != 3 or data.shape[2] < 3 or data.dtype.kind not in "uf":
        return None
    scale = float(np.iinfo(data.dtype).max) if data.dtype.kind == "u" else 1.0
    return data[..., :3].astype(np.float64) / scale


def _chart_corners_px(located, layout) -> np.ndarray:
    w, h = layout["size_mm"]
    pts = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], np.float64)
    q = pts @ np.asarray(located.homography, np.float64).T
    return q[:, :2] / q[:, 2:3]


def _poly_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def edge_blur_px(scan: np.ndarray, located, layout, n_rays: int = 48) -> float:
    """Estimated Gaussian blur (sigma, px) of the fiducial edges: median over rays of the
    10-90% rise distance / 2.563 (the value for a Gaussian-blurred step)."""
    from scipy import ndimage

    from fab.colour import srgb_to_linear

    from .detect import local_scale_px_per_mm

    grey = srgb_to_linear(scan).mean(axis=2)
    Hm = np.asarray(located.homography, np.float64)
    widths = []
    for f, c in zip(layout["fiducials"], np.asarray(located.fiducials_px, np.float64)):
        R = f["radius_mm"] * local_scale_px_per_mm(Hm, f["centre_mm"])
        if R < 3:
            continue
        t = np.linspace(0.35 * R, 1.45 * R, max(24, int(4 * 1.1 * R)))
        ang = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
        cols = c[0] + np.cos(ang)[:, None] * t[None, :]
        rows = c[1] + np.sin(ang)[:, None] * t[None, :]
        prof = ndimage.map_coordinates(grey, [rows, cols], order=1, mode="nearest")
        dt = t[1] - t[0]
        for p in prof:
            lo, hi = np.median(p[: len(p) // 5]), np.median(p[-len(p) // 6:])
            if hi - lo < 0.02:
                continue
            u = (p - lo) / (hi - lo)
            i10 = np.argmax(u > 0.1)
            i90 = np.argmax(u > 0.9)
            if i90 > i10 > 0:
                widths.append((i90 - i10) * dt)
    if not widths:
        return float("nan")
    return float(np.median(widths)) / 2.563


def check_scan(scan, located, layout) -> list[str]:
    """Problems that make a scan unreliable, as human messages; ``[]`` when it is usable.

    - coverage: the chart is partly outside the frame, or covers less than 20% of it;
    - exposure: patch channels that should be neither black nor white (nominal sRGB channel in
      (0.1, 0.9)) read as clipped (>= 254.5/255 or <= 0.5/255) in more than 5% of the cases;
    - focus: the fiducial edges are blurred so much (3 sigma) that blur reaches into the sampled
      boxes (more than 30% of a patch side), or cannot be measured.
    """
    from scipy import ndimage

    from .detect import local_scale_px_per_mm

    scan = np.asarray(scan, np.float32)
    H, W = scan.shape[:2]
    problems: list[str] = []
    corners = _chart_corners_px(located, layout)
    outside = (corners[:, 0] < -0.5) | (corners[:, 0] > W - 0.5) | (corners[:, 1] < -0.5) | \
        (corners[:, 1] > H - 0.5)
    frac = _poly_area(corners) / float(H * W)
    if outside.any():
        problems.append(f"coverage: the chart is partly outside the frame ({int(outside.sum())} of "
                        "4 corners); rescan with the whole chart visible")
    if frac < 0.20:
        problems.append(f"coverage: the chart fills only {100 * frac:.0f}% of the frame (want at "
                        "least 20%); scan closer or crop")

    # exposure: sample the centre of every patch (in sRGB, un-converted) and look for clipping
    Hm = np.asarray(located.homography, np.float64)
    n_hi = n_lo = n_hi_cases = n_lo_cases = 0
    g = np.linspace(0.35, 0.65, 5)
    for p in layout["patches"]:
        x0, y0, x1, y1 = p["rect_mm"]
        xs, ys = np.meshgrid(x0 + g * (x1 - x0), y0 + g * (y1 - y0))
        q = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)], 1) @ Hm.T
        cols, rows = q[:, 0] / q[:, 2], q[:, 1] / q[:, 2]
        if not ((cols >= 0) & (cols <= W - 1) & (rows >= 0) & (rows <= H - 1)).all():
            continue
        for ch, nominal in enumerate(p["srgb"]):
            if not 0.1 < nominal < 0.9:
                continue
            v = np.median(ndimage.map_coordinates(scan[..., ch], [rows, cols], order=1))
            n_hi_cases += 1
            n_lo_cases += 1
            n_hi += v >= CLIP_HI
            n_lo += v <= CLIP_LO
    if n_hi_cases and n_hi / n_hi_cases > 0.05:
        problems.append(f"exposure: over-exposed, {n_hi} of {n_hi_cases} mid-tone patch channels "
                        "are clipped to white; lower the exposure")
    if n_lo_cases and n_lo / n_lo_cases > 0.05:
        problems.append(f"exposure: under-exposed, {n_lo} of {n_lo_cases} mid-tone patch channels "
                        "are clipped to black; raise the exposure")

    # focus
    sigma = edge_blur_px(scan, located, layout)
    p0 = layout["patches"][0]["rect_mm"]
    cx, cy = (p0[0] + p0[2]) / 2, (p0[1] + p0[3]) / 2
    side_px = (p0[2] - p0[0]) * local_scale_px_per_mm(Hm, (cx, cy))
    if not np.isfinite(sigma):
        problems.append("focus: the fiducial edges cannot be measured (too small or no contrast)")
    elif 3 * sigma > 0.3 * side_px:
        problems.append(f"focus: out of focus, edge blur {sigma:.1f} px (sigma) against patches of "
                        f"{side_px:.0f} px; refocus or scan at a higher resolution")
    return problems
