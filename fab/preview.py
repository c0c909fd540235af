"""Preview images of a stack: renders on a background, defect overlays and the contact sheet.

Pure drawing: arrays in, image arrays out (PIL is used only to draw caption text in memory). The
command that reads a stack folder and writes the files is :mod:`commands.preview`.

Public objects
--------------
checkerboard
    A mid-grey checkerboard, so that see-through parts of a render show.
over_background, mesh_on_background
    A stack composite or a mesh render flattened onto a background.
defect_overlay
    Cracks in red and ghosts in blue over a dimmed stack render.
reduce_image
    Integer-factor downscaling (mean for images, max for masks).
caption_lines
    The text under each column of the contact sheet.
contact_sheet, sheet_size
    The grid: one column per view, one row per kind of image, captions below, and optionally
    header lines above (what the images assume).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = [
    "checkerboard", "over_background", "mesh_on_background", "defect_overlay", "reduce_image",
    "caption_lines", "contact_sheet", "sheet_size", "thumb_factor",
    "PAD", "LABEL_W", "MIN_COL_W", "LINE_H", "CAPTION_LINES", "CRACK_RGB", "GHOST_RGB",
]

#: Sheet layout, pixels: gap between cells, width of the row-label column, narrowest column,
#: height of one caption line and the number of caption lines under each column.
PAD = 6
LABEL_W = 96
MIN_COL_W = 150
LINE_H = 14
CAPTION_LINES = 4
#: Overlay colours (sRGB in [0, 1]).
CRACK_RGB = (1.0, 0.0, 0.0)
GHOST_RGB = (0.1, 0.35, 1.0)


def checkerboard(height: int, width: int, square: int = 8,
                 levels: tuple[float, float] = (0.42, 0.58)) -> np.ndarray:
    """(H, W, 3) float32 mid-grey checkerboard with squares of ``square`` pixels (sRGB)."""
    rows = (np.arange(height) // square)[:, None]
    cols = (np.arange(width) // square)[None, :]
    grey = np.where((rows + cols) % 2 == 0, levels[0], levels[1]).astype(np.float32)
    return np.repeat(grey[..., None], 3, axis=2)


def over_background(rgba: np.ndarray, background: np.ndarray | None = None) -> np.ndarray:
    """Flatten a composite onto a background with the over operator.

    Parameters
    ----------
    rgba : (H, W, 4) float in [0, 1]
        Straight (not premultiplied) sRGB colour and alpha, as ``composite_stack`` returns.
    background : (H, W, 3) float or None
        Defaults to :func:`checkerboard`.

    Returns
    -------
    (H, W, 3) float32
    """
    rgba = np.asarray(rgba, dtype=np.float32)
    if background is None:
        background = checkerboard(*rgba.shape[:2])
    a = rgba[..., 3:4]
    return (rgba[..., :3] * a + background * (1.0 - a)).astype(np.float32)


def mesh_on_background(rgb: np.ndarray, covered: np.ndarray,
                       background: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) float32: a mesh render where ``covered``, the background elsewhere."""
    rgb = np.asarray(rgb, dtype=np.float32)
    if background is None:
        background = checkerboard(*rgb.shape[:2])
    return np.where(np.asarray(covered, dtype=bool)[..., None], rgb, background).astype(np.float32)


def defect_overlay(stack_rgba: np.ndarray, cracks: np.ndarray, ghosts: np.ndarray,
                   dim: float = 0.35) -> np.ndarray:
    """Cracks (red) and ghosts (blue) painted over a dimmed stack render.

    Parameters
    ----------
    stack_rgba : (H, W, 4) float
        Stack composite of the view.
    cracks, ghosts : (H, W) bool
    dim : float
        Brightness the stack render is scaled to, so the marks stand out.

    Returns
    -------
    (H, W, 3) float32
    """
    out = over_background(stack_rgba) * np.float32(dim)
    out[np.asarray(cracks, dtype=bool)] = CRACK_RGB
    out[np.asarray(ghosts, dtype=bool)] = GHOST_RGB
    return out


def thumb_factor(height: int, width: int, thumb_max: int) -> int:
    """Integer downscaling factor that brings the larger side to at most ``thumb_max``."""
    return max(1, math.ceil(max(height, width) / max(1, thumb_max)))


def reduce_image(image: np.ndarray, factor: int, how: str = "mean") -> np.ndarray:
    """Downscale by an integer factor over ``factor`` x ``factor`` blocks.

    Parameters
    ----------
    image : (H, W) or (H, W, C) array
    factor : int
        Block size; the output is ``(ceil(H / factor), ceil(W / factor), ...)``. Partial blocks at
        the right and bottom edges are padded by repeating the edge.
    how : {"mean", "max"}
        Mean for images, max for masks (so a one-pixel crack survives the reduction).

    Returns
    -------
    array of the input's dtype ("max") or float32 ("mean")
    """
    if factor <= 1:
        return np.asarray(image)
    image = np.asarray(image)
    h, w = image.shape[:2]
    hh, ww = math.ceil(h / factor), math.ceil(w / factor)
    pad = [(0, hh * factor - h), (0, ww * factor - w)] + [(0, 0)] * (image.ndim - 2)
    blocks = np.pad(image, pad, mode="edge").reshape(hh, factor, ww, factor, *image.shape[2:])
    if how == "max":
        return blocks.max(axis=(1, 3))
    return blocks.mean(axis=(1, 3), dtype=np.float64).astype(np.float32)


def _fmt_pct(value) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{100.0 * value:.2f}%"


def caption_lines(theta_deg: float, phi_deg: float, score=None) -> list[str]:
    """Up to :data:`CAPTION_LINES` lines describing a view and, when scored, its figures.

    ``score`` is a :class:`fab.evaluate.ViewScore` (or anything with its attributes) or None.
    """
    lines = [f"theta {theta_deg:g}  phi {phi_deg:g}"]
    if score is None:
        return lines + ["no mesh: stack only"]
    de = score.delta_e_mean
    lines += [f"cracks {_fmt_pct(score.crack_fraction)} (raw {_fmt_pct(score.raw_crack_fraction)})",
              f"ghosts {_fmt_pct(score.ghost_fraction)}  band {score.band_px}px",
              "mean dE00 " + ("n/a" if not np.isfinite(de) else f"{de:.2f}")]
    return lines[:CAPTION_LINES]


def sheet_size(height: int, width: int, n_views: int, n_rows: int,
               thumb_max: int = 256, header_lines: int = 0) -> tuple[int, int]:
    """(sheet height, sheet width) in pixels of :func:`contact_sheet` for (H, W) images.

    Thumbnails are ``(ceil(H / f), ceil(W / f))`` with ``f = thumb_factor(H, W, thumb_max)``;
    columns are ``max(thumb width, MIN_COL_W)`` wide; the sheet is
    ``PAD + n_rows (th + PAD) + CAPTION_LINES LINE_H + PAD`` high, plus
    ``header_lines LINE_H + PAD`` with a header, and ``LABEL_W + n_views (column + PAD) + PAD``
    wide.
    """
    f = thumb_factor(height, width, thumb_max)
    th, tw = math.ceil(height / f), math.ceil(width / f)
    col_w = max(tw, MIN_COL_W)
    top = header_lines * LINE_H + PAD if header_lines > 0 else 0
    return (top + PAD + n_rows * (th + PAD) + CAPTION_LINES * LINE_H + PAD,
            LABEL_W + n_views * (col_w + PAD) + PAD)


def _wrap(text: str, fits) -> list[str]:
    """``text`` broken at spaces into lines for which ``fits(line)`` holds (a word longer than
    a line gets a line of its own)."""
    lines: list[str] = []
    for word in text.split(" "):
        if lines and fits(lines[-1] + " " + word):
            lines[-1] += " " + word
        else:
            lines.append(word)
    return lines or [""]


def _to_uint8(image: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(image, dtype=np.float32) * 255.0), 0, 255).astype(np.uint8)


def contact_sheet(cells: Sequence[Sequence[np.ndarray]], row_labels: Sequence[str],
                  captions: Sequence[Sequence[str]], thumb_max: int = 256,
                  masks: Sequence[Sequence[np.ndarray | None]] | None = None,
                  header: Sequence[str] | None = None) -> np.ndarray:
    """Lay out per-view images in a grid with row labels and captions.

    Parameters
    ----------
    cells : sequence (views) of sequence (rows) of (H, W, 3) float in [0, 1]
        ``cells[j][i]`` is row i of view j; every image has the same (H, W).
    row_labels : sequence of str
        One per row, drawn in the left margin.
    captions : sequence (views) of sequence of str
        Lines drawn under each column (at most :data:`CAPTION_LINES`).
    thumb_max : int
        Larger side of a thumbnail, pixels (images are reduced by an integer factor).
    masks : optional sequence (views) of sequence (rows) of (H, W, 3) float or None
        Where given, a cell is reduced as ``max(mean(cell), max(mask))`` so thin marks survive.
    header : optional sequence of str
        Lines drawn across the top of the sheet (each wrapped at spaces to the sheet's width);
        None or empty: no header, the sheet as :func:`sheet_size` gives it without one.

    Returns
    -------
    (sheet height, sheet width, 3) uint8
        See :func:`sheet_size` (``header_lines``: the wrapped header's lines).
    """
    from PIL import Image, ImageDraw, ImageFont

    n_views = len(cells)
    n_rows = len(row_labels)
    h, w = np.asarray(cells[0][0]).shape[:2]
    font = ImageFont.load_default()
    sheet_w = sheet_size(h, w, n_views, n_rows, thumb_max)[1]
    top_lines: list[str] = []
    if header:
        measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
        for line in header:
            top_lines += _wrap(str(line), lambda t: measure.textlength(t, font=font) <= sheet_w - 2 * PAD)
    sheet_h, sheet_w = sheet_size(h, w, n_views, n_rows, thumb_max, len(top_lines))
    top = len(top_lines) * LINE_H + PAD if top_lines else 0
    f = thumb_factor(h, w, thumb_max)
    th, tw = math.ceil(h / f), math.ceil(w / f)
    col_w = max(tw, MIN_COL_W)
    sheet = np.full((sheet_h, sheet_w, 3), 255, dtype=np.uint8)
    for j, column in enumerate(cells):
        x0 = LABEL_W + j * (col_w + PAD) + (col_w - tw) // 2
        for i, cell in enumerate(column[:n_rows]):
            thumb = reduce_image(cell, f, "mean")
            if masks is not None and masks[j][i] is not None:
                thumb = np.maximum(thumb, reduce_image(masks[j][i], f, "max"))
            y0 = top + PAD + i * (th + PAD)
            sheet[y0:y0 + th, x0:x0 + tw] = _to_uint8(thumb)
    canvas = Image.fromarray(sheet)
    draw = ImageDraw.Draw(canvas)
    for n, line in enumerate(top_lines):
        draw.text((PAD, PAD + n * LINE_H), line, fill=(0, 0, 0), font=font)
    for i, label in enumerate(row_labels):
        y0 = top + PAD + i * (th + PAD)
        draw.text((PAD, y0 + th // 2 - LINE_H // 2), label, fill=(0, 0, 0), font=font)
    y_cap = top + PAD + n_rows * (th + PAD)
    for j, lines in enumerate(captions):
        x0 = LABEL_W + j * (col_w + PAD)
        for n, line in enumerate(list(lines)[:CAPTION_LINES]):
            draw.text((x0, y_cap + n * LINE_H), line, fill=(0, 0, 0), font=font)
    return np.asarray(canvas)
