"""Shared helpers of the ALPS driver tests: a hand-built tiny job and a printer-profile stand-in."""

from __future__ import annotations

from dataclasses import dataclass

from drivers.alps.opcodes import SELECT_CODE, command_bytes


def tiny_job(inks=("white", "black"), width=16, rows=3) -> bytes:
    """A minimal valid RGL job built straight from the opcode table (not by the encoder)."""
    out = (command_bytes("enter_rgl") + command_bytes("resolution", 3) + b"\x00"
           + command_bytes("media", 8, 1) + command_bytes("paper", 0, 0)
           + command_bytes("page_length", rows) + command_bytes("page_width", width)
           + command_bytes("curl_correction", 0, 0) + command_bytes("transfer_mode", 4)
           + command_bytes("start_raster", 0))
    for i, ink in enumerate(inks):
        if i:
            out += command_bytes("backfeed", 0, 0)
        out += command_bytes("select_pass", SELECT_CODE[ink], 0x80 if i == len(inks) - 1 else 0)
        out += command_bytes("compression", 0, 0)
        for r in range(rows):
            out += command_bytes("last_row" if r == rows - 1 else "row", payload=b"\xff\x0f")
    return (out + command_bytes("end_raster") + command_bytes("eject")
            + command_bytes("leave_rgl") + command_bytes("reset"))


@dataclass(frozen=True)
class FakePrinter:
    """A printer profile stand-in (duck-typed like profiles' PrinterProfile)."""

    id: str = "test-alps"
    dpi: int = 600
    colour_inks: tuple[str, ...] = ("cyan", "magenta", "yellow")
    white_passes: int = 2
    choke_dots: int = 2
    halftone: str = "blue-noise"
    media: str = "ohp"
    paper: str = "a4"
    mirror: bool = False
    registration_marks: bool = True
    based_white_code: int | None = None


def whole_sheet_planes(rgba, pixel_pitch_mm: float, printer, tile, layer_index: int, *,
                       mirror: bool | None = None, halftone: str | None = None):
    """A layer's sheet made whole, each step on the whole tile or page at once: the independent
    reference for :func:`drivers.alps.plan.plan_layer`, which makes it band by band.

    Returns
    -------
    planes : dict ink -> (page_rows, page_cols) bool
        Colour inks (C, M, Y, K order), then the white (``based-white`` when mirrored).
    coverage : dict ink -> float
        Fraction of the tile's dots each ink deposits (marks excluded).
    """
    import numpy as np

    from drivers.alps.film import RIBBON_TRANSMITTANCE, WHITE_REFLECTANCE
    from drivers.alps.plan import COLOUR_ORDER
    from drivers.raster import sheet
    from drivers.raster.halftone import halftone as whole_halftone
    from drivers.raster.separation import separate_uint8

    mirror = bool(printer.mirror if mirror is None else mirror)
    inks = [i for i in COLOUR_ORDER if i in printer.colour_inks]
    inks += [i for i in printer.colour_inks if i not in inks]
    layout = sheet.layout_sheet(tile.width_mm, tile.height_mm, printer.dpi, printer.paper, mirror)
    shape, dpi = (layout.tile_rows, layout.tile_cols), (layout.row_dpi, layout.col_dpi)
    ink = rgba[..., 3] >= 128
    mask = sheet.resample_nearest(ink, pixel_pitch_mm, shape, dpi, fill=False)
    tiles = {name: np.zeros(shape, bool) for name in inks}
    if inks and mask.any():
        cov = separate_uint8(rgba[..., :3], inks, RIBBON_TRANSMITTANCE, WHITE_REFLECTANCE)
        stack = np.where(ink[..., None], np.stack([cov[i] for i in inks], axis=-1), np.float32(0))
        dots = sheet.resample_bilinear(stack, pixel_pitch_mm, shape, dpi, valid=ink)
        for k, name in enumerate(inks):
            seed = 1000 * layer_index + SELECT_CODE[name]
            tiles[name] = whole_halftone(dots[..., k] * mask, halftone or printer.halftone,
                                         seed) & mask
    if printer.white_passes:
        tiles["based-white" if mirror else "white"] = sheet.choke(mask, printer.choke_dots)
    marks = sheet.marks_plane(layout, f"layer {layer_index}  {tile.id}",
                              registration=bool(printer.registration_marks))
    planes = {name: sheet.place(p, layout, marks) for name, p in tiles.items()}
    return planes, {name: np.count_nonzero(p) / p.size for name, p in tiles.items()}
