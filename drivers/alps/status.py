"""The MD-5500 38-byte status reply: parse it (host) and build it (simulator).

Layout (``shared/specs/alps-rgl.md`` §1.5)::

    02 80 21 00 ss  r0 r0 r0  r1 r1 r1  ...  r10 r10 r10

``ss`` is the state (:class:`~drivers.alps.opcodes.StatusState`); each of the 11 records is 3
bytes whose first byte is a cassette barcode (:data:`~drivers.alps.opcodes.CASSETTE_BARCODE`,
``FF`` = empty). Record :data:`~drivers.alps.opcodes.HEAD_RECORD` (8) is the cassette on the
head; this module treats the other ten as the carousel slots, in record order. Bytes 1-2 of each
record are not understood and are kept raw.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from drivers.transports.errors import ProtocolError

from .opcodes import (CASSETTE_BARCODE, CASSETTE_EMPTY, HEAD_RECORD, STATUS_HEADER, STATUS_LENGTH,
                      STATUS_RECORDS, StatusState)

__all__ = ["PrinterStatus", "parse_status", "encode_status", "ink_for_barcode",
           "barcode_for_ink", "SLOT_RECORDS"]

_INK_BY_BARCODE = {code: ink for ink, code in CASSETTE_BARCODE.items()}
_HEADER_LEN = len(STATUS_HEADER) + 1
#: Status record indices that describe carousel slots (every record but the head's).
SLOT_RECORDS: tuple[int, ...] = tuple(i for i in range(STATUS_RECORDS) if i != HEAD_RECORD)

assert _HEADER_LEN + 3 * STATUS_RECORDS == STATUS_LENGTH


def ink_for_barcode(code: int) -> str | None:
    """Ink name of a cassette barcode; None for ``FF``; ``"barcode-0xNN"`` if unknown."""
    if code == CASSETTE_EMPTY:
        return None
    return _INK_BY_BARCODE.get(code, f"barcode-0x{code:02x}")


def barcode_for_ink(ink: str | int | None) -> int:
    """Barcode byte for an ink name (or a barcode int passed through); None -> ``FF``."""
    if ink is None:
        return CASSETTE_EMPTY
    if isinstance(ink, int):
        if not 0 <= ink <= 0xFF:
            raise ValueError(f"cassette barcode {ink} does not fit a byte")
        return ink
    try:
        return CASSETTE_BARCODE[ink]
    except KeyError:
        raise ValueError(f"unknown ink {ink!r}: known cassettes are "
                         f"{', '.join(sorted(CASSETTE_BARCODE))}") from None


@dataclass(frozen=True)
class PrinterStatus:
    """One parsed status reply.

    Attributes
    ----------
    state : StatusState
    cassettes : tuple of (str or None)
        Ink name per carousel slot (records :data:`SLOT_RECORDS` in order; None = empty).
    head : str or None
        Ink of the cassette on the head (None = none).
    records : tuple of bytes
        The 11 raw 3-byte records.
    raw : bytes
        The whole 38-byte reply.
    """

    state: StatusState
    cassettes: tuple[str | None, ...]
    head: str | None
    records: tuple[bytes, ...] = field(repr=False)
    raw: bytes = field(repr=False)

    @property
    def installed(self) -> tuple[str, ...]:
        """Inks of the cassettes present in the carousel."""
        return tuple(c for c in self.cassettes if c is not None)

    def missing(self, inks: Sequence[str]) -> list[str]:
        """Those of ``inks`` that no carousel slot holds (nor the head)."""
        have = set(self.installed) | ({self.head} if self.head else set())
        return [ink for ink in dict.fromkeys(inks) if ink not in have]

    def describe(self) -> str:
        slots = ", ".join(c or "-" for c in self.cassettes)
        return f"{self.state.name.lower()}; head: {self.head or 'none'}; cassettes: {slots}"


def parse_status(data: bytes, *, device: str = "printer", strict: bool = False) -> PrinterStatus:
    """Parse a 38-byte status reply.

    Parameters
    ----------
    data : bytes
        The reply, exactly :data:`STATUS_LENGTH` bytes.
    device : str
        Named in errors.
    strict : bool
        Also reject cassette barcodes missing from :data:`CASSETTE_BARCODE` (by default they
        are reported as ``"barcode-0xNN"`` so an unlisted cassette, e.g. a foil, does not stop
        printing).

    Raises
    ------
    ProtocolError
        Wrong length, wrong header, unknown state byte (the hex dump is in the message).
    """
    data = bytes(data)
    if len(data) != STATUS_LENGTH:
        raise ProtocolError(device, f"status reply is {len(data)} bytes, expected "
                            f"{STATUS_LENGTH}", data=data)
    if data[:len(STATUS_HEADER)] != STATUS_HEADER:
        raise ProtocolError(device, f"status reply does not start with "
                            f"{STATUS_HEADER.hex(' ')}", data=data)
    code = data[len(STATUS_HEADER)]
    try:
        state = StatusState(code)
    except ValueError:
        raise ProtocolError(device, f"unknown printer state 0x{code:02x} in status", data=data,
                            advice="note the reply and the printer's panel lights, and report "
                                   "them; switch the printer off and on") from None
    records = tuple(data[_HEADER_LEN + 3 * i:_HEADER_LEN + 3 * i + 3]
                    for i in range(STATUS_RECORDS))
    if strict:
        for i, rec in enumerate(records):
            if rec[0] != CASSETTE_EMPTY and rec[0] not in _INK_BY_BARCODE:
                raise ProtocolError(device, f"unknown cassette barcode 0x{rec[0]:02x} in "
                                    f"status record {i}", data=data)
    cassettes = tuple(ink_for_barcode(records[i][0]) for i in SLOT_RECORDS)
    head = ink_for_barcode(records[HEAD_RECORD][0])
    return PrinterStatus(state, cassettes, head, records, data)


def encode_status(state: StatusState | int, cassettes: Sequence[str | int | None] = (),
                  head: str | int | None = None) -> bytes:
    """Build a 38-byte status reply (the simulator's side of :func:`parse_status`).

    Parameters
    ----------
    state : StatusState or int
    cassettes : sequence of (ink name, barcode int or None)
        One per carousel slot, at most ``len(SLOT_RECORDS)`` (10); missing slots are empty.
    head : ink name, barcode int or None
        The cassette on the head.
    """
    if len(cassettes) > len(SLOT_RECORDS):
        raise ValueError(f"at most {len(SLOT_RECORDS)} carousel slots, got {len(cassettes)}")
    codes = [CASSETTE_EMPTY] * STATUS_RECORDS
    for slot, ink in zip(SLOT_RECORDS, cassettes):
        codes[slot] = barcode_for_ink(ink)
    codes[HEAD_RECORD] = barcode_for_ink(head)
    out = bytearray(STATUS_HEADER)
    out.append(int(state) & 0xFF)
    for code in codes:
        out += bytes((code, 0, 0))
    assert len(out) == STATUS_LENGTH
    return bytes(out)
