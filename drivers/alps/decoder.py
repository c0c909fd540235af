"""ALPS RGL decoder: job bytes -> header, passes and bool planes, with the grammar enforced.

Independent of the encoder: it shares only the opcode table (:mod:`drivers.alps.opcodes`) and has
its own PackBits expander, so a round trip checks the encoder rather than echoing it.

The bytes are split into commands by :func:`drivers.alps.tokens.tokenize` (table-driven, payloads
consumed whole, so a 0x0C inside a row is data); this module checks the grammar of spec 1.1-1.3,
as listed in :func:`decode_job`, and rebuilds the planes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from drivers.alps.job import AlpsJob, Pass
from drivers.alps.opcodes import (CASSETTE_BARCODE, LAST_PASS_FLAG, MEDIA, PAPER, PROCESS_INKS,
                                  SELECT_CODE, Compression, DotPitch, Resolution, TransferMode)
from drivers.alps.tokens import RglError, Token, tokenize

__all__ = ["RglError", "Token", "DecodedPass", "DecodedJob", "tokenize", "decode_job"]

_HEADER_ORDER = ("resolution", "media", "paper", "page_length", "page_width", "cassettes",
                 "x_shift", "y_shift", "curl_correction", "transfer_mode")
_REQUIRED = {"resolution", "media", "paper", "page_length", "page_width", "transfer_mode"}
_HEADER_EXTRA = {"feed_mode", "lf_adjust", "head_adjust", "print_mode", "reverse_side"}
_RASTER = {"select_pass", "backfeed", "compression", "skip_rows", "row", "last_row"}
_DPI = {int(Resolution.from_dpi(d)): d for d in (300, 600, 1200)}


@dataclass
class DecodedPass:
    """One pass read back: ink name, select code, flag, and its dots.

    The dots are kept as the rows came, 8 to a byte (``packed``, (page_length,
    ceil(page_width / 8)) uint8, MSB first): an A4 pass at 600 dpi is 3.8 MB, not 30 MB as bool.
    :attr:`plane` unpacks the whole (page_length, page_width) bool plane, :meth:`rows` a band.
    ``v_row`` is the row sent with ``V`` (the image's final row), None when the pass has none.
    """

    ink: str
    code: int
    flag: int
    packed: np.ndarray
    width: int
    offset: int
    data_rows: int = 0
    v_row: int | None = None

    @property
    def plane(self) -> np.ndarray:
        """(page_length, page_width) bool, True = deposit (unpacked on every use)."""
        return self.rows(0, self.packed.shape[0])

    def rows(self, r0: int, r1: int) -> np.ndarray:
        """(r1 - r0, page_width) bool: rows ``r0:r1`` of the plane, unpacked."""
        return np.unpackbits(self.packed[r0:r1], axis=1, count=self.width).view(bool)


@dataclass
class DecodedJob(DotPitch):
    """Everything a job says. Shifts in dots; ``extra``: (name, values) of optional commands.

    ``row_dpi`` / ``col_dpi``: rows per inch and dots per inch across (600, 1200 at 1200 dpi).
    """

    dpi: int
    media: str
    paper: str
    page_width_dots: int
    page_length_dots: int
    transfer_mode: int
    curl_correction: bool
    cassettes: list[int]
    x_shift: int
    y_shift: int
    stray_nul: bool
    start_raster: int
    passes: list[DecodedPass]
    ejects: int
    backfeeds: int
    reset: bool
    extra: list[tuple[str, tuple[int, ...]]] = field(default_factory=list)

    def to_job(self) -> AlpsJob:
        """The :class:`AlpsJob` this decodes to, for round-trip comparison.

        Planes are full-page, except that a pass with a ``V`` row ends there (``V`` marks the
        image's final row), so re-encoding gives the same bytes.
        """
        return AlpsJob(dpi=self.dpi, media=self.media, paper=self.paper,
                       page_width_dots=self.page_width_dots,
                       page_length_dots=self.page_length_dots,
                       passes=[Pass(p.ink, p.plane if p.v_row is None else p.plane[:p.v_row + 1])
                               for p in self.passes],
                       transfer_mode=self.transfer_mode, curl_correction=self.curl_correction,
                       cassettes=list(self.cassettes), x_shift=self.x_shift, y_shift=self.y_shift)


def _expand(payload: bytes, offset: int) -> bytes:
    """PackBits expansion, written independently of :mod:`drivers.alps.packbits`."""
    out, i = bytearray(), 0
    while i < len(payload):
        c = payload[i]
        if c == 0x80:
            raise RglError(offset + i, "PackBits control byte 0x80")
        k = c + 1 if c < 0x80 else 257 - c
        take = k if c < 0x80 else 1
        if i + 1 + take > len(payload):
            raise RglError(offset + i, f"PackBits data truncated (control 0x{c:02X})")
        out += payload[i + 1:i + 1 + take] * (1 if c < 0x80 else k)
        i += 1 + take
    return bytes(out)


class _State:
    """The parser's state between tokens (header fields, passes, counters)."""

    def __init__(self, codes: Mapping[int, str]):
        self.codes, self.head, self.extra = codes, {}, []
        self.phase, self.rank, self.stray, self.reset = "start", -1, False, False
        self.passes: list[DecodedPass] = []
        self.ejects = self.backfeeds = 0
        self.pending_backfeed, self.packed = False, None

    def header(self, t: Token) -> None:
        if t.name in _HEADER_EXTRA:
            self.extra.append((t.name, t.values))
            return
        rank = _HEADER_ORDER.index(t.name)
        if t.name in self.head or rank < self.rank:
            raise RglError(t.offset, f"{t.name} out of order or repeated in the header")
        self.rank, self.head[t.name] = rank, t

    def start(self, t: Token) -> None:
        h = self.head
        missing = sorted(_REQUIRED - set(h))
        if missing:
            raise RglError(t.offset, f"start raster before {', '.join(missing)}")
        try:
            self.dpi = _DPI[h["resolution"].values[0]]
            self.media = next(k for k, v in MEDIA.items() if v == h["media"].values)
            self.paper = next(k for k, v in PAPER.items() if v[0] == h["paper"].values[0])
        except (KeyError, StopIteration):
            raise RglError(t.offset, "unknown resolution, media or paper code") from None
        self.width, self.length = h["page_width"].values[0], h["page_length"].values[0]
        self.mode = h["transfer_mode"].values[0]
        if self.mode not in (TransferMode.COLOUR_PLANE, TransferMode.MULTI_PLANE):
            raise RglError(h["transfer_mode"].offset, f"transfer mode 0x{self.mode:02X}: only "
                           "colourPlane (04) and multiPlane (08) jobs, which select every pass")
        if (self.mode == TransferMode.MULTI_PLANE) != ("cassettes" in h):
            raise RglError(t.offset, "a cassette list belongs to multiPlane jobs, and only there")
        self.phase, self.start_param = "raster", t.values[0]

    def finish_pass(self) -> None:
        """The current pass is over (its rows are in its DecodedPass): no rows until a select."""
        self.packed = None

    def select(self, t: Token) -> None:
        code, flag = t.values
        if self.passes and not self.pending_backfeed:
            raise RglError(t.offset, f"pass {len(self.passes) + 1} not preceded by a backfeed")
        if flag not in (0, LAST_PASS_FLAG) or any(q.flag for q in self.passes):
            raise RglError(t.offset, f"select flag 0x{flag:02X}: only the last pass has 0x80")
        if code not in self.codes:
            raise RglError(t.offset, f"unknown select code 0x{code:02X}")
        self.finish_pass()
        self.packed = np.zeros((self.length, (self.width + 7) // 8), np.uint8)  # filled row by row
        self.passes.append(DecodedPass(self.codes[code], code, flag, self.packed, self.width,
                                       t.offset))
        self.row, self.comp, self.v_seen, self.pending_backfeed = 0, None, False, False

    def raster(self, t: Token) -> None:
        if t.name == "select_pass":
            return self.select(t)
        if t.name == "backfeed":
            if not self.passes or self.pending_backfeed:
                raise RglError(t.offset, "backfeed not between two passes")
            self.finish_pass()
            self.pending_backfeed, self.backfeeds = True, self.backfeeds + 1
        elif self.packed is None:
            raise RglError(t.offset, f"{t.name} outside a pass (no select since the last one)")
        elif self.v_seen:
            raise RglError(t.offset, f"{t.name} after the pass's V (last) row")
        elif t.name == "compression":
            if t.values[0] not in (Compression.RAW, Compression.PACKBITS) or t.values[1]:
                raise RglError(t.offset, f"unknown compression mode {t.values}")
            self.comp = t.values[0]
        elif t.name == "skip_rows":
            if self.row + t.values[0] > self.length:
                raise RglError(t.offset, f"skip to row {self.row + t.values[0]} is past the "
                                         f"page ({self.length} rows)")
            self.row += t.values[0]
        else:
            self.data_row(t)

    def data_row(self, t: Token) -> None:
        if self.comp is None:
            raise RglError(t.offset, "row before any compression command in this pass")
        if self.row >= self.length:
            raise RglError(t.offset, f"row {self.row} is past the page ({self.length} rows)")
        start = t.offset + t.length - len(t.payload)
        row = _expand(t.payload, start) if self.comp == Compression.PACKBITS else t.payload
        nbytes, tail = self.packed.shape[1], self.width % 8
        if len(row) > nbytes or (tail and len(row) == nbytes and row[-1] & (0xFF >> tail)):
            raise RglError(t.offset, f"row {self.row} is wider than the page ({self.width} dots)")
        self.packed[self.row, :len(row)] = np.frombuffer(row, np.uint8)
        if t.name == "last_row":
            self.passes[-1].v_row, self.v_seen = self.row, True
        self.row += 1
        self.passes[-1].data_rows += 1

    def check_cassettes(self) -> None:
        """A multiPlane cassette list names the cassettes the passes use, and no others.

        ppmtomd 1.6 lists one barcode per pass (a repeated white twice); a list of the distinct
        cassettes is accepted too, as long as both name the same set.
        """
        if self.mode != TransferMode.MULTI_PLANE:
            return
        t = self.head["cassettes"]
        listed = list(t.payload)
        if t.values[1] or not 0 < len(listed) <= 7:
            raise RglError(t.offset, f"cassette list {t.values}: 1 to 7 barcodes, second byte 00")
        needed = {CASSETTE_BARCODE[p.ink] for p in self.passes if p.ink in CASSETTE_BARCODE}
        unknown = {p.ink for p in self.passes if p.ink not in CASSETTE_BARCODE}
        stray = (set(listed) - needed) if unknown else (set(listed) ^ needed)
        if stray:
            raise RglError(t.offset, f"cassette list {listed} does not name the cassettes of the "
                           f"passes ({', '.join(p.ink for p in self.passes)}: "
                           f"{sorted(needed)})")


def decode_job(data: bytes, *, select_codes: Mapping[str, int] | None = None) -> DecodedJob:
    """Parse and check one RGL job.

    Grammar: enter RGL; header commands in spec order, each at most once (resolution, media,
    paper, page length and width, transfer mode required; feed mode, LF / head adjust, print mode
    and reverse side accepted anywhere in the header, kept in ``extra``); start raster; passes
    (select, rows), exactly one backfeed between consecutive passes; end raster; exactly one
    eject; leave RGL; optional reset (ppmtomd ``-noreset``). Flag 0x80 on the last pass only;
    rows only inside a pass, after a compression command, never past the page (rows, width,
    padding bits); ``V``, when sent, is its pass's last row; never 1200 dpi with a spot ink; a
    multiPlane cassette list names exactly the cassettes the passes use.

    Parameters
    ----------
    data : bytes
        The job as sent to the printer.
    select_codes : mapping, optional
        Extra ink name -> select code entries (as given to the encoder).

    Returns
    -------
    DecodedJob
        Planes are (page_length_dots, page_width_dots) bool, True = deposit (kept packed:
        :class:`DecodedPass`).

    Raises
    ------
    RglError
        The first grammar violation, with its byte offset.
    """
    names = {v: k for k, v in {**SELECT_CODE, **(select_codes or {})}.items()}
    s = _State(names)
    for t in tokenize(data):
        if s.phase == "start":
            if t.name != "enter_rgl":
                raise RglError(t.offset, f"job must start with enter RGL, got {t.name}")
            s.phase = "header"
        elif t.name == "stray_nul":
            s.stray = True
        elif s.phase == "header" and t.name == "start_raster":
            s.start(t)
        elif s.phase == "header" and (t.name in _HEADER_ORDER or t.name in _HEADER_EXTRA):
            s.header(t)
        elif s.phase == "raster" and t.name in _RASTER:
            s.raster(t)
        elif s.phase == "raster" and t.name == "end_raster":
            if s.pending_backfeed or not s.passes:
                raise RglError(t.offset, "end raster without a pass after the last backfeed")
            s.finish_pass()
            s.phase = "end"
        elif t.name == "eject" and s.phase == "end":
            s.ejects += 1
            if s.ejects > 1:
                raise RglError(t.offset, "second eject (a job has exactly one)")
        elif t.name == "leave_rgl" and s.phase == "end" and s.ejects == 1:
            s.phase = "left"
        elif t.name == "reset" and s.phase == "left":
            s.phase, s.reset = "done", True
        elif t.name in _RASTER:
            raise RglError(t.offset, f"raster command {t.name} outside start/end raster")
        elif t.name == "eject":
            raise RglError(t.offset, f"eject in the {s.phase} section (only after end raster)")
        else:
            raise RglError(t.offset, f"{t.name} not allowed in the {s.phase} section")
    if s.phase not in ("left", "done"):
        raise RglError(len(data), f"job ends in the {s.phase} section (truncated?)")
    if not s.passes[-1].flag:
        raise RglError(s.passes[-1].offset, "the last pass lacks the 0x80 flag")
    if s.mode == TransferMode.COLOUR_PLANE and len({p.ink for p in s.passes}) > 4:
        raise RglError(s.head["transfer_mode"].offset, "colourPlane job with more than 4 inks")
    spot = sorted({p.ink for p in s.passes} - PROCESS_INKS)
    if spot and s.dpi != 600:
        raise RglError(s.head["resolution"].offset,
                       f"{s.dpi} dpi with spot ink(s) {', '.join(spot)} (must be 600 x 600)")
    s.check_cassettes()
    if s.backfeeds != len(s.passes) - 1:  # guaranteed by the select/backfeed rules above
        raise RglError(len(data), f"{s.backfeeds} backfeeds for {len(s.passes)} passes")
    h = s.head
    value = lambda name, default: h[name].values[0] if name in h else default  # noqa: E731
    return DecodedJob(
        dpi=s.dpi, media=s.media, paper=s.paper, page_width_dots=s.width,
        page_length_dots=s.length, transfer_mode=s.mode,
        curl_correction=value("curl_correction", 0) == 0,
        cassettes=list(h["cassettes"].payload) if "cassettes" in h else [],
        x_shift=value("x_shift", 0), y_shift=value("y_shift", 0),
        stray_nul=s.stray, start_raster=s.start_param, passes=s.passes, ejects=s.ejects,
        backfeeds=s.backfeeds, reset=s.reset, extra=s.extra)
