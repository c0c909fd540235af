"""Photoshop image resources that name a TIFF's extra channels as spot inks.

A TIFF's extra samples carry no name: RIPs learn that the fourth (or fifth) channel is the white
spot ink from the Photoshop image resources stored in TIFF tag 34377 (``shared/specs/hotfolder.md``:
Harlequin reads 0x03EF/0x0435, 0x042B, 0x03EE and 0x041D; without them a RIP may print the channel
as black; ONYX wants the channel named exactly ``Spot 1``). The block is a sequence of resources::

    "8BIM"  id:u16  name: Pascal string padded to even length (00 00 when empty)
            size:u32  data (size bytes, padded to even length)

all big-endian. The resources written here, one entry per extra channel:

==========  ========================  ================================================
``0x03EE``  alpha channel names       Pascal strings (length byte + Latin-1/MacRoman)
``0x0415``  Unicode alpha names       u32 length (with the trailing NUL) + UTF-16BE
``0x041D``  alpha identifiers         u32 each
``0x03EF``  display info (old)        colour space u16, 4 x u16 colour, opacity u16,
                                      kind u8, pad u8 (14 bytes)
``0x0435``  display info              u32 version 1, then 13 bytes per channel (the
                                      same fields without the pad)
``0x042B``  alternate spot colours    u16 version 1, u16 count, then channel id u32,
                                      colour space u16 + 4 x u16 colour
==========  ========================  ================================================

Colour space 0 is RGB with 16-bit components; kind 2 is "spot"; opacity is a percentage.

Public objects: :class:`SpotChannel`, :func:`encode_resources`, :func:`parse_resources`,
:func:`spot_channels`, :data:`PHOTOSHOP_TAG`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

__all__ = ["SpotChannel", "encode_resources", "parse_resources", "spot_channels",
           "PHOTOSHOP_TAG", "RESOURCE_IDS", "ResourceError"]

#: TIFF tag holding the Photoshop image resource block.
PHOTOSHOP_TAG = 34377
ALPHA_NAMES, UNICODE_NAMES, ALPHA_IDS = 0x03EE, 0x0415, 0x041D
DISPLAY_OLD, DISPLAY_INFO, ALT_SPOT = 0x03EF, 0x0435, 0x042B
RESOURCE_IDS = (ALPHA_NAMES, UNICODE_NAMES, ALPHA_IDS, DISPLAY_OLD, DISPLAY_INFO, ALT_SPOT)
_RGB, _SPOT = 0, 2
_FIRST_ID = 10          # alpha identifiers; Photoshop numbers extra channels from about here


class ResourceError(ValueError):
    """A malformed image resource block (the message gives the byte offset)."""


@dataclass(frozen=True)
class SpotChannel:
    """One extra channel as a spot ink.

    Attributes
    ----------
    name : str
        The channel name the RIP maps to an ink (e.g. ``"Spot 1"``, ``"White"``).
    display_rgb : (int, int, int)
        The on-screen colour, 8-bit sRGB (stored as 16-bit).
    opacity_pct : int
        On-screen opacity, 0 to 100 (solidity of the ink).
    """

    name: str
    display_rgb: tuple[int, int, int] = (255, 255, 255)
    opacity_pct: int = 100


def _pascal(text: str) -> bytes:
    raw = text.encode("latin-1", "replace")[:255]
    return bytes([len(raw)]) + raw


def _resource(rid: int, data: bytes) -> bytes:
    pad = b"\0" if len(data) % 2 else b""
    return b"8BIM" + struct.pack(">H", rid) + b"\0\0" + struct.pack(">I", len(data)) + data + pad


def _colour16(rgb: tuple[int, int, int]) -> bytes:
    r, g, b = (int(round(c * 65535 / 255)) for c in rgb)
    return struct.pack(">H4H", _RGB, r, g, b, 0)


def encode_resources(channels: list[SpotChannel]) -> bytes:
    """The resource block naming ``channels`` (in extra-sample order) as spot inks."""
    for ch in channels:
        if not ch.name or not 0 <= ch.opacity_pct <= 100:
            raise ValueError(f"bad spot channel {ch!r}")
    names = b"".join(_pascal(c.name) for c in channels)
    uni = b"".join(struct.pack(">I", len(c.name) + 1) + (c.name + "\0").encode("utf-16-be")
                   for c in channels)
    ids = b"".join(struct.pack(">I", _FIRST_ID + k) for k in range(len(channels)))
    old = b"".join(_colour16(c.display_rgb) + struct.pack(">HBB", c.opacity_pct, _SPOT, 0)
                   for c in channels)
    new = struct.pack(">I", 1) + b"".join(_colour16(c.display_rgb)
                                          + struct.pack(">HB", c.opacity_pct, _SPOT)
                                          for c in channels)
    alt = struct.pack(">HH", 1, len(channels)) + b"".join(
        struct.pack(">I", _FIRST_ID + k) + _colour16(c.display_rgb)
        for k, c in enumerate(channels))
    return b"".join(_resource(rid, data) for rid, data in (
        (ALPHA_NAMES, names), (UNICODE_NAMES, uni), (ALPHA_IDS, ids), (DISPLAY_OLD, old),
        (DISPLAY_INFO, new), (ALT_SPOT, alt)))


def parse_resources(block: bytes) -> dict[int, bytes]:
    """Resource id -> data of a Photoshop image resource block (ResourceError if malformed)."""
    out: dict[int, bytes] = {}
    pos, n = 0, len(block)
    while pos < n:
        if n - pos < 4 and not block[pos:].strip(b"\0"):
            break                                   # trailing padding
        if block[pos:pos + 4] != b"8BIM" or pos + 8 > n:
            raise ResourceError(f"image resources: no '8BIM' signature at byte {pos}")
        rid = struct.unpack_from(">H", block, pos + 4)[0]
        name_len = block[pos + 6]
        pos += 6 + 1 + name_len
        pos += pos % 2
        if pos + 4 > n:
            raise ResourceError(f"image resources: resource 0x{rid:04X} truncated at byte {pos}")
        size = struct.unpack_from(">I", block, pos)[0]
        pos += 4
        if pos + size > n:
            raise ResourceError(f"image resources: resource 0x{rid:04X} needs {size} bytes at "
                                f"byte {pos}, {n - pos} left")
        out[rid] = bytes(block[pos:pos + size])
        pos += size + size % 2
    return out


def _names(data: bytes) -> list[str]:
    names, pos = [], 0
    while pos < len(data):
        k = data[pos]
        if pos + 1 + k > len(data):
            raise ResourceError(f"alpha names (0x03EE): name at byte {pos} runs past the end")
        names.append(data[pos + 1:pos + 1 + k].decode("latin-1"))
        pos += 1 + k
    return names


def _unicode_names(data: bytes) -> list[str]:
    names, pos = [], 0
    while pos + 4 <= len(data):
        k = struct.unpack_from(">I", data, pos)[0]
        raw = data[pos + 4:pos + 4 + 2 * k]
        if len(raw) != 2 * k:
            raise ResourceError(f"unicode alpha names (0x0415): name at byte {pos} truncated")
        names.append(raw.decode("utf-16-be").rstrip("\0"))
        pos += 4 + 2 * k
    return names


def spot_channels(block: bytes) -> list[SpotChannel]:
    """The extra channels a resource block names as spot inks, in order.

    Names come from the Unicode names when present, else the Pascal names; colour and opacity
    from the display info (0x0435, else 0x03EF). Channels whose display kind is not "spot"
    are left out. Raises ResourceError when there are no names or the records disagree.
    """
    res = parse_resources(block)
    if UNICODE_NAMES in res:
        names = _unicode_names(res[UNICODE_NAMES])
    elif ALPHA_NAMES in res:
        names = _names(res[ALPHA_NAMES])
    else:
        raise ResourceError("image resources name no channels (no 0x03EE / 0x0415)")
    if DISPLAY_INFO in res:
        data, step, start = res[DISPLAY_INFO], 13, 4
    elif DISPLAY_OLD in res:
        data, step, start = res[DISPLAY_OLD], 14, 0
    else:
        raise ResourceError("image resources have no display info (0x0435 / 0x03EF): the RIP "
                            "cannot tell spot channels from alpha channels")
    if (len(data) - start) // step != len(names):
        raise ResourceError(f"display info has {(len(data) - start) // step} channels, the names "
                            f"{len(names)}")
    out = []
    for k, name in enumerate(names):
        space, r, g, b, _, opacity, kind = struct.unpack_from(">H4HHB", data, start + k * step)
        if kind != _SPOT:
            continue
        if space != _RGB:
            raise ResourceError(f"channel {name!r}: display colour space {space} (only RGB, 0, "
                                f"is read)")
        rgb = tuple(int(round(c * 255 / 65535)) for c in (r, g, b))
        out.append(SpotChannel(name, rgb, opacity))   # type: ignore[arg-type]
    return out
