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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drivers.alps.encoder import MAX_PASSES, cassette_list, encode_job, transfer_mode_for
from drivers.alps.film import RIBBON_TRANSMITTANCE, WHITE_REFLECTANCE
from drivers.alps.job import AlpsJob, Pass
from drivers.alps.opcodes import SELECT_CODE, TransferMode
from drivers.raster import sheet
from drivers.raster.halftone import halftone as do_halftone
from drivers.raster.separation import per_distinct_colour, separate_uint8

__all__ = ["LayerPlan", "plan_layer", "pass_inks", "COLOUR_ORDER"]

COLOUR_ORDER = ("cyan", "magenta", "yellow", "black")


@dataclass
class LayerPlan:
    """One layer planned as one sheet.

    Attributes
    ----------
    job : AlpsJob
        Ready for :func:`drivers.alps.encoder.encode_job` (use :meth:`encode`).
    planes : dict ink -> (page_rows, page_cols) bool
        The halftoned plane of each ink in sheet coordinates, marks included (white once, though
        it is printed ``white_passes`` times).
    tile_box_dots : (row0, col0, rows, cols)
        Where the tile lies on the sheet.
    coverage : dict ink -> float
        Fraction of the tile's dots each ink deposits (marks excluded), per pass.
    layout : SheetLayout
    select_codes : dict
        Extra select codes the job needs (``based-white``); pass them to encoder and decoder.
    """

    job: AlpsJob
    planes: dict[str, np.ndarray]
    tile_box_dots: tuple[int, int, int, int]
    coverage: dict[str, float]
    layout: sheet.SheetLayout
    select_codes: dict[str, int] = field(default_factory=dict)

    def encode(self, **kwargs: Any) -> bytes:
        """``encode_job(self.job, select_codes=self.select_codes, **kwargs)``."""
        return encode_job(self.job, select_codes=self.select_codes, **kwargs)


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
    ink_model : drivers.raster.inks.InkModel, optional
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
    method = halftone or printer.halftone
    inks = tuple(i for i in COLOUR_ORDER if i in printer.colour_inks)
    inks += tuple(i for i in printer.colour_inks if i not in inks)
    white_ink = _check(printer, tuple(printer.colour_inks), mirror)
    layout = sheet.layout_sheet(tile.width_mm, tile.height_mm, printer.dpi, printer.paper, mirror)
    shape, dpi = (layout.tile_rows, layout.tile_cols), printer.dpi
    pitch = (layout.row_dpi, layout.col_dpi)       # 1200 dpi is 1200 across, 600 rows per inch

    ink = rgba[..., 3] >= 128
    mask = sheet.resample_nearest(ink, pixel_pitch_mm, shape, pitch, fill=False)
    tile_planes: dict[str, np.ndarray] = {}
    if inks and mask.any():
        # each distinct colour is separated once; the coverage is kept where there is ink
        cov = _separation(rgba, inks, ink_model, coverage)
        stack = np.where(ink[..., None], np.stack([cov[i] for i in inks], axis=-1),
                         np.float32(0))
        dots = sheet.resample_bilinear(stack, pixel_pitch_mm, shape, pitch, valid=ink,
                                       channels_first=True)
        for k, name in enumerate(inks):
            seed = 1000 * layer_index + SELECT_CODE[name]
            tile_planes[name] = do_halftone(dots[k] * mask, method, seed) & mask
    else:
        tile_planes = {name: np.zeros(shape, bool) for name in inks}
    if printer.white_passes:
        tile_planes[white_ink] = sheet.choke(mask, printer.choke_dots)

    marks = sheet.marks_plane(layout, f"layer {layer_index}  {tile.id}",
                              registration=bool(printer.registration_marks))
    planes = {name: sheet.place(p, layout, marks) for name, p in tile_planes.items()}
    order = pass_inks(printer, mirror)
    passes = [Pass(name, planes[name]) for name in order]

    mode = transfer_mode_for(len(order))           # multiPlane past 4 passes, as ppmtomd
    select_codes = ({white_ink: int(printer.based_white_code)} if white_ink != "white"
                    and printer.white_passes else {})
    job = AlpsJob(dpi=dpi, media=printer.media, paper=printer.paper,
                  page_width_dots=layout.page_cols, page_length_dots=layout.page_rows,
                  passes=passes, transfer_mode=mode,
                  cassettes=cassette_list(order) if mode == TransferMode.MULTI_PLANE else [])
    coverage = {name: np.count_nonzero(p) / p.size for name, p in tile_planes.items()}
    return LayerPlan(job, planes, layout.tile_box, coverage, layout, select_codes)
