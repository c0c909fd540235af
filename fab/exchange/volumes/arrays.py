"""NumPy volumes: ``.npy`` (one 3-D array) and ``.npz``.

An ``.npz`` holds either a single array (any name), or ``data`` (3-D) with optional
``spacing_mm`` (3,) and optional ``index_to_world`` (4, 4) (then the volume is oriented).
Without ``index_to_world`` the array is (slice, row, col) placed by the "images seen from the
front" convention. Files are loaded with ``allow_pickle=False``: object arrays are refused.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from fab.exchange.volumes.model import (Reading, VolumeLoadError, assumed_spacing_warning, fail,
                                        no_orientation_warning, unoriented_affine)

__all__ = ["read_npy", "read_npz"]

_NPZ_KEYS = ("data", "spacing_mm", "index_to_world")


def _check_volume(path: Path, array: np.ndarray, what: str) -> np.ndarray:
    if array.dtype.kind not in "biuf":
        raise fail(path, f"{what} has dtype {array.dtype}; a volume needs real numbers "
                         "(bool, integer or float)")
    if array.ndim != 3:
        raise fail(path, f"{what} has shape {array.shape}; a volume needs a 3-D array "
                         "(slice, row, col)")
    return array


def _pickle_problem(path: Path, exc: Exception):
    if "allow_pickle" in str(exc) or "pickle" in str(exc).lower():
        return fail(path, "holds an object array (Python objects, not numbers); only plain "
                          "numeric arrays are read (pickled data are refused)")
    return fail(path, f"cannot be read as a NumPy file ({type(exc).__name__}: {exc})")


def _unoriented(path: Path, data: np.ndarray, spacing, info: dict, fmt: str) -> Reading:
    name = path.name
    reading = Reading(data=data, index_to_world=unoriented_affine(spacing or (1.0, 1.0, 1.0)),
                      format=fmt, oriented=False, warnings=[no_orientation_warning(name)],
                      info=info)
    if spacing is None:
        reading.spacing_warnings.append(assumed_spacing_warning(
            name, "voxel spacing", "1 mm along each axis (give spacing_mm to set it)"))
        reading.assumed_axes = (0, 1, 2)
    return reading


def read_npy(path: Path) -> Reading:
    """Read a ``.npy`` holding a 3-D numeric array (raises VolumeLoadError)."""
    try:
        with open(path, "rb") as fh:        # closed here even when numpy gives up half way
            array = np.load(fh, allow_pickle=False)
    except ValueError as exc:
        raise _pickle_problem(path, exc) from exc
    except Exception as exc:
        raise fail(path, f"cannot be read as a .npy file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(array, np.ndarray):
        raise fail(path, "does not hold an array")
    _check_volume(path, array, "the array")
    info = {"dtype_in_file": str(array.dtype)}
    return _unoriented(path, np.ascontiguousarray(array, dtype=np.float32), None, info, "npy")


def _spacing(path: Path, value: np.ndarray) -> tuple[float, float, float]:
    spacing = np.asarray(value)
    if spacing.dtype.kind not in "iuf" or spacing.shape != (3,) or \
            not np.all(np.isfinite(spacing)) or np.any(spacing <= 0):
        raise fail(path, f"'spacing_mm' must be three positive numbers (mm along array axes 0, "
                         f"1, 2); got {spacing.tolist()!r}")
    return tuple(float(v) for v in spacing)


def _affine(path: Path, value: np.ndarray) -> np.ndarray:
    affine = np.asarray(value)
    if affine.dtype.kind not in "iuf" or affine.shape != (4, 4) or \
            not np.all(np.isfinite(affine)):
        raise fail(path, f"'index_to_world' must be a finite 4 x 4 matrix; got shape "
                         f"{affine.shape} {affine.dtype}")
    return affine.astype(np.float64)


def read_npz(path: Path) -> Reading:
    """Read an ``.npz`` volume (see the module docstring; raises VolumeLoadError)."""
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as archive:
            keys = list(archive.files)
            if len(keys) == 1:
                arrays = {"data": archive[keys[0]]}
            elif "data" in keys:
                extra = [k for k in keys if k not in _NPZ_KEYS]
                if extra:
                    raise fail(path, f"unexpected arrays {', '.join(map(repr, extra))} next to "
                                     f"'data'; an .npz volume holds 'data' and optionally "
                                     f"'spacing_mm' and 'index_to_world'")
                arrays = {k: archive[k] for k in keys}
            else:
                names = ", ".join(map(repr, keys)) or "none"
                raise fail(path, f"holds {len(keys)} arrays ({names}) and none is called "
                                 "'data'; an .npz volume holds one array, or 'data' with "
                                 "optional 'spacing_mm' and 'index_to_world'")
    except VolumeLoadError:
        raise
    except ValueError as exc:
        raise _pickle_problem(path, exc) from exc
    except (OSError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise fail(path, f"cannot be read as an .npz file ({type(exc).__name__}: {exc})") from exc
    name = keys[0] if len(keys) == 1 else "data"
    data = _check_volume(path, arrays["data"], f"array {name!r}")
    info = {"dtype_in_file": str(data.dtype), "npz_keys": keys}
    data = np.ascontiguousarray(data, dtype=np.float32)
    spacing = _spacing(path, arrays["spacing_mm"]) if "spacing_mm" in arrays else None
    if "index_to_world" not in arrays:
        return _unoriented(path, data, spacing, info, "npz")
    affine = _affine(path, arrays["index_to_world"])
    if spacing is not None:
        columns = np.linalg.norm(affine[:3, :3], axis=0)
        if not np.allclose(columns, spacing, rtol=1e-5, atol=0):
            raise fail(path, f"'spacing_mm' {list(spacing)} contradicts 'index_to_world', whose "
                             f"axes are {columns.round(6).tolist()} mm long; give one of them")
    info["affine_source"] = "index_to_world"
    return Reading(data=data, index_to_world=affine, format="npz", oriented=True, info=info)
