"""Diagnostic images of a calibration: the fit plot (the paper's Figure 10) and scan overlays.

Drawn with PIL only (no matplotlib). :func:`plot_fit` draws one panel per channel: every
patch's measured linear value (dots; held-out patches hollow) against the number of tiles /
depth, the model's curves for K = 0 and K = 1 (the visible range, bold) and, thin, the curve of
each fitted patch's K.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["plot_fit", "write_overlay", "render_fit"]

_CH = ((200, 40, 40), (30, 150, 50), (40, 70, 210))


def render_fit(fit, measurements: dict[float, np.ndarray], *, layer_spacing_mm: float | None = None,
               size: tuple[int, int] = (1200, 420)):
    """The fit plot as a PIL image (see :func:`plot_fit`)."""
    from PIL import Image, ImageDraw

    W, H = size
    img = Image.new("RGB", (W, H), "white")
    dr = ImageDraw.Draw(img)
    depths = sorted(float(d) for d in measurements)
    dmax = max(depths) or 1.0
    pw = W // 3
    ml, mr, mt, mb = 48, 14, 26, 40
    for c in range(3):
        x0, x1, y0, y1 = c * pw + ml, (c + 1) * pw - mr, mt, H - mb

        def X(d):
            return x0 + (x1 - x0) * d / dmax

        def Y(v):
            return y1 - (y1 - y0) * float(np.clip(v, -0.05, 1.1)) / 1.1

        dr.rectangle([x0, y0, x1, y1], outline=(0, 0, 0))
        for v in (0.0, 0.25, 0.5, 0.75, 1.0):
            dr.line([x0, Y(v), x1, Y(v)], fill=(225, 225, 225))
            dr.text((x0 - 34, Y(v) - 6), f"{v:.2f}", fill=(0, 0, 0))
        for d in depths:
            dr.line([X(d), y1, X(d), y1 + 4], fill=(0, 0, 0))
            label = f"{d / layer_spacing_mm:.0f}" if layer_spacing_mm else f"{d:.1f}"
            dr.text((X(d) - 6, y1 + 6), label, fill=(0, 0, 0))
        dr.text((x0 + 4, y1 + 22), "tiles over the chart" if layer_spacing_mm else "depth, mm",
                fill=(0, 0, 0))
        col = _CH[c]
        light = tuple(int(v + (255 - v) * 0.75) for v in col)
        t = np.linspace(0, dmax, 80)
        for k in fit.K[~fit.holdout][:: max(1, int((~fit.holdout).sum()) // 30), c]:
            pred = k * np.exp(-fit.sigma_per_mm[c] * t) + fit.A[c] * (1 - np.exp(-fit.beta_per_mm[c] * t))
            dr.line([(X(a), Y(b)) for a, b in zip(t, pred)], fill=light, width=1)
        for kk in (0.0, 1.0):
            pred = kk * np.exp(-fit.sigma_per_mm[c] * t) + fit.A[c] * (1 - np.exp(-fit.beta_per_mm[c] * t))
            dr.line([(X(a), Y(b)) for a, b in zip(t, pred)], fill=col, width=3)
        for d in depths:
            m = np.asarray(measurements[d] if d in measurements else
                           next(v for k, v in measurements.items() if float(k) == d))[:, c]
            for i, v in enumerate(m):
                px, py = X(d), Y(v)
                if fit.holdout[i]:
                    dr.ellipse([px - 3, py - 3, px + 3, py + 3], outline=(0, 0, 0))
                else:
                    dr.ellipse([px - 2, py - 2, px + 2, py + 2], fill=col)
        dr.text((x0 + 4, 6), f"{'RGB'[c]}: A {fit.A[c]:.3f}  sigma {fit.sigma_per_mm[c]:.4f}/mm  "
                             f"beta {fit.beta_per_mm[c]:.4f}/mm", fill=(0, 0, 0))
    return img


def plot_fit(fit, measurements: dict[float, np.ndarray], path: str | os.PathLike, *,
             layer_spacing_mm: float | None = None) -> Path:
    """Write the fit plot as a PNG (atomically) and return its path.

    ``layer_spacing_mm`` labels the x axis in tiles (depth / spacing) instead of mm.
    """
    import io

    from fab.exchange.atomic import atomic_write_bytes

    buf = io.BytesIO()
    render_fit(fit, measurements, layer_spacing_mm=layer_spacing_mm).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)


def write_overlay(path: str | os.PathLike, overlay_image: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 overlay (from ``calibration.sample.overlay``) as a PNG."""
    import io

    from PIL import Image

    from fab.exchange.atomic import atomic_write_bytes

    a = np.asarray(overlay_image)
    if a.dtype != np.uint8:
        a = np.clip(np.rint(a * (255 if a.max() <= 1.0 else 1)), 0, 255).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(a[..., :3]).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)
