"""The one table of the ESC/P2 raster subset: every command the encoder writes and decoder reads.

Source: ``shared/specs/escp2.md`` (no code from any other driver). Command shapes::

    00 00 00 1B 01 "@EJL 1284.4\\n@EJL     \\n"   pre-init: leave IEEE 1284.4 packet mode
    1B c p...                                 ESC + letter + a fixed number of parameter bytes
    1B 28 c n16 p...                          ESC ( letter + n16 (parameter byte count) + params
    1B 69 color comp bits bytes16 lines16 ... ESC i raster header + PackBits data
    0D / 0C                                   CR / FF

Multi-byte numbers are little-endian. A parameter layout is a :mod:`struct` format; an
``ESC (`` command may have several layouts told apart by n16 (e.g. ``ESC(U`` 1-byte and 5-byte
forms); the first one listed is the one the encoder writes.

Remote mode (``ESC(R 08 00 00 "REMOTE1"``) holds remote commands: two ASCII letters + n16 +
params, up to the exit ``1B 00 00 00``. Every remote command has that shape, so a reader skips
the ones it does not know (real streams carry ``IR EX PP MI PH IK``, whose meaning the spec does
not give); likewise an ``ESC ( c`` command it does not know, such as ``ESC(m``, is skipped by
its n16 in the setup section.

Units (as written by :mod:`drivers.escp2.encoder`): ``ESC(U`` 5-byte form ``page, vertical,
horizontal`` divisors and ``base`` = 1440, so a unit is ``divisor / base`` inch and a resolution
``base / divisor`` dpi. ``ESC(V``/``ESC(v`` count vertical units (dots at ``dpi_y``),
``ESC($`` horizontal units (dots at ``dpi_x``), ``(C``/``(c``/``(S`` page units.

``(D r v h``: a band row is ``v / r`` inch below the one before it (the head's nozzle pitch,
or the raster pitch under printer weave ``(i 01``), a band pixel ``h / r`` inch right of the one
before it.

Values the spec names but does not give (``ESC U``, ``(s``, ``SN`` parameters) are profile
values; the encoder's defaults are placeholders. **White**: the spec knows no white channel code
(gutenprint defines none; UV/DTG RIPs keep it secret), so it is not in :data:`COLOR_CODES`: it
is always passed in by the caller and is **unverified**. The profiles' placeholder 0x40 is a
byte real drivers already use (:data:`ALTERNATE_COLOR_CODES`: black on subchannel 4, the
R1800's K).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

__all__ = [
    "ESC", "CR", "FF", "PRE_INIT", "REMOTE_EXIT", "REMOTE_ENTER_PARAMS", "BASE_UNIT",
    "RASTER_UNIT", "Command", "COMMANDS", "BY_NAME", "BY_PREFIX", "SETUP_ORDER", "RASTER_SECTION",
    "SETUP_COMMANDS", "RemoteCommand", "REMOTE_COMMANDS", "REMOTE_BY_NAME", "COLOR_CODES",
    "ALTERNATE_COLOR_CODES", "INK_ORDER", "WHITE", "COMPRESSION_PACKBITS", "MICROWEAVE_OFF",
    "MICROWEAVE_ON", "VARIABLE_DOT_SIZES", "command_bytes", "remote_bytes", "remote_block",
]

ESC = 0x1B
CR = 0x0D
FF = 0x0C
#: Leaves IEEE 1284.4 packet mode (the spec's pre-init, without its trailing ``ESC @``, which is
#: the job's first ``reset``).
PRE_INIT = b"\x00\x00\x00\x1b\x01@EJL 1284.4\n@EJL     \n"
REMOTE_EXIT = b"\x1b\x00\x00\x00"
REMOTE_ENTER_PARAMS = b"\x00REMOTE1"
#: ``ESC(U`` base the encoder writes (units of 1/1440").
BASE_UNIT = 1440
#: ``ESC(D`` base (1/14400").
RASTER_UNIT = 14400
#: ``ESC i`` comp byte: each row PackBits-encoded, rows concatenated. The only one in the subset.
COMPRESSION_PACKBITS = 1
#: ``(i`` values: no printer weave (the host places every row) and printer weave (the printer
#: weaves the rows itself and takes 1-line bands: the Pro 4880 stream).
MICROWEAVE_OFF, MICROWEAVE_ON = 0, 1
#: ``(e 00 size`` values Gutenprint sends for variable (2-bit) dots.
VARIABLE_DOT_SIZES = (0x10, 0x11, 0x12)
#: Ink name of the white plane; its colour byte is the caller's ``white_code`` (unverified).
WHITE = "white"


@dataclass(frozen=True)
class Command:
    """One command of the main (non-remote) table.

    Attributes
    ----------
    name : str
        Identifier used by encoder, decoder and tests.
    prefix : bytes
        Leading bytes: ``ESC`` + letter, ``ESC ( letter``, or a whole fixed string.
    formats : tuple of str
        :mod:`struct` layouts of the parameters; for ``ESC (`` commands ``calcsize`` must equal
        n16 and picks the layout. The first is the one the encoder writes.
    const : bytes or None
        Parameter bytes that must be exactly these (``ESC(G``, remote enter).
    payload : str or None
        ``"packbits"``: the raster data that follows ``ESC i``; None: no payload.
    doc : str
        What it means (from the spec).
    """

    name: str
    prefix: bytes
    formats: tuple[str, ...] = ("",)
    const: bytes | None = None
    payload: str | None = None
    doc: str = ""

    @property
    def paren(self) -> bool:
        """``ESC ( c n16 params`` (True) or a fixed-length command (False)."""
        return len(self.prefix) == 3 and self.prefix[:2] == b"\x1b("

    def sizes(self) -> tuple[int, ...]:
        """Parameter byte counts of the layouts, in order."""
        return tuple(struct.calcsize(f) if f else 0 for f in self.formats)


COMMANDS: tuple[Command, ...] = (
    Command("pre_init", PRE_INIT, doc="exit 1284.4 packet mode (first bytes of a job)"),
    Command("reset", b"\x1b@", doc="ESC @: initialise the printer"),
    Command("remote_enter", b"\x1b(R", ("<8s",), const=REMOTE_ENTER_PARAMS,
            doc="enter remote mode (commands up to 1B 00 00 00)"),
    Command("graphics", b"\x1b(G", ("<B",), const=b"\x01", doc="ESC(G 01 00 01: graphics mode"),
    Command("units", b"\x1b(U", ("<BBBH", "<B"),
            doc="5-byte form: page, vertical, horizontal divisors, base16; 1-byte form: 1/3600\""),
    Command("colour_mode", b"\x1b(K", ("<BB",), doc="00 {1 grey | 2 colour}"),
    Command("microweave", b"\x1b(i", ("<B",), doc="ESC(i n (value: profile)"),
    Command("direction", b"\x1bU", ("<B",), doc="ESC U n: 1 unidirectional, 0 bidirectional"),
    Command("print_speed", b"\x1b(s", ("<B",), doc="ESC(s n (value: profile)"),
    Command("dot_size", b"\x1b(e", ("<BB",), doc="00 size (value: profile)"),
    Command("page_length", b"\x1b(C", ("<I", "<H"), doc="page length, page units"),
    Command("page_format", b"\x1b(c", ("<II", "<HH"), doc="top, bottom margins, page units"),
    Command("paper_dimensions", b"\x1b(S", ("<II", "<HH"), doc="width, length, page units"),
    Command("raster_resolution", b"\x1b(D", ("<HBB",),
            doc="r (14400 or 28800), v, h: band row and pixel pitches v/r, h/r inch"),
    Command("vertical_relative", b"\x1b(v", ("<i", "<h"), doc="move down, vertical units"),
    Command("vertical_absolute", b"\x1b(V", ("<I", "<H"),
            doc="from the top margin, vertical units"),
    Command("horizontal_absolute", b"\x1b($", ("<I",), doc="from the left edge, horizontal units"),
    Command("raster", b"\x1bi", ("<BBBHH",), payload="packbits",
            doc="color comp bits bytes16 lines16 + PackBits rows"),
    Command("cr", bytes((CR,)), doc="carriage return (ends every ESC i band)"),
    Command("ff", bytes((FF,)), doc="form feed: the page is done"),
)

BY_NAME: dict[str, Command] = {c.name: c for c in COMMANDS}
#: Lookup by prefix (the tokenizer's index).
BY_PREFIX: dict[bytes, Command] = {c.prefix: c for c in COMMANDS}

#: The setup commands in the order the encoder writes them (the spec's).
SETUP_ORDER: tuple[str, ...] = (
    "graphics", "units", "colour_mode", "microweave", "direction", "print_speed", "dot_size",
    "page_length", "page_format", "paper_dimensions", "raster_resolution",
)
#: Every setup command (a reader takes them in any order, each at most once).
SETUP_COMMANDS: frozenset[str] = frozenset(SETUP_ORDER)
#: Commands of the raster section (between the setup and FF).
RASTER_SECTION: frozenset[str] = frozenset(
    {"vertical_relative", "vertical_absolute", "horizontal_absolute", "raster", "cr"})


@dataclass(frozen=True)
class RemoteCommand:
    """One remote-mode command: two ASCII letters + n16 + params.

    ``formats`` as in :class:`Command`; None accepts any parameter bytes (kept raw).
    """

    name: str
    formats: tuple[str, ...] | None
    doc: str = ""

    @property
    def letters(self) -> bytes:
        return self.name.encode("ascii")


REMOTE_COMMANDS: tuple[RemoteCommand, ...] = (
    RemoteCommand("LD", ("",), "load defaults"),
    RemoteCommand("SN", None, "media / feed settings (parameters: profile)"),
    RemoteCommand("FP", ("<Bh",), "00 pos16: left margin in 1/360\" (-80 = borderless)"),
    RemoteCommand("CH", None, "head cleaning"),
    RemoteCommand("NC", None, "nozzle check"),
    RemoteCommand("IQ", None, "ink levels query"),
    RemoteCommand("JE", ("<B",), "end of job (JE 01 00 00; last of the closing remote block)"),
)
REMOTE_BY_NAME: dict[str, RemoteCommand] = {c.name: c for c in REMOTE_COMMANDS}

#: ``ESC i`` colour byte per ink (base | subchannel << 4). White is not here: see :data:`WHITE`.
COLOR_CODES: dict[str, int] = {
    "black": 0x00, "magenta": 0x01, "cyan": 0x02, "yellow": 0x04,
    "light-black": 0x10, "light-magenta": 0x11, "light-cyan": 0x12, "red": 0x07,
    "blue": 0x08, "light-light-black": 0x30,
}
#: Further bytes real drivers send for an ink of :data:`COLOR_CODES` (read, never written):
#: byte -> (ink, where it is used). A white code equal to one of them is legal but hazardous.
ALTERNATE_COLOR_CODES: dict[int, tuple[str, str]] = {
    0x40: ("black", "black on subchannel 4, the Epson R1800's K in Gutenprint's streams"),
}
#: Order of the colour planes inside a band (white goes before or after all of them).
INK_ORDER: tuple[str, ...] = tuple(COLOR_CODES)


def _pack(name: str, fmt: str, values: tuple, const: bytes | None) -> bytes:
    if const is not None and not values:
        return const
    if not fmt:
        if values:
            raise ValueError(f"{name} takes no parameters, got {values}")
        return b""
    try:
        return struct.pack(fmt, *values)
    except struct.error as exc:
        raise ValueError(f"{name}: parameters {values} do not fit the layout {fmt!r}: {exc}") \
            from None


def command_bytes(name: str, *values, payload: bytes = b"") -> bytes:
    """Serialise one command of :data:`COMMANDS` in its first (written) layout.

    Parameters
    ----------
    name : str
        A command name.
    *values : int or bytes
        The parameters in layout order (none for a ``const`` command).
    payload : bytes
        Data after the parameters (the ``ESC i`` PackBits rows).

    Raises
    ------
    ValueError
        A value does not fit its field.
    """
    cmd = BY_NAME[name]
    params = _pack(name, cmd.formats[0], values, cmd.const)
    head = cmd.prefix + (len(params).to_bytes(2, "little") if cmd.paren else b"")
    return head + params + bytes(payload)


def remote_bytes(name: str, *values, params: bytes | None = None) -> bytes:
    """Serialise one remote command: letters + n16 + params (``params=`` for raw ones)."""
    cmd = REMOTE_BY_NAME[name]
    if params is None:
        if cmd.formats is None:
            raise ValueError(f"remote {name} takes raw parameter bytes (params=...)")
        params = _pack(name, cmd.formats[0], values, None)
    elif values:
        raise ValueError("give values or params, not both")
    params = bytes(params)
    if len(params) > 0xFFFF:
        raise ValueError(f"remote {name}: {len(params)} parameter bytes do not fit n16")
    return cmd.letters + len(params).to_bytes(2, "little") + params


def remote_block(*commands: bytes) -> bytes:
    """Remote enter + the given serialised remote commands + exit."""
    return command_bytes("remote_enter") + b"".join(commands) + REMOTE_EXIT
