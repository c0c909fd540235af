"""Diagnostic images of a calibration: the fit plot (the paper's Figure 10) and scan overlays.

Drawn with PIL only (no matplotlib). :func:`plot_fit` draws one panel per channel: every
patch's measured linear value (dots; held-out patches as rings) against the number of tiles and
the depth in mm, the model's curves for K = 0 and K = 1 (the visible range, bold) and, thin, the
curve of each fitted patch's K; the y axis is labelled, and a key under the panels says what each
mark is.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["plot_fit", "write_overlay", "render_fit", "png_bytes", "Y_LABEL"]

_CH = ((200, 40, 40), (30, 150, 50), (40, 70, 210))


Y_LABEL = "apparent linear value (printed white = 1)"


def _vertical_text(img, xy, text: str, fill=(0, 0, 0)) -> None:
    """Paste ``text`` rotated 90 degrees (reading upwards) with its top-left corner at ``xy``."""
    from PIL import Image, ImageDraw

    probe = ImageDraw.Draw(img)
    x0, y0, x1, y1 = probe.textbbox((0, 0), text)
    tile = Image.new("RGB", (x1 + 2, y1 + 2), "white")
    ImageDraw.Draw(tile).text((1, 1), text, fill=fill)
    rot = tile.rotate(90, expand=True)
    img.paste(rot, (int(xy[0]), int(xy[1])))


def _legend(dr, x: int, y: int, col) -> None:
    """The key: what dots, rings and lines mean."""
    items = [("dot", "patch in the fit (measured)"), ("ring", "held-out patch (measured; "
             "predicted from its depth-0 value)"), ("bold", "model, K = 0 and K = 1 (visible range)"),
             ("thin", "model for a fitted patch's K")]
    for kind, text in items:
        if kind == "dot":
            dr.ellipse([x + 8, y + 3, x + 14, y + 9], fill=col)
        elif kind == "ring":
            dr.ellipse([x + 7, y + 2, x + 15, y + 10], outline=(0, 0, 0), width=2)
        elif kind == "bold":
            dr.line([x, y + 6, x + 22, y + 6], fill=col, width=3)
        else:
            dr.line([x, y + 6, x + 22, y + 6], fill=tuple(int(v + (255 - v) * 0.75) for v in col), width=1)
        dr.text((x + 28, y), text, fill=(0, 0, 0))
        x += 28 + int(dr.textlength(text)) + 28


def render_fit(fit, measurements: dict[float, np.ndarray], *, layer_spacing_mm: float | None = None,
               size: tuple[int, int] = (1200, 470)):
    """The fit plot as a PIL image (see :func:`plot_fit`).

    Per channel: the y axis is the apparent linear value (printed white = 1); the x axis is the
    depth, labelled in tiles over the chart and in mm when ``layer_spacing_mm`` is given (else
    in mm only); a key under the panels says what dots, rings and lines are.
    """
    from PIL import Image, ImageDraw

    W, H = size
    img = Image.new("RGB", (W, H), "white")
    dr = ImageDraw.Draw(img)
    depths = sorted(float(d) for d in measurements)
    dmax = max(depths) or 1.0
    pw = W // 3
    ml, mr, mt, mb = 64, 14, 26, 86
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
        _vertical_text(img, (c * pw + 4, y0 + 20), Y_LABEL)
        for d in depths:
            dr.line([X(d), y1, X(d), y1 + 4], fill=(0, 0, 0))
            if layer_spacing_mm:
                dr.text((X(d) - 6, y1 + 6), f"{d / layer_spacing_mm:.0f}", fill=(0, 0, 0))
            dr.text((X(d) - 8, y1 + 20), f"{d:.1f}", fill=(90, 90, 90))
        dr.text((x0 + 4, y1 + 34), "tiles over the chart (top), depth in mm (below)"
                if layer_spacing_mm else "depth, mm", fill=(0, 0, 0))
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
                    dr.ellipse([px - 4, py - 4, px + 4, py + 4], outline=(0, 0, 0), width=2)
                else:
                    dr.ellipse([px - 3, py - 3, px + 3, py + 3], fill=col)
        dr.text((x0 + 4, 6), f"{'RGB'[c]}: A {fit.A[c]:.3f}  sigma {fit.sigma_per_mm[c]:.4f}/mm  "
                             f"beta {fit.beta_per_mm[c]:.4f}/mm", fill=(0, 0, 0))
    _legend(dr, ml, H - 26, (90, 90, 90))
    return img


def png_bytes(image) -> bytes:
    """A PIL image, or an (H, W, 3) uint8 array, encoded as PNG."""
    import io

    from PIL import Image

    if not hasattr(image, "save"):
        image = Image.fromarray(np.asarray(image, np.uint8)[..., :3])
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    return buf.getvalue()


def plot_fit(fit, measurements: dict[float, np.ndarray], path: str | os.PathLike, *,
             layer_spacing_mm: float | None = None) -> Path:
    """Write the fit plot as a PNG (atomically) and return its path.

    ``layer_spacing_mm`` labels the x axis in tiles (depth / spacing) instead of mm.
    """
    from fab.exchange.atomic import atomic_write_bytes

    atomic_write_bytes(path, png_bytes(render_fit(fit, measurements, layer_spacing_mm=layer_spacing_mm)))
    return Path(path)


def write_overlay(path: str | os.PathLike, overlay_image: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 overlay (from ``calibration.sample.overlay``) as a PNG."""
    from fab.exchange.atomic import atomic_write_bytes

    a = np.asarray(overlay_image)
    if a.dtype != np.uint8:
        a = np.clip(np.rint(a * (255 if a.max() <= 1.0 else 1)), 0, 255).astype(np.uint8)
    atomic_write_bytes(path, png_bytes(a))
    return Path(path)
