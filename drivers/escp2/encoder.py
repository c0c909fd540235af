"""ESC/P2 raster encoder: :class:`Escp2Job` -> job bytes. Pure (no I/O).

Source: ``shared/specs/escp2.md``. Every command comes from :mod:`drivers.escp2.opcodes`; this
module decides which, in which order, with which values:

1. (pre-init) ``ESC @``; remote mode ``LD``, ``SN``, ``FP`` and exit; ``ESC(G``; ``ESC(U``
   5-byte form (page, vertical, horizontal divisors, base 1440); ``(K``; ``(i``; ``ESC U``;
   ``(s``; ``(e``; ``(C``; ``(c``; ``(S``; ``(D``;
2. the raster, band by band (``band_lines`` rows; the last band may be shorter). A band with no
   dot in any plane is skipped. Before the first printed band ``ESC(V`` sets the absolute
   vertical position, before each later one ``ESC(v`` moves down relatively. In a band, every
   plane with a dot gets ``ESC($`` (absolute horizontal position of its first inked column) and
   ``ESC i color 01 bits bytes16 lines16`` + the rows PackBits-encoded one by one and
   concatenated + CR. The raster spans the band's inked columns only (a tight column range).
   White goes before the colour planes when ``white_first``, after them otherwise; colours in
   :data:`~drivers.escp2.opcodes.INK_ORDER`;
3. ``FF``, ``ESC @``, remote ``LD`` and exit.

Units and positions (the decoder agrees):

- ``ESC(U``: vertical divisor = 1440 / dpi_y, horizontal divisor = 1440 / dpi_x, page divisor
  = 1440 / lcm(dpi_x, dpi_y) (the lcm divides 1440 when both dpis do), so ``ESC(V``/``ESC(v``
  count dots at dpi_y, ``ESC($`` dots at dpi_x from the page's left edge, and page sizes are
  exact in page units;
- ``(c`` top margin 0, bottom = the page length; ``ESC(V`` counts from that top margin;
- ``(D 14400 v h`` with v = 14400 / dpi_y, h = 14400 / dpi_x (the raster pitches; a real head's
  nozzle pitch may differ: the spec gives no values);
- ``ESC i`` does not move vertically; the horizontal position is always set by ``ESC($`` first.

Pixels pack MSB first: 1 bit (on/off) or 2 bits per pixel (variable dot: 1..3 small, medium,
large), the leftmost pixel in the high bits; padding bits are 0. ``white_code`` (the white
plane's colour byte) is **unverified**: it comes from the printer profile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.alps.packbits import packbits_encode

from .opcodes import (BASE_UNIT, COLOR_CODES, COMPRESSION_PACKBITS, INK_ORDER, RASTER_UNIT,
                      WHITE, command_bytes, remote_block, remote_bytes)

__all__ = ["Escp2Job", "encode_job", "job_summary", "pack_rows", "valid_dpis"]

_U32 = 0xFFFFFFFF


def valid_dpis() -> tuple[int, ...]:
    """Resolutions the encoder takes: divisors of 1440 whose ``(D`` pitch fits a byte."""
    return tuple(d for d in range(1, BASE_UNIT + 1)
                 if BASE_UNIT % d == 0 and RASTER_UNIT // d <= 0xFF and RASTER_UNIT % d == 0)


@dataclass
class Escp2Job:
    """One page (one tile) of ESC/P2 raster.

    Attributes
    ----------
    dpi_x, dpi_y : int
        Resolution; each must divide 1440 (the ``ESC(U`` base) and be >= 60 (``(D`` pitch byte).
    planes : dict of str to ndarray
        Ink name -> (rows, cols) integer dot values in 0..2**bits-1, all the same shape; row 0
        is the top of the printed area, col 0 its left.
    bits : int
        1 (on/off) or 2 (variable dot: 1..3 small/medium/large).
    white_code : int or None
        ``ESC i`` colour byte of the ``"white"`` plane (required iff it is present; unverified,
        from the printer profile).
    top_dots, left_dots : int
        Position of row 0 below the page top (dots at dpi_y) and of col 0 right of the left edge
        (dots at dpi_x, the ``ESC($`` unit).
    band_lines : int
        Rows per ``ESC i`` command.
    pre_init, remote : bool
        Send the 1284.4 exit; send the remote-mode blocks.
    white_first : bool
        White bands before the colour bands (white underbase); False for mirrored back-face
        printing.
    page_width_dots, page_length_dots : int or None
        Page size for ``(S``/``(C`` (default: offsets + the planes' shape).
    microweave, print_speed, dot_size : int
        ``(i``, ``(s``, ``(e`` values (profile values; defaults are placeholders).
    unidirectional : bool
        ``ESC U 01`` (True) or ``ESC U 00``.
    sn_params : bytes
        Parameters of the remote ``SN`` command (profile value; the default is a placeholder).
    fp_margin : int
        Remote ``FP`` margin in 1/360" (-80 = borderless).
    """

    dpi_x: int
    dpi_y: int
    planes: dict[str, np.ndarray]
    bits: int = 2
    white_code: int | None = None
    top_dots: int = 0
    left_dots: int = 0
    band_lines: int = 64
    pre_init: bool = True
    remote: bool = True
    white_first: bool = True
    page_width_dots: int | None = None
    page_length_dots: int | None = None
    microweave: int = 0
    unidirectional: bool = True
    print_speed: int = 0
    dot_size: int = 0
    sn_params: bytes = b"\x00\x00\x00"
    fp_margin: int = 0

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the planes."""
        return tuple(np.shape(next(iter(self.planes.values()))))  # type: ignore[return-value]

    def page_size(self) -> tuple[int, int]:
        """(page_length_dots, page_width_dots)."""
        rows, cols = self.shape
        length = self.top_dots + rows if self.page_length_dots is None else self.page_length_dots
        width = self.left_dots + cols if self.page_width_dots is None else self.page_width_dots
        return int(length), int(width)


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _codes(job: Escp2Job) -> dict[str, int]:
    """Ink name -> colour byte of the job's inks, checked."""
    codes = {}
    for ink in job.planes:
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


def _check(job: Escp2Job) -> dict[str, np.ndarray]:
    """Validate the job; return its planes as uint8 arrays."""
    dpis = valid_dpis()
    for name in ("dpi_x", "dpi_y"):
        v = getattr(job, name)
        if not _is_int(v) or v not in dpis:
            raise ValueError(f"{name} must divide {BASE_UNIT} (the ESC(U base) and be >= "
                             f"{dpis[0]}: one of {', '.join(map(str, dpis))}; got {v!r}")
    if job.bits not in (1, 2):
        raise ValueError(f"bits must be 1 (on/off) or 2 (variable dot), got {job.bits!r}")
    if not job.planes:
        raise ValueError("a job needs at least one plane")
    top = 2 ** job.bits - 1
    planes, shape = {}, None
    for ink, plane in job.planes.items():
        a = np.asarray(plane)
        if a.ndim != 2 or not (np.issubdtype(a.dtype, np.integer) or a.dtype == bool):
            raise ValueError(f"plane {ink!r}: expected a 2-D integer array, got {a.dtype} "
                             f"{a.shape}")
        if shape is None:
            shape = a.shape
        elif a.shape != shape:
            raise ValueError(f"plane {ink!r} has shape {a.shape}, the others {shape}: all planes "
                             "must be the same shape")
        if a.size and (a.min() < 0 or a.max() > top):
            raise ValueError(f"plane {ink!r}: values must be 0..{top} for bits={job.bits}, got "
                             f"{a.min()}..{a.max()}")
        planes[ink] = a.astype(np.uint8)
    for name in ("top_dots", "left_dots"):
        v = getattr(job, name)
        if not _is_int(v) or v < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
    if not _is_int(job.band_lines) or not 1 <= job.band_lines <= 0xFFFF:
        raise ValueError(f"band_lines must be 1..65535, got {job.band_lines!r}")
    rows, cols = shape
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
    return planes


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


def _band_raster(color: int, band: np.ndarray, bits: int) -> tuple[int, bytes]:
    """(first inked column, ESC i command + data + CR) of one plane's band (has a dot)."""
    cols = np.flatnonzero(band.any(axis=0))
    x0, x1 = int(cols[0]), int(cols[-1]) + 1
    packed = pack_rows(band[:, x0:x1], bits)
    data = b"".join(packbits_encode(row.tobytes()) for row in packed)
    nbytes, lines = packed.shape[1], packed.shape[0]
    return x0, (command_bytes("raster", color, COMPRESSION_PACKBITS, bits, nbytes, lines,
                              payload=data) + command_bytes("cr"))


def _order(job: Escp2Job) -> list[str]:
    colours = [ink for ink in INK_ORDER if ink in job.planes]
    white = [WHITE] if WHITE in job.planes else []
    return white + colours if job.white_first else colours + white


def _raster(job: Escp2Job, planes: dict[str, np.ndarray], codes: dict[str, int]) -> list[bytes]:
    out: list[bytes] = []
    rows = job.shape[0]
    order = _order(job)
    y = None
    for b in range(0, rows, job.band_lines):
        bands = {ink: planes[ink][b:b + job.band_lines] for ink in order}
        inked = [ink for ink in order if bands[ink].any()]
        if not inked:
            continue                                  # skipped: the next move covers it
        target = job.top_dots + b
        if y is None:
            out.append(command_bytes("vertical_absolute", target))
        else:
            out.append(command_bytes("vertical_relative", target - y))
        y = target
        for ink in inked:
            x0, cmd = _band_raster(codes[ink], bands[ink], job.bits)
            out.append(command_bytes("horizontal_absolute", job.left_dots + x0))
            out.append(cmd)
    return out


def encode_job(job: Escp2Job) -> bytes:
    """Serialise one page to ESC/P2 bytes (see the module docstring for the exact stream).

    Parameters
    ----------
    job : Escp2Job

    Returns
    -------
    bytes

    Raises
    ------
    ValueError
        Unknown ink, white without (or with a colliding) ``white_code``, values out of range for
        ``bits``, mismatched shapes, a dpi that does not divide 1440, bad offsets or sizes.
    """
    codes = _codes(job)
    planes = _check(job)
    length, width = job.page_size()
    page_dpi = math.lcm(job.dpi_x, job.dpi_y)
    length_pu = length * (page_dpi // job.dpi_y)
    width_pu = width * (page_dpi // job.dpi_x)
    grey = set(job.planes) <= {"black", "light-black"}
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
        command_bytes("microweave", job.microweave),
        command_bytes("direction", 1 if job.unidirectional else 0),
        command_bytes("print_speed", job.print_speed),
        command_bytes("dot_size", 0, job.dot_size),
        command_bytes("page_length", length_pu),
        command_bytes("page_format", 0, length_pu),
        command_bytes("paper_dimensions", width_pu, length_pu),
        command_bytes("raster_resolution", RASTER_UNIT, RASTER_UNIT // job.dpi_y,
                      RASTER_UNIT // job.dpi_x),
    ]
    out += _raster(job, planes, codes)
    out += [command_bytes("ff"), command_bytes("reset")]
    if job.remote:
        out.append(remote_block(remote_bytes("LD")))
    return b"".join(out)


def job_summary(job: Escp2Job) -> dict:
    """Dot counts and size of a job.

    Returns
    -------
    dict
        ``{"inks": {ink: {"dots": n, "levels": [n1, n2, n3]}}, "bytes": len(encode_job(job)),
        "page_dots": (length, width)}``; ``levels`` counts values 1..2**bits-1.
    """
    data = encode_job(job)
    inks = {}
    for ink, plane in job.planes.items():
        a = np.asarray(plane).astype(np.int64)
        counts = np.bincount(a.ravel(), minlength=2 ** job.bits)
        inks[ink] = {"dots": int(counts[1:].sum()), "levels": [int(c) for c in counts[1:]]}
    return {"inks": inks, "bytes": len(data), "page_dots": job.page_size()}
