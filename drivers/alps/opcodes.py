"""The one table of the ALPS MD-5000/5500 raster language (RGL) and its USB packet link.

Every byte the encoder writes, the decoder reads and the status parser checks is named here
(facts: ``shared/specs/alps-rgl.md``; no code from any other driver). Commands have one of a few
shapes, all "prefix, parameter bytes, terminator"::

    1B 25 80 41                     fixed (no parameters)
    1B 2A 74 rr 52                  prefix 3, one u8, terminator
    1B 1A a b T                     prefix 2, two u8, terminator T picks the command
    1B 26 6C p p T / 1B 26 61 p p T / 1B 2A 62 p p T
                                    prefix 3, two bytes (a u16 LE or two u8), terminator T
    1B 2A 62 len16 57 + len bytes   as above, followed by a payload of len bytes

so a decoder reads the prefix, skips the parameter bytes and looks the terminator up. Multi-byte
numbers are little-endian.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "Command", "COMMANDS", "BY_NAME", "ESC", "EJECT_BYTE", "LAST_PASS_FLAG", "Resolution", "SELECT_CODE",
    "CASSETTE_BARCODE", "TransferMode", "Compression", "MEDIA", "PAPER", "PAPER_MARGIN_DOTS",
    "LINK", "STATUS_LENGTH", "STATUS_HEADER", "StatusState", "STATUS_RECORDS", "HEAD_RECORD",
    "MAX_CHUNK", "command_bytes", "dot_pitch", "DotPitch",
]

ESC = 0x1B
EJECT_BYTE = 0x0C


@dataclass(frozen=True)
class Command:
    """One RGL command.

    Attributes
    ----------
    name : str
        Identifier used by encoder and decoder.
    prefix : bytes
        Leading bytes (``ESC`` included).
    params : str
        Layout of the parameter bytes between prefix and terminator: ``""`` none, ``"u8"`` one
        byte, ``"u8u8"`` two bytes, ``"u16"`` one little-endian 16-bit value.
    terminator : int or None
        Final byte that identifies the command within its prefix family (None: the prefix is the
        whole command).
    payload : str or None
        ``"len"``: the u16 parameter is the number of data bytes that follow; ``"count"``: the
        first u8 parameter is the number of data bytes that follow; None: no payload.
    """

    name: str
    prefix: bytes
    params: str
    terminator: int | None
    payload: str | None = None

    @property
    def n_param_bytes(self) -> int:
        return {"": 0, "u8": 1, "u8u8": 2, "u16": 2}[self.params]

    @property
    def length(self) -> int:
        """Bytes before any payload."""
        return len(self.prefix) + self.n_param_bytes + (self.terminator is not None)


COMMANDS: tuple[Command, ...] = (
    Command("enter_rgl", b"\x1b\x25\x80\x41", "", None),
    Command("leave_rgl", b"\x1b\x25\x00\x58", "", None),
    Command("reset", b"\x1b\x65", "", None),
    Command("eject", b"\x0c", "", None),
    Command("resolution", b"\x1b\x2a\x74", "u8", 0x52),          # + optional stray 00 (ppmtomd)
    Command("media", b"\x1b\x26\x6c", "u8u8", 0x4D),             # b1 b2
    Command("paper", b"\x1b\x26\x6c", "u8u8", 0x41),             # code, 00
    Command("page_length", b"\x1b\x26\x6c", "u16", 0x50),        # dots
    Command("cassettes", b"\x1b\x26\x6c", "u8u8", 0x43, "count"),  # cnt, 00, then cnt barcodes
    Command("feed_mode", b"\x1b\x26\x6c", "u8u8", 0x48),         # 1 auto / 2 manual, 00
    Command("y_shift", b"\x1b\x26\x6c", "u16", 0x45),
    Command("page_width", b"\x1b\x26\x61", "u16", 0x4D),         # dots
    Command("x_shift", b"\x1b\x26\x61", "u16", 0x4C),
    Command("curl_correction", b"\x1b\x1a", "u8u8", 0x43),       # 0 apply / 1 suppress, 00
    Command("select_pass", b"\x1b\x1a", "u8u8", 0x72),           # select code, flag (80 = last pass)
    Command("backfeed", b"\x1b\x1a", "u8u8", 0x0C),              # 00 00
    Command("lf_adjust", b"\x1b\x1a", "u8u8", 0x4C),
    Command("head_adjust", b"\x1b\x1a", "u8u8", 0x56),
    Command("print_mode", b"\x1b\x1a", "u8u8", 0x55),
    Command("reverse_side", b"\x1b\x1a", "u8u8", 0x41),
    Command("transfer_mode", b"\x1b\x2a\x72", "u8", 0x55),
    Command("start_raster", b"\x1b\x2a\x72", "u8", 0x41),        # 00 (ppmtomd) or 01 (OEM)
    Command("end_raster", b"\x1b\x2a\x72\x43", "", None),
    Command("compression", b"\x1b\x2a\x62", "u8u8", 0x4D),       # 00 raw / 02 packbits, 00
    Command("skip_rows", b"\x1b\x2a\x62", "u16", 0x59),
    Command("row", b"\x1b\x2a\x62", "u16", 0x57, "len"),         # W: a row
    Command("last_row", b"\x1b\x2a\x62", "u16", 0x56, "len"),    # V: the image's final row
)

BY_NAME: dict[str, Command] = {c.name: c for c in COMMANDS}

LAST_PASS_FLAG = 0x80


def command_bytes(name: str, *values: int, payload: bytes = b"") -> bytes:
    """Serialise one command from the table.

    ``values`` are the parameters in order (one for ``u8``/``u16``, two for ``u8u8``). For
    ``payload="len"`` commands the u16 is the payload length and is filled in here when no value
    is given.
    """
    cmd = BY_NAME[name]
    if cmd.payload == "len" and not values:
        values = (len(payload),)
    out = bytearray(cmd.prefix)
    if cmd.params == "u8":
        (v,) = values
        out.append(v & 0xFF)
    elif cmd.params == "u8u8":
        a, b = values
        out += bytes((a & 0xFF, b & 0xFF))
    elif cmd.params == "u16":
        (v,) = values
        if not 0 <= v <= 0xFFFF:
            raise ValueError(f"{name}: {v} does not fit 16 bits")
        out += int(v).to_bytes(2, "little")
    elif values:
        raise ValueError(f"{name} takes no parameters")
    if cmd.terminator is not None:
        out.append(cmd.terminator)
    return bytes(out + payload)


class Resolution(IntEnum):
    """``resolution`` parameter: dots per inch."""

    DPI_300 = 0x02
    DPI_600 = 0x03
    DPI_1200x600 = 0x04

    @classmethod
    def from_dpi(cls, dpi: int) -> "Resolution":
        return {300: cls.DPI_300, 600: cls.DPI_600, 1200: cls.DPI_1200x600}[int(dpi)]


def dot_pitch(dpi: int) -> tuple[int, int]:
    """(rows per inch, dots per inch across) of a job resolution: 1200 is 1200 x 600.

    Code 04 doubles only the width: the head lays 1200 dots per inch across the sheet, the feed
    still advances 600 lines per inch (spec 1.4: at 1200 the paper table doubles the width only).
    """
    if int(dpi) not in (300, 600, 1200):
        raise ValueError(f"dpi must be 300, 600 or 1200, got {dpi}")
    return (600, 1200) if int(dpi) == 1200 else (int(dpi), int(dpi))


class DotPitch:
    """Mixin for anything with a job resolution ``dpi``: its ``row_dpi`` and ``col_dpi``."""

    dpi: int

    @property
    def row_dpi(self) -> int:
        """Rows (feed direction) per inch: 600 for a 1200 x 600 job."""
        return dot_pitch(self.dpi)[0]

    @property
    def col_dpi(self) -> int:
        """Dots per inch across the sheet: 1200 for a 1200 x 600 job."""
        return dot_pitch(self.dpi)[1]


#: ``select_pass`` codes per ink (verified set from the spec).
SELECT_CODE: dict[str, int] = {
    "black": 0x00, "cyan": 0x01, "magenta": 0x02, "yellow": 0x03,
    "metallic-gold": 0x04, "metallic-red": 0x05, "metallic-blue": 0x06, "metallic-silver": 0x07,
    "white": 0x0B, "finish": 0x0E, "primer": 0x10, "econo-black": 0x16,
}

#: Cassette barcodes (a separate numbering, used in the cassette list and in status records).
#: ``finish`` (the ink of select 0x0E) is 19, the Finish II cassette: that is the barcode
#: ppmtomd 1.6 lists for it, in jobs people print with. The spec's table also has 17, the first
#: Finish cassette, kept here as ``finish-1`` (a status record may show it); no job of this
#: driver asks for it, since which select code prints it is not known.
CASSETTE_BARCODE: dict[str, int] = {
    "black": 0, "yellow": 1, "magenta": 2, "cyan": 3, "based-white": 7,
    "metallic-gold": 8, "metallic-silver": 9, "metallic-red": 10, "metallic-blue": 11,
    "ohp-yellow": 13, "ohp-magenta": 14, "ohp-cyan": 15, "white": 16, "finish-1": 17,
    "primer": 18, "finish": 19, "econo-black": 23,
}


class TransferMode(IntEnum):
    SINGLE_PLANE = 0x00
    ECONO_BLACK = 0x01
    COLOUR_PLANE = 0x04   # up to 4 inks
    MULTI_PLANE = 0x08    # 5-7 inks: needs the cassette list


class Compression(IntEnum):
    RAW = 0x00
    PACKBITS = 0x02


#: Media type (b1, b2) by name; ``verified`` per the spec's golden set is noted in the profile.
MEDIA: dict[str, tuple[int, int]] = {
    "plain": (0x00, 0x00), "plain-fine": (0x00, 0x02), "special-ohp": (0x01, 0x01),
    "cardboard": (0x05, 0x00), "postcard": (0x06, 0x00), "ohp": (0x08, 0x01), "ohp-fine": (0x08, 0x00),
    "back-print-film": (0x09, 0x00), "glossy": (0x0F, 0x00),
}

#: Paper code and (width, length) in 600-dpi dots.
PAPER: dict[str, tuple[int, tuple[int, int] | None]] = {
    "custom": (0, None), "executive": (1, (4190, 5660)), "letter": (2, (4940, 5960)),
    "legal": (3, (4940, 7760)), "a4": (4, (4800, 6372)), "b5": (5, (4138, 5430)),
    "postcard": (6, (2202, 3082)),
}

#: Unprintable margins in 600-dpi dots: (left, top); postcard has a 71-dot top margin.
PAPER_MARGIN_DOTS: dict[str, tuple[int, int]] = {"default": (80, 284), "postcard": (80, 71)}

# ------------------------------------------------------------------ the USB packet link (MD-5500)
#: Link bytes. Host -> printer: ``hello`` (expects ACK), ``data`` + len16(payload - 1) + payload
#: (expects ACK), ``status`` (expects a 38-byte status). Printer -> host: ACK, NAK, UNSUPPORTED.
LINK = {
    "hello": b"\x05\xff",
    "data": b"\x02\x01",
    "status": b"\x05\x01",
    "ack": 0x06,
    "nak": 0x15,
    "unsupported": 0x04,
}
MAX_CHUNK = 32764
STATUS_LENGTH = 38
STATUS_HEADER = b"\x02\x80\x21\x00"
STATUS_RECORDS = 11      # 3 bytes each after the 5-byte header
HEAD_RECORD = 8          # the record describing the cassette on the head


class StatusState(IntEnum):
    """Status byte 4 (00 idle, 09 printing, 01 done: partly confirmed on hardware).

    The ``SIM_*`` codes are **simulator-only** (:mod:`drivers.alps.simulator`): the real
    printer's fault codes are unknown. A real printer is not known to send them.
    """

    IDLE = 0x00
    DONE = 0x01
    PRINTING = 0x09
    SIM_REJECTED = 0xE0     # simulator only: the job did not decode (a real printer misprints)
    SIM_RIBBON_OUT = 0xE1   # simulator only: the ribbon on the head ran out / cassette missing


#: Cassette byte of an empty status record (no cassette in that slot / on the head).
CASSETTE_EMPTY = 0xFF
__all__ += ["CASSETTE_EMPTY"]

#: The stray NUL ppmtomd sends right after the ``resolution`` command (its sprintf terminator):
#: every golden contains it, the OEM driver omits it; decoders accept it there and only there.
RESOLUTION_STRAY_NUL = b"\x00"

#: Inks that may print at 1200 x 600 dpi. Every other ink (white, metallics, finish, primer) is a
#: spot ink: the printer takes its scan pitch from the cassette barcode and prints it at 600 dpi,
#: so a job with any spot ink must be 600 x 600 (spec 1.3).
PROCESS_INKS: frozenset[str] = frozenset({"black", "cyan", "magenta", "yellow", "econo-black"})
__all__ += ["RESOLUTION_STRAY_NUL", "PROCESS_INKS"]
