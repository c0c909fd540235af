"""The flatbed print file: a TIFF of the colour plus named white spot channel(s), bytes in, bytes out.

Layout (one image, chunky samples, written with tifffile)::

    RGB + spot:   PhotometricInterpretation RGB (2), samples R G B S, ExtraSamples [0]
    CMYK + spot:  PhotometricInterpretation Separated (5), InkSet CMYK, samples C M Y K S,
                  ExtraSamples [0]

ExtraSamples 0 is "unspecified data": not alpha, so no RIP composites the white as transparency.
The spot channels are named by Photoshop image resources in tag 34377
(:mod:`drivers.flatbed.psd_resources`). RGB files carry an sRGB ICC profile (tag 34675), since the
layer colours are sRGB and the RIP separates them. 8 or 16 bits per sample; uncompressed or
Adobe Deflate (compression 8), in strips of :data:`STRIP_ROWS` rows each compressed on its own
(written band by band, :func:`encode_print_tiff_bands`, and read strip by strip,
:class:`PrintTiffReader`, so a large tile's file is never whole in memory); XResolution/YResolution in
pixels per inch.

**Size.** The image is the tile at the printer's resolution: ``round(size_mm / 25.4 * dpi)``
pixels per side. The resolution tags are written as ``pixels / (size_mm / 25.4)`` exactly (a
rational), so the file's physical size is the tile's to the micrometre even when the tile is not
a whole number of dots (100 mm at 720 dpi: 2835 px, 720.09 ppi).

Values: colour channels as usual (RGB: 1 = no ink; CMYK: 0 = no ink); a spot channel holds the
ink amount, full scale = 100 % ink, unless the profile says the RIP wants it inverted
(``inverted=True``: 0 = 100 % ink). :func:`read_print_tiff` reads a file back independently of
the writer's arrays (for the simulated RIP and the tests).

Public objects: :func:`encode_print_tiff`, :func:`read_print_tiff`, :class:`PrintTiff`,
:func:`srgb_icc_profile`.
"""

from __future__ import annotations

import io
import os
import zlib
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Iterable

import numpy as np

from .psd_resources import PHOTOSHOP_TAG, ResourceError, SpotChannel, encode_resources, spot_channels

__all__ = ["encode_print_tiff", "encode_print_tiff_bands", "read_print_tiff", "PrintTiffReader", "PrintTiff", "srgb_icc_profile",
           "COLOUR_MODELS", "COMPRESSIONS", "MM_PER_INCH"]

MM_PER_INCH = 25.4
COLOUR_MODELS = {"rgb": ("rgb", 3), "cmyk": ("separated", 4)}
COMPRESSIONS = {"none": None, "deflate": "adobe_deflate"}


@lru_cache(maxsize=1)
def srgb_icc_profile() -> bytes:
    """An sRGB ICC profile (little CMS through pillow)."""
    from PIL import ImageCms

    return ImageCms.ImageCmsProfile(ImageCms.createProfile("sRGB")).tobytes()


#: Rows per TIFF strip (RIPs read strips of a few hundred kB; 64 rows of a 300 mm tile at 600 dpi
#: in 16-bit RGB + white are 3.6 MB before compression).
STRIP_ROWS = 64


def encode_print_tiff(colour: np.ndarray, spots: list[tuple[SpotChannel, np.ndarray]], *,
                      size_mm: tuple[float, float], colour_model: str = "rgb",
                      bits: int = 16, compression: str = "deflate",
                      inverted: bool = False, software: str = "multilayer") -> bytes:
    """Encode one tile's print file.

    Parameters
    ----------
    colour : (H, W, 3) or (H, W, 4) float
        sRGB in [0, 1] (``colour_model="rgb"``, 1 = no ink) or CMYK ink amounts in [0, 1]
        (``"cmyk"``, 0 = no ink). Row 0 is the top of the tile as printed.
    spots : list of (SpotChannel, (H, W) float)
        Spot channels in order, ink amount in [0, 1].
    size_mm : (width, height)
        The tile's size; sets the resolution tags.
    colour_model, bits, compression
        ``"rgb"`` | ``"cmyk"``; 8 | 16; ``"none"`` | ``"deflate"``.
    inverted : bool
        Store spot channels inverted (0 = 100 % ink).

    Returns
    -------
    bytes
        The TIFF file.
    """
    colour = np.asarray(colour, dtype=np.float32)
    if colour.ndim != 3:
        raise ValueError(f"{colour_model} colour must be (H, W, C), got {colour.shape}")
    return encode_print_tiff_bands([(colour, [plane for _, plane in spots])], colour.shape[:2],
                                   [ch for ch, _ in spots], size_mm=size_mm, colour_model=colour_model,
                                   bits=bits, compression=compression, inverted=inverted, software=software)


def encode_print_tiff_bands(bands: Iterable[tuple[np.ndarray, list[np.ndarray]]], shape: tuple[int, int],
                            channels: list[SpotChannel], *, size_mm: tuple[float, float],
                            colour_model: str = "rgb", bits: int = 16, compression: str = "deflate",
                            inverted: bool = False, software: str = "multilayer") -> bytes:
    """Encode a print file from bands of rows, top to bottom, in strips of :data:`STRIP_ROWS`
    rows each compressed on its own (what :func:`encode_print_tiff` writes): memory holds a band,
    not the tile.

    Parameters
    ----------
    bands : iterable of ((n, W, C) float, list of (n, W) float)
        Colour rows and the spot channels' rows, as :func:`encode_print_tiff` takes them whole.
    shape : (H, W)
        The whole image; the bands must add up to H rows.
    channels : list of SpotChannel
        The spot channels, in the order of each band's list.
    size_mm, colour_model, bits, compression, inverted, software
        As :func:`encode_print_tiff`.
    """
    import tifffile

    if colour_model not in COLOUR_MODELS:
        raise ValueError(f"colour model {colour_model!r}: expected one of {', '.join(COLOUR_MODELS)}")
    if bits not in (8, 16):
        raise ValueError(f"bits per sample must be 8 or 16, got {bits}")
    if compression not in COMPRESSIONS:
        raise ValueError(f"compression {compression!r}: expected one of {', '.join(COMPRESSIONS)}")
    photometric, n_colour = COLOUR_MODELS[colour_model]
    h, w = int(shape[0]), int(shape[1])
    samples = n_colour + len(channels)
    dtype = np.uint16 if bits == 16 else np.uint8
    top = (1 << bits) - 1

    def samples_of(colour, planes) -> np.ndarray:
        colour = np.asarray(colour, dtype=np.float32)
        if colour.ndim != 3 or colour.shape[1:] != (w, n_colour):
            raise ValueError(f"{colour_model} colour must be (H, W, {n_colour}) with W {w}, got {colour.shape}")
        if len(planes) != len(channels):
            raise ValueError(f"{len(planes)} spot planes for {len(channels)} spot channels")
        out = [colour[..., k] for k in range(n_colour)]
        for ch, plane in zip(channels, planes):
            plane = np.asarray(plane, dtype=np.float32)
            if plane.shape != colour.shape[:2]:
                raise ValueError(f"spot channel {ch.name!r} is {plane.shape}, the colour {colour.shape[:2]}")
            out.append(1.0 - plane if inverted else plane)
        data = np.stack(out, axis=-1)
        if not np.isfinite(data).all():
            raise ValueError("print file: non-finite values")
        return np.rint(np.clip(data, 0.0, 1.0) * top).astype(dtype)

    def strips():
        carry, rows = None, 0
        for colour, planes in bands:
            data = samples_of(colour, planes)
            rows += data.shape[0]
            if rows > h:
                raise ValueError(f"print file: {rows} rows for a {h}-row image")
            data = data if carry is None else np.concatenate([carry, data])
            whole = data.shape[0] - data.shape[0] % STRIP_ROWS if rows < h else data.shape[0]
            for r in range(0, whole, STRIP_ROWS):
                yield _encoded_strip(data[r:r + STRIP_ROWS], compression)
            carry = data[whole:] if whole < data.shape[0] else None
        if rows != h:
            raise ValueError(f"print file: {rows} of {h} rows given")

    width_in, height_in = size_mm[0] / MM_PER_INCH, size_mm[1] / MM_PER_INCH
    extratags = []
    if channels:
        block = encode_resources(list(channels))
        extratags.append((PHOTOSHOP_TAG, 7, len(block), block, True))
    if colour_model == "cmyk":
        extratags.append((332, 3, 1, 1, True))                   # InkSet = CMYK
    buf = io.BytesIO()
    with tifffile.TiffWriter(buf, bigtiff=h * w * samples * np.dtype(dtype).itemsize > 3_900_000_000) as tw:
        tw.write(strips(), shape=(h, w, samples), dtype=dtype, photometric=photometric, planarconfig="contig",
                 extrasamples=[0] * len(channels) if channels else None, rowsperstrip=STRIP_ROWS,
                 resolution=(w / width_in, h / height_in), resolutionunit="INCH",
                 compression=COMPRESSIONS[compression],
                 iccprofile=srgb_icc_profile() if colour_model == "rgb" else None,
                 software=software, extratags=extratags, metadata=None)
    return buf.getvalue()


def _encoded_strip(rows: np.ndarray, compression: str) -> bytes:
    """One strip's bytes as the TIFF stores them (little-endian samples, deflated or raw)."""
    raw = np.ascontiguousarray(rows.astype(rows.dtype.newbyteorder("<"), copy=False)).tobytes()
    return zlib.compress(raw, 6) if compression == "deflate" else raw


@dataclass
class PrintTiff:
    """A print file as read back.

    Attributes
    ----------
    colour : (H, W, C) float32
        The colour channels scaled to [0, 1] (C = 3 RGB or 4 CMYK).
    spots : dict name -> (H, W) float32
        Spot channels, ink amount in [0, 1] (un-inverted when ``inverted``).
    channel_names : list of str
        The spot names in sample order.
    display : dict name -> SpotChannel
    dpi : (x, y) float
        Pixels per inch from the resolution tags.
    size_mm : (width, height) float
    colour_model : str
    bits : int
    compression : int
        The TIFF compression code (1 none, 8 Adobe Deflate).
    has_icc : bool
    extra_samples : list of int
    size_px : (H, W) or None
        The whole image's size (a band from :class:`PrintTiffReader` holds fewer rows).
    """

    colour: np.ndarray
    spots: dict[str, np.ndarray]
    channel_names: list[str]
    display: dict[str, SpotChannel]
    dpi: tuple[float, float]
    size_mm: tuple[float, float]
    colour_model: str
    bits: int
    compression: int
    has_icc: bool
    extra_samples: list[int] = field(default_factory=list)
    size_px: tuple[int, int] | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the rows held (a band's rows, or the whole image)."""
        return self.colour.shape[0], self.colour.shape[1]


def _rational(value) -> float:
    if isinstance(value, tuple):
        return value[0] / value[1] if value[1] else 0.0
    return float(value)


def read_print_tiff(source: bytes | str | os.PathLike, *, inverted: bool = False) -> PrintTiff:
    """Read a print file (bytes or path), whole.

    Raises
    ------
    ValueError
        Not a TIFF, truncated, not one chunky RGB/CMYK image with 8/16-bit samples, no or bad
        resolution, extra channels without Photoshop names, or names that do not match the
        number of extra samples. The message starts with the source.
    """
    with PrintTiffReader(source, inverted=inverted) as reader:
        bands = [band for _, band in reader.bands()]
    head = reader.header
    return replace(head, colour=np.concatenate([b.colour for b in bands]),
                   spots={name: np.concatenate([b.spots[name] for b in bands]) for name in head.channel_names})


class PrintTiffReader:
    """A print file read strip by strip (memory holds a strip, not the tile).

    ``with PrintTiffReader(source) as r:`` checks the file's tags (the ValueErrors of
    :func:`read_print_tiff`); ``r.header`` is a :class:`PrintTiff` of its facts with no rows
    (``colour`` is (0, W, C)), ``r.shape`` the image's (H, W), and ``r.bands()`` yields
    ``(first row, PrintTiff of those rows)`` top to bottom (a ValueError naming the source when
    a strip cannot be decoded).
    """

    def __init__(self, source: bytes | str | os.PathLike, *, inverted: bool = False):
        self._source, self._inverted = source, inverted
        self.where = "print file" if isinstance(source, (bytes, bytearray)) else str(source)
        self._tf = None

    def __enter__(self) -> "PrintTiffReader":
        import tifffile

        source = self._source
        fh = io.BytesIO(source) if isinstance(source, (bytes, bytearray)) else Path(source)
        try:
            self._tf = tifffile.TiffFile(fh)
            self._page = self._tf.pages.first
            tags = {t.code: t.value for t in self._page.tags.values()}
            shape = self._page.shape
        except Exception as exc:  # noqa: BLE001 - tifffile raises many kinds on truncated data
            self.close()
            raise ValueError(f"{self.where}: cannot read the TIFF (truncated or not a TIFF: {exc})") from None
        try:
            self.header, self._n_colour = _print_tiff_header(tags, shape, self.where)
        except ValueError:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._tf is not None:
            self._tf.close()
            self._tf = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.header.size_px

    def bands(self):
        """(first row, PrintTiff of the rows of one strip), top to bottom."""
        head, n_colour, top = self.header, self._n_colour, float((1 << self.header.bits) - 1)
        rows = 0
        try:
            for segment, index, _ in self._page.segments():
                arr = np.asarray(segment)
                arr = arr.reshape(arr.shape[-3], arr.shape[-2], -1)
                r0 = int(index[-3])
                scaled = arr.astype(np.float32) / top
                spots = {}
                for k, name in enumerate(head.channel_names):
                    plane = scaled[..., n_colour + k]
                    spots[name] = 1.0 - plane if self._inverted else plane
                rows += arr.shape[0]
                yield r0, replace(head, colour=scaled[..., :n_colour], spots=spots)
        except ValueError:
            raise
        except Exception as exc:  # noqa: BLE001 - a damaged strip: zlib, struct, index errors
            raise ValueError(f"{self.where}: cannot read the TIFF (truncated or not a TIFF: {exc})") from None
        if rows != head.size_px[0]:
            raise ValueError(f"{self.where}: cannot read the TIFF (truncated: {rows} of {head.size_px[0]} rows)")


def _print_tiff_header(tags: dict, shape: tuple, where: str) -> tuple[PrintTiff, int]:
    """The facts of a print file from its tags, checked (no rows), and its colour samples."""
    photometric = int(tags.get(262, -1))
    model = {2: "rgb", 5: "cmyk"}.get(photometric)
    if model is None:
        raise ValueError(f"{where}: photometric interpretation {photometric}, expected RGB (2) "
                         f"or separated CMYK (5)")
    n_colour = COLOUR_MODELS[model][1]
    bits_tag = tags.get(258, 1)
    bits = int(bits_tag[0] if isinstance(bits_tag, tuple) else bits_tag)
    if bits not in (8, 16):
        raise ValueError(f"{where}: {bits} bits per sample, expected 8 or 16")
    samples = shape[2] if len(shape) == 3 else 1
    if int(tags.get(284, 1)) != 1:
        raise ValueError(f"{where}: planar samples; expected chunky (PlanarConfiguration 1)")
    extra = tags.get(338, ())
    extra = list(extra) if isinstance(extra, tuple) else [int(extra)]
    if samples != n_colour + len(extra):
        raise ValueError(f"{where}: {samples} samples per pixel, {n_colour} colour + "
                         f"{len(extra)} extra expected")
    names: list[str] = []
    display: dict[str, SpotChannel] = {}
    if extra:
        if PHOTOSHOP_TAG not in tags:
            raise ValueError(f"{where}: {len(extra)} extra channel(s) but no Photoshop image "
                             f"resources (tag 34377) naming them: a RIP may print them as black")
        try:
            chans = spot_channels(bytes(tags[PHOTOSHOP_TAG]))
        except ResourceError as exc:
            raise ValueError(f"{where}: {exc}") from None
        if len(chans) != len(extra):
            raise ValueError(f"{where}: {len(extra)} extra channel(s) but the image resources "
                             f"name {len(chans)} spot channel(s)")
        names = [c.name for c in chans]
        display = {c.name: c for c in chans}
    unit = int(tags.get(296, 2))
    xres, yres = _rational(tags.get(282, 0)), _rational(tags.get(283, 0))
    if unit not in (2, 3) or xres <= 0 or yres <= 0:
        raise ValueError(f"{where}: no usable resolution (XResolution {xres}, YResolution "
                         f"{yres}, unit {unit})")
    per_inch = 2.54 if unit == 3 else 1.0
    dpi = (xres * per_inch, yres * per_inch)
    h, w = int(shape[0]), int(shape[1])
    head = PrintTiff(colour=np.zeros((0, w, n_colour), np.float32), spots={}, channel_names=names,
                     display=display, dpi=dpi,
                     size_mm=(w / dpi[0] * MM_PER_INCH, h / dpi[1] * MM_PER_INCH),
                     colour_model=model, bits=bits, compression=int(tags.get(259, 1)),
                     has_icc=34675 in tags, extra_samples=[int(e) for e in extra], size_px=(h, w))
    return head, n_colour
