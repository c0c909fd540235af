"""One stack layer as a flatbed print: continuous-tone colour and white at the printer's resolution.

A flatbed prints straight onto the tile, so the raster is the tile itself: ``round(size_mm / 25.4
* dpi)`` dots per side, dot (0, 0) at the tile corner that is the layer's pixel (0, 0) corner.
Per dot (pure arrays in, arrays out):

* ``coverage``: the layer's alpha, nearest-neighbour (each layer pixel becomes a block of dots,
  so the white reproduces the coverage exactly);
* ``white``: by ``white.mode``: ``under`` = coverage x density, eroded by the choke (a grey
  erosion by a disc of ``choke_mm``, the tile edge counting as uncovered) so the white never
  peeks out from under the colour; ``only`` = the same white and no colour; ``flood`` = density
  over the whole tile; ``none`` = no white;
* colour: the layer's sRGB, bilinear where the layer has ink (uncovered pixels do not pull the
  edges), with the ink amount scaled by the coverage: in RGB ``1 - coverage (1 - rgb)`` (1 = no
  ink), in CMYK the separation (:func:`drivers.raster.separation.separate`) times coverage;
* ``mirror``: columns reversed, for printing on the back face (read through the tile).

:func:`print_file` makes the hot-folder TIFF (:mod:`drivers.flatbed.tiff`); :func:`escp2_planes`
halftones the same layer to variable-size dots for the ESC/P2 driver. For large tiles both are
made band by band (:data:`PLAN_BAND_ROWS` dot rows planned at once; a band's dots are those rows
of the whole plan): :func:`print_file_in_bands` writes the TIFF strip by strip,
:func:`escp2_job_in_bands` halftones and encodes one band of every ink's plane at a time
(:class:`drivers.escp2.encoder.PlaneBands`); each gives the bytes of the whole tile's path.

Public objects: :class:`FlatbedLayer`, :func:`plan_flatbed_layer`, :func:`tile_dots`,
:func:`print_file`, :func:`print_file_in_bands`, :func:`escp2_planes`,
:func:`escp2_job_in_bands`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from drivers.escp2.encoder import Escp2Job, PlaneBands, iter_raster, job_header, job_trailer
from drivers.raster import sheet
from drivers.raster.halftone import blue_noise_levels
from drivers.raster.separation import separate

from .psd_resources import SpotChannel
from .tiff import MM_PER_INCH, encode_print_tiff, encode_print_tiff_bands

__all__ = ["FlatbedLayer", "plan_flatbed_layer", "tile_dots", "print_file", "print_file_in_bands", "escp2_planes",
           "escp2_job_in_bands", "ESCP2_SEED", "PLAN_BAND_ROWS"]

#: Halftone seed per ink (layer k adds 1000 k), so the planes do not correlate.
ESCP2_SEED = {"cyan": 2, "magenta": 1, "yellow": 4, "black": 0, "white": 7}


def tile_dots(tile: Any, dpi: int) -> tuple[int, int]:
    """(rows, cols) of the tile at ``dpi``."""
    return (int(round(tile.height_mm / MM_PER_INCH * dpi)),
            int(round(tile.width_mm / MM_PER_INCH * dpi)))


@dataclass
class FlatbedLayer:
    """One layer planned for a flatbed.

    Attributes
    ----------
    index : int
        Layer (= tile) index, 0 = front.
    dpi : int
    rgb : (rows, cols, 3) float32
        sRGB in [0, 1], 1 = no ink, ink amount already scaled by coverage; all 1 in ``only``.
    white : (rows, cols) float32
        White ink amount in [0, 1].
    coverage : (rows, cols) float32
        The layer's alpha at the printer's resolution (before choke and density).
    ink_mask : (rows, cols) bool
        Dots where the layer has colour ink (coverage > 0 and the mode prints colour).
    mirror : bool
        Columns reversed (back-face printing).
    """

    index: int
    dpi: int
    rgb: np.ndarray
    white: np.ndarray
    coverage: np.ndarray
    ink_mask: np.ndarray
    mirror: bool
    rgb_layer: np.ndarray | None = None       # (h, w, 3) layer sRGB, for the CMYK separation
    layer_valid: np.ndarray | None = None     # (h, w) bool: layer pixels with ink
    pixel_pitch_mm: float = 0.0
    window: sheet.RowWindow | None = None     # a band: which dot rows, from which layer rows
    sheet_shape: tuple[int, int] | None = None  # the whole tile's dots (a band's are fewer)

    @property
    def shape(self) -> tuple[int, int]:
        return self.white.shape  # type: ignore[return-value]


def _disc(radius: int) -> np.ndarray:
    r = np.arange(-radius, radius + 1)
    return (r[:, None] ** 2 + r[None, :] ** 2) <= radius * radius


def _choke(white: np.ndarray, dots: int) -> np.ndarray:
    if dots <= 0 or not white.any():
        return white
    return ndimage.grey_erosion(white, footprint=_disc(dots), mode="constant", cval=0.0)


def plan_flatbed_layer(rgba: np.ndarray, pixel_pitch_mm: float, printer: Any, tile: Any,
                       index: int, *, mirror: bool | None = None,
                       rows: tuple[int, int] | None = None) -> FlatbedLayer:
    """Plan one layer for a flatbed printer.

    Parameters
    ----------
    rgba : (H, W, 4) uint8
        The layer: sRGB colour, alpha = coverage.
    pixel_pitch_mm : float
        Layer pixel size on the tile, mm.
    printer : FlatbedProfile
        Needs ``dpi, white_mode, white_density, mirror`` and ``choke_dots()``.
    tile : TileProfile
        Needs ``width_mm, height_mm``.
    index : int
        Layer index.
    mirror : bool, optional
        Override the profile's ``mirror``.
    rows : (int, int), optional
        Plan only the tile's dot rows ``rows[0]:rows[1]`` (a band, full width): the same dots
        as those rows of the whole plan, from the layer rows they need. Default: the whole tile.
    """
    rgba = np.asarray(rgba)
    if rgba.ndim != 3 or rgba.shape[2] != 4 or rgba.dtype != np.uint8:
        raise ValueError(f"layer must be (H, W, 4) uint8, got {rgba.shape} {rgba.dtype}")
    dpi = int(printer.dpi)
    full = tile_dots(tile, dpi)
    mode = printer.white_mode
    mirror = bool(printer.mirror if mirror is None else mirror)
    band = (0, full[0]) if rows is None else (max(0, int(rows[0])), min(full[0], int(rows[1])))
    choke = printer.choke_dots() if mode in ("under", "only") else 0
    # the choke erodes the coverage of the dot rows around the band; the colour interpolates, and
    # looks for the nearest inked pixel, a few layer rows around them
    grown = (max(0, band[0] - choke), min(full[0], band[1] + choke))
    per_dot = MM_PER_INCH / dpi / pixel_pitch_mm
    halo = 3 + (int(round(per_dot)) if per_dot > 1.5 else 0)
    r0, r1 = sheet.RowWindow.layer_rows_for(grown, pixel_pitch_mm, dpi, rgba.shape[0], halo)
    part = rgba[r0:r1]
    window = sheet.RowWindow(band, r0, rgba.shape[0])
    shape = (band[1] - band[0], full[1])
    alpha = part[..., 3].astype(np.float32) / 255.0
    coverage_grown = sheet.resample_nearest(alpha, pixel_pitch_mm, full, dpi, fill=0.0,
                                            window=sheet.RowWindow(grown, r0, rgba.shape[0]))
    coverage_grown = coverage_grown.astype(np.float32)
    inner = slice(band[0] - grown[0], band[1] - grown[0])
    coverage = coverage_grown[inner]
    density = float(printer.white_density)
    if mode == "flood":
        white = np.full(shape, density, np.float32)
    elif mode == "none":
        white = np.zeros(shape, np.float32)
    else:
        white = _choke(coverage_grown * density, choke)
        white = white[inner].astype(np.float32)
    rgb = np.ones(shape + (3,), np.float32)
    ink_mask = coverage > 0 if mode != "only" else np.zeros(shape, bool)
    valid = alpha > 0
    if ink_mask.any():
        colour = sheet.resample_bilinear(part[..., :3].astype(np.float32) / 255.0,
                                         pixel_pitch_mm, full, dpi, valid=valid, window=window)
        rgb = 1.0 - coverage[..., None] * (1.0 - np.clip(colour, 0.0, 1.0))
        rgb[~ink_mask] = 1.0
    if mirror:
        rgb, white, coverage, ink_mask = (a[:, ::-1].copy() for a in (rgb, white, coverage,
                                                                        ink_mask))
    return FlatbedLayer(index, dpi, rgb.astype(np.float32), white, coverage, ink_mask, mirror,
                        part[..., :3].astype(np.float32) / 255.0, valid, float(pixel_pitch_mm),
                        window, full)


def _cmyk(layer: FlatbedLayer, inks: tuple[str, ...], shape: tuple[int, int]) -> dict[str, np.ndarray]:
    """CMY(K) ink amounts at the printer's resolution, scaled by coverage (mirrored if needed)."""
    out = {ink: np.zeros(shape, np.float32) for ink in inks}
    if not layer.ink_mask.any() or layer.rgb_layer is None:
        return out
    valid = layer.layer_valid
    cov = separate(layer.rgb_layer[valid], inks)
    stack = np.zeros(valid.shape + (len(inks),), np.float32)
    stack[valid] = np.stack([cov[i] for i in inks], axis=-1)
    dots = sheet.resample_bilinear(stack, layer.pixel_pitch_mm, layer.sheet_shape or shape, layer.dpi,
                                   valid=valid, window=layer.window)
    if layer.mirror:
        dots = dots[:, ::-1]
    cover = np.where(layer.ink_mask, layer.coverage, 0.0)
    return {ink: np.clip(dots[..., k] * cover, 0.0, 1.0).astype(np.float32)
            for k, ink in enumerate(inks)}


def _spot_channels(printer: Any) -> list[SpotChannel]:
    if printer.white_mode == "none":
        return []
    return [SpotChannel(printer.white_channel_name, tuple(printer.white_display_rgb))]


def _print_colour(layer: FlatbedLayer, printer: Any) -> np.ndarray:
    """The print file's colour samples of a planned layer (or band): RGB, or CMYK amounts."""
    if printer.colour_model == "cmyk":
        inks = ("cyan", "magenta", "yellow", "black")
        amounts = _cmyk(layer, inks, layer.shape)
        return np.stack([amounts[i] for i in inks], axis=-1)
    return layer.rgb


def print_file(layer: FlatbedLayer, printer: Any, tile: Any) -> bytes:
    """The hot-folder TIFF of a planned layer: colour (RGB or CMYK) plus the named white spot
    channel (none when ``white.mode`` is ``none``), sized exactly to the tile."""
    channels = _spot_channels(printer)
    return encode_print_tiff(_print_colour(layer, printer), [(ch, layer.white) for ch in channels],
                             size_mm=(tile.width_mm, tile.height_mm),
                             colour_model=printer.colour_model, bits=printer.bits_per_sample,
                             compression=printer.compression, inverted=printer.white_inverted)


#: Dot rows planned at once when a print file is made band by band.
PLAN_BAND_ROWS = 512


def print_file_in_bands(rgba: np.ndarray, pixel_pitch_mm: float, printer: Any, tile: Any, index: int,
                        band_rows: int = PLAN_BAND_ROWS) -> tuple[bytes, float]:
    """:func:`print_file` of :func:`plan_flatbed_layer`, planned and encoded ``band_rows`` dot
    rows at a time (the same bytes; memory holds a band, not the tile).

    Returns
    -------
    data : bytes
        The TIFF file.
    coverage : float
        Mean coverage over the tile's dots.
    """
    full = tile_dots(tile, int(printer.dpi))
    channels = _spot_channels(printer)
    total = [0.0]

    def bands():
        for r in range(0, full[0], band_rows):
            layer = plan_flatbed_layer(rgba, pixel_pitch_mm, printer, tile, index, rows=(r, r + band_rows))
            total[0] += float(layer.coverage.sum(dtype=np.float64))
            yield _print_colour(layer, printer), [layer.white for _ in channels]

    data = encode_print_tiff_bands(bands(), full, channels, size_mm=(tile.width_mm, tile.height_mm),
                                   colour_model=printer.colour_model, bits=printer.bits_per_sample,
                                   compression=printer.compression, inverted=printer.white_inverted)
    return data, total[0] / (full[0] * full[1])


def escp2_planes(layer: FlatbedLayer, inks: tuple[str, ...], bits: int) -> dict[str, np.ndarray]:
    """Halftoned dot planes for the ESC/P2 driver: ink -> (rows, cols) uint8 in 0 .. 2**bits - 1.

    Colour inks come from the CMY(K) separation of the layer (times coverage), white from
    ``layer.white``; each plane is a blue-noise multi-level halftone with its own seed
    (:data:`ESCP2_SEED` + 1000 x layer index). Planes without a dot are left out.

    A band of the tile (``plan_flatbed_layer(rows=(r0, r1))``) gives rows ``r0:r1`` of the whole
    tile's planes exactly: the halftone's mask is placed by the band's first row
    (``layer.window``); an ink without a dot in the band is left out of it.

    Parameters
    ----------
    layer : FlatbedLayer
        The planned tile, or a band of it.
    inks : tuple of str
        The colour inks (a subset of cyan, magenta, yellow, black).
    bits : {1, 2}
        Bits per dot.

    Returns
    -------
    dict of str to (rows, cols) uint8
        The colour inks in ``inks`` order, then ``"white"``; ``rows`` those of ``layer``.
    """
    levels = (1 << int(bits)) - 1
    amounts = _cmyk(layer, tuple(inks), layer.shape)
    amounts["white"] = layer.white
    row0 = layer.window.rows[0] if layer.window is not None else 0
    out = {}
    for ink, amount in amounts.items():
        if not amount.any():
            continue
        plane = blue_noise_levels(amount, levels, 1000 * layer.index + ESCP2_SEED.get(ink, 9),
                                  row0=row0)
        if plane.any():
            out[ink] = plane
    return out


def escp2_job_in_bands(rgba: np.ndarray, pixel_pitch_mm: float, printer: Any, tile: Any, index: int,
                       band_rows: int = PLAN_BAND_ROWS) -> tuple[bytes, dict[str, int]]:
    """The ESC/P2 job of one tile, planned, halftoned and encoded ``band_rows`` dot rows at a
    time: memory holds one band of every ink's plane, never a whole plane.

    The bytes are those of the whole tile's planes, ``encode_job(Escp2Job(planes=escp2_planes(
    plan_flatbed_layer(...))))`` with the profile's settings (printer weave, white first unless
    mirrored, the page = the tile). That job's inks are the ones that print a dot (the first
    colour ink when none does), and they set the header's ``(K`` colour mode (grey for black
    alone), so the raster is encoded first, band by band, and the header after it.

    Parameters
    ----------
    rgba, pixel_pitch_mm, printer, tile, index
        As :func:`plan_flatbed_layer`; ``printer`` needs an ``escp2`` table (``inks``,
        ``dot_bits``, ``band_lines``, ``white_channel_code``).
    band_rows : int
        Dot rows planned and halftoned at once.

    Returns
    -------
    data : bytes
        The job.
    dots : dict of str to int
        The job's inks (colour inks in the profile's order, then white) -> dots printed.
    """
    e = printer.escp2
    inks, bits = tuple(e["inks"]), int(e["dot_bits"])
    rows, cols = tile_dots(tile, int(printer.dpi))
    candidates = inks + (("white",) if printer.white_mode != "none" else ())
    dots = dict.fromkeys(candidates, 0)

    def planes_for(r0: int, r1: int) -> dict[str, np.ndarray]:
        band = plan_flatbed_layer(rgba, pixel_pitch_mm, printer, tile, index, rows=(r0, r1))
        planes = escp2_planes(band, inks, bits)
        for ink, plane in planes.items():
            dots[ink] += int(np.count_nonzero(plane))
        return planes

    def job(job_inks: tuple[str, ...]) -> Escp2Job:
        return Escp2Job(dpi_x=int(printer.dpi), dpi_y=int(printer.dpi),
                        planes=PlaneBands(job_inks, (rows, cols), planes_for, band_rows), bits=bits,
                        white_code=int(e["white_channel_code"]) if "white" in job_inks else None,
                        band_lines=int(e["band_lines"]), white_first=not printer.mirror,
                        page_width_dots=cols, page_length_dots=rows)

    raster = list(iter_raster(job(candidates)))            # compressed: the job's own bytes
    printed = job(tuple(ink for ink in candidates if dots[ink]) or inks[:1])
    data = b"".join([job_header(printed), *raster, job_trailer(printed)])
    return data, {ink: dots[ink] for ink in printed.inks}
