"""A PNG written band of rows by band of rows, so a layer never has to be whole in memory.

8-bit RGBA, non-interlaced (PNG specification, ISO/IEC 15948): the rows are filtered with the
*Sub* filter (type 1: each byte less the same channel of the pixel to its left, which turns the
flat runs of a layer into zeros), deflated through one running zlib stream and written as IDAT
chunks as the stream gives them. Pillow (and every other PNG reader) decodes the result; the
tests read it back with Pillow.

:func:`iter_png_rows` reads such a file back band by band (any 8-bit RGBA PNG whose rows use the
None, Sub or Up filter; Average and Paeth reconstruct pixel by pixel and are left to Pillow).

Public objects: :class:`PngRowWriter`, :func:`iter_png_rows`.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np

__all__ = ["PngRowWriter", "iter_png_rows", "PngRowsUnsupported", "PngDamaged"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Deflated bytes gathered before an IDAT chunk is written.
_CHUNK_BYTES = 1 << 20


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def sub_filtered(rows: np.ndarray) -> bytes:
    """Rows of RGBA pixels as PNG scanlines with the Sub filter.

    Parameters
    ----------
    rows : (n, W, 4) uint8

    Returns
    -------
    bytes
        ``n * (1 + 4 W)`` bytes: per row the filter byte 1, then each byte less the byte four
        before it (mod 256).
    """
    n, w, _ = rows.shape
    flat = rows.reshape(n, w * 4)
    out = np.empty((n, 1 + w * 4), np.uint8)
    out[:, 0] = 1
    out[:, 1:5] = flat[:, :4]
    np.subtract(flat[:, 4:], flat[:, :-4], out=out[:, 5:], dtype=np.uint8, casting="unsafe")
    return out.tobytes()


class PngRowWriter:
    """Write an RGBA PNG of known size from bands of rows, top to bottom.

    Parameters
    ----------
    path : path-like
        The file to write (created or truncated).
    width, height : int
        Pixels.
    level : int
        zlib level, 0-9.

    Raises
    ------
    ValueError
        From :meth:`write` when a band has the wrong width or would pass the last row, and
        from :meth:`close` when rows are missing.
    """

    def __init__(self, path: str | os.PathLike, width: int, height: int, level: int = 3):
        if width < 1 or height < 1:
            raise ValueError(f"PNG size must be positive, got {width} x {height}")
        self.path = Path(path)
        self.width, self.height = int(width), int(height)
        self.rows_written = 0
        self._zip = zlib.compressobj(level)
        self._pending: list[bytes] = []
        self._pending_bytes = 0
        self._fh = open(self.path, "wb")
        header = struct.pack(">IIBBBBB", self.width, self.height, 8, 6, 0, 0, 0)
        self._fh.write(_SIGNATURE + _chunk(b"IHDR", header))

    def write(self, rows: np.ndarray) -> None:
        """Append a band of rows, (n, width, 4) uint8."""
        rows = np.asarray(rows)
        if rows.dtype != np.uint8 or rows.ndim != 3 or rows.shape[1:] != (self.width, 4):
            raise ValueError(f"{self.path}: rows must be (n, {self.width}, 4) uint8, got {rows.shape} {rows.dtype}")
        if self.rows_written + rows.shape[0] > self.height:
            raise ValueError(f"{self.path}: {self.rows_written + rows.shape[0]} rows for a {self.height}-row image")
        self._add(self._zip.compress(sub_filtered(rows)))
        self.rows_written += rows.shape[0]

    def _add(self, data: bytes, flush: bool = False) -> None:
        if data:
            self._pending.append(data)
            self._pending_bytes += len(data)
        if self._pending_bytes >= _CHUNK_BYTES or (flush and self._pending_bytes):
            self._fh.write(_chunk(b"IDAT", b"".join(self._pending)))
            self._pending, self._pending_bytes = [], 0

    def close(self) -> None:
        """Finish the stream and the file (every row must have been written)."""
        if self._fh.closed:
            return
        try:
            if self.rows_written != self.height:
                raise ValueError(f"{self.path}: {self.rows_written} of {self.height} rows written")
            self._add(self._zip.flush(), flush=True)
            self._fh.write(_chunk(b"IEND", b""))
        finally:
            self._fh.close()

    def abandon(self) -> None:
        """Close the file unfinished (its folder is being thrown away)."""
        self._fh.close()

    def __enter__(self) -> "PngRowWriter":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abandon()


class PngRowsUnsupported(ValueError):
    """A PNG the row reader does not take (not 8-bit RGBA, interlaced, or rows filtered with
    Average or Paeth, which reconstruct pixel by pixel): read it whole instead."""


class PngDamaged(ValueError):
    """A PNG whose chunks or image data are damaged (the message says how)."""


def _chunks(fh):
    """(kind, data) of every chunk, CRCs checked."""
    while True:
        head = fh.read(8)
        if len(head) < 8:
            raise PngDamaged("the file ends before its IEND chunk")
        length, kind = struct.unpack(">I4s", head)
        if length > 1 << 31:
            raise PngDamaged(f"a {kind!r} chunk claims {length} bytes")
        data = fh.read(length)
        crc = fh.read(4)
        if len(data) < length or len(crc) < 4:
            raise PngDamaged("the file ends inside a chunk")
        if struct.unpack(">I", crc)[0] != zlib.crc32(kind + data) & 0xFFFFFFFF:
            raise PngDamaged(f"the CRC of a {kind.decode('latin-1')!r} chunk does not match")
        yield kind, data
        if kind == b"IEND":
            return


def _unfilter(filtered: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """Rows (n, 1 + 4 W) of filter byte + filtered RGBA bytes -> (n, 4 W) uint8, each row after
    the row above (``prior``, (4 W,)); None, Sub and Up only."""
    kinds = filtered[:, 0]
    data = filtered[:, 1:]
    if np.any(kinds > 2):
        raise PngRowsUnsupported("rows filtered with Average or Paeth")
    out = np.empty_like(data)
    n, width4 = data.shape
    if np.all(kinds == 1):  # the writer's own filter: a running sum per channel along the row
        out[:] = np.cumsum(data.reshape(n, width4 // 4, 4), axis=1, dtype=np.uint8).reshape(n, width4)
        return out
    above = prior
    for i in range(n):
        if kinds[i] == 0:
            out[i] = data[i]
        elif kinds[i] == 1:
            out[i] = np.cumsum(data[i].reshape(-1, 4), axis=0, dtype=np.uint8).ravel()
        else:
            np.add(data[i], above, out=out[i], dtype=np.uint8, casting="unsafe")
        above = out[i]
    return out


def iter_png_rows(path: str | os.PathLike, band_rows: int = 256):
    """Bands of rows of an 8-bit RGBA PNG, top to bottom, without decoding the whole image.

    Parameters
    ----------
    path : path-like
    band_rows : int
        Rows per band (the last may be shorter).

    Yields
    ------
    (r0, rows) : int, (n, W, 4) uint8

    Raises
    ------
    PngRowsUnsupported
        Not 8-bit RGBA or interlaced (before any band), or rows with the Average or Paeth
        filter (when the first band holding one is reached: read such a file whole).
    PngDamaged
        Bad signature, chunk CRC, zlib stream, or too few or too many rows.
    OSError
        The file cannot be read.
    """
    with open(path, "rb") as fh:
        if fh.read(8) != _SIGNATURE:
            raise PngDamaged("not a PNG (bad signature)")
        chunks = _chunks(fh)
        kind, data = next(chunks)
        if kind != b"IHDR" or len(data) != 13:
            raise PngDamaged("the first chunk is not a valid IHDR")
        width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", data)
        if depth != 8 or colour != 6 or interlace != 0:
            raise PngRowsUnsupported(f"{depth}-bit colour type {colour}, interlace {interlace} (not 8-bit RGBA)")
        stride = 1 + 4 * width
        inflate = zlib.decompressobj()
        pending = bytearray()
        prior = np.zeros(4 * width, np.uint8)
        r0 = 0
        band_bytes = stride * band_rows
        for kind, data in chunks:
            if kind != b"IDAT":
                continue
            while data:  # inflate at most a band at a time: a chunk may hold far more rows
                try:
                    pending += inflate.decompress(data, max(band_bytes - len(pending), 1))
                except zlib.error as exc:
                    raise PngDamaged(f"damaged image data ({exc})") from None
                data = inflate.unconsumed_tail
                while len(pending) >= band_bytes or (inflate.eof and pending):
                    n = min(band_rows, len(pending) // stride)
                    if n == 0 or r0 + n > height:
                        raise PngDamaged(f"image data for more than its {height} rows, or a partial row")
                    filtered = np.frombuffer(bytes(pending[:n * stride]), np.uint8).reshape(n, stride)
                    del pending[:n * stride]
                    rows = _unfilter(filtered, prior)
                    prior = rows[-1]
                    yield r0, rows.reshape(n, width, 4)
                    r0 += n
        if r0 != height or pending or not inflate.eof:
            raise PngDamaged(f"image data for {r0} of {height} rows")
