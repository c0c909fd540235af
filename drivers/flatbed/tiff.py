"""The flatbed print file: a TIFF of the colour plus named white spot channel(s), bytes in, bytes out.

Layout (one image, chunky samples, written with tifffile)::

    RGB + spot:   PhotometricInterpretation RGB (2), samples R G B S, ExtraSamples [0]
    CMYK + spot:  PhotometricInterpretation Separated (5), InkSet CMYK, samples C M Y K S,
                  ExtraSamples [0]

ExtraSamples 0 is "unspecified data": not alpha, so no RIP composites the white as transparency.
The spot channels are named by Photoshop image resources in tag 34377
(:mod:`drivers.flatbed.psd_resources`). RGB files carry an sRGB ICC profile (tag 34675), since the
layer colours are sRGB and the RIP separates them. 8 or 16 bits per sample; uncompressed or
Adobe Deflate (compression 8); XResolution/YResolution in pixels per inch.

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
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from .psd_resources import PHOTOSHOP_TAG, ResourceError, SpotChannel, encode_resources, spot_channels

__all__ = ["encode_print_tiff", "read_print_tiff", "PrintTiff", "srgb_icc_profile",
           "COLOUR_MODELS", "COMPRESSIONS", "MM_PER_INCH"]

MM_PER_INCH = 25.4
COLOUR_MODELS = {"rgb": ("rgb", 3), "cmyk": ("separated", 4)}
COMPRESSIONS = {"none": None, "deflate": "adobe_deflate"}


@lru_cache(maxsize=1)
def srgb_icc_profile() -> bytes:
    """An sRGB ICC profile (little CMS through pillow)."""
    from PIL import ImageCms

    return ImageCms.ImageCmsProfile(ImageCms.createProfile("sRGB")).tobytes()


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
    import tifffile

    if colour_model not in COLOUR_MODELS:
        raise ValueError(f"colour model {colour_model!r}: expected one of {', '.join(COLOUR_MODELS)}")
    if bits not in (8, 16):
        raise ValueError(f"bits per sample must be 8 or 16, got {bits}")
    if compression not in COMPRESSIONS:
        raise ValueError(f"compression {compression!r}: expected one of {', '.join(COMPRESSIONS)}")
    photometric, n_colour = COLOUR_MODELS[colour_model]
    colour = np.asarray(colour, dtype=np.float32)
    if colour.ndim != 3 or colour.shape[2] != n_colour:
        raise ValueError(f"{colour_model} colour must be (H, W, {n_colour}), got {colour.shape}")
    h, w = colour.shape[:2]
    planes = [colour[..., k] for k in range(n_colour)]
    for ch, plane in spots:
        plane = np.asarray(plane, dtype=np.float32)
        if plane.shape != (h, w):
            raise ValueError(f"spot channel {ch.name!r} is {plane.shape}, the colour {(h, w)}")
        planes.append(1.0 - plane if inverted else plane)
    top = (1 << bits) - 1
    data = np.stack(planes, axis=-1)
    if not np.isfinite(data).all():
        raise ValueError("print file: non-finite values")
    data = np.rint(np.clip(data, 0.0, 1.0) * top).astype(np.uint16 if bits == 16 else np.uint8)
    width_in, height_in = size_mm[0] / MM_PER_INCH, size_mm[1] / MM_PER_INCH
    extratags = []
    if spots:
        block = encode_resources([ch for ch, _ in spots])
        extratags.append((PHOTOSHOP_TAG, 7, len(block), block, True))
    if colour_model == "cmyk":
        extratags.append((332, 3, 1, 1, True))                   # InkSet = CMYK
    buf = io.BytesIO()
    with tifffile.TiffWriter(buf, bigtiff=data.nbytes > 3_900_000_000) as tw:
        tw.write(data, photometric=photometric, planarconfig="contig",
                 extrasamples=[0] * len(spots) if spots else None,
                 resolution=(w / width_in, h / height_in), resolutionunit="INCH",
                 compression=COMPRESSIONS[compression],
                 iccprofile=srgb_icc_profile() if colour_model == "rgb" else None,
                 software=software, extratags=extratags, metadata=None)
    return buf.getvalue()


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

    @property
    def shape(self) -> tuple[int, int]:
        return self.colour.shape[0], self.colour.shape[1]


def _rational(value) -> float:
    if isinstance(value, tuple):
        return value[0] / value[1] if value[1] else 0.0
    return float(value)


def read_print_tiff(source: bytes | str | os.PathLike, *, inverted: bool = False) -> PrintTiff:
    """Read a print file (bytes or path).

    Raises
    ------
    ValueError
        Not a TIFF, truncated, not one chunky RGB/CMYK image with 8/16-bit samples, no or bad
        resolution, extra channels without Photoshop names, or names that do not match the
        number of extra samples. The message starts with the source.
    """
    import tifffile

    where = "print file" if isinstance(source, (bytes, bytearray)) else str(source)
    fh = io.BytesIO(source) if isinstance(source, (bytes, bytearray)) else Path(source)
    try:
        with tifffile.TiffFile(fh) as tf:
            page = tf.pages.first
            tags = {t.code: t.value for t in page.tags.values()}
            arr = page.asarray()
    except Exception as exc:  # noqa: BLE001 - tifffile raises many kinds on truncated data
        raise ValueError(f"{where}: cannot read the TIFF (truncated or not a TIFF: {exc})") from None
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
    if arr.ndim == 2:
        arr = arr[..., None]
    if int(tags.get(284, 1)) != 1:
        raise ValueError(f"{where}: planar samples; expected chunky (PlanarConfiguration 1)")
    extra = tags.get(338, ())
    extra = list(extra) if isinstance(extra, tuple) else [int(extra)]
    if arr.shape[2] != n_colour + len(extra):
        raise ValueError(f"{where}: {arr.shape[2]} samples per pixel, {n_colour} colour + "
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
    h, w = arr.shape[:2]
    scaled = arr.astype(np.float32) / float((1 << bits) - 1)
    spots = {}
    for k, name in enumerate(names):
        plane = scaled[..., n_colour + k]
        spots[name] = 1.0 - plane if inverted else plane
    return PrintTiff(colour=scaled[..., :n_colour], spots=spots, channel_names=names,
                     display=display, dpi=dpi,
                     size_mm=(w / dpi[0] * MM_PER_INCH, h / dpi[1] * MM_PER_INCH),
                     colour_model=model, bits=bits, compression=int(tags.get(259, 1)),
                     has_icc=34675 in tags, extra_samples=[int(e) for e in extra])
