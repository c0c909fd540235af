"""TIFF volumes: a multi-page TIFF / ImageJ hyperstack (Z, Y, X), or a folder of 2-D slices.

TIFF has no orientation: the stack is placed by the "images seen from the front" convention
(:func:`~fab.exchange.volumes.model.unoriented_affine`). In-plane spacing comes from
XResolution/YResolution (pixels per unit) with ResolutionUnit inch or centimetre, or with
ImageJ's ``unit`` metadata when ResolutionUnit is none; slice spacing from ImageJ's ``spacing``
(in the same unit). Anything missing is assumed 1 mm and said so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import tifffile

from fab.exchange.volumes.detect import TIFF_SUFFIXES, is_hidden, natural_key
from fab.exchange.volumes.model import (Reading, VolumeLoadError, assumed_spacing_warning, fail,
                                        no_orientation_warning, unoriented_affine)

__all__ = ["read_tiff", "read_tiff_folder"]

_UNIT_MM = {"mm": 1.0, "millimeter": 1.0, "millimetre": 1.0, "cm": 10.0, "centimeter": 10.0,
            "centimetre": 10.0, "m": 1000.0, "meter": 1000.0, "metre": 1000.0, "inch": 25.4,
            "in": 25.4, "um": 1e-3, "micron": 1e-3, "microns": 1e-3, "µm": 1e-3, "μm": 1e-3,
            "\\u00b5m": 1e-3, "micrometer": 1e-3, "micrometre": 1e-3, "nm": 1e-6,
            "nanometer": 1e-6, "nanometre": 1e-6}
_RESOLUTION_UNIT_MM = {2: 25.4, 3: 10.0}  # TIFF ResolutionUnit: 1 none, 2 inch, 3 centimetre
_DEFAULT_DPI = (72.0, 96.0)  # what image software writes when nobody set a resolution
_CHANNEL_AXES = {"S": "samples per pixel", "C": "channels", "E": "lambda/excitation channels"}


def _single_image(path: Path, what: str):
    """A single 2-D image is not a volume: it would fill every layer with the same picture."""
    return fail(path, f"{what}: a single 2-D image, not a volume; a TIFF volume needs at least "
                      "2 slices (a multi-page TIFF or ImageJ stack, or a folder of .tif slices)")


def _open_error(path: Path, exc: Exception):
    return fail(path, f"cannot be read as TIFF ({type(exc).__name__}: {exc})")


def _series_array(path: Path, s, label: str, channels_are_slices: bool = False
                  ) -> tuple[np.ndarray, str]:
    """(array (Z, Y, X), slice axis letter or "") of one tifffile series; raises for colour
    images and for more than three dimensions."""
    axes, shape = s.axes, tuple(s.shape)
    extra = [a for a, n in zip(axes, shape) if a not in "YX" and n > 1]
    for letter, what in _CHANNEL_AXES.items():
        if letter == "C" and channels_are_slices and extra == ["C"]:
            continue
        if letter in axes and shape[axes.index(letter)] > 1:
            hint = (" (if they are slices, save the stack with axes 'ZYX')"
                    if letter == "C" and extra == ["C"] else "")
            raise fail(path, f"volume must be single-channel; got {shape[axes.index(letter)]} "
                             f"{what} ({label}axes {axes}, shape {shape}){hint}")
    if "Y" not in axes or "X" not in axes or axes.index("Y") > axes.index("X"):
        raise fail(path, f"unexpected image axes {axes} ({label}shape {shape})")
    if len(extra) > 1:
        raise fail(path, f"has more than three dimensions ({label}axes {axes}, shape {shape}); "
                         "a single 3-D stack (Z, Y, X) is needed")
    data = s.asarray()
    data = data[tuple(0 if a not in "YX" and n == 1 else slice(None)
                      for a, n in zip(axes, shape))]
    if not extra:
        return data[None], ""
    rest = [a for a, n in zip(axes, shape) if a in "YX" or n > 1]
    return np.moveaxis(data, rest.index(extra[0]), 0), extra[0]


def _stack_array(path: Path, tif: tifffile.TiffFile, notes: list[str] | None = None
                 ) -> tuple[np.ndarray, str]:
    """(array (Z, Y, X), name of the slice axis) of an open TIFF.

    An ImageJ file whose only extra axis is C (channels) but which gives a slice ``spacing`` is
    a z-stack mislabelled (tifffile writes 3-D arrays as channels unless told axes='ZYX'): its
    channels are read as slices and a sentence goes to ``notes``.
    """
    series = list(tif.series)
    if not series:
        raise fail(path, "holds no images")
    if len(series) == 1:
        ij = tif.imagej_metadata or {}
        as_slices = bool(tif.is_imagej and "spacing" in ij and int(ij.get("slices", 1) or 1) == 1)
        data, axis = _series_array(path, series[0], "", channels_are_slices=as_slices)
        if axis == "C" and notes is not None:
            notes.append(f"{path.name}: the ImageJ metadata call the {data.shape[0]} images "
                         "channels, with no slices, but give a slice spacing: they are read as "
                         "slices (save z-stacks with axes 'ZYX')")
        return data, axis
    # pages written one by one end up as one series each: stack them if they are all alike
    arrays = []
    for k, s in enumerate(series):
        array, _ = _series_array(path, s, f"image {k + 1}: ")
        if array.shape[0] != 1:
            raise fail(path, f"holds {len(series)} image series and series {k + 1} is itself "
                             f"a stack (shape {tuple(s.shape)}); cannot make one volume")
        if arrays and (array.shape != arrays[0].shape or array.dtype != arrays[0].dtype):
            raise fail(path, f"holds images of different sizes or types: image 1 is "
                             f"{arrays[0].shape[2]} x {arrays[0].shape[1]} {arrays[0].dtype}, "
                             f"image {k + 1} is {array.shape[2]} x {array.shape[1]} {array.dtype}")
        arrays.append(array)
    return np.concatenate(arrays), "pages"


def _unit_mm(unit) -> float | None:
    if not isinstance(unit, str):
        return None
    return _UNIT_MM.get(unit.strip().lower().replace("\u00b5", "µ"))


def _spacing(path: Path, tif: tifffile.TiffFile) -> tuple[list[float | None], dict]:
    """[ds, dr, dc] in mm (None where the file has none) and info about where they came from."""
    page = tif.pages.first if hasattr(tif.pages, "first") else tif.pages[0]
    ij = tif.imagej_metadata or {}
    ij_unit = _unit_mm(ij.get("unit"))
    tags = page.tags
    res_unit = int(tags["ResolutionUnit"].value) if "ResolutionUnit" in tags else 2
    per_unit = _RESOLUTION_UNIT_MM.get(res_unit, ij_unit)
    info = {"resolution_unit": res_unit, "imagej_unit": ij.get("unit")}
    in_plane = [None, None]
    if per_unit is not None:
        for k, tag in ((0, "YResolution"), (1, "XResolution")):
            if tag in tags:
                num, den = tags[tag].value
                if num > 0 and den > 0:
                    in_plane[k] = per_unit * den / num
    if res_unit == 2 and None not in in_plane and \
            any(abs(25.4 / d - dpi) < 1e-6 for d in in_plane for dpi in _DEFAULT_DPI):
        info["default_dpi_note"] = (
            f"{path.name}: resolution {25.4 / in_plane[1]:g} x {25.4 / in_plane[0]:g} dpi is a "
            "common software default rather than a measured pixel size; using it anyway "
            f"({in_plane[0]:.4g} x {in_plane[1]:.4g} mm): give spacing_mm if it is wrong")
    z_unit = ij_unit if ij_unit is not None else _RESOLUTION_UNIT_MM.get(res_unit)
    dz = None
    try:
        value = float(ij.get("spacing")) if "spacing" in ij else None
    except (TypeError, ValueError):
        value = None
    if value is not None and value > 0 and z_unit is not None:
        dz = value * z_unit
    info["imagej_spacing"] = ij.get("spacing")
    return [dz] + in_plane, info


def _reading(path: Path, data: np.ndarray, spacing: list[float | None], info: dict) -> Reading:
    name = path.name or str(path)
    if spacing[1] is None or spacing[2] is None:
        spacing[1] = spacing[2] = None
    assumed = tuple(k for k in range(3) if spacing[k] is None)
    missing = {(0, 1, 2): "pixel size or slice spacing",
               (1, 2): "pixel size (XResolution/YResolution with a length unit)",
               (0,): "slice spacing (ImageJ 'spacing')"}.get(assumed)
    notes = []
    if missing:
        what = (["1 mm x 1 mm in-plane"] if 1 in assumed else []) + \
            (["1 mm between slices"] if 0 in assumed else [])
        notes.append(assumed_spacing_warning(name, missing, " and ".join(what)))
    dpi_note = info.pop("default_dpi_note", None)
    values = [1.0 if v is None else v for v in spacing]
    return Reading(data=data, index_to_world=unoriented_affine(values), format="tiff",
                   oriented=False, warnings=[no_orientation_warning(name)],
                   spacing_warnings=notes + ([dpi_note] if dpi_note else []),
                   assumed_axes=assumed, info=info)


def read_tiff(path: Path) -> Reading:
    """Read a multi-page TIFF as a (Z, Y, X) stack (raises VolumeLoadError, also for a single
    2-D image)."""
    try:
        with tifffile.TiffFile(path) as tif:
            notes: list[str] = []
            data, slice_axis = _stack_array(path, tif, notes)
            spacing, info = _spacing(path, tif)
            imagej = bool(tif.is_imagej)
    except VolumeLoadError:
        raise
    except Exception as exc:  # tifffile raises TiffFileError, ValueError, KeyError, ...
        raise _open_error(path, exc) from exc
    if data.dtype.kind not in "biuf":
        raise fail(path, f"unsupported sample type {data.dtype}")
    if data.shape[0] < 2:
        raise _single_image(path, f"holds one {data.shape[2]} x {data.shape[1]} image")
    info.update({"dtype_in_file": str(data.dtype), "n_slices": int(data.shape[0]),
                 "imagej": imagej, "slice_axis": slice_axis, "n_files": 1})
    reading = _reading(path, data, spacing, info)
    reading.warnings.extend(notes)
    return reading


def read_tiff_folder(folder: Path) -> Reading:
    """Read a folder of single-image .tif/.tiff files, sorted in natural order."""
    files = sorted((p for p in folder.iterdir() if p.is_file() and not is_hidden(p.name)
                    and p.name.lower().endswith(TIFF_SUFFIXES)), key=lambda p: natural_key(p.name))
    if not files:
        raise fail(folder, "no .tif/.tiff files in this folder")
    if len(files) < 2:
        raise _single_image(folder, f"holds one .tif file ({files[0].name})")
    data = spacing = info = None
    for k, path in enumerate(files):
        try:
            with tifffile.TiffFile(path) as tif:
                image, _ = _stack_array(path, tif)
                if k == 0:
                    spacing, info = _spacing(path, tif)
        except VolumeLoadError:
            raise
        except Exception as exc:
            raise _open_error(path, exc) from exc
        if image.shape[0] != 1:
            raise fail(path, f"holds {image.shape[0]} images; a folder of slices needs one "
                             "image per file")
        if data is None:
            data = np.empty((len(files),) + image.shape[1:], dtype=np.float32)
            first_dtype = image.dtype
        elif image.shape[1:] != data.shape[1:] or image.dtype != first_dtype:
            raise fail(path, f"is {image.shape[2]} x {image.shape[1]} {image.dtype}; the other "
                             f"slices (from {files[0].name}) are {data.shape[2]} x "
                             f"{data.shape[1]} {first_dtype}")
        data[k] = image[0]
    info.update({"dtype_in_file": str(first_dtype), "n_slices": len(files),
                 "n_files": len(files), "slice_files": [p.name for p in files]})
    return _reading(folder, data, spacing, info)
