"""Dry run of a print: what the printed sheets would give once stacked, as pictures.

:func:`printed_layer_rgba` brings one decoded sheet (what the simulated printer read) back onto
the stack's pixel grid: the reflected colour of :func:`drivers.alps.film.render_reflected`,
area-averaged in linear light, and the white underbase's coverage as alpha.
:func:`write_dry_run_pictures` writes each printed tile, the stack assembled from them (seen
straight on and from inside the viewing cone, with :func:`fab.evaluate.composite_stack`) and one
contact sheet drawn with :mod:`fab.preview`'s helpers.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from drivers.alps.film import WHITE_INKS, render_reflected
from fab.area_resample import area_resize
from fab.colour import linear_to_srgb, srgb_to_linear, to_uint8
from fab.evaluate import composite_stack
from fab.exchange.atomic import atomic_write_bytes
from fab.preview import PAD, checkerboard, contact_sheet, over_background

__all__ = ["printed_layer_rgba", "render_reflected_measured", "resample_printed", "resample_premultiplied", "write_dry_run_pictures",
           "default_dry_run_views", "THUMB_MAX", "TILE_THUMB_MAX"]

#: Larger side of an assembled view's thumbnail on the sheet, and of a tile's, pixels.
THUMB_MAX = 256
TILE_THUMB_MAX = 128
#: Rows of printed dots turned into linear, premultiplied colour at once.
_BAND_ROWS = 512


def printed_layer_rgba(decoded, tile_box_dots: tuple[int, int, int, int],
                       shape: tuple[int, int], ink_model=None) -> np.ndarray:
    """What one printed sheet contributes to the stack, on the stack's pixel grid.

    Parameters
    ----------
    decoded : DecodedJob
        The sheet as the printer decoded it (:func:`drivers.alps.decoder.decode_job`).
    tile_box_dots : (row0, col0, rows, cols)
        Where the tile lies on the sheet, dots (a plan's ``tile_box_dots``); it covers exactly
        the stack's ``shape`` pixels, so the dots-per-pixel factors ``rows / H`` and
        ``cols / W`` need not be integers.
    shape : (H, W)
        The stack's layer size, pixels.
    ink_model : fab.ink_model.InkModel, optional
        The printer's measured inks: the colour is theirs (:func:`render_reflected_measured`)
        instead of the nominal ribbons'.

    Returns
    -------
    (H, W, 4) float32 in [0, 1]
        A: fraction of each pixel's area covered by any white underbase pass (``white`` or
        ``based-white``); on a sheet without white, by any ink. RGB: sRGB of the mean linear
        colour of ``render_reflected(decoded, box=tile_box_dots)`` (or of the measured inks) over the covered part of the
        pixel (area-weighted, i.e. un-premultiplied); 0 where A is 0.
    """
    r0, c0, rows, cols = (int(v) for v in tile_box_dots)
    h, w = (int(v) for v in shape)
    if min(rows, cols, h, w) <= 0 or r0 < 0 or c0 < 0:
        raise ValueError(f"bad tile box {tile_box_dots} or shape {shape}")
    if r0 + rows > decoded.page_length_dots or c0 + cols > decoded.page_width_dots:
        raise ValueError(f"tile box {tile_box_dots} exceeds the page "
                         f"({decoded.page_length_dots} x {decoded.page_width_dots} dots)")
    passes = [p for p in decoded.passes if p.ink in WHITE_INKS] or list(decoded.passes)
    mask = np.zeros((rows, cols), bool)
    for p in passes:
        mask |= p.rows(r0, r0 + rows)[:, c0:c0 + cols]
    box = (r0, c0, rows, cols)
    rgb = render_reflected(decoded, box=box) if ink_model is None else render_reflected_measured(decoded, ink_model, box)
    return resample_printed(rgb, mask, shape)


#: Side of the square of dots over which the measured-ink picture takes each ink's coverage.
INK_WINDOW_DOTS = 4


def render_reflected_measured(decoded, ink_model, box: tuple[int, int, int, int]) -> np.ndarray:
    """The print seen from the viewer's side under measured inks, dot by dot.

    A halftone model (:class:`fab.ink_model.InkModel`) gives the colour of an area of
    dots, not of one dot: each ink's coverage is taken over a :data:`INK_WINDOW_DOTS` square
    around every dot (a box filter of its plane), and the model gives that area's colour; the
    bare underbase is the model's white, clear film the nominal white card.

    Returns
    -------
    (rows, cols, 3) float32 sRGB in [0, 1]
    """
    from scipy.ndimage import uniform_filter

    from drivers.alps.film import WHITE_REFLECTANCE

    r0, c0, rows, cols = box
    planes = {p.ink: p for p in decoded.passes}
    cov = np.zeros((rows, cols, ink_model.n_inks), np.float32)
    for k, ink in enumerate(ink_model.inks):
        if ink in planes:
            dots = planes[ink].rows(r0, r0 + rows)[:, c0:c0 + cols].astype(np.float32)
            cov[..., k] = uniform_filter(dots, INK_WINDOW_DOTS, mode="nearest")
    white = np.zeros((rows, cols), bool)
    for p in decoded.passes:
        if p.ink in WHITE_INKS:
            white |= p.rows(r0, r0 + rows)[:, c0:c0 + cols]
    light = np.empty((rows, cols, 3), np.float32)
    for top in range(0, rows, 256):   # the model in strips (it works in float64)
        part = cov[top:top + 256]
        light[top:top + 256] = ink_model.reflectance(part)
    if not white.all():
        # off the underbase the ink lies on clear film over the nominal white card
        light[~white] *= np.float32(WHITE_REFLECTANCE) / ink_model.white().astype(np.float32)
    return np.asarray(linear_to_srgb(light), np.float32)


def resample_printed(rgb: np.ndarray, coverage: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A printed tile, at the printer's dots, as a layer on the stack's pixel grid.

    Parameters
    ----------
    rgb : (rows, cols, 3) float
        sRGB of the printed dots in [0, 1] (what the tile looks like where it is printed).
    coverage : (rows, cols) bool or float
        Opaque (white or ink) fraction of each dot.
    shape : (H, W)
        The stack's layer size; ``rows / H`` need not be an integer.

    Returns
    -------
    (H, W, 4) float32
        A: area-averaged coverage; RGB: sRGB of the coverage-weighted mean linear colour
        (un-premultiplied), 0 where A is 0.
    """
    h, w = (int(v) for v in shape)
    premul = np.empty(np.shape(rgb)[:2] + (4,), np.float32)
    for top in range(0, premul.shape[0], _BAND_ROWS):    # the temporaries of one band of dots
        band = slice(top, top + _BAND_ROWS)
        cover = np.clip(np.asarray(coverage[band], dtype=np.float32), 0.0, 1.0)
        premul[band, :, :3] = srgb_to_linear(np.asarray(rgb[band], dtype=np.float32))
        premul[band, :, :3] *= cover[..., None]
        premul[band, :, 3] = cover
    return resample_premultiplied(area_resize(premul, h, w))


def resample_premultiplied(premul: np.ndarray) -> np.ndarray:
    """(H, W, 4) float32 layer from area-averaged premultiplied linear colour and coverage
    (H, W, 4): sRGB of the un-premultiplied colour, 0 where the coverage is 0."""
    h, w = premul.shape[:2]
    alpha = np.clip(premul[..., 3], 0.0, 1.0)
    alpha[alpha < 1e-9] = 0.0
    out = np.zeros((h, w, 4), np.float32)
    hit = alpha > 0
    out[hit, :3] = linear_to_srgb(premul[hit, :3] / alpha[hit, None])
    out[..., 3] = alpha
    return out


def default_dry_run_views(theta_max_deg: float) -> list[tuple[float, float]]:
    """Straight on; ``min(30, theta_max)`` at phi 0, 90, 180, 270; ``min(40, theta_max)`` at
    phi 0, 180 (duplicates, e.g. when the cone is narrower than 30 degrees, dropped)."""
    t30, t40 = min(30.0, float(theta_max_deg)), min(40.0, float(theta_max_deg))
    views = [(0.0, 0.0)] + [(t30, p) for p in (0.0, 90.0, 180.0, 270.0)]
    views += [(t40, p) for p in (0.0, 180.0)]
    return list(dict.fromkeys((t, p if t else 0.0) for t, p in views))


def _png(image: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG")
    return buf.getvalue()


def _view_name(theta: float, phi: float) -> str:
    return f"assembled_t{theta:02g}_p{phi % 360:03g}.png"


def write_dry_run_pictures(folder: Path, layers_rgba: list[np.ndarray], z_mm, pitch_mm: float,
                           theta_max_deg: float, views: list[tuple[float, float]] | None = None,
                           tile_labels: list[str] | None = None, kind: str = "surface"
                           ) -> list[Path]:
    """Write the pictures of a dry run into ``folder``, each file atomically.

    Parameters
    ----------
    folder : Path
        Created if missing.
    layers_rgba : list of (H, W, 4) float in [0, 1] (or uint8)
        The printed layers, front to back (e.g. from :func:`printed_layer_rgba`).
    z_mm : (L,) float
        Depth of each layer plane, mm.
    pitch_mm : float
        Pixel pitch, mm.
    theta_max_deg : float
        Viewing-cone half angle inside the medium, degrees (shapes the default views).
    views : list of (theta_deg, phi_deg), optional
        Default :func:`default_dry_run_views`.
    tile_labels : list of str, optional
        One per layer, under its thumbnail (default ``"tile NN"``).
    kind : {"surface", "volume"}
        The stack's kind. Surface tiles are composited with *over* onto a checkerboard; volume
        tiles are colour filters, so the assembled views are the backlit product of their
        transmittances (:func:`fab.volume.render.backlit_view`) on a white light box and each
        tile is shown over white.

    Returns
    -------
    list of Path
        ``tile_NN.png`` (8-bit RGBA, per layer), ``assembled_tTT_pPPP.png`` (8-bit RGB, the
        composite over a mid-grey checkerboard, per view), then ``assembled_sheet.png``: the
        views with their captions on top, every tile's thumbnail (over the checkerboard) with its
        label below, the narrower part padded with white on the right.
    """
    folder = Path(folder)
    layers = [np.asarray(a, np.float32) / (255.0 if np.asarray(a).dtype == np.uint8 else 1.0)
              for a in layers_rgba]
    if not layers or any(a.shape != layers[0].shape or a.ndim != 3 or a.shape[2] != 4
                         for a in layers):
        raise ValueError("layers must be a non-empty list of equal (H, W, 4) images")
    if len(z_mm) != len(layers):
        raise ValueError(f"{len(layers)} layers but {len(z_mm)} depths")
    labels = list(tile_labels) if tile_labels is not None else [
        f"tile {k:02d}" for k in range(len(layers))]
    if len(labels) != len(layers):
        raise ValueError(f"{len(layers)} layers but {len(labels)} tile labels")
    views = [(float(t), float(p)) for t, p in (views or default_dry_run_views(theta_max_deg))]
    h, w = layers[0].shape[:2]
    written: list[Path] = []

    def save(name: str, image: np.ndarray) -> None:
        atomic_write_bytes(folder / name, _png(image))
        written.append(folder / name)

    for k, layer in enumerate(layers):
        save(f"tile_{k:02d}.png", to_uint8(layer))
    shown = []
    if kind == "volume":
        from fab.volume.render import backlit_view

        images = [to_uint8(layer) for layer in layers]
        background = np.ones((h, w, 3), np.float32)

        def view(theta: float, phi: float) -> np.ndarray:
            return linear_to_srgb(backlit_view(images, z_mm, pitch_mm, theta, phi))
    else:
        stack = np.stack(layers)
        background = checkerboard(h, w)

        def view(theta: float, phi: float) -> np.ndarray:
            return over_background(composite_stack(stack, z_mm, pitch_mm, theta, phi))
    for theta, phi in views:
        image = view(theta, phi)
        shown.append(image)
        save(_view_name(theta, phi), to_uint8(image))
    top = contact_sheet([[im] for im in shown], ["assembled"],
                        [[f"theta {t:g}  phi {p:g}"] for t, p in views], thumb_max=THUMB_MAX)
    bottom = contact_sheet([[over_background(a, background)] for a in layers], ["tiles"],
                           [[label] for label in labels], thumb_max=TILE_THUMB_MAX)
    sheet = np.full((top.shape[0] + bottom.shape[0] - PAD, max(top.shape[1], bottom.shape[1]), 3),
                    255, np.uint8)
    sheet[:top.shape[0], :top.shape[1]] = top
    sheet[top.shape[0] - PAD:, :bottom.shape[1]] = bottom
    save("assembled_sheet.png", sheet)
    return written
