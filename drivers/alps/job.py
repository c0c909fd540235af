"""An ALPS print job as data: what the encoder writes and the decoder reads back.

A job is one sheet: a header (resolution, media, paper, page size, transfer mode) and an ordered
list of passes, each one ribbon over the whole sheet, the first pass at the bottom (the white
underbase), with a backfeed between passes so registration holds, and one eject at the end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Pass", "AlpsJob"]


@dataclass
class Pass:
    """One ribbon pass.

    Attributes
    ----------
    ink : str
        Ink name, a key of :data:`drivers.alps.opcodes.SELECT_CODE` (e.g. ``"white"``).
    plane : (rows, cols) bool
        Dots to deposit, in sheet coordinates (rows down the feed direction, at the job's dpi),
        already placed on the sheet and mirrored if the film is printed face down. True = ink.
    """

    ink: str
    plane: np.ndarray


@dataclass
class AlpsJob:
    """One sheet for the ALPS RGL encoder.

    Attributes
    ----------
    dpi : int
        300, 600 or 1200 (1200 x 600; never with white or other spot inks).
    media : str
        Key of :data:`drivers.alps.opcodes.MEDIA` (``"ohp"`` for acetate film).
    paper : str
        Key of :data:`drivers.alps.opcodes.PAPER`.
    page_width_dots, page_length_dots : int
        Printable page size at ``dpi``.
    passes : list of Pass
        In print order; every plane has shape (page_length_dots, page_width_dots) or fewer rows
        (trailing blank rows are never sent).
    transfer_mode : int
        :class:`drivers.alps.opcodes.TransferMode` value.
    curl_correction : bool
        True: let the printer apply curl correction (parameter 0).
    cassettes : list of int
        Cassette barcodes in print order (multiPlane jobs only; empty otherwise).
    x_shift, y_shift : int
        Optional shifts in dots (emitted only when > 0).
    """

    dpi: int
    media: str
    paper: str
    page_width_dots: int
    page_length_dots: int
    passes: list[Pass] = field(default_factory=list)
    transfer_mode: int = 0x04
    curl_correction: bool = True
    cassettes: list[int] = field(default_factory=list)
    x_shift: int = 0
    y_shift: int = 0
