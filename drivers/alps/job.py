"""An ALPS print job as data: what the encoder writes and the decoder reads back.

A job is one sheet: a header (resolution, media, paper, page size, transfer mode) and an ordered
list of passes, each one ribbon over the whole sheet, the first pass at the bottom (the white
underbase), with a backfeed between passes so registration holds, and one eject at the end.

A pass's plane is either a whole (rows, cols) bool array or a :class:`BandedPlane`, which makes
its rows band by band when the encoder asks for them, so a sheet need never be whole in memory;
:meth:`Pass.bands` gives either as bands of rows.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Pass", "AlpsJob", "BandedPlane", "BAND_ROWS"]

#: Rows of a plane made or read at once unless told otherwise (the encoder's default band): a
#: band of an A4 page at 600 dpi is 2.5 MB of bool.
BAND_ROWS = 512


@dataclass(frozen=True)
class BandedPlane:
    """A plane made band by band, top to bottom, on demand.

    Attributes
    ----------
    shape : (rows, cols)
        The whole plane's size.
    make_bands : callable (band_rows: int) -> iterator of (n_k, cols) bool
        Each call makes the plane afresh, top to bottom, in bands of ``band_rows`` rows (the
        last may be shorter); the bands add up to ``rows``.
    """

    shape: tuple[int, int]
    make_bands: Callable[[int], Iterator[np.ndarray]]

    def bands(self, band_rows: int) -> Iterator[np.ndarray]:
        """The plane in bands of ``band_rows`` rows, top to bottom."""
        return self.make_bands(max(1, int(band_rows)))

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        """The whole plane, (rows, cols) bool (made now, :data:`BAND_ROWS` rows at a time)."""
        whole = np.zeros(self.shape, bool)
        top = 0
        for band in self.bands(BAND_ROWS):
            whole[top:top + band.shape[0]] = band
            top += band.shape[0]
        return whole if dtype is None else whole.astype(dtype)


@dataclass
class Pass:
    """One ribbon pass.

    Attributes
    ----------
    ink : str
        Ink name, a key of :data:`drivers.alps.opcodes.SELECT_CODE` (e.g. ``"white"``).
    plane : (rows, cols) bool array or BandedPlane
        Dots to deposit, in sheet coordinates (rows down the feed direction, at the job's dpi),
        already placed on the sheet and mirrored if the film is printed face down. True = ink.
    """

    ink: str
    plane: np.ndarray | BandedPlane

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the plane."""
        if isinstance(self.plane, BandedPlane):
            return self.plane.shape
        return np.shape(self.plane)

    def bands(self, band_rows: int | None = None) -> Iterator[np.ndarray]:
        """The plane in bands of ``band_rows`` rows, top to bottom (None: one band, the whole)."""
        rows = self.shape[0]
        step = max(1, rows if band_rows is None else int(band_rows))
        if isinstance(self.plane, BandedPlane):
            return self.plane.bands(step)
        plane = np.asarray(self.plane)
        return (plane[r:r + step] for r in range(0, rows, step))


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
