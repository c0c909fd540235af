"""Reading DICOM datasets with pydicom: headers, attribute values, pixels, rescale and units.

Shared by the series reader (:mod:`.dicom_series`) and the single-file reader
(:mod:`.dicom_file`). pydicom decides how stored values become numbers (signed or unsigned
pixel representation, bits stored); this module applies RescaleSlope/RescaleIntercept itself.
"""

from __future__ import annotations

import warnings as _warnings
from pathlib import Path

import numpy as np
import pydicom
from pydicom.dataset import Dataset
from pydicom.errors import InvalidDicomError

from fab.exchange.volumes.model import fail

__all__ = ["read_dataset", "floats", "text", "decode_pixels", "release_pixels", "rescale_of",
           "units_for", "apply_rescale", "check_single_channel", "InvalidDicomError",
           "DICOMDIR_SOP_CLASS", "PIXEL_KEYWORDS"]

DICOMDIR_SOP_CLASS = "1.2.840.10008.1.3.10"  # Media Storage Directory Storage
_DEFER = "64 KB"  # elements larger than this (the pixel data) are read only when used
PIXEL_KEYWORDS = ("PixelData", "FloatPixelData", "DoubleFloatPixelData")


def read_dataset(path: Path, messages: list[str] | None = None) -> Dataset:
    """Parse a DICOM Part 10 file (``force=False``) leaving its pixel data on disk.

    Raises :class:`InvalidDicomError` for a file without the DICOM preamble (callers decide
    whether to skip it) and :class:`~fab.exchange.volumes.model.VolumeLoadError` for a file
    that has it but cannot be parsed. pydicom's own warnings go to ``messages``.
    """
    with _warnings.catch_warnings(record=True) as caught:
        _warnings.simplefilter("always")
        try:
            ds = pydicom.dcmread(path, force=False, defer_size=_DEFER)
        except InvalidDicomError:
            raise
        except Exception as exc:  # pydicom raises anything from EOFError to KeyError
            raise fail(path, f"cannot be read as DICOM ({type(exc).__name__}: {exc})") from exc
    if messages is not None:
        messages.extend(str(w.message) for w in caught if str(w.message) not in messages)
    return ds


def floats(ds: Dataset, keyword: str, count: int | None = None) -> list[float] | None:
    """The numeric value(s) of ``keyword`` in ``ds`` as floats, or None if absent or unusable."""
    if keyword not in ds:
        return None
    try:
        value = ds[keyword].value
    except Exception:  # an undecodable DS/IS string
        return None
    if value is None or value == "":
        return None
    many = isinstance(value, (list, tuple, pydicom.multival.MultiValue))
    items = list(value) if many else [value]
    try:
        out = [float(v) for v in items]
    except (TypeError, ValueError):
        return None
    if not out or not all(np.isfinite(out)) or (count is not None and len(out) != count):
        return None
    return out


def text(ds: Dataset, keyword: str) -> str:
    """``ds.keyword`` as a stripped string ('' if absent)."""
    try:
        value = ds.get(keyword, "")
    except Exception:
        return ""
    return "" if value is None else str(value).strip()


def check_single_channel(path: Path, ds: Dataset) -> None:
    samples = int(ds.get("SamplesPerPixel", 1) or 1)
    if samples != 1:
        raise fail(path, f"volume must be single-channel; got {samples} samples per pixel "
                         f"({text(ds, 'PhotometricInterpretation') or 'colour'})")


def _plugin_list(missing: list[str]) -> str:
    """pydicom's "gdcm - requires gdcm>=3.0.10" entries as "gdcm (needs gdcm>=3.0.10)"."""
    return ", ".join(f"{m.split(' - ')[0]} (needs {m.split(' - requires ')[-1]})"
                     if " - requires " in m else m for m in missing)


def _decoder_advice(uid) -> tuple[str, bool]:
    """(which pydicom plugins decode transfer syntax ``uid``, whether one is installed)."""
    try:
        from pydicom.pixels import get_decoder
        decoder = get_decoder(uid)
    except Exception:
        return "pydicom has no decoder for this transfer syntax", False
    missing = list(getattr(decoder, "missing_dependencies", []) or [])
    if not decoder.is_available:
        return ("it needs a pydicom plugin and none is installed: install one of "
                f"{_plugin_list(missing)} (gdcm is the PyPI package python-gdcm), or convert the "
                "files to uncompressed DICOM (e.g. gdcmconv --raw)"), False
    if missing:
        return ("the installed plugins failed (corrupt data?); other plugins that may decode it: "
                f"{_plugin_list(missing)}"), True
    return "the data may be corrupt", True


def decode_pixels(path: Path, ds: Dataset) -> np.ndarray:
    """Stored pixel values of ``ds`` as pydicom returns them ((rows, cols) or (frames, ...))."""
    if not any(k in ds for k in PIXEL_KEYWORDS):
        raise fail(path, "has no pixel data")
    uid = ds.file_meta.get("TransferSyntaxUID", None) if hasattr(ds, "file_meta") else None
    try:
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")
            return ds.pixel_array
    except Exception as exc:
        if not uid:
            raise fail(path, "pixel data cannot be decoded: the file meta has no "
                             f"TransferSyntaxUID ({type(exc).__name__}: {exc})") from exc
        advice, tried = _decoder_advice(uid)
        detail = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise fail(path, f"pixel data cannot be decoded: transfer syntax {uid} "
                         f"({getattr(uid, 'name', 'unknown')}): {advice}"
                         + (f" (pydicom: {detail})" if tried else "")) from exc


def release_pixels(ds: Dataset) -> None:
    """Drop the pixel data and pydicom's decoded copy from ``ds`` (keeps a series' memory at
    one slice beyond the output array)."""
    for keyword in PIXEL_KEYWORDS:
        if keyword in ds:
            delattr(ds, keyword)


def rescale_of(item: Dataset | None) -> tuple[float, float, str] | None:
    """(slope, intercept, RescaleType) from ``item`` (a dataset or a functional-group item)
    when it has RescaleSlope or RescaleIntercept; None otherwise."""
    if item is None:
        return None
    slope = floats(item, "RescaleSlope", 1)
    intercept = floats(item, "RescaleIntercept", 1)
    if slope is None and intercept is None:
        return None
    return (1.0 if slope is None else slope[0], 0.0 if intercept is None else intercept[0],
            text(item, "RescaleType").upper())


def units_for(modality: str, rescales: list[tuple[float, float, str] | None]) -> str:
    """``"HU"`` for CT with a rescale (Modality CT, or any RescaleType HU), else ``"value"``."""
    present = [r for r in rescales if r is not None]
    if any(r[2] == "HU" for r in present):
        return "HU"
    return "HU" if modality.upper() == "CT" and present else "value"


def apply_rescale(stored: np.ndarray, rescale: tuple[float, float, str] | None,
                  ds: Dataset | None = None) -> np.ndarray:
    """float32 values = stored * slope + intercept (computed in float64).

    Without a rescale, a Modality LUT Sequence in ``ds`` is applied by pydicom; else the stored
    values are the values.
    """
    if rescale is None:
        if ds is not None and "ModalityLUTSequence" in ds:
            from pydicom.pixels import apply_modality_lut
            return np.asarray(apply_modality_lut(stored, ds), dtype=np.float32)
        return stored.astype(np.float32)
    slope, intercept, _ = rescale
    return (stored.astype(np.float64) * slope + intercept).astype(np.float32)
