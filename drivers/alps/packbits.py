"""PackBits run-length coding of RGL raster rows (spec 1.2).

Each control byte ``c`` is followed by data:

* ``0 <= c <= 127``: ``c + 1`` literal bytes follow;
* ``0x81 <= c <= 0xFF``: the next byte is repeated ``257 - c`` times (2 to 128);
* ``0x80``: never emitted; rejected by the decoder (TIFF treats it as a no-op, the printer's
  firmware is not known to).

:func:`packbits_rows` encodes many rows at once, byte for byte as :func:`packbits_encode`
(the RGL encoder uses it for a whole pass, then picks per row the shorter form).

The encoder finds runs with numpy and groups them with one rule: a run of 3 or more bytes is a
repeat; a run of 2 is a repeat unless a literal is pending (joining it to the literal costs the
same 2 bytes and saves the next literal's control byte), single bytes are literals. The output is
valid PackBits but not byte-identical to ppmtomd's ``packbits()`` in every corner case (ppmtomd,
for example, splits a literal followed by a run of 3 as ``literal+1, repeat 2``); the printer
decodes either. The raw-or-packed choice (packed only if strictly shorter) is the encoder's.
"""

from __future__ import annotations

import numpy as np

__all__ = ["packbits_encode", "packbits_decode", "packbits_rows", "PackBitsError"]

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


def _segments(rows: np.ndarray, lengths: np.ndarray):
    """The segments :func:`packbits_encode` makes of many rows at once (the same runs, pairs
    and grouping): the rows end to end (``flat``), and per segment its start in ``flat``, its
    length, whether it is a repeat, and its row."""
    rows = np.asarray(rows, np.uint8)
    lengths = np.asarray(lengths, np.int64)
    flat = rows[np.arange(rows.shape[1])[None, :] < lengths[:, None]]   # the rows, end to end
    row_start = np.concatenate(([0], np.cumsum(lengths)[:-1]))
    first = np.zeros(flat.size, bool)
    first[row_start] = True
    new_run = first.copy()
    new_run[1:] |= flat[1:] != flat[:-1]
    starts = np.flatnonzero(new_run)
    run_len = np.diff(np.append(starts, flat.size))
    run_first = first[starts]                                  # a row's first run
    run_row = np.cumsum(run_first) - 1
    rep = run_len >= 3
    two = run_len == 2
    # a pair repeats unless a literal is pending: take the repeat flag of the last run in the
    # row that is not a pair (True when there is none; a row's first run stands for "none")
    last = np.maximum.accumulate(np.where(~two | run_first, np.arange(starts.size), -1))
    rep = rep | (two & np.where(two[last], True, rep[last]))
    new_seg = rep | run_first
    new_seg[1:] |= rep[:-1]
    seg_len = np.bincount(np.cumsum(new_seg) - 1, weights=run_len).astype(np.int64)
    return flat, starts[new_seg], seg_len, rep[new_seg], run_row[new_seg]


def packbits_rows(rows: np.ndarray, lengths: np.ndarray) -> tuple[bytes, np.ndarray]:
    """:func:`packbits_encode` of many rows at once, byte for byte, with numpy.

    Parameters
    ----------
    rows : (n, w) uint8
        Rows, each used up to its length.
    lengths : (n,) int
        Bytes of each row to encode (1 <= length <= w).

    Returns
    -------
    data : bytes
        The encoded rows end to end.
    offsets : (n + 1,) int64
        Row ``i`` is ``data[offsets[i]:offsets[i + 1]]``.
    """
    n = np.size(lengths)
    if n == 0:
        return b"", np.zeros(1, np.int64)
    flat, seg_start, seg_len, seg_rep, seg_row = _segments(rows, lengths)
    chunks = -(-seg_len // _MAX)
    cost = np.where(seg_rep, 2 * chunks, seg_len + chunks)
    seg_out = np.concatenate(([0], np.cumsum(cost)[:-1]))
    out = np.empty(int(cost.sum()), np.uint8)
    # chunk c of a segment: its size (the last two of a repeat 128 m + 1 are 127 + 2: never a
    # repeat of one), where it starts in the segment and in the output
    seg_of = np.repeat(np.arange(seg_len.size), chunks)
    c = np.arange(seg_of.size) - np.repeat(np.cumsum(chunks) - chunks, chunks)
    left = seg_len[seg_of] - _MAX * c
    size = np.minimum(left, _MAX)
    odd = seg_rep[seg_of] & (seg_len[seg_of] % _MAX == 1) & (seg_len[seg_of] > 1)
    size = np.where(odd & (left == _MAX + 1), _MAX - 1, size)          # 129 left: 127, then 2
    size = np.where(odd & (left == 1), 2, size)                        # ... the final 2
    into = np.where(seg_rep[seg_of], 2 * c, (_MAX + 1) * c) + seg_out[seg_of]
    rep_chunk = seg_rep[seg_of]
    out[into] = np.where(rep_chunk, 257 - size, size - 1)              # control bytes
    out[into[rep_chunk] + 1] = flat[seg_start[seg_of[rep_chunk]]]      # repeated values
    lit = ~seg_rep                                                     # literal bytes
    lit_seg = np.repeat(np.flatnonzero(lit), seg_len[lit])
    j = np.arange(lit_seg.size) - np.repeat(np.cumsum(seg_len[lit]) - seg_len[lit], seg_len[lit])
    out[seg_out[lit_seg] + j + j // _MAX + 1] = flat[seg_start[lit_seg] + j]
    per_row = np.bincount(seg_row, weights=cost, minlength=n).astype(np.int64)
    return out.tobytes(), np.concatenate(([0], np.cumsum(per_row)))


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
