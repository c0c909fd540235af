"""PackBits run-length coding of RGL raster rows (spec 1.2).

Each control byte ``c`` is followed by data:

* ``0 <= c <= 127``: ``c + 1`` literal bytes follow;
* ``0x81 <= c <= 0xFF``: the next byte is repeated ``257 - c`` times (2 to 128);
* ``0x80``: never emitted; rejected by the decoder (TIFF treats it as a no-op, the printer's
  firmware is not known to).

The encoder finds runs with numpy and groups them with one rule: a run of 3 or more bytes is a
repeat; a run of 2 is a repeat unless a literal is pending (joining it to the literal costs the
same 2 bytes and saves the next literal's control byte), single bytes are literals. The output is
valid PackBits but not byte-identical to ppmtomd's ``packbits()`` in every corner case (ppmtomd,
for example, splits a literal followed by a run of 3 as ``literal+1, repeat 2``); the printer
decodes either. The raw-or-packed choice (packed only if strictly shorter) is the encoder's.
"""

from __future__ import annotations

import numpy as np

__all__ = ["packbits_encode", "packbits_decode", "PackBitsError"]

_MAX = 128  # longest literal and longest repeat


class PackBitsError(ValueError):
    """Malformed PackBits data; the message gives the byte offset in the packed data."""


def _runs(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run starts, lengths and repeat flags of a (n,) uint8 array (n >= 1)."""
    starts = np.concatenate(([0], np.flatnonzero(a[1:] != a[:-1]) + 1))
    lengths = np.diff(np.append(starts, a.size))
    rep = lengths >= 3
    two = lengths == 2
    if two.any():
        idx = np.arange(lengths.size)
        last_other = np.maximum.accumulate(np.where(two, -1, idx))  # last run that is not a pair
        rep |= two & np.where(last_other >= 0, rep[np.maximum(last_other, 0)], True)
    return starts, lengths, rep


def packbits_encode(row: bytes) -> bytes:
    """PackBits-encode one row.

    Parameters
    ----------
    row : bytes
        Raw row bytes (any length; the RGL encoder passes rows with trailing zeros trimmed).

    Returns
    -------
    bytes
        Control/data bytes; ``packbits_decode(packbits_encode(r)) == r`` for every ``r``.
    """
    a = np.frombuffer(bytes(row), dtype=np.uint8)
    if a.size == 0:
        return b""
    starts, lengths, rep = _runs(a)
    # A segment is one repeat run, or a maximal sequence of literal runs.
    new = rep.copy()
    new[0] = True
    new[1:] |= rep[:-1]
    seg = np.flatnonzero(new)
    seg_start = starts[seg]
    seg_end = np.append(seg_start[1:], a.size)
    raw = a.tobytes()
    out = bytearray()
    for s, e, is_rep in zip(seg_start.tolist(), seg_end.tolist(), rep[seg].tolist()):
        if is_rep:
            left, value = e - s, raw[s]
            while left:
                k = min(left, _MAX)
                if left - k == 1:   # never leave a run of one: split 129 as 127 + 2
                    k -= 1
                out += bytes((257 - k, value))
                left -= k
        else:
            for p in range(s, e, _MAX):
                chunk = raw[p:min(p + _MAX, e)]
                out.append(len(chunk) - 1)
                out += chunk
    return bytes(out)


def packbits_decode(data: bytes, expected_len: int | None = None) -> bytes:
    """Expand PackBits data.

    Parameters
    ----------
    data : bytes
        Control/data bytes.
    expected_len : int, optional
        If given, the decoded length must equal it.

    Returns
    -------
    bytes

    Raises
    ------
    PackBitsError
        On a 0x80 control byte, on data that ends inside a literal or before a repeat's value,
        or on a decoded length other than ``expected_len``; the message gives the offset.
    """
    data = bytes(data)
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        c = data[i]
        if c < 0x80:
            k = c + 1
            if i + 1 + k > n:
                raise PackBitsError(f"PackBits: literal of {k} bytes at offset {i} is truncated "
                                    f"({n - i - 1} bytes left)")
            out += data[i + 1:i + 1 + k]
            i += 1 + k
        elif c == 0x80:
            raise PackBitsError(f"PackBits: control byte 0x80 at offset {i} (never valid here)")
        else:
            if i + 1 >= n:
                raise PackBitsError(f"PackBits: repeat control 0x{c:02X} at offset {i} has no "
                                    "value byte (truncated)")
            out += data[i + 1:i + 2] * (257 - c)
            i += 2
        if expected_len is not None and len(out) > expected_len:
            raise PackBitsError(f"PackBits: decoded {len(out)} bytes by offset {i}, more than "
                                f"the expected {expected_len}")
    if expected_len is not None and len(out) != expected_len:
        raise PackBitsError(f"PackBits: decoded {len(out)} bytes, expected {expected_len}")
    return bytes(out)
