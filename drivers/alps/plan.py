"""Plan one layer of a stack as one ALPS sheet: separation, halftone, placement, pass order.

**Viewing side and pass order.** The first pass is the bottom layer of ink on the film (spec
1.3). A *front-viewed* film (``mirror=False``, the default) is seen from its ink side: the
viewer must meet the colour first and the white behind it, so the white underbase is printed
first (``white_passes`` times, each repeat behind a backfeed, for opacity) and the colour on top
of it; the image is not mirrored. A *reverse-viewed* film (``mirror=True``: printed face down,
seen through the film) needs the opposite: the image mirrored, colour printed first (next to the
film, nearest the viewer) and white over it. The manual says special white (0x0B) cannot be
printed over full colour on OHP film; that needs Based White (MDC-OPWH), whose select code is
unknown. So reverse view with white is refused unless the printer profile gives a verified
``based_white_code``, which is then used for the white passes (ink name ``"based-white"``).

**Colour order** C, M, Y, (K): the order the carousel rotates (C->M->Y->K in the printer's
status records, spec 1.5), ppmtomd's default pass order and the CMYK cassette list
``03 02 01 00`` of [G]; black last puts the densest ink on top.

**Ink.** Colour passes are restricted to where the layer has ink (alpha >= 0.5, resampled
nearest); the white plane is the same mask eroded by ``choke_dots`` so white never peeks out past
the colour. Colour is separated at the layer's own pixels with the ribbon model of
:mod:`drivers.alps.film` (the separation inverts ``render_reflected``), the coverage is resampled
bilinearly to dots and halftoned, one seed per ink. Registration crosses, the corner bracket and
the layer label go into every pass.

**Band by band.** An A4 page is 4800 x 6372 dots per pass (30 MB as bool, 5 passes or more with
repeated white), so the sheet is never made whole: :func:`plan_layer` does the work at the
layer's pixels once (the ink mask,
the separation, and the coverage filled and filtered for bilinear resampling,
:func:`drivers.raster.sheet.bilinear_prefilter`: a float32 layer per colour ink), and each pass's
plane is a :class:`~drivers.alps.job.BandedPlane` whose bands of page rows are made when the
encoder reads them (:data:`~drivers.alps.encoder.BAND_ROWS` rows at a time): the dots of those
rows (nearest mask, bilinear coverage, halftone), the white's choke from the mask rows around
the band (a halo of ``choke_dots`` rows), the marks and label drawn into the band's rows
(:class:`~drivers.raster.sheet.SheetMarks`), placed (:func:`~drivers.raster.sheet.place`). Every
band is those rows of the whole sheet, exactly: blue noise thresholds each band against its rows
of the whole tile's mask, and error diffusion reads the tile's coverage once for its nonzero box
and then diffuses band after band with the error row carried between them
(:func:`drivers.raster.halftone.halftone_bands`). The coverage fractions are counted band by
band as the passes are encoded; :attr:`LayerPlan.planes` makes whole planes, for tests and
pictures only.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from drivers.alps.encoder import (BAND_ROWS, MAX_PASSES, cassette_list, encode_job,
                                  transfer_mode_for)
from drivers.alps.film import RIBBON_TRANSMITTANCE, WHITE_REFLECTANCE
from drivers.alps.job import AlpsJob, BandedPlane, Pass
from drivers.alps.opcodes import SELECT_CODE, TransferMode
from drivers.raster import sheet
from drivers.raster.halftone import halftone_bands
from drivers.raster.separation import per_distinct_colour, separate_uint8

__all__ = ["LayerPlan", "plan_layer", "pass_inks", "COLOUR_ORDER"]

COLOUR_ORDER = ("cyan", "magenta", "yellow", "black")

Rows = tuple[int, int]


@dataclass(frozen=True)
class _LayerSheet:
    """One layer's sheet, held at the layer's pixels, made any band of page rows at a time.

    Attributes
    ----------
    layout : SheetLayout
    pitch_mm : float
        Layer pixel size, mm.
    ink : (H, W) bool
        Layer pixels with ink (alpha >= 128).
    coverage : dict colour ink -> (H, W) float32
        Separated coverage (0 where there is no ink), filled and filtered for bilinear
        resampling; empty when the layer has no ink or the sheet no colour ink.
    colour_inks : tuple of str
    white_ink : str or None
        ``"white"`` / ``"based-white"``, or None without white passes.
    choke_dots : int
    method : str
        Halftone name.
    seeds : dict colour ink -> int
    marks : SheetMarks
    """

    layout: sheet.SheetLayout
    pitch_mm: float
    ink: np.ndarray
    coverage: dict[str, np.ndarray]
    colour_inks: tuple[str, ...]
    white_ink: str | None
    choke_dots: int
    method: str
    seeds: dict[str, int]
    marks: sheet.SheetMarks

    @property
    def inks(self) -> tuple[str, ...]:
        """The distinct inks of the sheet: the colour inks, then the white."""
        return self.colour_inks + ((self.white_ink,) if self.white_ink else ())

    @property
    def _tile_shape(self) -> tuple[int, int]:
        return self.layout.tile_rows, self.layout.tile_cols

    def _window(self, rows: Rows) -> sheet.RowWindow:
        return sheet.RowWindow(rows, 0, self.ink.shape[0])

    def mask_rows(self, rows: Rows) -> np.ndarray:
        """(n, tile_cols) bool: tile rows ``rows`` of the ink mask (nearest layer pixel)."""
        L = self.layout
        return sheet.resample_nearest(self.ink, self.pitch_mm, self._tile_shape,
                                      (L.row_dpi, L.col_dpi), fill=False,
                                      window=self._window(rows))

    def white_rows(self, rows: Rows) -> np.ndarray:
        """(n, tile_cols) bool: tile rows ``rows`` of the white, the mask choked by
        ``choke_dots``, from the mask rows within ``choke_dots`` of them."""
        d = int(self.choke_dots)
        grown = (max(0, rows[0] - d), min(self.layout.tile_rows, rows[1] + d))
        choked = sheet.choke(self.mask_rows(grown), d)
        return choked[rows[0] - grown[0]:rows[1] - grown[0]]

    def coverage_rows(self, ink: str, rows: Rows) -> np.ndarray:
        """(n, tile_cols) float32: tile rows ``rows`` of ``ink``'s coverage, 0 off the mask."""
        L = self.layout
        dots = sheet.bilinear_rows(self.coverage[ink], self.pitch_mm, self._tile_shape,
                                   (L.row_dpi, L.col_dpi), self._window(rows))
        return dots * self.mask_rows(rows)

    def tile_bands(self, ink: str, windows: list[Rows]) -> Iterator[np.ndarray]:
        """The tile's dots of ``ink`` in ``windows`` (consecutive tile rows, top to bottom)."""
        if ink == self.white_ink:
            return (self.white_rows(w) for w in windows)
        if ink not in self.coverage:                   # no ink on the layer: no colour dots
            return (np.zeros((w[1] - w[0], self.layout.tile_cols), bool) for w in windows)
        dots = halftone_bands(lambda: (self.coverage_rows(ink, w) for w in windows),
                              self.method, self.seeds[ink])
        return (d & self.mask_rows(w) for d, w in zip(dots, windows))

    def page_bands(self, ink: str, band_rows: int,
                   dot_counts: dict[str, int]) -> Iterator[np.ndarray]:
        """The page's plane of ``ink`` in bands of ``band_rows`` page rows, top to bottom.

        Once every band is made, the tile's dots of ``ink`` (marks excluded) are recorded in
        ``dot_counts`` (if they are not there already).
        """
        L = self.layout
        pages = [(a, min(a + band_rows, L.page_rows)) for a in range(0, L.page_rows, band_rows)]
        windows = [sheet.tile_rows_in(L, rows) for rows in pages]
        tiles = self.tile_bands(ink, [w for w in windows if w[0] < w[1]])
        empty = np.zeros((0, L.tile_cols), bool)
        dots = 0
        for rows, (t0, t1) in zip(pages, windows):
            tile = next(tiles) if t0 < t1 else empty
            dots += int(np.count_nonzero(tile))
            yield sheet.place(tile, L, self.marks.rows(*rows), rows)
        dot_counts.setdefault(ink, dots)

    def count_dots(self, ink: str, band_rows: int = BAND_ROWS) -> int:
        """The tile's dots of ``ink`` (marks excluded), counted band by band."""
        L = self.layout
        windows = [(a, min(a + band_rows, L.tile_rows)) for a in range(0, L.tile_rows, band_rows)]
        return sum(int(np.count_nonzero(t)) for t in self.tile_bands(ink, windows))


@dataclass
class LayerPlan:
    """One layer planned as one sheet.

    Attributes
    ----------
    job : AlpsJob
        Ready for :func:`drivers.alps.encoder.encode_job` (use :meth:`encode`); every pass's
        plane is a :class:`~drivers.alps.job.BandedPlane`, made band by band as it is encoded.
    tile_box_dots : (row0, col0, rows, cols)
        Where the tile lies on the sheet.
    layout : SheetLayout
    select_codes : dict
        Extra select codes the job needs (``based-white``); pass them to encoder and decoder.
    """

    job: AlpsJob
    tile_box_dots: tuple[int, int, int, int]
    layout: sheet.SheetLayout
    select_codes: dict[str, int]
    _sheet: _LayerSheet = field(repr=False)
    _dot_counts: dict[str, int] = field(default_factory=dict, repr=False)

    def encode(self, **kwargs: Any) -> bytes:
        """``encode_job(self.job, select_codes=self.select_codes, **kwargs)``: the passes are
        made and encoded band by band (``band_rows``, default
        :data:`~drivers.alps.encoder.BAND_ROWS`), and their dots counted for :attr:`coverage`."""
        return encode_job(self.job, select_codes=self.select_codes, **kwargs)

    @property
    def coverage(self) -> dict[str, float]:
        """ink -> fraction of the tile's dots it deposits (marks excluded), per pass.

        Counted band by band: by :meth:`encode` on the way, or else by a pass of its own.
        """
        for ink in self._sheet.inks:
            if ink not in self._dot_counts:
                self._dot_counts[ink] = self._sheet.count_dots(ink)
        area = self.layout.tile_rows * self.layout.tile_cols
        return {ink: self._dot_counts[ink] / area for ink in self._sheet.inks}

    @cached_property
    def planes(self) -> dict[str, np.ndarray]:
        """ink -> (page_rows, page_cols) bool: the halftoned plane of each ink in sheet
        coordinates, marks included (white once, though it is printed ``white_passes`` times).

        Made whole on first use and kept (about 30 MB an ink on A4 at 600 dpi): for tests and
        pictures; printing never needs it.
        """
        planes = {p.ink: p.plane for p in self.job.passes}
        return {ink: np.asarray(planes[ink]) for ink in self._sheet.inks}


def _check(printer: Any, inks: tuple[str, ...], mirror: bool) -> str:
    """Validate the profile for this plan; return the white ink name."""
    unknown = [i for i in inks if i not in SELECT_CODE or i == "white"]
    if unknown or len(set(inks)) != len(inks):
        raise ValueError(f"printer {printer.id}: colour inks {inks} must be distinct colour "
                         "ribbons of the opcode table (white is set by white_passes)")
    if printer.white_passes and printer.dpi != 600:
        raise ValueError(f"printer {printer.id}: white needs 600 dpi, profile says {printer.dpi}")
    if not 0 < len(inks) + int(printer.white_passes) <= MAX_PASSES:
        raise ValueError(f"printer {printer.id}: {int(printer.white_passes)} white pass(es) and "
                         f"{len(inks)} colour ink(s) make {len(inks) + int(printer.white_passes)} "
                         f"passes; a sheet takes 1 to {MAX_PASSES}")
    if not (mirror and printer.white_passes):
        return "white"
    if getattr(printer, "based_white_code", None) is None:
        raise ValueError(
            f"printer {printer.id}: a mirrored (reverse-viewed, face-down) film is printed colour "
            "first and white over it, and special white (0x0B) cannot be printed over full "
            "colour on OHP film: that needs Based White (MDC-OPWH), whose select code is unknown. "
            "Print front-viewed (mirror=False), set white_passes = 0, or give a verified "
            "based_white_code in the printer profile.")
    return "based-white"


def _separation(rgba: np.ndarray, inks: tuple[str, ...], ink_model: Any,
                coverage: dict[str, np.ndarray] | None) -> dict[str, np.ndarray]:
    """Colour ink -> (H, W) float32 coverage: given, or separated by the measured or the
    nominal inks."""
    if coverage is not None:
        missing = [i for i in inks if i not in coverage]
        if missing:
            raise ValueError(f"coverage given for {', '.join(coverage)}, the printer prints {', '.join(inks)}")
        return {i: np.clip(np.asarray(coverage[i], np.float32), 0.0, 1.0) for i in inks}
    if ink_model is None:
        return separate_uint8(rgba[..., :3], inks, RIBBON_TRANSMITTANCE, WHITE_REFLECTANCE)
    if tuple(ink_model.inks) != tuple(inks):
        raise ValueError(f"the measured inks are {', '.join(ink_model.inks)}, the printer prints {', '.join(inks)}")
    cov = per_distinct_colour(np.ascontiguousarray(rgba[..., :3]),
                              lambda distinct: ink_model.separate(distinct / 255.0).astype(np.float32))
    return {ink: cov[..., k] for k, ink in enumerate(inks)}


def pass_inks(printer: Any, mirror: bool | None = None) -> list[str]:
    """The inks of a sheet's passes in print order (what :func:`plan_layer` will print).

    Cheap (no image work), so a print job can list every tile's passes before planning any.
    Raises ValueError for a profile :func:`plan_layer` would refuse.
    """
    mirror = bool(printer.mirror if mirror is None else mirror)
    inks = tuple(i for i in COLOUR_ORDER if i in printer.colour_inks)
    inks += tuple(i for i in printer.colour_inks if i not in inks)
    whites = [_check(printer, tuple(printer.colour_inks), mirror)] * int(printer.white_passes)
    return list(inks) + whites if mirror else whites + list(inks)


def plan_layer(rgba: np.ndarray, pixel_pitch_mm: float, printer: Any, tile: Any,
               layer_index: int, *, mirror: bool | None = None,
               halftone: str | None = None, ink_model: Any = None,
               coverage: dict[str, np.ndarray] | None = None) -> LayerPlan:
    """Plan one layer image as one printed sheet.

    The work at the layer's pixels is done here; the sheet's dots are made band by band when
    the plan is encoded (see the module docstring).

    Parameters
    ----------
    rgba : (H, W, 4) uint8
        The layer: sRGB colour, alpha = ink coverage (>= 128 counts as ink).
    pixel_pitch_mm : float
        Size of a layer pixel on the tile, mm; pixel (0, 0)'s outer corner is the tile corner.
    printer : printer profile
        Needs ``id, dpi, colour_inks, white_passes, choke_dots, halftone, media, paper, mirror,
        registration_marks`` and optionally ``based_white_code``.
    tile : tile profile
        Needs ``id, width_mm, height_mm``.
    layer_index : int
        Layer number (0 = front), printed in the label and used to seed the halftone.
    mirror, halftone : optional
        Override the profile's ``mirror`` / ``halftone``.
    ink_model : fab.ink_model.InkModel, optional
        The printer's measured inks (:func:`drivers.raster.inks_file.ink_model_for`): the
        colour is separated by inverting them. None: the nominal ribbons of
        :mod:`drivers.alps.film`.
    coverage : dict colour ink -> (H, W) float, optional
        Print exactly these coverages (in [0, 1], at the layer's pixels) instead of separating
        the colour: the ink chart (:mod:`calibration.ink_chart`).

    Returns
    -------
    LayerPlan
    """
    rgba = np.asarray(rgba)
    if rgba.ndim != 3 or rgba.shape[2] != 4 or rgba.dtype != np.uint8:
        raise ValueError(f"layer must be (H, W, 4) uint8, got {rgba.shape} {rgba.dtype}")
    mirror = bool(printer.mirror if mirror is None else mirror)
    inks = tuple(i for i in COLOUR_ORDER if i in printer.colour_inks)
    inks += tuple(i for i in printer.colour_inks if i not in inks)
    white_ink = _check(printer, tuple(printer.colour_inks), mirror)
    layout = sheet.layout_sheet(tile.width_mm, tile.height_mm, printer.dpi, printer.paper, mirror)
    ink = rgba[..., 3] >= 128
    layer = _LayerSheet(
        layout, float(pixel_pitch_mm), ink,
        _coverage(rgba, ink, inks, pixel_pitch_mm, (layout.row_dpi, layout.col_dpi), ink_model, coverage),
        inks,
        white_ink if printer.white_passes else None, int(printer.choke_dots),
        halftone or printer.halftone,
        {name: 1000 * layer_index + SELECT_CODE[name] for name in inks},
        sheet.SheetMarks(layout, f"layer {layer_index}  {tile.id}",
                         registration=bool(printer.registration_marks)))
    dot_counts: dict[str, int] = {}
    order = pass_inks(printer, mirror)
    passes = [Pass(name, _banded_plane(layer, name, dot_counts)) for name in order]

    mode = transfer_mode_for(len(order))           # multiPlane past 4 passes, as ppmtomd
    select_codes = ({white_ink: int(printer.based_white_code)} if white_ink != "white"
                    and printer.white_passes else {})
    job = AlpsJob(dpi=printer.dpi, media=printer.media, paper=printer.paper,
                  page_width_dots=layout.page_cols, page_length_dots=layout.page_rows,
                  passes=passes, transfer_mode=mode,
                  cassettes=cassette_list(order) if mode == TransferMode.MULTI_PLANE else [])
    return LayerPlan(job, layout.tile_box, layout, select_codes, layer, dot_counts)


def _coverage(rgba: np.ndarray, ink: np.ndarray, inks: tuple[str, ...], pitch_mm: float,
              dpi: tuple[float, float], ink_model: Any = None,
              coverage: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Colour ink -> (H, W) float32 coverage, 0 where there is no ink, ready for bilinear rows.

    Each distinct colour is separated once (:func:`_separation`: given coverages, measured or
    nominal inks); the pixels without ink then take the coverage of
    the nearest inked pixel (so edges are not pulled towards 0) and the layer is box-filtered
    where a dot spans more than 1.5 pixels (:func:`drivers.raster.sheet.bilinear_prefilter`).
    Empty without colour inks or without ink on the layer.
    """
    if not inks or not ink.any():
        return {}
    separated = _separation(rgba, inks, ink_model, coverage)
    nearest = sheet.nearest_valid(ink)
    return {name: sheet.bilinear_prefilter(np.where(ink, separated.pop(name), np.float32(0)),
                                           pitch_mm, dpi, nearest)
            for name in inks}


def _banded_plane(layer: _LayerSheet, ink: str, dot_counts: dict[str, int]) -> BandedPlane:
    """The page plane of ``ink``, made band by band (its tile dots counted into ``dot_counts``)."""
    L = layer.layout
    return BandedPlane((L.page_rows, L.page_cols),
                       lambda band_rows: layer.page_bands(ink, band_rows, dot_counts))
