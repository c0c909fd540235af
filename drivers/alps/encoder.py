"""ALPS RGL encoder: :class:`~drivers.alps.job.AlpsJob` -> job bytes (spec 1.1, 1.2). Pure.

Every command comes from :mod:`drivers.alps.opcodes` through ``command_bytes``; this module only
decides which commands, in which order, with which values:

1. enter RGL; resolution (+ ppmtomd's stray NUL, ``stray_nul=True``); media; paper code; page
   length; page width; cassette list (multiPlane only: one barcode per pass, in print order, as
   ppmtomd 1.6 sends it); x / y shift (only when > 0); curl correction; transfer mode
   (colourPlane for up to 4 passes, multiPlane for 5 to 7, counting repeated passes as ppmtomd
   counts its printing colours); start raster (``00``, as ppmtomd);
2. per pass: select (ink code, flag 0x80 on the last pass only), then its rows; one backfeed
   between consecutive passes (``passes - 1`` of them);
3. end raster, the only eject, leave RGL, reset.

Rows (per pass, as ppmtomd does per plane): packed MSB-first, 1 = deposit; trailing zero bytes
trimmed; an empty row is only counted, and the count goes out as one ``skip_rows`` just before
the next data row; PackBits is used only when strictly shorter than the trimmed row; the
compression command is sent whenever the mode changes, and the mode starts unset at every pass,
so each pass's first data row carries it; rows go out with ``W``, except the image's final row
(row ``H - 1`` of the plane), which goes out with ``V`` (``last_row``) when it holds data: as
ppmtomd 1.6 does, a pass whose last row is blank has no ``V`` at all (``V`` is not moved up to
the last data row); trailing blank rows are never sent.

Bands: each pass's plane is read :data:`BAND_ROWS` rows at a time (:meth:`Pass.bands
<drivers.alps.job.Pass.bands>`: slices of an array, or the bands a
:class:`~drivers.alps.job.BandedPlane` makes as they are asked for), and the row rules run on
one band after the other with what they carry (:class:`_RowState`: the count of blank rows not
yet skipped, the compression mode in force, the plane's final row for ``V``), so the bytes are
the same for every band size, one row or the whole plane (``band_rows=None``), and memory holds
one band of one pass.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from drivers.alps.job import BAND_ROWS, AlpsJob, BandedPlane, Pass
from drivers.alps.opcodes import (CASSETTE_BARCODE, LAST_PASS_FLAG, MEDIA, PAPER, PROCESS_INKS,
                                  RESOLUTION_STRAY_NUL, SELECT_CODE, Compression, Resolution,
                                  TransferMode, command_bytes)
from drivers.alps.packbits import packbits_rows

__all__ = ["encode_job", "encode_rows", "cassette_list", "transfer_mode_for", "MAX_CASSETTES",
           "MAX_PASSES", "COLOUR_PLANE_MAX_PASSES", "BAND_ROWS"]

MAX_CASSETTES = 7
#: A sheet has at most 7 passes (ppmtomd refuses more printing colours; 7 cassettes at most).
MAX_PASSES = 7
#: colourPlane carries up to 4 passes; 5 to 7 go in multiPlane with a cassette list.
COLOUR_PLANE_MAX_PASSES = 4


def cassette_list(inks: Sequence[str]) -> list[int]:
    """The multiPlane cassette list of passes with these inks: one barcode per pass, in order.

    This is ppmtomd 1.6's form: two white passes list the white barcode twice.
    """
    try:
        return [CASSETTE_BARCODE[i] for i in inks]
    except KeyError as exc:
        raise ValueError(f"no cassette barcode is known for ink {exc.args[0]!r}") from None


def transfer_mode_for(n_passes: int) -> TransferMode:
    """colourPlane up to :data:`COLOUR_PLANE_MAX_PASSES` passes, multiPlane above (ppmtomd)."""
    if not 1 <= n_passes <= MAX_PASSES:
        raise ValueError(f"a sheet has 1 to {MAX_PASSES} passes, not {n_passes}")
    return (TransferMode.COLOUR_PLANE if n_passes <= COLOUR_PLANE_MAX_PASSES
            else TransferMode.MULTI_PLANE)


def _check(job: AlpsJob, codes: Mapping[str, int]) -> None:
    """Raise ValueError for anything the printer cannot take or this encoder does not write."""
    if job.dpi not in (300, 600, 1200):
        raise ValueError(f"dpi must be 300, 600 or 1200, got {job.dpi}")
    if job.media not in MEDIA:
        raise ValueError(f"unknown media {job.media!r}; known: {', '.join(MEDIA)}")
    if job.paper not in PAPER:
        raise ValueError(f"unknown paper {job.paper!r}; known: {', '.join(PAPER)}")
    for name in ("page_width_dots", "page_length_dots"):
        v = getattr(job, name)
        if not (isinstance(v, (int, np.integer)) and 0 < v <= 0xFFFF):
            raise ValueError(f"{name} must be an integer in 1..65535, got {v!r}")
    if min(job.x_shift, job.y_shift) < 0:
        raise ValueError("negative shifts are not supported (ppmtomd trims the raster instead)")
    if not job.passes:
        raise ValueError("a job needs at least one pass")
    for k, p in enumerate(job.passes):
        if p.ink not in codes:
            raise ValueError(f"pass {k}: unknown ink {p.ink!r}; known: {', '.join(codes)}")
        if not isinstance(p.plane, BandedPlane):          # a banded plane's bands are checked
            _check_band(np.asarray(p.plane), k, p.ink)    # as they are made
        shape = tuple(p.shape)
        if len(shape) != 2 or shape[1] != job.page_width_dots or shape[0] > job.page_length_dots:
            raise ValueError(f"pass {k} ({p.ink}): plane {shape} does not fit the page "
                             f"({job.page_length_dots} rows x {job.page_width_dots} dots)")
    spot = sorted({p.ink for p in job.passes} - PROCESS_INKS)
    if spot and job.dpi != 600:
        raise ValueError(f"{job.dpi} dpi with spot ink(s) {', '.join(spot)}: the printer prints "
                         "spot inks at 600 dpi (scan pitch from the cassette barcode), so the job "
                         "must be 600 x 600")
    n, mode = len(job.passes), job.transfer_mode
    if n > MAX_PASSES:
        raise ValueError(f"{n} passes: a sheet takes at most {MAX_PASSES}")
    if mode == TransferMode.COLOUR_PLANE:
        if n > COLOUR_PLANE_MAX_PASSES:
            raise ValueError(f"colourPlane takes at most {COLOUR_PLANE_MAX_PASSES} passes, the "
                             f"job has {n}: use multiPlane with a cassette list")
        if job.cassettes:
            raise ValueError("the cassette list is sent in multiPlane jobs only")
    elif mode == TransferMode.MULTI_PLANE:
        inks = [p.ink for p in job.passes]
        expected = [CASSETTE_BARCODE.get(i) for i in inks]
        if list(job.cassettes) != expected:
            raise ValueError(f"multiPlane needs the cassette list of its passes, one barcode per "
                             f"pass in print order ({', '.join(inks)}: {expected}), got "
                             f"{list(job.cassettes)}")
    else:
        raise ValueError(f"transfer mode 0x{mode:02X} is not written by this encoder "
                         "(colourPlane 0x04 or multiPlane 0x08 only: both select each pass)")


def _check_band(band: np.ndarray, k: int, ink: str, cols: int | None = None) -> None:
    """Raise ValueError unless ``band`` is 2-D bool (and ``cols`` wide, when given)."""
    if band.dtype != bool or band.ndim != 2 or (cols is not None and band.shape[1] != cols):
        raise ValueError(f"pass {k} ({ink}): plane must be a 2-D bool array"
                         f"{'' if cols is None else f' of {cols} dots'}, got {band.dtype} "
                         f"{band.shape}")


@dataclass
class _RowState:
    """What the row rules carry from one band of a pass to the next."""

    last_row: int                    # the plane's final row: sent with V when it holds data
    next_row: int = 0                # the plane row the next band starts at
    last_sent: int = -1              # the last data row sent; blank rows since then are counted
    mode: int | None = None          # compression in force (unset at the start of every pass)


def _band_commands(band: np.ndarray, state: _RowState) -> bytes:
    """The row commands of the next band of a pass's rows (the rules of the module docstring).

    Parameters
    ----------
    band : (n, cols) bool
        Plane rows ``state.next_row`` to ``state.next_row + n - 1``; True = deposit.
    state : _RowState
        Updated for the next band.

    Returns
    -------
    bytes
        Compression / skip / ``W`` / ``V`` commands of the band's data rows (a blank row is only
        counted, in ``state``, until a data row follows).
    """
    packed = np.packbits(band, axis=1)             # MSB first
    top = state.next_row
    state.next_row += packed.shape[0]
    nonzero = packed != 0
    data_rows = np.flatnonzero(nonzero.any(axis=1))
    if data_rows.size == 0:
        return b""
    ends = packed.shape[1] - np.argmax(nonzero[:, ::-1], axis=1)  # trim trailing zero bytes
    # every data row PackBits-encoded at once (byte for byte packbits_encode), then per row
    # the shorter form: packed only when strictly shorter than the trimmed raw row
    packed_rows, offsets = packbits_rows(packed[data_rows], ends[data_rows])
    out: list[bytes] = []
    for k, i in enumerate(data_rows.tolist()):
        a, b = int(offsets[k]), int(offsets[k + 1])
        if b - a < ends[i]:
            mode, body = Compression.PACKBITS, packed_rows[a:b]
        else:
            mode, body = Compression.RAW, packed[i, :ends[i]].tobytes()
        if mode != state.mode:
            out.append(command_bytes("compression", mode, 0))
            state.mode = mode
        row = top + i
        if row - state.last_sent > 1:
            out.append(command_bytes("skip_rows", row - state.last_sent - 1))
        out.append(command_bytes("last_row" if row == state.last_row else "row", payload=body))
        state.last_sent = row
    return b"".join(out)


def _pass_rows(p: Pass, k: int, band_rows: int | None) -> bytes:
    """The row commands of pass ``k`` (no select), its plane read ``band_rows`` rows at a time."""
    rows, cols = p.shape
    state = _RowState(last_row=rows - 1)
    out = []
    for band in p.bands(band_rows):
        band = np.asarray(band)
        _check_band(band, k, p.ink, cols)
        out.append(_band_commands(band, state))
    if state.next_row != rows:
        raise ValueError(f"pass {k} ({p.ink}): its bands hold {state.next_row} rows, its plane "
                         f"{rows}")
    return b"".join(out)


def encode_rows(plane: np.ndarray | BandedPlane, band_rows: int | None = None) -> bytes:
    """The row commands of one pass (no select).

    Parameters
    ----------
    plane : (rows, cols) bool, or BandedPlane
        True = deposit; row 0 is the top of the sheet.
    band_rows : int, optional
        Read the plane this many rows at a time (the bytes are the same for every value);
        None: the whole plane at once.

    Returns
    -------
    bytes
        Compression / skip / ``W`` / ``V`` commands; empty for a blank plane. ``V`` only on
        row ``rows - 1``, and only when that row holds data (ppmtomd 1.6).
    """
    return _pass_rows(Pass("", plane), 0, band_rows)


def encode_job(job: AlpsJob, *, stray_nul: bool = True,
               select_codes: Mapping[str, int] | None = None,
               band_rows: int | None = BAND_ROWS) -> bytes:
    """Serialise a job to RGL bytes.

    Parameters
    ----------
    job : AlpsJob
        Planes are (rows <= page_length_dots, page_width_dots) bool in sheet coordinates:
        arrays, or :class:`~drivers.alps.job.BandedPlane` made band by band as they are read.
    stray_nul : bool
        Send ppmtomd's NUL after the resolution command (every golden has it; the OEM driver
        does not).
    select_codes : mapping, optional
        Extra ink name -> select code entries (e.g. a verified ``"based-white"`` code from a
        printer profile); :data:`~drivers.alps.opcodes.SELECT_CODE` otherwise.
    band_rows : int, optional
        Rows of a pass read (and, for a banded plane, made) at a time: memory holds one band of
        one pass; the bytes are the same for every value. None: each plane whole at once.

    Returns
    -------
    bytes

    Raises
    ------
    ValueError
        Unknown names, planes that do not fit the page, spot inks at other than 600 dpi, a
        transfer mode that does not match the inks or cassette list.
    """
    codes = {**SELECT_CODE, **(select_codes or {})}
    _check(job, codes)
    out = [command_bytes("enter_rgl"),
           command_bytes("resolution", Resolution.from_dpi(job.dpi))
           + (RESOLUTION_STRAY_NUL if stray_nul else b""),
           command_bytes("media", *MEDIA[job.media]),
           command_bytes("paper", PAPER[job.paper][0], 0),
           command_bytes("page_length", job.page_length_dots),
           command_bytes("page_width", job.page_width_dots)]
    if job.transfer_mode == TransferMode.MULTI_PLANE:
        out.append(command_bytes("cassettes", len(job.cassettes), 0,
                                 payload=bytes(job.cassettes)))
    if job.x_shift > 0:
        out.append(command_bytes("x_shift", job.x_shift))
    if job.y_shift > 0:
        out.append(command_bytes("y_shift", job.y_shift))
    out += [command_bytes("curl_correction", 0 if job.curl_correction else 1, 0),
            command_bytes("transfer_mode", job.transfer_mode),
            command_bytes("start_raster", 0)]
    last = len(job.passes) - 1
    for k, p in enumerate(job.passes):
        if k:
            out.append(command_bytes("backfeed", 0, 0))
        out.append(command_bytes("select_pass", codes[p.ink], LAST_PASS_FLAG if k == last else 0))
        out.append(_pass_rows(p, k, band_rows))
    out += [command_bytes("end_raster"), command_bytes("eject"), command_bytes("leave_rgl"),
            command_bytes("reset")]
    return b"".join(out)
