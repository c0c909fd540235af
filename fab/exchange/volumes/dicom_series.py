"""A folder of single-frame DICOM files = one series ("dicom-series").

Every visible file in the folder (not its subfolders) is read; a DICOMDIR is skipped, files
without the DICOM preamble and without a DICOM suffix are skipped with a warning, and so are
DICOM files without image data (reports, presentation states). The remaining files must form
one regular stack: one SeriesInstanceUID, one size, one orientation, one pixel spacing, every
slice positioned, positions evenly spaced along the slice normal. Slices are sorted by
position (never by file name or InstanceNumber).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from fab.exchange.volumes.detect import DICOM_SUFFIXES, is_dicomdir_name, is_hidden, natural_key
from fab.exchange.volumes.dicom_file import dataset_info, reading_from_dataset
from fab.exchange.volumes.dicom_geometry import (direction_cosines, order_slices, same_orientation,
                                                 slice_affine)
from fab.exchange.volumes.dicom_read import (DICOMDIR_SOP_CLASS, PIXEL_KEYWORDS, InvalidDicomError,
                                             apply_rescale, check_single_channel, decode_pixels,
                                             floats, read_dataset, release_pixels, rescale_of,
                                             text, units_for)
from fab.exchange.volumes.model import Reading, assumed_spacing_warning, fail

__all__ = ["read_dicom_folder"]

_LIST = 4  # file names quoted in a message before "..."


def _names(paths: list[Path]) -> str:
    names = [p.name for p in paths[:_LIST]]
    return ", ".join(names) + (f", ... ({len(paths)} in all)" if len(paths) > _LIST else "")


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _read_all(folder: Path, messages: list[str]):
    """(datasets as [(path, ds)], skipped non-DICOM paths, skipped image-less paths, subfolders)."""
    entries = sorted(folder.iterdir(), key=lambda p: natural_key(p.name))
    subfolders = [p for p in entries if p.is_dir() and not is_hidden(p.name)]
    datasets, not_dicom, no_image = [], [], []
    for path in entries:
        if is_hidden(path.name) or not path.is_file() or is_dicomdir_name(path.name):
            continue
        try:
            ds = read_dataset(path, messages)
        except InvalidDicomError as exc:
            if path.suffix.lower() in DICOM_SUFFIXES:
                raise fail(path, "is not a DICOM file (no 'DICM' marker at byte 128); remove it "
                                 "from the series folder or replace it") from exc
            not_dicom.append(path)
            continue
        meta = getattr(ds, "file_meta", None)
        if meta is not None and str(meta.get("MediaStorageSOPClassUID", "")) == DICOMDIR_SOP_CLASS:
            continue
        if not any(k in ds for k in PIXEL_KEYWORDS):
            no_image.append(path)
            continue
        datasets.append((path, ds))
    return datasets, not_dicom, no_image, subfolders


def _check_one_series(folder: Path, datasets) -> None:
    uid_of = [text(ds, "SeriesInstanceUID") or "(no SeriesInstanceUID)" for _, ds in datasets]
    uids = Counter(uid_of)
    if len(uids) > 1:
        example = {uid: datasets[uid_of.index(uid)][0].name for uid in uids}
        listing = "; ".join(f"{uid}: {_plural(n, 'file')} (e.g. {example[uid]})"
                            for uid, n in uids.most_common())
        raise fail(folder, f"holds {len(uids)} series ({listing}); point at the folder of one "
                           "series (move each series into a folder of its own)")
    multi = [(p, int(floats(ds, "NumberOfFrames", 1)[0])) for p, ds in datasets
             if floats(ds, "NumberOfFrames", 1) and floats(ds, "NumberOfFrames", 1)[0] > 1]
    if multi:
        raise fail(folder, f"holds multi-frame files ({multi[0][0].name}: {multi[0][1]} frames) "
                           f"among {len(datasets)} files; point at one multi-frame file instead")


def _check_same(folder: Path, datasets, values: list, what: str, show) -> None:
    """Raise if ``values`` (one per dataset, comparable) are not all equal to the most common."""
    counts = Counter(values)
    if len(counts) <= 1:
        return
    common = counts.most_common(1)[0][0]
    odd = [p for (p, _), v in zip(datasets, values) if v != common]
    listing = "; ".join(f"{show(v)}: {_plural(n, 'file')}" for v, n in counts.most_common())
    raise fail(folder, f"slices have different {what} ({listing}); the odd ones: {_names(odd)}")


def _check_orientation(folder: Path, datasets, orientations: list) -> list[float]:
    missing = [p for (p, _), o in zip(datasets, orientations) if o is None]
    if missing:
        raise fail(folder, f"{len(missing)} of {len(datasets)} slices have no "
                           f"ImageOrientationPatient ({_names(missing)}): the slices of a series "
                           "cannot be ordered without it; load a single file instead")
    first = orientations[0]
    odd = [p for (p, _), o in zip(datasets, orientations) if not same_orientation(o, first)]
    if odd:
        other = orientations[[p for p, _ in datasets].index(odd[0])]
        raise fail(folder, f"slices have different ImageOrientationPatient: "
                           f"{datasets[0][0].name} has {[round(v, 5) for v in first]}, "
                           f"{odd[0].name} has {[round(v, 5) for v in other]} "
                           f"({_plural(len(odd), 'file')} differ{'s' if len(odd) == 1 else ''}: "
                           f"{_names(odd)}); a series must "
                           "be one stack of parallel slices")
    return first


def _pixel_spacing(folder: Path, datasets) -> list[float] | None:
    spacings = [floats(ds, "PixelSpacing", 2) for _, ds in datasets]
    missing = [p for (p, _), s in zip(datasets, spacings) if s is None]
    if len(missing) == len(datasets):
        return None
    if missing:
        raise fail(folder, f"PixelSpacing is missing in {_names(missing)} but present in the "
                           "other slices")
    rounded = [tuple(round(v, 5) for v in s) for s in spacings]
    _check_same(folder, datasets, rounded, "PixelSpacing",
                lambda v: f"{v[0]:g} x {v[1]:g} mm")
    return spacings[0] if min(spacings[0]) > 0 else None


def read_dicom_folder(folder: Path) -> Reading:
    """Read the DICOM series in ``folder`` (raises VolumeLoadError)."""
    messages: list[str] = []
    datasets, not_dicom, no_image, subfolders = _read_all(folder, messages)
    name = folder.name or str(folder)
    skipped = []
    if not_dicom:
        skipped.append(f"{name}: {_plural(len(not_dicom), 'file')} that "
                       f"{'is' if len(not_dicom) == 1 else 'are'} not DICOM skipped "
                       f"({_names(not_dicom)})")
    if no_image:
        skipped.append(f"{name}: {_plural(len(no_image), 'DICOM file')} without image data "
                       f"skipped ({_names(no_image)})")
    if not datasets:
        found = f" ({'; '.join(s.split(': ', 1)[1] for s in skipped)})" if skipped else ""
        hint = (f"; it has {_plural(len(subfolders), 'subfolder')} ({_names(subfolders)}): point "
                "at the one that holds the series" if subfolders else "")
        raise fail(folder, "no DICOM image files (nor .tif/.tiff slices) in this "
                           f"folder{found}{hint}")
    if len(datasets) == 1:
        path, ds = datasets[0]
        reading = reading_from_dataset(path, ds, messages)
        reading.warnings[:0] = skipped
        reading.info.update({"n_files": 1, "n_skipped": len(not_dicom) + len(no_image)})
        return reading
    _check_one_series(folder, datasets)
    for path, ds in datasets:
        check_single_channel(path, ds)
    sizes = [(int(ds.get("Rows", 0) or 0), int(ds.get("Columns", 0) or 0)) for _, ds in datasets]
    _check_same(folder, datasets, sizes, "Rows x Columns", lambda v: f"{v[0]} x {v[1]}")
    orientation = _check_orientation(
        folder, datasets, [floats(ds, "ImageOrientationPatient", 6) for _, ds in datasets])
    positions = [floats(ds, "ImagePositionPatient", 3) for _, ds in datasets]
    unplaced = [p for (p, _), x in zip(datasets, positions) if x is None]
    if unplaced:
        raise fail(folder, f"{len(unplaced)} of {len(datasets)} slices have no "
                           f"ImagePositionPatient ({_names(unplaced)}): cannot order the slices "
                           "of a multi-slice series")
    pixel = _pixel_spacing(folder, datasets)
    row, col, normal = direction_cosines(folder, orientation, datasets[0][0].name)
    labels = [p.name for p, _ in datasets]
    order, step_vector, step, note = order_slices(folder, np.array(positions), normal, labels)
    reading = Reading(data=np.empty(0), index_to_world=np.eye(4), format="dicom-series",
                      oriented=True, warnings=skipped + ([note] if note else []))
    if pixel is None:
        reading.spacing_warnings.append(assumed_spacing_warning(
            name, "pixel spacing (PixelSpacing)", "1 mm x 1 mm in-plane"))
        reading.assumed_axes = (1, 2)
    dr, dc = pixel if pixel is not None else (1.0, 1.0)
    reading.index_to_world = slice_affine(np.asarray(positions[order[0]]), step_vector, row, col,
                                          dr, dc)
    rows, cols = sizes[0]
    data = np.empty((len(datasets), rows, cols), dtype=np.float32)
    rescales, dtypes = [], set()
    for out_index, k in enumerate(order):
        path, ds = datasets[k]
        stored = decode_pixels(path, ds)
        if stored.shape != (rows, cols):
            raise fail(path, f"pixel data have shape {stored.shape}; Rows x Columns is "
                             f"{rows} x {cols}")
        rescales.append(rescale_of(ds))
        dtypes.add(str(stored.dtype))
        data[out_index] = apply_rescale(stored, rescales[-1], ds)
        release_pixels(ds)
    reading.data = data
    first = datasets[order[0]][1]
    reading.units = units_for(text(first, "Modality"), rescales)
    thickness = floats(first, "SliceThickness", 1)
    unique = sorted({r[:2] for r in rescales if r is not None})
    reading.info = {**dataset_info(first, messages), "n_files": len(datasets),
                    "n_slices": len(datasets), "n_skipped": len(not_dicom) + len(no_image),
                    "dtype_in_file": "/".join(sorted(dtypes)), "slice_step_mm": step,
                    "slice_thickness_mm": thickness[0] if thickness else None,
                    "orientation_source": "ImageOrientationPatient",
                    "slice_files": [datasets[k][0].name for k in order],
                    "rescale": [list(r) for r in unique[:10]] if unique else None}
    return reading
