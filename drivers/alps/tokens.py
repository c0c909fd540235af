"""Tokenizer of ALPS RGL job bytes: the commands of :mod:`drivers.alps.opcodes`, no grammar.

At ``ESC`` the fixed commands are tried first (``end_raster`` shares its prefix with
``start_raster`` and ``transfer_mode``), then the parameter families: the prefix, the number of
parameter bytes and the terminator pick the command. Payloads (rows, the cassette list) are
consumed whole, so a 0x0C inside a row is data and only a bare 0x0C outside a payload is an
eject. A NUL is accepted only right after the resolution command (ppmtomd's stray NUL, token
``stray_nul``); any other byte is rejected with its value and offset.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from drivers.alps.opcodes import COMMANDS, ESC, RESOLUTION_STRAY_NUL

__all__ = ["RglError", "Token", "tokenize"]

_FIXED = sorted((c for c in COMMANDS if c.terminator is None), key=lambda c: -len(c.prefix))
_FAMILY = sorted((c for c in COMMANDS if c.terminator is not None), key=lambda c: -len(c.prefix))


class RglError(ValueError):
    """A job that breaks the RGL grammar; ``offset`` is the byte offset at fault."""

    def __init__(self, offset: int, message: str):
        super().__init__(f"RGL offset {offset} (0x{offset:X}): {message}")
        self.offset = offset


@dataclass(frozen=True)
class Token:
    """One command: its table name, parameter values, payload, byte offset and total length."""

    name: str
    values: tuple[int, ...]
    payload: bytes
    offset: int
    length: int


def tokenize(data: bytes) -> Iterator[Token]:
    """Split job bytes into commands (no grammar); raises RglError on unknown bytes."""
    data = bytes(data)
    i, n, prev = 0, len(data), None
    while i < n:
        b = data[i]
        cmd = next((c for c in _FIXED if data.startswith(c.prefix, i)), None)
        if cmd is None and b == ESC:
            for c in _FAMILY:
                end = i + len(c.prefix) + c.n_param_bytes
                if data.startswith(c.prefix, i) and end < n and data[end] == c.terminator:
                    cmd = c
                    break
        if cmd is None:
            if prev == "resolution" and data.startswith(RESOLUTION_STRAY_NUL, i):
                tok = Token("stray_nul", (), b"", i, 1)
            elif b == ESC:
                raise RglError(i, f"unknown or truncated command {data[i:i + 6].hex(' ')}")
            else:
                raise RglError(i, f"unknown byte 0x{b:02X} outside any command")
        else:
            raw = data[i + len(cmd.prefix):i + len(cmd.prefix) + cmd.n_param_bytes]
            vals = (raw[0] | raw[1] << 8,) if cmd.params == "u16" else tuple(raw)
            size = vals[0] if cmd.payload else 0   # "len": u16 byte count; "count": first u8
            if i + cmd.length + size > n:
                raise RglError(i, f"{cmd.name}: payload of {size} bytes is truncated "
                                  f"({n - i - cmd.length} left)")
            tok = Token(cmd.name, vals, data[i + cmd.length:i + cmd.length + size], i,
                        cmd.length + size)
        yield tok
        prev = tok.name
        i += tok.length
