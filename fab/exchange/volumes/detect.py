"""Which reader a path needs: by suffix, by magic bytes, or by what a folder holds.

Everything here is cheap (names and at most 132 bytes of a few files); nothing is parsed.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

__all__ = ["VOLUME_SUFFIXES", "DICOM_SUFFIXES", "TIFF_SUFFIXES", "suffix_of", "has_dicom_preamble",
           "is_hidden", "is_dicomdir_name", "natural_key", "file_kind", "folder_kind",
           "is_volume_path"]

DICOM_SUFFIXES = (".dcm", ".dicom", ".ima")
TIFF_SUFFIXES = (".tif", ".tiff")
VOLUME_SUFFIXES = (".nii", ".nii.gz") + DICOM_SUFFIXES + TIFF_SUFFIXES + (".npy", ".npz")
_KIND_OF_SUFFIX = {".nii": "nifti", ".nii.gz": "nifti", ".npy": "npy", ".npz": "npz",
                   **{s: "dicom" for s in DICOM_SUFFIXES}, **{s: "tiff" for s in TIFF_SUFFIXES}}
_TIFF_MAGIC = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")  # classic and BigTIFF
_SNIFF_LIMIT = 64  # files of a folder whose first bytes is_volume_path looks at


def suffix_of(path: str | os.PathLike) -> str:
    """Lower-case volume suffix of ``path`` (``".nii.gz"`` counts as one), or ``""``."""
    name = Path(path).name.lower()
    for suffix in sorted(VOLUME_SUFFIXES, key=len, reverse=True):
        if name.endswith(suffix) and len(name) > len(suffix):
            return suffix
    return ""


def has_dicom_preamble(path: str | os.PathLike) -> bool:
    """True if the file has ``DICM`` at byte 128 (a DICOM Part 10 file)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(132)
    except OSError:
        return False
    return len(head) == 132 and head[128:132] == b"DICM"


def _has_tiff_magic(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(4) in _TIFF_MAGIC
    except OSError:
        return False


def is_hidden(name: str) -> bool:
    return name.startswith(".")


def is_dicomdir_name(name: str) -> bool:
    return name.upper() == "DICOMDIR"


def natural_key(name: str) -> list:
    """Sort key putting ``slice2`` before ``slice10`` (digit runs compared as numbers)."""
    return [(0, int(part), part) if part.isdigit() else (1, 0, part.lower())
            for part in re.split(r"(\d+)", name) if part]


def file_kind(path: Path) -> str | None:
    """``"dicom"``, ``"nifti"``, ``"tiff"``, ``"npy"``, ``"npz"`` for a file, or None."""
    kind = _KIND_OF_SUFFIX.get(suffix_of(path))
    if kind is not None:
        return kind
    if has_dicom_preamble(path):
        return "dicom"
    if _has_tiff_magic(path):
        return "tiff"
    return None


def _visible_files(folder: Path) -> list[os.DirEntry]:
    with os.scandir(folder) as entries:
        return sorted((e for e in entries if not is_hidden(e.name) and e.is_file()),
                      key=lambda e: e.name)


def folder_kind(folder: Path, limit: int | None = None) -> str | None:
    """``"dicom"`` if the folder holds DICOM files (by suffix or preamble), else ``"tiff"`` if it
    holds .tif/.tiff files, else None. ``limit`` caps how many files have their bytes read."""
    files = [e for e in _visible_files(folder) if not is_dicomdir_name(e.name)]
    if any(e.name.lower().endswith(DICOM_SUFFIXES) for e in files):
        return "dicom"
    others = [e for e in files if not e.name.lower().endswith(TIFF_SUFFIXES)]
    if any(has_dicom_preamble(e.path) for e in others[:limit]):
        return "dicom"
    if len(others) < len(files):
        return "tiff"
    return None


def is_volume_path(path: str | os.PathLike) -> bool:
    """Cheap test: does ``path`` look like something :func:`load_volume` reads?

    True for a name ending in one of :data:`VOLUME_SUFFIXES` (whether or not it exists), a file
    with the DICOM preamble, or a folder holding DICOM files or .tif/.tiff slices. Nothing is
    parsed; the answer says nothing about whether loading will succeed.
    """
    try:
        path = Path(path)
        if suffix_of(path) and not path.is_dir():
            return True
        if path.is_dir():
            return folder_kind(path, limit=_SNIFF_LIMIT) is not None
        return path.is_file() and has_dicom_preamble(path)
    except (OSError, TypeError, ValueError):
        return False
