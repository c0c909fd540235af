"""Raw sensor (Bayer) images stored as single-channel TIFF: demosaic them, never read them as grey.

A camera's raw mosaic holds one colour per pixel behind a colour filter array (CFA). Read as a
greyscale image it would give three identical channels, and the fit would calibrate one grey
channel three times over. A TIFF that says it is a mosaic (PhotometricInterpretation 32803
"CFA", or the TIFF/EP tags CFARepeatPatternDim 33421 and CFAPattern 33422 giving a 2 x 2 Bayer
pattern) is demosaiced with colour-science's ``colour-demosaicing`` (Menon 2007), after the
black and white levels (DNG tags 50714 / 50717, else 0 and the sample range) are taken out. The
result is the sensor's own linear RGB (no camera colour matrix is applied; the calibration's
paper-white normalisation balances the channels), returned sRGB-encoded like every other scan.

A single-channel image without such a pattern is refused by :func:`calibration.scans.read_scan`:
it could be a greyscale scan or a mosaic whose pattern is unknown, and neither can calibrate
colour.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import ScanError

__all__ = ["read_cfa_tiff", "bayer_pattern"]

_COLOURS = "RGB"  # TIFF/EP CFAPattern values 0, 1, 2


def bayer_pattern(tags: dict) -> str | None:
    """The 2 x 2 Bayer pattern ('RGGB', 'BGGR', 'GRBG', 'GBRG') a TIFF's tags declare, or None.

    ``tags``: tag code -> value (CFARepeatPatternDim 33421, CFAPattern 33422).
    """
    dim = tags.get(33421)
    pat = tags.get(33422)
    if pat is None:
        return None
    pat = list(bytes(pat) if isinstance(pat, (bytes, bytearray)) else np.ravel(pat).tolist())
    if dim is not None and list(np.ravel(dim).tolist()) != [2, 2]:
        return None
    if len(pat) != 4 or any(v not in (0, 1, 2) for v in pat):
        return None
    name = "".join(_COLOURS[v] for v in pat)
    return name if name in ("RGGB", "BGGR", "GRBG", "GBRG") else None


def read_cfa_tiff(path: Path) -> np.ndarray | None:
    """Demosaic a single-channel CFA TIFF; None when ``path`` is not one.

    Returns
    -------
    (H, W, 3) float32 sRGB-encoded in [0, 1], or None (not a TIFF, not single-channel, or no
    declared CFA).

    Raises
    ------
    ScanError
        The TIFF declares a CFA this reader cannot demosaic (not a 2 x 2 Bayer pattern), or its
        data cannot be read.
    """
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            pages = [tif.pages[0], *(getattr(tif.pages[0], "pages", None) or [])]
            page = next((p for p in pages if int(getattr(p, "photometric", 0) or 0) == 32803), None)
            if page is None:
                page = pages[0]
            tags = {t.code: t.value for t in page.tags.values()}
            if page.samplesperpixel != 1:
                return None
            declared = int(page.photometric) == 32803 or 33422 in tags
            if not declared:
                return None
            pattern = bayer_pattern(tags)
            if pattern is None:
                raise ScanError(f"{path}: raw sensor data with a colour filter pattern this reader "
                                "cannot demosaic (only 2 x 2 Bayer patterns); convert it to RGB "
                                "with a raw converter")
            data = page.asarray().astype(np.float64)
            bits = int(page.bitspersample)
    except (tifffile.TiffFileError, OSError, ValueError, KeyError) as exc:
        if isinstance(exc, ScanError):
            raise
        return None
    black = float(np.mean(tags.get(50714, 0)))
    white = float(np.max(tags.get(50717, (1 << bits) - 1 if bits <= 32 else data.max())))
    if not white > black:
        raise ScanError(f"{path}: raw data with white level {white:g} not above black level {black:g}")
    if data.ndim != 2:
        return None
    linear = np.clip((data - black) / (white - black), 0.0, 1.0)
    return demosaic(linear, pattern)


def demosaic(linear: np.ndarray, pattern: str) -> np.ndarray:
    """(H, W) linear mosaic -> (H, W, 3) float32 sRGB-encoded, by Menon (2007)."""
    from fab.colour import _colour_science, linear_to_srgb

    _colour_science()  # imports colour quietly before colour_demosaicing imports it
    import colour_demosaicing

    rgb = colour_demosaicing.demosaicing_CFA_Bayer_Menon2007(np.asarray(linear, np.float64), pattern)
    return np.asarray(linear_to_srgb(np.clip(rgb, 0.0, 1.0)), np.float32)
