"""The :class:`Volume` every reader returns, its error, and the checks common to all formats.

Readers build a :class:`Reading` (what the file says, plus the assumptions they had to make) and
:func:`finish` turns it into a :class:`Volume`: it applies a caller's spacing override, checks
the geometry and the values, and makes ``data`` float32 and C-contiguous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fab.exchange.library_output import one_line

__all__ = ["Volume", "VolumeLoadError", "Reading", "fail", "finish", "check_spacing",
           "unoriented_affine", "no_orientation_warning", "assumed_spacing_warning", "jsonable"]

# LPS (DICOM patient coordinates) -> RAS+ (NIfTI / nibabel world): negate x and y.
LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])


class VolumeLoadError(ValueError):
    """A volume that cannot be read; the message names the file or folder and the problem."""


def fail(path: str | Path, problem: str) -> VolumeLoadError:
    """The error for ``path`` (as the caller spelled it) with ``problem`` in plain words, on one
    line (library messages quoted in ``problem`` may hold line breaks: nibabel's do)."""
    return VolumeLoadError(f"{path}: {one_line(problem)}")


@dataclass
class Volume:
    """A scalar 3-D volume in world millimetres.

    Attributes
    ----------
    data : (N0, N1, N2) float32, C-contiguous
        Values in ``units`` (DICOM rescale slope/intercept, NIfTI scl_slope/scl_inter applied).
    index_to_world : (4, 4) float64
        Maps the homogeneous array index ``(i0, i1, i2, 1)`` to RAS+ millimetres
        (+x towards the subject's right, +y anterior, +z superior).
    units : str
        ``"HU"`` for CT with a rescale, else ``"value"``.
    path : Path
        The file or folder given to :func:`~fab.exchange.volumes.load_volume`.
    format : str
        ``"dicom-series"``, ``"dicom-multiframe"``, ``"dicom-slice"``, ``"nifti"``, ``"tiff"``,
        ``"npy"`` or ``"npz"``.
    oriented : bool
        True when the directions of ``index_to_world`` come from the file's orientation; False
        when the array was placed by the "images seen from the front" convention.
    warnings : list of str
        One full sentence per assumption made, each starting with the file or folder name.
    info : dict
        JSON-able extras (modality, uids, file and slice counts, dtype in the file, ...).
    """

    data: np.ndarray
    index_to_world: np.ndarray
    units: str
    path: Path
    format: str
    oriented: bool
    warnings: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def spacing_mm(self) -> np.ndarray:
        """(3,) float64 voxel size along array axes 0, 1, 2 in mm (column norms of the affine)."""
        return np.linalg.norm(np.asarray(self.index_to_world, dtype=np.float64)[:3, :3], axis=0)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(N0, N1, N2) of ``data``."""
        n0, n1, n2 = self.data.shape
        return int(n0), int(n1), int(n2)


@dataclass
class Reading:
    """What a format reader found (internal; :func:`finish` makes the Volume).

    ``spacing_warnings`` are the "spacing missing, 1 mm assumed" sentences; they are dropped when
    the caller gives ``spacing_mm``. ``assumed_axes`` lists the array axes whose spacing was
    assumed rather than read.
    """

    data: np.ndarray
    index_to_world: np.ndarray
    format: str
    oriented: bool
    units: str = "value"
    warnings: list[str] = field(default_factory=list)
    spacing_warnings: list[str] = field(default_factory=list)
    assumed_axes: tuple[int, ...] = ()
    info: dict = field(default_factory=dict)


def unoriented_affine(spacing: tuple[float, float, float]) -> np.ndarray:
    """(4, 4) affine for an array (slices, rows, cols) without orientation.

    ``spacing`` = (ds, dr, dc) in mm. World x = col*dc, y = -row*dr, z = -slice*ds: seen from
    +z, slice 0 is nearest the viewer and each slice is upright, rows down, columns to the right.
    """
    ds, dr, dc = (float(v) for v in spacing)
    return np.array([[0.0, 0.0, dc, 0.0],
                     [0.0, -dr, 0.0, 0.0],
                     [-ds, 0.0, 0.0, 0.0],
                     [0.0, 0.0, 0.0, 1.0]])


def no_orientation_warning(name: str) -> str:
    return (f"{name}: no orientation in the file: the array is taken as (slice, row, column) "
            "and the slices as images seen from the front, slice 0 nearest the viewer "
            "(world x = column, y = -row, z = -slice)")


def assumed_spacing_warning(name: str, missing: str, assumption: str) -> str:
    """E.g. ``(name, "pixel spacing", "1 mm x 1 mm in-plane and 1 mm between frames")``."""
    return f"{name}: no {missing}: assuming {assumption}"


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars/arrays, tuples and Paths turned into JSON types; NaN -> None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def check_spacing(path: str, spacing_mm) -> np.ndarray:
    """``spacing_mm`` as (3,) float64 mm; raises unless three positive finite numbers."""
    try:
        values = np.asarray(spacing_mm, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        values = np.empty(0)
    if values.shape != (3,) or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise fail(path, f"spacing_mm must be three positive numbers (mm along array axes "
                         f"0, 1, 2); got {spacing_mm!r}")
    return values


def _fmt(values) -> str:
    return " x ".join(f"{float(v):.6g}" for v in values) + " mm"


def finish(path: str | Path, reading: Reading, spacing_mm=None) -> Volume:
    """Check ``reading`` and make the :class:`Volume` (raises :class:`VolumeLoadError`).

    ``spacing_mm`` (3,) overrides the column lengths of the affine (directions kept) and
    suppresses the reading's "missing spacing" warnings; the file's own spacing is recorded in
    ``info["spacing_override"]``.
    """
    source = str(path)
    name = Path(path).name or source
    data = np.asarray(reading.data)
    if data.ndim != 3:
        raise fail(source, f"expected a 3-D volume; got an array of shape {data.shape}")
    if min(data.shape) == 0:
        raise fail(source, f"volume is empty (shape {data.shape})")
    data = np.ascontiguousarray(data, dtype=np.float32)
    with np.errstate(over="ignore", invalid="ignore"):   # inf + -inf: NaN, said below
        total = np.sum(data, dtype=np.float64)
    if not np.isfinite(total):
        bad = int(data.size - np.count_nonzero(np.isfinite(data)))
        raise fail(source, f"{bad} of {data.size} values are not finite (NaN or infinity); "
                           "replace them in the file (nothing is filled in silently)")
    affine = np.array(reading.index_to_world, dtype=np.float64)
    if affine.shape != (4, 4) or not np.all(np.isfinite(affine)):
        raise fail(source, "the index-to-world matrix is not a finite 4 x 4 matrix")
    if not np.allclose(affine[3], [0, 0, 0, 1]):
        raise fail(source, f"the index-to-world matrix has bottom row {affine[3].tolist()}, "
                           "expected [0, 0, 0, 1]")
    warnings = list(reading.warnings)
    info = dict(reading.info)
    file_spacing = np.linalg.norm(affine[:3, :3], axis=0)
    if spacing_mm is not None:
        wanted = check_spacing(source, spacing_mm)
        if np.any(file_spacing <= 0):
            raise fail(source, "the file's geometry has a zero-length axis; cannot rescale it")
        affine[:3, :3] = affine[:3, :3] / file_spacing * wanted
        known = [k for k in range(3) if k not in reading.assumed_axes]
        info["spacing_override"] = {
            "spacing_mm": wanted.tolist(),
            "file_spacing_mm": [None if k in reading.assumed_axes else float(file_spacing[k])
                                for k in range(3)]}
        differs = [k for k in known
                   if abs(wanted[k] - file_spacing[k]) > 1e-6 * max(wanted[k], file_spacing[k])]
        if differs:
            warnings.append(f"{name}: spacing_mm {_fmt(wanted)} replaces the spacing in the file "
                            f"({_fmt(file_spacing)}) along array axes "
                            f"{', '.join(str(k) for k in differs)}")
    else:
        warnings = list(reading.spacing_warnings) + warnings
    linear = affine[:3, :3]
    if abs(np.linalg.det(linear)) <= 1e-12 * max(float(np.prod(np.linalg.norm(linear, axis=0))),
                                                 1e-300):
        raise fail(source, "the index-to-world matrix is singular (a zero voxel size or "
                           f"parallel axes): {np.round(linear, 6).tolist()}")
    info.setdefault("shape", list(data.shape))
    return Volume(data=data, index_to_world=affine, units=reading.units, path=Path(path),
                  format=reading.format, oriented=bool(reading.oriented), warnings=warnings,
                  info=jsonable(info))
