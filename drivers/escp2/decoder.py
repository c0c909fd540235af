"""ESC/P2 raster decoder: job bytes -> setup values and full-page planes, grammar enforced.

Independent of the encoder: it shares only the opcode table (:mod:`drivers.escp2.opcodes`) and
the PackBits expander (:func:`drivers.alps.packbits.packbits_decode`), so a round trip checks
the encoder rather than echoing it. Source: ``shared/specs/escp2.md``. It reads what real
drivers send (the structure of Gutenprint 5.3.4's R1800, R2400 and Pro 4880 streams), not only
what :mod:`drivers.escp2.encoder` writes.

**Tokens** (:func:`next_token`, :func:`tokenize`): at each offset the table names the command;
``ESC (`` commands carry n16, which must be the size of one of the command's layouts; ``ESC i``
data is walked control byte by control byte until ``bytes * lines`` are filled (a run that would
overfill is an overrun). An ``ESC ( c`` command the table does not know is a token with
``known=False`` (its n16 says where it ends). In remote mode, two capital letters + n16 + params
up to ``1B 00 00 00``; remote commands the table does not know are tokens with ``known=False``.
Anything else is an :class:`Escp2DecodeError` naming the byte offset and the bytes there;
``truncated`` is True when the data ended inside a command or before the job's end.

**Grammar** (:func:`decode_job`): optional pre-init (first only); ``ESC @``, repeated as often as
it comes before the first setup command (the pre-init's own ``ESC @`` and another, as real
drivers send); remote blocks only before the first setup command; setup commands in any order,
each at most once (``(G``, ``(U``, ``(S`` required before the raster); raster section
(``ESC(V``, ``ESC(v``, ``ESC($``, ``ESC i``, CR); one ``FF``; ``ESC @``; and, iff the job opened
remote mode, a closing remote block; nothing after. Unknown remote commands (anywhere in remote
mode) and unknown ``ESC ( c`` commands in the setup are skipped and listed in
:attr:`DecodedEscp2.skipped`; an unknown command in the raster section is an error (it might
move the head, and a picture drawn without it would be wrong).

**Positions**: ``ESC(V`` = top margin (``(c``) + n vertical units, ``ESC(v`` adds n, ``ESC($``
= n horizontal units from the left edge. Resolutions: dpi = base / divisor of ``ESC(U`` (1-byte
form: 3600 / unit), so positions are dots. ``(D r v h`` sets the band geometry: row ``j`` of an
``ESC i`` band lands ``j * row_pitch`` rows below the vertical position and pixel ``k``
``k * column_pitch`` columns right of the horizontal position, with ``row_pitch = v * dpi_y / r``
and ``column_pitch = h * dpi_x / r`` (whole dots, else an error; 1 and 1 without ``(D``). So a
180 dpi head (``(D 14400 80 ..``) at 720 rows per inch prints every 4th row, and the driver
fills the rest with further passes moved by ``ESC(v`` (interleaving); under printer weave
(``(i 01``) drivers declare the raster pitch and send 1-line bands. A band moves the horizontal
position to its right end; CR moves it to 0. Dots of a band land in the planes with ``max``
(re-printed dots are counted in ``overprinted_dots``); a non-zero dot outside the page is an
error. A colour byte equal to ``white_code`` (unverified, from the profile) is ``"white"``, even
when real drivers use it for another ink (:data:`~drivers.escp2.opcodes.ALTERNATE_COLOR_CODES`:
0x40 is the R1800's black), which :attr:`DecodedEscp2.notes` then says.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from drivers.alps.packbits import PackBitsError, packbits_decode

from .opcodes import (ALTERNATE_COLOR_CODES, BY_PREFIX, COLOR_CODES, COMPRESSION_PACKBITS, CR,
                      ESC, FF, PRE_INIT, RASTER_SECTION, REMOTE_BY_NAME, REMOTE_EXIT,
                      SETUP_COMMANDS, WHITE, Command)
from .white import white_code_hazard

__all__ = ["Escp2DecodeError", "Token", "RasterBand", "SkippedCommand", "DecodedEscp2",
           "next_token", "tokenize", "decode_job", "crop", "colour_names"]

_DUMP = 16


class Escp2DecodeError(ValueError):
    """A job that breaks the grammar.

    Attributes
    ----------
    offset : int
        Byte offset at fault.
    truncated : bool
        The data ended inside a command or before the job's end (more bytes could fix it).
    """

    def __init__(self, offset: int, message: str, data: bytes = b"", *, truncated: bool = False):
        near = bytes(data[offset:offset + _DUMP])
        dump = near.hex(" ") if near else "(end of data)"
        if len(data) > offset + _DUMP:
            dump += " ..."
        super().__init__(f"ESC/P2 offset {offset} (0x{offset:X}): {message} [bytes: {dump}]")
        self.offset, self.truncated = offset, truncated


@dataclass(frozen=True)
class Token:
    """One command: table name, parameter values, payload, offset and total length in bytes.

    ``remote`` marks remote-mode commands (name = the two letters; ``payload`` = raw params).
    ``known`` is False for a command the table does not have (an ``ESC ( c`` one is named like
    ``"ESC(m"``, a remote one by its letters; ``payload`` = its raw params, ``values`` empty).
    """

    name: str
    values: tuple
    payload: bytes
    offset: int
    length: int
    remote: bool = False
    known: bool = True


def _short(data: bytes, i: int, what: str) -> Escp2DecodeError:
    return Escp2DecodeError(i, f"{what} is truncated ({len(data) - i} bytes left)", data,
                            truncated=True)


def _params(data: bytes, i: int, start: int, size: int, cmd_name: str, formats) -> tuple:
    """Unpack ``size`` parameter bytes at ``start`` with the layout of that size."""
    fmt = next((f for f in formats if (struct.calcsize(f) if f else 0) == size), None)
    if fmt is None:
        sizes = ", ".join(str(struct.calcsize(f) if f else 0) for f in formats)
        raise Escp2DecodeError(i, f"{cmd_name}: n16 = {size}, expected {sizes}", data)
    return struct.unpack_from(fmt, data, start) if fmt else ()


def _packbits_extent(data: bytes, start: int, need: int, cmd_at: int) -> int:
    """End offset of the PackBits data at ``start`` that expands to exactly ``need`` bytes."""
    i, got, n = start, 0, len(data)
    while got < need:
        if i >= n:
            raise Escp2DecodeError(cmd_at, f"ESC i data ends after {got} of {need} bytes", data,
                                   truncated=True)
        c = data[i]
        if c == 0x80:
            raise Escp2DecodeError(i, "PackBits control byte 0x80 (not valid here)", data)
        k, step = (c + 1, c + 2) if c < 0x80 else (257 - c, 2)
        if got + k > need:
            raise Escp2DecodeError(i, f"PackBits overrun: control 0x{c:02X} expands to {k} bytes "
                                      f"with {need - got} of the band's {need} left", data)
        if i + step > n:
            raise Escp2DecodeError(cmd_at, "ESC i data is truncated inside a PackBits run", data,
                                   truncated=True)
        got, i = got + k, i + step
    return i


def _remote_token(data: bytes, i: int) -> Token:
    n = len(data)
    if data.startswith(REMOTE_EXIT, i):
        return Token("remote_exit", (), b"", i, len(REMOTE_EXIT), True)
    if n - i < len(REMOTE_EXIT) and REMOTE_EXIT.startswith(data[i:]):
        raise _short(data, i, "remote command")
    letters = bytes(data[i:i + 2])
    name = letters.decode("latin-1")
    if not (letters.isalpha() and letters.isupper()):
        raise Escp2DecodeError(i, f"unknown byte(s) {letters.hex(' ')} in remote mode "
                                  "(expected two capital letters or the exit 1B 00 00 00)", data)
    if i + 4 > n:
        raise _short(data, i, "remote command")
    size = int.from_bytes(data[i + 2:i + 4], "little")
    if i + 4 + size > n:
        raise _short(data, i, f"remote {name}")
    params = bytes(data[i + 4:i + 4 + size])
    cmd = REMOTE_BY_NAME.get(name)
    if cmd is None:                        # two letters + n16 + params: skipped by its length
        return Token(name, (), params, i, 4 + size, True, known=False)
    values = () if cmd.formats is None else _params(data, i, i + 4, size, f"remote {name}",
                                                    cmd.formats)
    return Token(name, values, params, i, 4 + size, True)


def _fixed(cmd: Command, data: bytes, i: int) -> Token:
    start = i + len(cmd.prefix)
    if cmd.paren:
        if start + 2 > len(data):
            raise _short(data, i, cmd.name)
        size = int.from_bytes(data[start:start + 2], "little")
        start += 2
    else:
        size = cmd.sizes()[0]
    if start + size > len(data):
        raise _short(data, i, cmd.name)
    values = _params(data, i, start, size, cmd.name, cmd.formats)
    raw = data[start:start + size]
    if cmd.const is not None and raw != cmd.const:
        raise Escp2DecodeError(i, f"{cmd.name}: parameters {raw.hex(' ')}, expected "
                                  f"{cmd.const.hex(' ')}", data)
    end = start + size
    payload = b""
    if cmd.payload == "packbits":
        color, comp, bits, nbytes, lines = values
        if comp != COMPRESSION_PACKBITS:
            raise Escp2DecodeError(i, f"ESC i compression {comp}: only 1 (PackBits rows) is in "
                                      "this subset", data)
        stop = _packbits_extent(data, end, nbytes * lines, i)
        payload, end = bytes(data[end:stop]), stop
    return Token(cmd.name, values, payload, i, end - i)


def next_token(data: bytes | bytearray, i: int, *, remote: bool = False) -> Token:
    """The command at offset ``i`` (``remote``: parse remote-mode commands).

    ``data`` may be a growing ``bytearray`` (the simulator frames jobs with it).

    Raises
    ------
    Escp2DecodeError
        Unknown byte or command, bad n16, wrong constant parameters, PackBits overrun, or
        ``truncated`` when ``data`` ends inside the command.
    """
    if remote:
        return _remote_token(data, i)
    n, b = len(data), data[i]
    if b in (CR, FF):
        return Token(BY_PREFIX[bytes((b,))].name, (), b"", i, 1)
    if b == 0x00:
        if data.startswith(PRE_INIT, i):
            return Token("pre_init", (), b"", i, len(PRE_INIT))
        if PRE_INIT.startswith(data[i:]):
            raise _short(data, i, "pre-init")
        raise Escp2DecodeError(i, "unknown byte 0x00 (not the pre-init sequence)", data)
    if b != ESC:
        raise Escp2DecodeError(i, f"unknown byte 0x{b:02X} outside any command", data)
    if i + 1 >= n or (data[i + 1] == 0x28 and i + 2 >= n):
        raise _short(data, i, "ESC command")
    prefix = bytes(data[i:i + 3] if data[i + 1] == 0x28 else data[i:i + 2])
    cmd = BY_PREFIX.get(prefix)
    if cmd is None and len(prefix) == 3:
        return _unknown_paren(data, i)
    if cmd is None:
        raise Escp2DecodeError(i, f"unknown command {prefix.hex(' ')} "
                                  f"(ESC {chr(prefix[1])!r}: not length-prefixed, so it cannot "
                                  "be skipped)", data)
    return _fixed(cmd, data, i)


def paren_label(letter: int) -> str:
    """``"ESC(m"`` for an ``ESC ( c`` command (``"ESC(0x07"`` when c is not printable)."""
    return "ESC(" + (chr(letter) if 0x21 <= letter <= 0x7E else f"0x{letter:02X}")


def _unknown_paren(data: bytes, i: int) -> Token:
    """An ``ESC ( c n16 params`` command the table does not know, as a ``known=False`` token."""
    if i + 5 > len(data):
        raise _short(data, i, "ESC ( command")
    size = int.from_bytes(data[i + 3:i + 5], "little")
    if i + 5 + size > len(data):
        raise _short(data, i, paren_label(data[i + 2]))
    return Token(paren_label(data[i + 2]), (), bytes(data[i + 5:i + 5 + size]), i, 5 + size,
                 known=False)


def tokenize(data: bytes) -> Iterator[Token]:
    """All commands of ``data`` in order (remote mode followed; no other grammar)."""
    data = bytes(data)
    i, remote = 0, False
    while i < len(data):
        t = next_token(data, i, remote=remote)
        if t.name == "remote_enter":
            remote = True
        elif t.name == "remote_exit":
            remote = False
        yield t
        i += t.length


@dataclass(frozen=True)
class RasterBand:
    """One ``ESC i`` command as placed: ink, colour byte, position (dots), size, offset.

    Its rows are ``row_pitch`` rows apart and its pixels ``column_pitch`` columns apart (the
    job's ``(D`` geometry, :class:`DecodedEscp2`).
    """

    ink: str
    color: int
    y: int
    x: int
    lines: int
    width: int          # pixels (bytes * 8 / bits, padding included)
    nbytes: int
    offset: int


@dataclass(frozen=True)
class SkippedCommand:
    """A command the table does not know, skipped by its length.

    ``name`` is ``"ESC(m"`` for an ``ESC ( c`` command or ``"remote:IR"`` for a remote one;
    ``params`` its raw parameter bytes; ``offset`` where it starts.
    """

    name: str
    offset: int
    params: bytes


@dataclass
class DecodedEscp2:
    """A job read back.

    Attributes
    ----------
    dpi_x, dpi_y : int
        From ``ESC(U``.
    bits : int or None
        Bits per pixel of the ``ESC i`` bands (None: no band).
    page_width_dots, page_length_dots : int
        From ``(S`` and ``(C`` (``(S`` length when ``(C`` is absent), in dots.
    planes : dict of str to ndarray
        Ink -> (page_length_dots, page_width_dots) uint8 dot values, for every ink with a band.
    commands : list of str
        Command names in order (remote commands as ``"remote:LD"``; ``"remote_exit"``;
        unknown ``ESC ( c`` commands as ``"ESC(m"``).
    remote_commands : list of str
        Remote command names in order (both blocks, known and skipped).
    setup : dict of str to tuple
        Parameter values of each setup command.
    remote : list of (str, bytes)
        Remote commands with their raw parameters.
    bands : list of RasterBand
        The ``ESC i`` commands in order.
    pre_init : bool
        The job began with the 1284.4 exit.
    top_margin_dots : int
        ``(c`` top margin in vertical dots (``ESC(V`` counts from it).
    overprinted_dots : int
        Dots a later band printed where a dot already was.
    row_pitch, column_pitch : int
        Rows between two rows of a band, columns between two pixels of a band (from ``(D``).
    microweave : int or None
        The ``(i`` value (1: printer weave), None without ``(i``.
    skipped : list of SkippedCommand
        Commands the table does not know, skipped by their length, in order.
    notes : list of str
        Things a reader of this job should know (a white code that real drivers use for an ink).
    """

    dpi_x: int
    dpi_y: int
    bits: int | None
    page_width_dots: int
    page_length_dots: int
    planes: dict[str, np.ndarray]
    commands: list[str]
    remote_commands: list[str]
    setup: dict[str, tuple] = field(default_factory=dict)
    remote: list[tuple[str, bytes]] = field(default_factory=list)
    bands: list[RasterBand] = field(default_factory=list)
    pre_init: bool = False
    top_margin_dots: int = 0
    overprinted_dots: int = 0
    row_pitch: int = 1
    column_pitch: int = 1
    microweave: int | None = None
    skipped: list[SkippedCommand] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def skipped_names(self) -> list[str]:
        """Names of the skipped commands, each once, in order of first appearance."""
        return list(dict.fromkeys(c.name for c in self.skipped))


def colour_names(white_code: int | None = None) -> dict[int, str]:
    """Colour byte -> ink name: the table, the bytes other drivers use for its inks
    (:data:`~drivers.escp2.opcodes.ALTERNATE_COLOR_CODES`), and ``white_code`` -> ``"white"``
    (which may take one of the latter, never a table byte)."""
    names = {v: k for k, v in COLOR_CODES.items()}
    names.update({code: ink for code, (ink, _) in ALTERNATE_COLOR_CODES.items()})
    if white_code is not None:
        if not 0 <= int(white_code) <= 0xFF:
            raise ValueError(f"white_code must be a byte 0..255, got {white_code!r}")
        if int(white_code) in COLOR_CODES.values():
            raise ValueError(f"white_code 0x{int(white_code):02X} is already the colour byte of "
                             f"{names[int(white_code)]!r}")
        names[int(white_code)] = WHITE
    return names


def _white_note(white_code: int) -> str | None:
    """What a reader should know about ``white_code`` (None: no driver uses it for an ink)."""
    hazard = white_code_hazard(white_code)
    return None if hazard is None else (f"colour byte 0x{white_code:02X} read as white (the "
                                        f"unverified white_code), but {hazard}")


def _unpack(raw: bytes, lines: int, nbytes: int, bits: int) -> np.ndarray:
    """(lines, nbytes * 8 / bits) dot values from MSB-first packed rows."""
    b = np.unpackbits(np.frombuffer(raw, np.uint8).reshape(lines, nbytes), axis=1)
    if bits == 1:
        return b
    return (b[:, 0::2] << 1) | b[:, 1::2]


def _pitch(t: Token, which: str, value: int, base: int, dpi: int, data: bytes) -> int:
    """Whole dots between two rows (or pixels) of a band: ``value / base`` inch at ``dpi``."""
    if value == 0 or base == 0 or (value * dpi) % base:
        raise Escp2DecodeError(t.offset, f"raster_resolution: {which} pitch {value}/{base}\" is "
                                         f"not a whole number of dots at {dpi} dpi", data)
    return value * dpi // base


class _Reader:
    """Grammar state while walking the tokens of one job."""

    def __init__(self, data: bytes, names: Mapping[int, str], white_code: int | None = None):
        self.data, self.names = data, names
        self.white_note = None if white_code is None else _white_note(int(white_code))
        self.phase = "start"
        self.setup: dict[str, Token] = {}
        self.commands: list[str] = []
        self.remote_names: list[str] = []
        self.remote: list[tuple[str, bytes]] = []
        self.skipped: list[SkippedCommand] = []
        self.notes: list[str] = []
        self.opened_remote = self.closed_remote = self.in_remote = False
        self.pre_init = False
        self.bands: list[RasterBand] = []
        self.planes: dict[str, np.ndarray] = {}
        self.bits: int | None = None
        self.y = self.x = 0
        self.row_pitch = self.column_pitch = 1
        self.overprinted = 0

    def error(self, t: Token | int, message: str, **kw) -> Escp2DecodeError:
        offset = t if isinstance(t, int) else t.offset
        return Escp2DecodeError(offset, message, self.data, **kw)

    # ----------------------------------------------------------------- sections
    def feed(self, t: Token) -> None:
        self.commands.append(f"remote:{t.name}" if t.remote and t.name != "remote_exit"
                             else t.name)
        if t.remote:
            self.feed_remote(t)
        elif t.name == "remote_enter":
            self.enter_remote(t)
        elif not t.known:
            if self.phase != "setup":
                head = bytes(self.data[t.offset:t.offset + 3]).hex(" ")
                raise self.error(t, f"unknown command {head} ({t.name}) in the {self.phase} "
                                    "section: unknown commands are skipped only in the setup "
                                    "(here one may move the head)")
            self.skipped.append(SkippedCommand(t.name, t.offset, t.payload))
        elif self.phase == "start":
            if t.name == "pre_init" and not self.pre_init and t.offset == 0:
                self.pre_init = True
            elif t.name == "reset":
                self.phase = "setup"
            else:
                raise self.error(t, f"a job starts with the pre-init or ESC @, not {t.name}")
        elif self.phase == "setup" and t.name == "reset" and not self.setup:
            pass                               # ESC @ repeated at the start, as drivers send it
        elif self.phase == "setup" and t.name in SETUP_COMMANDS:
            if t.name in self.setup:
                raise self.error(t, f"{t.name} repeated (first at offset "
                                    f"{self.setup[t.name].offset})")
            self.setup[t.name] = t
        elif self.phase in ("setup", "raster") and (t.name in RASTER_SECTION or t.name == "ff"):
            if self.phase == "setup":
                self.begin_raster(t)
            if t.name == "ff":
                self.phase = "end"
            else:
                self.raster(t)
        elif self.phase == "end" and t.name == "reset":
            self.phase = "closed" if self.opened_remote else "done"
        elif self.phase == "done":
            raise self.error(t, f"{t.name} after the end of the job (FF, ESC @"
                                f"{', remote exit' if self.opened_remote else ''})")
        else:
            raise self.error(t, f"{t.name} not allowed in the {self.phase} section")

    def feed_remote(self, t: Token) -> None:
        if t.name == "remote_exit":
            self.in_remote = False
            if self.phase == "closed":
                self.phase = "done"
            return
        self.remote_names.append(t.name)
        self.remote.append((t.name, t.payload))
        if not t.known:
            self.skipped.append(SkippedCommand(f"remote:{t.name}", t.offset, t.payload))

    def enter_remote(self, t: Token) -> None:
        if self.phase == "setup" and not self.setup:
            self.opened_remote = True
        elif self.phase == "closed" and self.opened_remote:
            self.closed_remote = True
        else:
            raise self.error(t, "remote mode only after ESC @ and before ESC(G (the first setup "
                                "command), or at the very end of a job that opened it")
        self.in_remote = True

    def begin_raster(self, t: Token) -> None:
        missing = [n for n in ("graphics", "units", "paper_dimensions") if n not in self.setup]
        if missing:
            raise self.error(t, f"{t.name} before {', '.join(missing)}")
        u = self.setup["units"].values
        if len(u) == 1:
            if u[0] == 0:
                raise self.error(self.setup["units"], "ESC(U unit 0")
            page = vert = horiz = (3600, u[0])
        else:
            if 0 in u:
                raise self.error(self.setup["units"], f"ESC(U divisors/base {u} include 0")
            page, vert, horiz = ((u[3], u[k]) for k in range(3))
        for name, (base, div) in (("vertical", vert), ("horizontal", horiz)):
            if base % div:
                raise self.error(self.setup["units"], f"ESC(U {name} unit {div}/{base}\" is not "
                                                      "a whole dpi")
        self.dpi_y, self.dpi_x = vert[0] // vert[1], horiz[0] // horiz[1]
        if "raster_resolution" in self.setup:
            d = self.setup["raster_resolution"]
            base, v, h = d.values
            self.row_pitch = _pitch(d, "row", v, base, self.dpi_y, self.data)
            self.column_pitch = _pitch(d, "column", h, base, self.dpi_x, self.data)
        base, div = page                       # a page unit is div / base inch
        width_pu, length_pu = self.setup["paper_dimensions"].values
        if "page_length" in self.setup:
            length_pu = self.setup["page_length"].values[0]
        self.width = -(-width_pu * div * self.dpi_x // base)         # ceil: whole dots
        self.length = -(-length_pu * div * self.dpi_y // base)
        top_pu = self.setup["page_format"].values[0] if "page_format" in self.setup else 0
        self.top = top_pu * div * self.dpi_y // base                 # floor
        self.y, self.x = self.top, 0
        self.phase = "raster"

    def raster(self, t: Token) -> None:
        if t.name == "vertical_absolute":
            self.y = self.top + t.values[0]
        elif t.name == "vertical_relative":
            if self.y + t.values[0] < 0:
                raise self.error(t, f"ESC(v {t.values[0]} moves above the page top")
            self.y += t.values[0]
        elif t.name == "horizontal_absolute":
            self.x = t.values[0]
        elif t.name == "cr":
            self.x = 0
        else:
            self.band(t)

    def band(self, t: Token) -> None:
        color, _comp, bits, nbytes, lines = t.values
        if bits not in (1, 2):
            raise self.error(t, f"ESC i bits = {bits}: only 1 or 2 are in this subset")
        if self.bits is not None and bits != self.bits:
            raise self.error(t, f"ESC i bits = {bits} after bands of {self.bits} bits")
        if color not in self.names:
            raise self.error(t, f"unknown colour byte 0x{color:02X} (known: " + ", ".join(
                f"{v}=0x{k:02X}" for k, v in sorted(self.names.items())) +
                "; a white channel needs white_code)")
        self.bits = bits
        ink = self.names[color]
        if ink == WHITE and self.white_note and self.white_note not in self.notes:
            self.notes.append(self.white_note)
        try:
            raw = packbits_decode(t.payload, nbytes * lines)
        except PackBitsError as exc:                   # the tokenizer already walked it
            raise self.error(t, f"ESC i data: {exc}") from None
        dots = _unpack(raw, lines, nbytes, bits)
        width = dots.shape[1]
        y, x, sy, sx = self.y, self.x, self.row_pitch, self.column_pitch
        plane = self.planes.get(ink)
        if plane is None:
            plane = np.zeros((self.length, self.width), np.uint8)
        target = plane[y:y + sy * lines:sy, x:x + sx * width:sx]    # the rows and columns it hits
        inside = dots[:target.shape[0], :target.shape[1]]
        if np.count_nonzero(dots) != np.count_nonzero(inside):
            raise self.error(t, f"ESC i band of {lines} x {width} dots (pitch {sy} rows, {sx} "
                                f"columns) at row {y}, column {x} prints outside the page "
                                f"({self.length} x {self.width} dots)")
        self.planes.setdefault(ink, plane)
        if inside.size:
            self.overprinted += int(np.count_nonzero((target > 0) & (inside > 0)))
            np.maximum(target, inside, out=target)
        self.bands.append(RasterBand(ink, color, y, x, lines, width, nbytes, t.offset))
        self.x = x + sx * width

    def result(self) -> DecodedEscp2:
        if self.in_remote or self.phase != "done":
            where = ("in remote mode" if self.in_remote else
                     "before its closing remote block" if self.phase == "closed" else
                     f"in the {self.phase} section")
            raise self.error(len(self.data), f"job ends {where} (truncated?)", truncated=True)
        weave = self.setup.get("microweave")
        return DecodedEscp2(
            dpi_x=self.dpi_x, dpi_y=self.dpi_y, bits=self.bits, page_width_dots=self.width,
            page_length_dots=self.length, planes=self.planes, commands=self.commands,
            remote_commands=self.remote_names,
            setup={k: v.values for k, v in self.setup.items()}, remote=self.remote,
            bands=self.bands, pre_init=self.pre_init, top_margin_dots=self.top,
            overprinted_dots=self.overprinted, row_pitch=self.row_pitch,
            column_pitch=self.column_pitch, microweave=None if weave is None else weave.values[0],
            skipped=self.skipped, notes=self.notes)


def decode_job(data: bytes, *, white_code: int | None = None) -> DecodedEscp2:
    """Parse and check one ESC/P2 job (see the module docstring for grammar and positions).

    Parameters
    ----------
    data : bytes
        The job as sent to the printer.
    white_code : int, optional
        Colour byte that reads as ``"white"`` (unverified; from the printer profile).

    Returns
    -------
    DecodedEscp2

    Raises
    ------
    Escp2DecodeError
        The first violation, with its byte offset and the bytes there.
    ValueError
        ``white_code`` is not a byte or collides with a table colour (a byte other drivers use
        for an ink is allowed, and noted in :attr:`DecodedEscp2.notes`).
    """
    data = bytes(data)
    reader = _Reader(data, colour_names(white_code), white_code)
    for t in tokenize(data):
        reader.feed(t)
    return reader.result()


def crop(decoded: DecodedEscp2, top_dots: int, left_dots: int, rows: int, cols: int,
         inks=None) -> dict[str, np.ndarray]:
    """The (rows, cols) window at (top_dots, left_dots) of each plane.

    Parameters
    ----------
    decoded : DecodedEscp2
    top_dots, left_dots, rows, cols : int
        Window in page dots (as the job's ``top_dots``, ``left_dots`` and plane shape).
    inks : iterable of str, optional
        Inks to return (zeros for an ink without a band); default: the decoded inks.

    Returns
    -------
    dict of str to (rows, cols) uint8
    """
    names = list(decoded.planes) if inks is None else list(inks)
    out = {}
    for ink in names:
        window = np.zeros((rows, cols), np.uint8)
        plane = decoded.planes.get(ink)
        if plane is not None:
            part = plane[top_dots:top_dots + rows, left_dots:left_dots + cols]
            window[:part.shape[0], :part.shape[1]] = part
        out[ink] = window
    return out
