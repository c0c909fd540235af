"""ESC/P2 raster encoder: :class:`Escp2Job` -> job bytes. Pure (no I/O).

Source: ``shared/specs/escp2.md``. Every command comes from :mod:`drivers.escp2.opcodes`; this
module decides which, in which order, with which values:

1. (pre-init) ``ESC @``; remote mode ``LD``, ``SN``, ``FP`` and exit; ``ESC(G``; ``ESC(U``
   5-byte form (page, vertical, horizontal divisors, base 1440); ``(K``; ``(i``; ``ESC U``;
   ``(s``; ``(e``; ``(C``; ``(c``; ``(S``; ``(D``;
2. the raster, pass by pass (the weave below), made band by band (below). A pass with no dot
   in any plane is skipped. Before the first printed pass ``ESC(V`` sets the absolute vertical
   position, before each later one ``ESC(v`` moves down relatively (from the last printed pass,
   in an earlier band or this one). In a pass, every plane with a dot gets ``ESC($``
   (absolute horizontal position of its first inked column) and ``ESC i color 01 bits bytes16
   lines16`` + the rows PackBits-encoded one by one and concatenated + CR. The raster spans the
   pass's inked columns only (a tight column range). White goes before the colour planes when
   ``white_first``, after them otherwise; colours in :data:`~drivers.escp2.opcodes.INK_ORDER`;
3. ``FF``, ``ESC @``, remote ``LD``, ``JE`` (end of job, as real drivers close a job) and exit.

**Weave.** An ``ESC i`` band of n lines prints its rows one nozzle pitch apart, and ``(D``
tells the printer that pitch, so the two must agree with the head. Two forms, both as
Gutenprint drives Epson heads:

- ``weave="printer"`` (the default): ``(i 01`` asks the printer to weave, ``(D`` gives the
  raster pitch (14400 / dpi_y) and every band is 1 line (the Pro 4880 stream). A 1-line band
  lands on one row whatever the head's nozzle pitch is, so this form does not depend on head
  geometry the project does not know (no public source gives the Direct Jet's head): the safe
  form. ``band_lines`` is not used.
- ``weave="interleave"``: ``(i 00``, ``(D`` gives the head's true nozzle pitch
  (``nozzle_pitch_dpi``, e.g. 180 on the R1800 and R2400: ``(D 14400 80 ..``), and the host
  fills the rows between nozzles with further passes: with ``s = dpi_y / nozzle_pitch_dpi``,
  a group of ``s * band_lines`` rows is printed in ``s`` passes, pass ``k`` taking rows ``k,
  k + s, k + 2s, ...`` (``band_lines`` nozzles), each pass ``ESC(v 1`` below the one before.
  Every row is printed by one nozzle, in one pass (no overlap, so a weak nozzle shows as a
  faint row where the printer's own weave would spread it).

**Bands of rows** (of the planes; not the ``ESC i`` bands above). ``Escp2Job.planes`` holds
whole arrays, or :class:`PlaneBands`: the job's inks, the planes' shape and a callable
``planes_for(r0, r1)`` that makes rows ``r0:r1`` of every plane. The raster is made from one
band at a time, top to bottom (:func:`band_windows`: ``band_rows`` rows, rounded up under
interleaving to whole groups of ``s * band_lines`` rows, so that no pass spans two bands;
whole planes are one band). The vertical position of the last printed pass is carried from
band to band, so the stream is byte for byte that of the whole planes while memory holds one
band of planes. The inks and the shape are checked before the header; each band's inks, shape
and dot values when it is made, with the messages whole planes get.

:func:`encode_job` returns the stream; :func:`iter_job` yields it in chunks (the header, one
chunk per band, the trailer). :func:`job_header`, :func:`iter_raster` and :func:`job_trailer`
are those three parts, for a caller that knows the job's inks, and so the ``(K`` colour mode,
only once the raster is made (the flatbed driver's job has the inks that print a dot).

Units and positions (the decoder agrees):

- ``ESC(U``: vertical divisor = 1440 / dpi_y, horizontal divisor = 1440 / dpi_x, page divisor
  = 1440 / lcm(dpi_x, dpi_y) (the lcm divides 1440 when both dpis do), so ``ESC(V``/``ESC(v``
  count dots at dpi_y, ``ESC($`` dots at dpi_x from the page's left edge, and page sizes are
  exact in page units;
- ``(c`` top margin 0, bottom = the page length; ``ESC(V`` counts from that top margin;
- ``(D 14400 v h``: v as above, h = 14400 / dpi_x (each band pixel is one horizontal dot);
- ``ESC i`` does not move vertically; the horizontal position is always set by ``ESC($`` first.

Pixels pack MSB first: 1 bit (on/off) or 2 bits per pixel (variable dot: 1..3 small, medium,
large), the leftmost pixel in the high bits; padding bits are 0. 2-bit dots need a
variable-dot size in ``(e`` (0x10-0x12, Gutenprint's values; 0x10 by default): ``(e 00 00``
selects no variable-dot mode. ``white_code`` (the white plane's colour byte) is **unverified**:
it comes from the printer profile (:mod:`drivers.escp2.white` says what the placeholder 0x40 is
on real Epson engines).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from drivers.alps.packbits import packbits_encode

from .opcodes import (BASE_UNIT, COLOR_CODES, COMPRESSION_PACKBITS, INK_ORDER, MICROWEAVE_OFF,
                      MICROWEAVE_ON, RASTER_UNIT, VARIABLE_DOT_SIZES, WHITE, command_bytes,
                      remote_block, remote_bytes)

__all__ = ["Escp2Job", "PlaneBands", "band_windows", "encode_job", "iter_job", "job_header",
           "iter_raster", "job_trailer", "job_summary", "pack_rows", "valid_dpis", "WEAVES"]

_U32 = 0xFFFFFFFF
#: The weave forms (see the module docstring).
WEAVES = ("printer", "interleave")


def valid_dpis() -> tuple[int, ...]:
    """Resolutions the encoder takes: divisors of 1440 whose ``(D`` pitch fits a byte."""
    return tuple(d for d in range(1, BASE_UNIT + 1)
                 if BASE_UNIT % d == 0 and RASTER_UNIT // d <= 0xFF and RASTER_UNIT % d == 0)


@dataclass(frozen=True)
class PlaneBands:
    """A job's planes made band by band, so that no whole plane is ever in memory.

    Attributes
    ----------
    inks : tuple of str
        The job's inks, as the keys of whole planes would be: they set the ``(K`` colour mode,
        the colour bytes checked before the header and the order of the planes in a pass.
    shape : (int, int)
        (rows, cols) of the whole planes, dots.
    planes_for : callable (r0, r1) -> mapping of str to ndarray
        Rows ``r0:r1`` of the planes: ink -> (r1 - r0, cols) integer dot values in
        0..2**bits-1. An ink left out has no dot in these rows. Called once per band, top to
        bottom, with the rows of :func:`band_windows`.
    band_rows : int
        Rows per band (the last one may hold fewer); under interleaving rounded up to whole
        groups of ``s * band_lines`` rows.
    """

    inks: tuple[str, ...]
    shape: tuple[int, int]
    planes_for: Callable[[int, int], Mapping[str, np.ndarray]]
    band_rows: int


@dataclass
class Escp2Job:
    """One page (one tile) of ESC/P2 raster.

    Attributes
    ----------
    dpi_x, dpi_y : int
        Resolution; each must divide 1440 (the ``ESC(U`` base) and be >= 60 (``(D`` pitch byte).
    planes : dict of str to ndarray, or PlaneBands
        Ink name -> (rows, cols) integer dot values in 0..2**bits-1, all the same shape; row 0
        is the top of the printed area, col 0 its left. Or the same planes band by band
        (:class:`PlaneBands`).
    bits : int
        1 (on/off) or 2 (variable dot: 1..3 small/medium/large).
    white_code : int or None
        ``ESC i`` colour byte of the ``"white"`` plane (required iff it is present; unverified,
        from the printer profile).
    top_dots, left_dots : int
        Position of row 0 below the page top (dots at dpi_y) and of col 0 right of the left edge
        (dots at dpi_x, the ``ESC($`` unit).
    band_lines : int
        ``weave="interleave"``: nozzles per pass (rows per ``ESC i`` command, at most the
        head's nozzle count). Not used by printer weave (1-line bands).
    pre_init, remote : bool
        Send the 1284.4 exit; send the remote-mode blocks.
    white_first : bool
        White bands before the colour bands (white underbase); False for mirrored back-face
        printing.
    page_width_dots, page_length_dots : int or None
        Page size for ``(S``/``(C`` (default: offsets + the planes' shape).
    weave : {"printer", "interleave"}
        Printer weave with 1-line bands (the safe default) or host interleaving at the head's
        nozzle pitch (see the module docstring).
    nozzle_pitch_dpi : int or None
        ``weave="interleave"``: the head's nozzle pitch in nozzles per inch (180 on the R1800
        and R2400); it must divide dpi_y and 14400 with ``14400 / pitch`` <= 255. Not used by
        printer weave.
    print_speed : int
        ``(s`` value (profile value; the default is a placeholder).
    dot_size : int or None
        ``(e`` value; None: 0x10 for 2-bit dots (a variable-dot size, which 2-bit dots require:
        0x10-0x12), 0 for 1-bit dots (a placeholder).
    unidirectional : bool
        ``ESC U 01`` (True) or ``ESC U 00``.
    sn_params : bytes
        Parameters of the remote ``SN`` command (profile value; the default is a placeholder).
    fp_margin : int
        Remote ``FP`` margin in 1/360" (-80 = borderless).
    """

    dpi_x: int
    dpi_y: int
    planes: dict[str, np.ndarray] | PlaneBands
    bits: int = 2
    white_code: int | None = None
    top_dots: int = 0
    left_dots: int = 0
    band_lines: int = 64
    weave: str = "printer"
    nozzle_pitch_dpi: int | None = None
    pre_init: bool = True
    remote: bool = True
    white_first: bool = True
    page_width_dots: int | None = None
    page_length_dots: int | None = None
    unidirectional: bool = True
    print_speed: int = 0
    dot_size: int | None = None
    sn_params: bytes = b"\x00\x00\x00"
    fp_margin: int = 0

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the planes."""
        if isinstance(self.planes, PlaneBands):
            return tuple(self.planes.shape)  # type: ignore[return-value]
        return tuple(np.shape(next(iter(self.planes.values()))))  # type: ignore[return-value]

    @property
    def inks(self) -> tuple[str, ...]:
        """The job's inks: the keys of the whole planes, or :attr:`PlaneBands.inks`."""
        if isinstance(self.planes, PlaneBands):
            return tuple(self.planes.inks)
        return tuple(self.planes)

    def page_size(self) -> tuple[int, int]:
        """(page_length_dots, page_width_dots)."""
        rows, cols = self.shape
        length = self.top_dots + rows if self.page_length_dots is None else self.page_length_dots
        width = self.left_dots + cols if self.page_width_dots is None else self.page_width_dots
        return int(length), int(width)

    def row_pitch(self) -> int:
        """Rows between two rows of one ``ESC i`` band (1 under printer weave)."""
        if self.weave == "printer":
            return 1
        return self.dpi_y // self.nozzle_pitch_dpi

    def dot_size_value(self) -> int:
        """The ``(e`` value sent (``dot_size`` or its default for ``bits``)."""
        if self.dot_size is not None:
            return self.dot_size
        return VARIABLE_DOT_SIZES[0] if self.bits == 2 else 0


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _codes(job: Escp2Job) -> dict[str, int]:
    """Ink name -> colour byte of the job's inks, checked."""
    codes = {}
    for ink in job.inks:
        if ink == WHITE:
            if job.white_code is None:
                raise ValueError("a 'white' plane needs white_code (the ESC i colour byte of the "
                                 "white channel, from the printer profile: it is unverified)")
            if not _is_int(job.white_code) or not 0 <= job.white_code <= 0xFF:
                raise ValueError(f"white_code must be a byte 0..255, got {job.white_code!r}")
            clash = [k for k, v in COLOR_CODES.items() if v == job.white_code]
            if clash:
                raise ValueError(f"white_code 0x{job.white_code:02X} is already the colour byte "
                                 f"of {clash[0]!r}")
            codes[ink] = int(job.white_code)
        elif ink in COLOR_CODES:
            codes[ink] = COLOR_CODES[ink]
        else:
            raise ValueError(f"unknown ink {ink!r}: use one of {', '.join(COLOR_CODES)} or "
                             f"{WHITE!r} (with white_code)")
    return codes


def _integer_plane(ink: str, plane: ArrayLike) -> np.ndarray:
    """``plane`` as an array, checked to be 2-D and of integers (or bools)."""
    a = np.asarray(plane)
    if a.ndim != 2 or not (np.issubdtype(a.dtype, np.integer) or a.dtype == bool):
        raise ValueError(f"plane {ink!r}: expected a 2-D integer array, got {a.dtype} {a.shape}")
    return a


def _check_planes_layout(job: Escp2Job) -> None:
    """The inks and shapes of the planes (what the header needs), not their dot values."""
    if not job.inks:
        raise ValueError("a job needs at least one plane")
    if isinstance(job.planes, PlaneBands):
        bands = job.planes
        if len(bands.shape) != 2 or not all(_is_int(v) and v >= 0 for v in bands.shape):
            raise ValueError(f"PlaneBands.shape must be (rows, cols) of integers >= 0, got "
                             f"{bands.shape!r}")
        if not _is_int(bands.band_rows) or bands.band_rows < 1:
            raise ValueError(f"PlaneBands.band_rows must be an integer >= 1, got "
                             f"{bands.band_rows!r}")
        return
    shape = None
    for ink, plane in job.planes.items():
        a = _integer_plane(ink, plane)
        if shape is None:
            shape = a.shape
        elif a.shape != shape:
            raise ValueError(f"plane {ink!r} has shape {a.shape}, the others {shape}: all planes "
                             "must be the same shape")


def _check(job: Escp2Job) -> dict[str, int]:
    """Validate the job but for the planes' dot values (checked band by band,
    :func:`_band_planes`); return its colour bytes (:func:`_codes`)."""
    codes = _codes(job)
    dpis = valid_dpis()
    for name in ("dpi_x", "dpi_y"):
        v = getattr(job, name)
        if not _is_int(v) or v not in dpis:
            raise ValueError(f"{name} must divide {BASE_UNIT} (the ESC(U base) and be >= "
                             f"{dpis[0]}: one of {', '.join(map(str, dpis))}; got {v!r}")
    if job.bits not in (1, 2):
        raise ValueError(f"bits must be 1 (on/off) or 2 (variable dot), got {job.bits!r}")
    _check_planes_layout(job)
    for name in ("top_dots", "left_dots"):
        v = getattr(job, name)
        if not _is_int(v) or v < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
    if not _is_int(job.band_lines) or not 1 <= job.band_lines <= 0xFFFF:
        raise ValueError(f"band_lines must be 1..65535, got {job.band_lines!r}")
    _check_weave(job)
    size = job.dot_size_value()
    if not _is_int(size) or not 0 <= size <= 0xFF:
        raise ValueError(f"dot_size must be a byte 0..255, got {size!r}")
    if job.bits == 2 and size not in VARIABLE_DOT_SIZES:
        raise ValueError(f"2-bit (variable) dots need a variable-dot size in (e: one of "
                         f"{', '.join(f'0x{v:02X}' for v in VARIABLE_DOT_SIZES)} (Gutenprint's "
                         f"values), got 0x{size:02X}")
    rows, cols = job.shape
    length, width = job.page_size()
    if length < job.top_dots + rows or width < job.left_dots + cols:
        raise ValueError(f"page {length} x {width} dots (length x width) is smaller than the "
                         f"planes {rows} x {cols} at offset ({job.top_dots}, {job.left_dots})")
    if -(-job.bits * cols // 8) > 0xFFFF:
        raise ValueError(f"{cols} columns at {job.bits} bits do not fit ESC i's bytes16")
    if not -0x8000 <= job.fp_margin <= 0x7FFF:
        raise ValueError(f"fp_margin {job.fp_margin} does not fit 16 bits")
    page_scale = math.lcm(job.dpi_x, job.dpi_y)
    if max(length * page_scale // job.dpi_y, width * page_scale // job.dpi_x) > _U32:
        raise ValueError("page too large for 32-bit page units")
    return codes


def _band_planes(job: Escp2Job, band: Mapping[str, np.ndarray],
                 rows: tuple[int, int]) -> dict[str, np.ndarray]:
    """Check one band's planes as whole planes are checked (inks, shape, dot values).

    Parameters
    ----------
    job : Escp2Job
    band : mapping of str to (r1 - r0, cols) integer array
        What ``planes_for(r0, r1)`` gave.
    rows : (r0, r1)
        The band's rows of the whole planes.

    Returns
    -------
    dict of str to (r1 - r0, cols) uint8
        The band's planes, in the order of ``job.inks`` (inks the band left out: none).
    """
    expected = (rows[1] - rows[0], job.shape[1])
    top = 2 ** job.bits - 1
    unlisted = [ink for ink in band if ink not in job.inks]
    if unlisted:
        raise ValueError(f"rows {rows[0]}:{rows[1]} have a plane {unlisted[0]!r} the job does not "
                         f"list (its inks: {', '.join(job.inks)})")
    planes = {}
    for ink in job.inks:
        if ink not in band:
            continue
        a = _integer_plane(ink, band[ink])
        if a.shape != expected:
            raise ValueError(f"plane {ink!r} has shape {a.shape} in rows {rows[0]}:{rows[1]}, "
                             f"expected {expected}: a band holds its rows of every plane")
        if a.size and (a.min() < 0 or a.max() > top):
            raise ValueError(f"plane {ink!r}: values must be 0..{top} for bits={job.bits}, got "
                             f"{a.min()}..{a.max()}")
        planes[ink] = a.astype(np.uint8, copy=False)
    return planes


def _check_weave(job: Escp2Job) -> None:
    if job.weave not in WEAVES:
        raise ValueError(f"weave must be one of {', '.join(WEAVES)}, got {job.weave!r}")
    if job.weave == "printer":
        return
    p = job.nozzle_pitch_dpi
    if not _is_int(p) or p <= 0:
        raise ValueError("weave='interleave' needs nozzle_pitch_dpi, the head's nozzle pitch in "
                         f"nozzles per inch (180 on the R1800 and R2400), got {p!r}")
    if job.dpi_y % p or RASTER_UNIT % p or RASTER_UNIT // p > 0xFF:
        raise ValueError(f"nozzle_pitch_dpi {p} must divide dpi_y ({job.dpi_y}) and "
                         f"{RASTER_UNIT} (the (D base) with {RASTER_UNIT} / pitch <= 255")


def pack_rows(values: np.ndarray, bits: int) -> np.ndarray:
    """Pack dot values MSB first.

    Parameters
    ----------
    values : (rows, cols) uint8
        Dot values in 0..2**bits-1.
    bits : {1, 2}
        Bits per pixel.

    Returns
    -------
    (rows, ceil(bits * cols / 8)) uint8
        Packed rows; the leftmost pixel in the high bits, padding bits 0.
    """
    v = np.asarray(values, dtype=np.uint8)
    if bits == 1:
        return np.packbits(v.astype(bool), axis=1)
    b = np.empty((v.shape[0], 2 * v.shape[1]), dtype=np.uint8)
    b[:, 0::2] = v >> 1
    b[:, 1::2] = v & 1
    return np.packbits(b, axis=1)


def _esc_i(color: int, rows: np.ndarray, bits: int, x0: int, x1: int) -> bytes:
    """ESC i command + data + CR of columns ``x0:x1`` (its inked ones) of one plane's rows of a
    pass."""
    packed = pack_rows(rows[:, x0:x1], bits)
    data = b"".join(packbits_encode(row.tobytes()) for row in packed)
    nbytes, lines = packed.shape[1], packed.shape[0]
    return (command_bytes("raster", color, COMPRESSION_PACKBITS, bits, nbytes, lines,
                          payload=data) + command_bytes("cr"))


class _InkedColumns:
    """First and last inked column of every row of a plane (rows without a dot: none)."""

    def __init__(self, plane: np.ndarray):
        dots = plane > 0
        self.any = dots.any(axis=1)
        cols = plane.shape[1]
        self.first = np.where(self.any, dots.argmax(axis=1), cols)
        self.last = np.where(self.any, cols - 1 - dots[:, ::-1].argmax(axis=1), -1)

    def span(self, rows: slice) -> tuple[int, int]:
        """(x0, x1): the inked columns of these rows (x0 < x1 when any row has a dot)."""
        return int(self.first[rows].min()), int(self.last[rows].max()) + 1


def _order(job: Escp2Job) -> list[str]:
    colours = [ink for ink in INK_ORDER if ink in job.inks]
    white = [WHITE] if WHITE in job.inks else []
    return white + colours if job.white_first else colours + white


def _pass_group(job: Escp2Job) -> int:
    """Rows in a group of passes (which print these rows and no others): 1 under printer weave,
    ``s * band_lines`` under interleaving."""
    return 1 if job.weave == "printer" else job.row_pitch() * job.band_lines


def band_windows(job: Escp2Job) -> list[tuple[int, int]]:
    """The rows ``(r0, r1)`` of each band of the raster, top to bottom.

    Bands hold ``band_rows`` rows (:class:`PlaneBands`; whole planes are one band) rounded up to
    whole groups of passes (:func:`_pass_group`), so every pass lies in one band; the last band
    holds the rows left. Needs a checked job.
    """
    rows = job.shape[0]
    wanted = job.planes.band_rows if isinstance(job.planes, PlaneBands) else max(rows, 1)
    group = _pass_group(job)
    step = -(-wanted // group) * group
    return [(r0, min(r0 + step, rows)) for r0 in range(0, rows, step)]


def _passes(job: Escp2Job, rows: int) -> list[slice]:
    """The rows of each pass of a band of ``rows`` rows that starts a group, top to bottom: one
    row each under printer weave; under interleaving, rows ``k, k + s, ...`` of each group of
    ``s * band_lines`` rows."""
    if job.weave == "printer":
        return [slice(r, r + 1) for r in range(rows)]
    s, group = job.row_pitch(), _pass_group(job)
    return [slice(g + k, min(g + group, rows), s)
            for g in range(0, rows, group) for k in range(s) if g + k < rows]


def _whole_planes_as_bands(job: Escp2Job) -> PlaneBands:
    """The job's planes as :class:`PlaneBands` (whole planes: views of their rows)."""
    if isinstance(job.planes, PlaneBands):
        return job.planes
    whole = {ink: np.asarray(plane) for ink, plane in job.planes.items()}
    return PlaneBands(tuple(whole), job.shape,
                      lambda r0, r1: {ink: plane[r0:r1] for ink, plane in whole.items()},
                      max(job.shape[0], 1))


def _raster(job: Escp2Job, codes: dict[str, int]) -> Iterator[bytes]:
    """The raster, one chunk per band (:func:`band_windows`), of a checked job; no band's planes
    are referenced once its chunk is made."""
    order, bands = _order(job), _whole_planes_as_bands(job)
    y = None                            # dots below the page top of the last printed pass
    for r0, r1 in band_windows(job):
        planes = _band_planes(job, bands.planes_for(r0, r1), (r0, r1))
        chunk, y = _band_raster(job, codes, order, planes, (r0, r1), y)
        del planes                      # before the next band is made
        yield chunk


def _band_raster(job: Escp2Job, codes: dict[str, int], order: list[str],
                 planes: dict[str, np.ndarray], rows: tuple[int, int],
                 y: int | None) -> tuple[bytes, int | None]:
    """The passes of one band: ``ESC(V``/``ESC(v`` to each pass that prints, then its planes.

    Parameters
    ----------
    job, codes, order
        The checked job, its colour bytes, its inks in pass order (:func:`_order`).
    planes : dict of str to (r1 - r0, cols) uint8
        The band's planes (inks without a dot may be missing).
    rows : (r0, r1)
        The band's rows of the whole planes; r0 starts a pass group (:func:`band_windows`).
    y : int or None
        Dots below the page top of the last pass printed before the band (None: none yet).

    Returns
    -------
    chunk : bytes
    y : int or None
        The same after the band.
    """
    columns = {ink: _InkedColumns(planes[ink]) for ink in order if ink in planes}
    out: list[bytes] = []
    for pass_rows in _passes(job, rows[1] - rows[0]):
        inked = [ink for ink, ink_columns in columns.items() if ink_columns.any[pass_rows].any()]
        if not inked:
            continue                                  # skipped: the next move covers it
        target = job.top_dots + rows[0] + pass_rows.start
        if y is None:
            out.append(command_bytes("vertical_absolute", target))
        else:
            out.append(command_bytes("vertical_relative", target - y))
        y = target
        for ink in inked:
            x0, x1 = columns[ink].span(pass_rows)
            out.append(command_bytes("horizontal_absolute", job.left_dots + x0))
            out.append(_esc_i(codes[ink], planes[ink][pass_rows], job.bits, x0, x1))
    return b"".join(out), y


def _header(job: Escp2Job) -> bytes:
    """Everything before the raster; a checked job."""
    length, width = job.page_size()
    page_dpi = math.lcm(job.dpi_x, job.dpi_y)
    length_pu = length * (page_dpi // job.dpi_y)
    width_pu = width * (page_dpi // job.dpi_x)
    grey = set(job.inks) <= {"black", "light-black"}
    out = [command_bytes("pre_init")] if job.pre_init else []
    out.append(command_bytes("reset"))
    if job.remote:
        out.append(remote_block(remote_bytes("LD"), remote_bytes("SN", params=job.sn_params),
                                remote_bytes("FP", 0, job.fp_margin)))
    out += [
        command_bytes("graphics"),
        command_bytes("units", BASE_UNIT // page_dpi, BASE_UNIT // job.dpi_y,
                      BASE_UNIT // job.dpi_x, BASE_UNIT),
        command_bytes("colour_mode", 0, 1 if grey else 2),
        command_bytes("microweave",
                      MICROWEAVE_ON if job.weave == "printer" else MICROWEAVE_OFF),
        command_bytes("direction", 1 if job.unidirectional else 0),
        command_bytes("print_speed", job.print_speed),
        command_bytes("dot_size", 0, job.dot_size_value()),
        command_bytes("page_length", length_pu),
        command_bytes("page_format", 0, length_pu),
        command_bytes("paper_dimensions", width_pu, length_pu),
        command_bytes("raster_resolution", RASTER_UNIT,
                      RASTER_UNIT * job.row_pitch() // job.dpi_y, RASTER_UNIT // job.dpi_x),
    ]
    return b"".join(out)


def job_header(job: Escp2Job) -> bytes:
    """The stream before the raster: pre-init, reset, remote setup and the setup commands.

    Raises
    ------
    ValueError
        As :func:`encode_job`, for everything but the planes' dot values.
    """
    _check(job)
    return _header(job)


def iter_raster(job: Escp2Job) -> Iterator[bytes]:
    """The raster of the job, one chunk per band (:func:`band_windows`), each band of planes
    made (``PlaneBands.planes_for``) and checked only when its chunk is asked for.

    Raises
    ------
    ValueError
        As :func:`encode_job`: the job's settings at the call, a band's planes when it is made.
    """
    return _raster(job, _check(job))


def job_trailer(job: Escp2Job) -> bytes:
    """The stream after the raster: ``FF``, ``ESC @`` and, with ``remote``, ``LD`` and ``JE``."""
    out = [command_bytes("ff"), command_bytes("reset")]
    if job.remote:
        out.append(remote_block(remote_bytes("LD"), remote_bytes("JE", 0)))
    return b"".join(out)


def iter_job(job: Escp2Job) -> Iterator[bytes]:
    """:func:`encode_job` in chunks: the header, one chunk per band of the raster, the trailer
    (memory holds one band of planes; see the module docstring).

    Raises
    ------
    ValueError
        As :func:`encode_job`: the job's settings at the call, a band's planes when it is made.
    """
    return itertools.chain((job_header(job),), iter_raster(job), (job_trailer(job),))


def encode_job(job: Escp2Job) -> bytes:
    """Serialise one page to ESC/P2 bytes (see the module docstring for the exact stream).

    Parameters
    ----------
    job : Escp2Job
        Whole planes, or :class:`PlaneBands` (the same bytes, made band by band).

    Returns
    -------
    bytes

    Raises
    ------
    ValueError
        Unknown ink, white without (or with a colliding) ``white_code``, values out of range for
        ``bits``, mismatched shapes, a dpi that does not divide 1440, bad offsets or sizes, an
        unknown weave or a nozzle pitch that does not fit it, a dot size 2-bit dots cannot use;
        for :class:`PlaneBands`, also a band's plane of the wrong shape or an ink the job does
        not list.
    """
    return b"".join(iter_job(job))


def job_summary(job: Escp2Job) -> dict:
    """Dot counts and size of a job (:class:`PlaneBands` are made twice: to encode, to count).

    Returns
    -------
    dict
        ``{"inks": {ink: {"dots": n, "levels": [n1, n2, n3]}}, "bytes": len(encode_job(job)),
        "page_dots": (length, width)}``; ``levels`` counts values 1..2**bits-1.
    """
    size = len(encode_job(job))
    bands = _whole_planes_as_bands(job)
    counts = {ink: np.zeros(2 ** job.bits, np.int64) for ink in job.inks}
    for r0, r1 in band_windows(job):
        for ink, plane in _band_planes(job, bands.planes_for(r0, r1), (r0, r1)).items():
            counts[ink] += np.bincount(plane.ravel(), minlength=2 ** job.bits)
    inks = {ink: {"dots": int(c[1:].sum()), "levels": [int(v) for v in c[1:]]}
            for ink, c in counts.items()}
    return {"inks": inks, "bytes": size, "page_dots": job.page_size()}
