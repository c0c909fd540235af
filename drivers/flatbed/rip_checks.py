"""What a RIP checks before it prints a tile's TIFF, and what it would print.

The simulated RIP (:class:`drivers.hotfolder.simulator.SimulatedRip`) is configured like the real
one, from the printer and tile profiles: :func:`make_validator` returns its validator. A print file
passes when it reads as a TIFF (:func:`drivers.flatbed.tiff.read_print_tiff`: a truncated file
fails here), has the profile's colour model and bits, a resolution within 0.5 % of the printer's,
the tile's physical size within 0.1 mm (and the ticket's, when there is one), and exactly the
spot channel the RIP maps to white. The preview is the tile as printed, seen from the front on a
light table (white ink opaque, colour over it), at most 1024 px on the long side.

:func:`printed_layer_from_tiff` turns a print file back into a stack layer (the dry-run pictures).

Public objects: :func:`inspect_print_file`, :func:`make_validator`, :func:`preview_image`,
:func:`printed_layer_from_tiff`.
"""

from __future__ import annotations

from pathlib import Path
from dataclasses import replace
from typing import Any

import numpy as np

from .tiff import PrintTiff, PrintTiffReader, read_print_tiff

__all__ = ["inspect_print_file", "inspect_and_preview", "make_validator", "preview_image", "printed_layer_from_tiff",
           "PREVIEW_MAX", "DPI_TOLERANCE", "SIZE_TOLERANCE_MM"]

PREVIEW_MAX = 1024
DPI_TOLERANCE = 0.005
SIZE_TOLERANCE_MM = 0.1


def _print_rgb(tif: PrintTiff) -> np.ndarray:
    """(H, W, 3) sRGB the colour inks make on white, RGB or CMYK (naive complement for CMYK)."""
    if tif.colour_model == "rgb":
        return tif.colour
    c, m, y, k = (tif.colour[..., i] for i in range(4))
    return np.stack([(1 - c) * (1 - k), (1 - m) * (1 - k), (1 - y) * (1 - k)], axis=-1)


def _opaque(tif: PrintTiff, white_name: str | None) -> np.ndarray:
    """Opaque fraction per dot: the white ink, else how much colour ink there is."""
    if white_name and white_name in tif.spots:
        return tif.spots[white_name]
    return np.clip(1.0 - _print_rgb(tif).min(axis=2), 0.0, 1.0)


def preview_image(tif: PrintTiff, white_name: str | None, *, mirrored: bool = False,
                  max_side: int = PREVIEW_MAX) -> np.ndarray:
    """(h, w, 4) uint8 RGBA of the printed tile seen from the front (un-mirrored), downsampled."""
    rgb, alpha = _print_rgb(tif), _opaque(tif, white_name)
    step = max(1, int(np.ceil(max(rgb.shape[:2]) / max_side)))
    rgba = np.concatenate([rgb, alpha[..., None]], axis=2)[::step, ::step]
    if mirrored:
        rgba = rgba[:, ::-1]
    return np.rint(np.clip(rgba, 0, 1) * 255).astype(np.uint8)


def inspect_print_file(path_or_bytes, printer: Any, tile: Any, ticket: Any = None
                       ) -> tuple[list[str], PrintTiff | None]:
    """The problems a RIP configured for ``printer`` and ``tile`` finds in one print file.

    Returns
    -------
    (problems, tif)
        ``problems`` empty when printable; ``tif`` None when the file could not be read.
    """
    try:
        tif = read_print_tiff(path_or_bytes, inverted=printer.white_inverted)
    except ValueError as exc:
        return [f"truncated or unreadable: {exc}"], None
    return _problems(tif, printer, tile, ticket), tif


def inspect_and_preview(path_or_bytes, printer: Any, tile: Any, ticket: Any = None,
                        max_side: int = PREVIEW_MAX) -> tuple[list[str], np.ndarray | None]:
    """:func:`inspect_print_file` and :func:`preview_image` of its file, read strip by strip
    (a large tile's file is never whole in memory): (problems, preview or None)."""
    white = None if printer.white_mode == "none" else printer.white_channel_name
    try:
        with PrintTiffReader(path_or_bytes, inverted=printer.white_inverted) as reader:
            step = max(1, int(np.ceil(max(reader.shape) / max_side)))
            rows = []
            for r0, band in reader.bands():
                take = np.arange((-r0) % step, band.shape[0], step)
                if take.size:
                    part = replace(band, colour=band.colour[take][:, ::step],
                                   spots={k: v[take][:, ::step] for k, v in band.spots.items()})
                    rows.append(np.concatenate([_print_rgb(part), _opaque(part, white)[..., None]], axis=2))
    except ValueError as exc:
        return [f"truncated or unreadable: {exc}"], None
    rgba = np.concatenate(rows)
    if printer.mirror:
        rgba = rgba[:, ::-1]
    return _problems(reader.header, printer, tile, ticket), np.rint(np.clip(rgba, 0, 1) * 255).astype(np.uint8)


def _problems(tif: PrintTiff, printer: Any, tile: Any, ticket: Any) -> list[str]:
    """What a RIP configured for ``printer`` and ``tile`` finds wrong with a file's facts."""
    problems = []
    if tif.colour_model != printer.colour_model:
        problems.append(f"colour model {tif.colour_model}, the queue expects "
                        f"{printer.colour_model}")
    if tif.bits != printer.bits_per_sample:
        problems.append(f"{tif.bits}-bit samples, the queue expects {printer.bits_per_sample}")
    for axis, dpi in zip("xy", tif.dpi):
        if abs(dpi - printer.dpi) > DPI_TOLERANCE * printer.dpi:
            problems.append(f"{axis} resolution {dpi:.2f} ppi, the queue prints {printer.dpi}")
    sizes = [("tile", (tile.width_mm, tile.height_mm))]
    if ticket is not None and getattr(ticket, "width_mm", None):
        sizes.append(("ticket", (ticket.width_mm, ticket.height_mm)))
    for what, (w, h) in sizes:
        if (abs(tif.size_mm[0] - w) > SIZE_TOLERANCE_MM
                or abs(tif.size_mm[1] - h) > SIZE_TOLERANCE_MM):
            problems.append(f"image is {tif.size_mm[0]:.2f} x {tif.size_mm[1]:.2f} mm, the "
                            f"{what} {w:.2f} x {h:.2f} mm")
    want = [] if printer.white_mode == "none" else [printer.white_channel_name]
    if tif.channel_names != want:
        problems.append(f"spot channels {tif.channel_names}, the queue maps "
                        f"{want or 'none'} (a channel it does not map prints as black or is "
                        f"dropped)")
    return problems


def make_validator(printer: Any, tile: Any):
    """The simulated RIP's validator for ``printer`` and ``tile``:
    ``(path, ticket) -> Inspection(problems, preview)``."""
    from drivers.hotfolder.simulator import Inspection

    def validate(path: Path, ticket=None):
        return Inspection(*inspect_and_preview(Path(path), printer, tile, ticket))

    return validate


def printed_layer_from_tiff(data: bytes, printer: Any, shape: tuple[int, int]) -> np.ndarray:
    """A print file as a layer on the stack's (H, W) grid: (H, W, 4) float32, front view.

    Colour is un-premultiplied (the file holds ink amount x coverage), alpha is the white ink (or
    the colour ink's amount without white), both area-averaged
    (:func:`drivers.jobs.dryrun.resample_printed`); the file is read strip by strip, each
    averaged onto the grid as it comes.
    """
    from drivers.jobs.dryrun import resample_premultiplied
    from fab.area_resample import BandedAreaResize
    from fab.colour import srgb_to_linear

    white = None if printer.white_mode == "none" else printer.white_channel_name
    density = max(float(printer.white_density), 1e-6) if white else 1.0
    h, w = (int(v) for v in shape)
    with PrintTiffReader(data, inverted=printer.white_inverted) as reader:
        average = BandedAreaResize(*reader.shape, h, w, 4)
        for r0, band in reader.bands():
            rgb, cover = _print_rgb(band), _opaque(band, white)
            ink = np.clip(1.0 - rgb.min(axis=2), 0.0, 1.0)
            amount = np.maximum(np.clip(cover / density, 0.0, 1.0), ink)[..., None]
            colour = np.where(amount > 0, 1.0 - (1.0 - rgb) / np.maximum(amount, 1e-6), 1.0)
            if printer.mirror:
                colour, cover = colour[:, ::-1], cover[:, ::-1]
            cover = np.clip(cover, 0.0, 1.0).astype(np.float32)
            lin = srgb_to_linear(np.clip(colour, 0.0, 1.0).astype(np.float32))
            average.add(r0, np.concatenate([lin * cover[..., None], cover[..., None]], axis=2))
    return resample_premultiplied(average.result)
