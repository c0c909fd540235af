"""Read scalar 3-D volumes (CT/MRI and other scans) into a :class:`Volume` in RAS+ millimetres.

Formats: a folder holding one DICOM series, a single DICOM file (2-D slice or multi-frame),
NIfTI (.nii, .nii.gz), TIFF stacks (multi-page or ImageJ hyperstack, or a folder of 2-D
slices), NumPy .npy/.npz. See docs/volume_readers.md for the conventions, warnings and errors.

World frame
-----------
RAS+ millimetres, as NIfTI/nibabel: x increases from the subject's left to the Right, y from
posterior to Anterior, z from inferior to Superior. DICOM patient coordinates (LPS+) are
converted by negating x and y.

Public objects
--------------
load_volume
    Path -> Volume.
is_volume_path
    Cheap test by suffix / folder content.
Volume, VolumeLoadError, VOLUME_SUFFIXES
"""

from __future__ import annotations

import os
from pathlib import Path

from fab.exchange.library_output import held_library_output
from fab.exchange.volumes.detect import VOLUME_SUFFIXES, file_kind, folder_kind, is_volume_path
from fab.exchange.volumes.model import Volume, VolumeLoadError, check_spacing, fail, finish

__all__ = ["Volume", "VolumeLoadError", "load_volume", "is_volume_path", "VOLUME_SUFFIXES"]

_NEEDS = {"pydicom": "pydicom", "nibabel": "nibabel", "tifffile": "tifffile"}
_KIND_NAMES = {"dicom": "DICOM", "dicom-folder": "a DICOM series", "nifti": "NIfTI",
               "tiff": "TIFF", "tiff-folder": "TIFF slices", "npy": ".npy", "npz": ".npz"}


def _reader(kind: str):
    """The reader function for ``kind`` (imported on use: pydicom/nibabel load only if needed)."""
    if kind == "dicom":
        from fab.exchange.volumes.dicom_file import read_dicom_file
        return read_dicom_file
    if kind == "dicom-folder":
        from fab.exchange.volumes.dicom_series import read_dicom_folder
        return read_dicom_folder
    if kind == "nifti":
        from fab.exchange.volumes.nifti import read_nifti
        return read_nifti
    if kind in ("tiff", "tiff-folder"):
        from fab.exchange.volumes.tiff import read_tiff, read_tiff_folder
        return read_tiff if kind == "tiff" else read_tiff_folder
    from fab.exchange.volumes.arrays import read_npy, read_npz
    return read_npy if kind == "npy" else read_npz


def _kind_of(source: str, path: Path) -> str:
    if path.is_dir():
        return "tiff-folder" if folder_kind(path) == "tiff" else "dicom-folder"
    kind = file_kind(path)
    if kind is None:
        raise fail(source, f"unsupported file type; expected a DICOM file or a file ending in "
                           f"{', '.join(VOLUME_SUFFIXES)}, or a folder of DICOM or TIFF slices")
    if path.stat().st_size == 0:
        raise fail(source, "file is empty")
    return kind


def load_volume(path: str | os.PathLike, *,
                spacing_mm: tuple[float, float, float] | None = None) -> Volume:
    """Load a scalar volume from a file or a folder.

    Parameters
    ----------
    path : str or os.PathLike
        A folder holding one DICOM series (or .tif/.tiff slices), or a ``.dcm``/``.dicom``/
        ``.ima`` (or any DICOM Part 10 file), ``.nii``/``.nii.gz``, ``.tif``/``.tiff``,
        ``.npy`` or ``.npz`` file.
    spacing_mm : (3,) float, optional
        Voxel size in mm along array axes 0, 1, 2. Replaces the lengths of the columns of
        ``index_to_world`` (their directions are kept) and silences the "no spacing, 1 mm
        assumed" warnings. Spacing read from the file is replaced too (the file's values are
        kept in ``info["spacing_override"]`` and a warning says so).

    Returns
    -------
    Volume
        ``data`` (N0, N1, N2) float32 C-contiguous (rescale applied), ``index_to_world``
        (4, 4) float64 index -> RAS+ mm, ``units``, ``format``, ``oriented``, ``warnings``
        (each assumption made, as a sentence naming the file) and ``info``.

    Raises
    ------
    VolumeLoadError
        The path does not exist, the file type is not supported, the file is unreadable or
        corrupt, the data are not one single-channel 3-D volume, a DICOM series is not one
        regular stack (several series, mixed sizes/orientations/spacings, duplicate or missing
        slices), pixel data cannot be decoded, or the values contain NaN/infinity. The message
        starts with the path and says what is wrong.
    """
    source = os.fspath(path)
    source = source.decode() if isinstance(source, bytes) else source
    if spacing_mm is not None:
        check_spacing(source, spacing_mm)
    path = Path(source)
    if not path.exists():
        raise fail(source, "no such file or folder")
    kind = None
    try:
        with held_library_output() as notes:  # pydicom, nibabel, tifffile: nothing on stderr
            kind = _kind_of(source, path)
            reading = _reader(kind)(path)
    except VolumeLoadError:
        raise
    except ModuleNotFoundError as exc:
        package = _NEEDS.get((exc.name or "").split(".")[0])
        if package is None:
            raise
        raise fail(source, f"reading {_KIND_NAMES.get(kind, 'this file')} needs the Python "
                           f"package {package} (pip install {package})") from exc
    except OSError as exc:
        raise fail(source, f"cannot be read ({exc.strerror or exc})") from exc
    except Exception as exc:  # never hand the caller a bare pydicom/nibabel/tifffile error
        raise fail(source, f"cannot be read as {_KIND_NAMES.get(kind, 'a volume')} "
                           f"({type(exc).__name__}: {exc})") from exc
    volume = finish(source, reading, spacing_mm)
    volume.warnings.extend(f"{path.name or source}: {note}" for note in notes)
    return volume
