"""One DICOM file: a single 2-D slice ("dicom-slice") or a multi-frame image ("dicom-multiframe").

Multi-frame (enhanced) geometry is read from the functional groups: per-frame items first, then
the shared item, then the classic top-level attributes (legacy multi-frame files keep
PixelSpacing, ImageOrientationPatient, RescaleSlope, ... there). Frames are sorted by their
PlanePositionSequence position along the slice normal when every frame has one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydicom.dataset import Dataset

from fab.exchange.volumes.dicom_geometry import direction_cosines, order_slices, slice_affine
from fab.exchange.volumes.dicom_read import (InvalidDicomError, apply_rescale, check_single_channel,
                                             decode_pixels, floats, read_dataset, rescale_of, text,
                                             units_for)
from fab.exchange.volumes.model import (Reading, assumed_spacing_warning, fail,
                                        no_orientation_warning, unoriented_affine)

__all__ = ["read_dicom_file", "reading_from_dataset", "dataset_info"]


def read_dicom_file(path: Path) -> Reading:
    """Read one DICOM file (raises VolumeLoadError)."""
    messages: list[str] = []
    try:
        ds = read_dataset(path, messages)
    except InvalidDicomError as exc:
        raise fail(path, "is not a DICOM file (no 'DICM' marker at byte 128; files without the "
                         "DICOM Part 10 preamble are not read)") from exc
    return reading_from_dataset(path, ds, messages)


def dataset_info(ds: Dataset, messages: list[str]) -> dict:
    """JSON-able facts about a dataset for ``Volume.info``."""
    meta = getattr(ds, "file_meta", Dataset())
    ts = meta.get("TransferSyntaxUID", None)
    info = {"modality": text(ds, "Modality"), "series_uid": text(ds, "SeriesInstanceUID"),
            "study_uid": text(ds, "StudyInstanceUID"),
            "series_description": text(ds, "SeriesDescription"),
            "sop_class_uid": text(ds, "SOPClassUID"),
            "sop_class": getattr(ds.get("SOPClassUID", None), "name", ""),
            "transfer_syntax": str(ts) if ts else "", "transfer_syntax_name":
                getattr(ts, "name", "") if ts else "",
            "photometric": text(ds, "PhotometricInterpretation"),
            "bits_stored": int(ds.get("BitsStored", 0) or 0),
            "pixel_representation": "signed" if int(ds.get("PixelRepresentation", 0) or 0)
                else "unsigned"}
    if messages:
        info["pydicom_messages"] = messages[:10]
    return info


def _slice_spacing(items: list[Dataset | None]) -> tuple[float | None, str]:
    """(spacing, source) from SpacingBetweenSlices, else SliceThickness, of the first item that
    has a positive one."""
    for keyword in ("SpacingBetweenSlices", "SliceThickness"):
        for label, item in items:
            value = floats(item, keyword, 1) if item is not None else None
            if value is not None and value[0] > 0:
                return value[0], f"{keyword}{label}"
    return None, ""


def _spacing_warning(name: str, pixel: bool, between: bool, word: str) -> str:
    missing = {(True, True): f"pixel spacing or {word} spacing", (True, False): "pixel spacing",
               (False, True): f"{word} spacing (SpacingBetweenSlices or SliceThickness)"}
    gap = "1 mm between frames" if word == "frame" else "1 mm slice thickness"
    what = (["1 mm x 1 mm in-plane"] if pixel else []) + ([gap] if between else [])
    return assumed_spacing_warning(name, missing[(pixel, between)], " and ".join(what))


def _assumed(pixel_missing: bool, gap_missing: bool) -> tuple[int, ...]:
    """Array axes whose spacing is assumed: 0 for the slice gap, 1 and 2 for pixel spacing."""
    return tuple(([0] if gap_missing else []) + ([1, 2] if pixel_missing else []))


def reading_from_dataset(path: Path, ds: Dataset, messages: list[str]) -> Reading:
    """Reading of a parsed single file (also used for a folder holding one DICOM file)."""
    check_single_channel(path, ds)
    frames = int(floats(ds, "NumberOfFrames", 1)[0]) if floats(ds, "NumberOfFrames", 1) else 1
    grouped = "PerFrameFunctionalGroupsSequence" in ds or "SharedFunctionalGroupsSequence" in ds
    if frames > 1 or grouped:
        return _multiframe(path, ds, messages, frames)
    return _single_slice(path, ds, messages)


def _single_slice(path: Path, ds: Dataset, messages: list[str]) -> Reading:
    name = path.name
    stored = decode_pixels(path, ds)
    rows, cols = int(ds.get("Rows", 0) or 0), int(ds.get("Columns", 0) or 0)
    if stored.shape not in ((rows, cols), (1, rows, cols)):
        raise fail(path, f"pixel data have shape {stored.shape}; Rows x Columns is {rows} x {cols}")
    rescale = rescale_of(ds)
    data = apply_rescale(stored.reshape(rows, cols), rescale, ds)[None]
    pixel = floats(ds, "PixelSpacing", 2)
    pixel = pixel if pixel is not None and min(pixel) > 0 else None
    dz, dz_source = _slice_spacing([("", ds)])
    reading = Reading(data=data, index_to_world=np.eye(4), format="dicom-slice", oriented=False,
                      units=units_for(text(ds, "Modality"), [rescale]))
    if pixel is None or dz is None:
        reading.spacing_warnings.append(_spacing_warning(name, pixel is None, dz is None, "slice"))
        reading.assumed_axes = _assumed(pixel is None, dz is None)
    dr, dc = pixel if pixel is not None else (1.0, 1.0)
    dz = 1.0 if dz is None else dz
    _place(path, reading, floats(ds, "ImageOrientationPatient", 6),
           floats(ds, "ImagePositionPatient", 3), dz, dr, dc, "the slice")
    reading.info = {**reading.info, **dataset_info(ds, messages), "n_files": 1, "n_slices": 1,
                    "dtype_in_file": str(stored.dtype), "slice_spacing_source":
                        dz_source or "assumed", "rescale": list(rescale[:2]) if rescale else None}
    return reading


def _place(path: Path, reading: Reading, iop, ipp, dz: float, dr: float, dc: float,
           what: str) -> None:
    """Fill ``reading``'s affine for one plane (or equally spaced frames) from IOP/IPP."""
    if iop is None:
        reading.index_to_world = unoriented_affine((dz, dr, dc))
        reading.warnings.append(no_orientation_warning(path.name))
        reading.info["orientation_source"] = "none"
        return
    row, col, normal = direction_cosines(path, iop, what)
    if ipp is None:
        reading.warnings.append(f"{path.name}: no ImagePositionPatient: the first pixel of "
                                f"{what} is placed at the world origin")
    origin = np.zeros(3) if ipp is None else np.asarray(ipp)
    reading.index_to_world = slice_affine(origin, normal * dz, row, col, dr, dc)
    reading.oriented = True
    reading.info["orientation_source"] = "ImageOrientationPatient"


class _Groups:
    """Functional-group lookup: per-frame item, then shared item, then the dataset itself."""

    def __init__(self, path: Path, ds: Dataset, frames: int):
        self.ds = ds
        shared = ds.get("SharedFunctionalGroupsSequence", None)
        self.shared = shared[0] if shared else None
        per = ds.get("PerFrameFunctionalGroupsSequence", None)
        self.per = list(per) if per else []
        if self.per and len(self.per) != frames:
            raise fail(path, f"PerFrameFunctionalGroupsSequence has {len(self.per)} items for "
                             f"{frames} frames")

    def item(self, k: int, sequence: str) -> Dataset | None:
        for source in ((self.per[k] if self.per else None), self.shared):
            if source is not None and sequence in source and len(source[sequence].value):
                return source[sequence].value[0]
        return None

    def values(self, frames: int, sequence: str, keyword: str, count: int) -> list:
        return [floats(self.item(k, sequence), keyword, count)
                if self.item(k, sequence) is not None else None for k in range(frames)]


def _one_value(path: Path, values: list, keyword: str, labels: list[str], tolerance: float):
    """The common value of a per-frame attribute (None if no frame has it; raises if they
    differ or only some frames have it)."""
    present = [v for v in values if v is not None]
    if not present:
        return None
    if len(present) < len(values):
        missing = [labels[k] for k, v in enumerate(values) if v is None]
        raise fail(path, f"{keyword} is missing for {len(missing)} of {len(values)} frames "
                         f"(e.g. {', '.join(missing[:3])})")
    odd = [labels[k] for k, v in enumerate(values)
           if np.max(np.abs(np.subtract(v, present[0]))) > tolerance * max(1.0, np.max(np.abs(v)))]
    if odd:
        raise fail(path, f"frames have different {keyword}: {labels[0]} has {present[0]}, "
                         f"{odd[0]} has {values[labels.index(odd[0])]} ({len(odd)} frames differ)")
    return present[0]


def _multiframe(path: Path, ds: Dataset, messages: list[str], frames: int) -> Reading:
    name = path.name
    groups = _Groups(path, ds, frames)
    labels = [f"frame {k + 1}" for k in range(frames)]
    stored = decode_pixels(path, ds)
    rows, cols = int(ds.get("Rows", 0) or 0), int(ds.get("Columns", 0) or 0)
    if stored.size != frames * rows * cols:
        raise fail(path, f"pixel data have shape {stored.shape}; expected {frames} frames of "
                         f"{rows} x {cols}")
    stored = stored.reshape(frames, rows, cols)
    stacks = {text(groups.item(k, "FrameContentSequence"), "StackID")
              for k in range(frames) if groups.item(k, "FrameContentSequence") is not None}
    if len(stacks - {""}) > 1:
        ids = sorted(stacks - {""})
        raise fail(path, f"holds {len(ids)} stacks (StackID {', '.join(ids)}); only "
                         "single-stack files are read")
    pixel = _one_value(path, groups.values(frames, "PixelMeasuresSequence", "PixelSpacing", 2),
                       "PixelSpacing", labels, 1e-4)
    pixel_source = f"PixelSpacing {'in the Pixel Measures' if pixel else 'at the top level'}"
    pixel = pixel or floats(ds, "PixelSpacing", 2)
    pixel = pixel if pixel is not None and min(pixel) > 0 else None
    iop = _one_value(path, groups.values(frames, "PlaneOrientationSequence",
                                         "ImageOrientationPatient", 6),
                     "ImageOrientationPatient", labels, 1e-4)
    iop = iop if iop is not None else floats(ds, "ImageOrientationPatient", 6)
    positions = groups.values(frames, "PlanePositionSequence", "ImagePositionPatient", 3)
    rescales = [rescale_of(groups.item(k, "PixelValueTransformationSequence")) or rescale_of(ds)
                for k in range(frames)]
    measures = [(" in the Pixel Measures", groups.item(k, "PixelMeasuresSequence"))
                for k in range(frames)]
    dz, dz_source = _slice_spacing(measures[:1] + [(" at the top level", ds)])
    reading = Reading(data=np.empty(0), index_to_world=np.eye(4), format="dicom-multiframe",
                      oriented=False, units=units_for(text(ds, "Modality"), rescales))
    reading.info = {**dataset_info(ds, messages), "n_files": 1, "n_slices": frames,
                    "n_frames": frames, "dtype_in_file": str(stored.dtype)}
    order = np.arange(frames)
    sorted_ok = iop is not None and frames > 1 and all(p is not None for p in positions)
    if sorted_ok:
        row, col, normal = direction_cosines(path, iop, "the frames")
        order, step_vector, dz, note = order_slices(path, np.array(positions), normal, labels,
                                                    "frames")
        dz_source = "PlanePositionSequence"
        if note:
            reading.warnings.append(note)
    dr, dc = pixel if pixel is not None else (1.0, 1.0)
    if pixel is None or dz is None:
        reading.spacing_warnings.append(_spacing_warning(name, pixel is None, dz is None, "frame"))
        reading.assumed_axes = _assumed(pixel is None, dz is None)
    dz = 1.0 if dz is None else dz
    if sorted_ok:
        reading.index_to_world = slice_affine(np.asarray(positions[order[0]]), step_vector,
                                              row, col, dr, dc)
        reading.oriented = True
        reading.info["orientation_source"] = "ImageOrientationPatient"
    else:
        if frames > 1:
            have = sum(p is not None for p in positions)
            why = ("no frame positions or orientation" if iop is None and not have else
                   "no orientation to sort the frame positions by" if iop is None else
                   "no frame positions (PlanePositionSequence)" if not have else
                   f"only {have} of {frames} frames have a position (PlanePositionSequence)")
            spacing = f"{dz:g} mm apart ({dz_source})" if dz_source else "1 mm apart (assumed)"
            reading.warnings.append(f"{name}: {why}: frames are taken in file order, {spacing}")
        first = positions[0] if positions[0] is not None else floats(ds, "ImagePositionPatient", 3)
        _place(path, reading, iop, first, dz, dr, dc, "frame 1")
    reading.info["slice_spacing_source"] = dz_source or "assumed"
    reading.info["pixel_spacing_source"] = pixel_source if pixel is not None else "assumed"
    reading.info["frame_order"] = [int(k) + 1 for k in order] if sorted_ok else "file order"
    unique = sorted({r[:2] for r in rescales if r is not None})
    reading.info["rescale"] = [list(r) for r in unique[:10]] if unique else None
    data = np.empty((frames, rows, cols), dtype=np.float32)
    for out_index, k in enumerate(order):
        data[out_index] = apply_rescale(stored[k], rescales[k], ds)
    reading.data = data
    return reading
