"""DICOM slice geometry: direction cosines, ordering slices along their normal, the affine.

Conventions (DICOM PS3.3 C.7.6.2): ImageOrientationPatient = (row direction cosines: the
direction of increasing column index, column direction cosines: the direction of increasing row
index); PixelSpacing = (spacing between rows, spacing between columns); ImagePositionPatient is
the centre of the first transmitted pixel; all in LPS+ millimetres. The array is
(slice, row, col) and the LPS position of (s, r, c) is
``IPP_first + c*dc*rowcos + r*dr*colcos + s*step``; index_to_world is that in RAS+ (x, y negated).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fab.exchange.volumes.model import LPS_TO_RAS, fail

__all__ = ["ORIENTATION_TOLERANCE", "direction_cosines", "same_orientation", "order_slices",
           "slice_affine"]

ORIENTATION_TOLERANCE = 1e-4  # largest difference between direction cosines of one stack
SPACING_TOLERANCE = 0.01      # relative: slice gaps may differ from the common step this much
SHEAR_TOLERANCE = 0.01        # relative: in-plane drift per slice (gantry tilt) beyond this shears


def direction_cosines(path: Path, iop: list[float], where: str
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rowcos, colcos, normal) unit (3,) vectors from ImageOrientationPatient ``iop`` (6,).

    ``normal = rowcos x colcos``. Raises if the two vectors are not unit-length and perpendicular
    (to 1e-3, the precision DICOM writers round to).
    """
    values = np.asarray(iop, dtype=np.float64)
    row, col = values[:3], values[3:]
    lengths = np.linalg.norm(row), np.linalg.norm(col)
    if min(lengths) < 1e-6 or max(abs(n - 1) for n in lengths) > 1e-2 \
            or abs(np.dot(row, col)) > 1e-2:
        raise fail(path, f"ImageOrientationPatient of {where} ({', '.join(f'{v:g}' for v in iop)}) "
                         "is not two perpendicular unit vectors")
    row, col = row / lengths[0], col / lengths[1]
    normal = np.cross(row, col)
    return row, col, normal / np.linalg.norm(normal)


def same_orientation(a: list[float], b: list[float]) -> bool:
    return bool(np.max(np.abs(np.subtract(a, b))) <= ORIENTATION_TOLERANCE)


def order_slices(path: Path, positions: np.ndarray, normal: np.ndarray, labels: list[str],
                 what: str = "slices") -> tuple[np.ndarray, np.ndarray, float, str | None]:
    """Sort slices by the projection of their positions on ``normal`` and check the spacing.

    Parameters
    ----------
    path : Path
        File or folder named in errors.
    positions : (n, 3) float64
        ImagePositionPatient of each slice (LPS mm), n >= 2.
    normal : (3,) float64
        Unit slice normal.
    labels : list of str
        Name of each slice for messages (file name, or "frame 3").
    what : str
        "slices" or "frames", for messages.

    Returns
    -------
    order : (n,) int64
        Indices into ``positions`` from the lowest to the highest projection.
    slice_vector : (3,) float64
        LPS step from one sorted slice to the next: ``step * normal``, or the mean measured
        step when the stack is sheared (then ``note`` says so).
    step : float
        Uniform spacing between slices along the normal, mm.
    note : str or None
        Sentence about a sheared stack (gantry tilt), else None.
    """
    positions = np.asarray(positions, dtype=np.float64)
    n = len(positions)
    proj = positions @ normal
    order = np.argsort(proj, kind="stable")
    gaps = np.diff(proj[order])
    positive = gaps[gaps > 1e-6]
    step = float(np.median(positive)) if positive.size else 0.0
    same = np.flatnonzero(gaps <= max(1e-6, SPACING_TOLERANCE * step))
    if same.size:
        k = int(same[0])
        more = f" ({same.size} pairs in all)" if same.size > 1 else ""
        raise fail(path, f"two {what} at the same position: {labels[order[k]]} and "
                         f"{labels[order[k + 1]]} are both at {proj[order[k]]:.4g} mm along the "
                         f"slice normal{more}; the {what} hold more than one volume (several "
                         "acquisitions, echoes or time points?): point at one volume's files")
    irregular = np.flatnonzero(np.abs(gaps - step) > SPACING_TOLERANCE * step)
    if irregular.size:
        k = int(irregular[0])
        more = f"; {irregular.size} irregular gaps in all" if irregular.size > 1 else ""
        raise fail(path, f"non-uniform slice spacing: the gap between {labels[order[k]]} and "
                         f"{labels[order[k + 1]]} is {gaps[k]:.4g} mm where the other {what} are "
                         f"{step:.4g} mm apart (missing slice?{more})")
    ordered = positions[order]
    measured = (ordered[-1] - ordered[0]) / (n - 1)
    fitted = ordered[0] + np.arange(n)[:, None] * measured
    drift = float(np.max(np.linalg.norm(ordered - fitted, axis=1)))
    if drift > 0.1 * step:
        raise fail(path, f"the {what}' positions do not lie on one line (off by up to "
                         f"{drift:.3g} mm): not one regular stack")
    in_plane = measured - np.dot(measured, normal) * normal
    if np.linalg.norm(in_plane) <= SHEAR_TOLERANCE * step:
        return order, step * normal, step, None
    angle = np.degrees(np.arctan2(np.linalg.norm(in_plane), np.dot(measured, normal)))
    note = (f"{path.name}: each of the {what} is shifted {np.linalg.norm(in_plane):.3g} mm "
            f"in-plane from the previous one ({angle:.3g} degrees, gantry tilt?): the volume is "
            "sheared and index_to_world follows the slice positions")
    return order, measured, step, note


def slice_affine(origin_lps, slice_vector_lps, rowcos, colcos, row_spacing: float,
                 col_spacing: float) -> np.ndarray:
    """(4, 4) RAS+ index_to_world of an array (slice, row, col) from LPS geometry.

    ``row_spacing`` (dr, PixelSpacing[0]) is the distance between rows, i.e. the step along
    ``colcos``; ``col_spacing`` (dc, PixelSpacing[1]) the step along ``rowcos``.
    """
    lps = np.eye(4)
    lps[:3, 0] = slice_vector_lps
    lps[:3, 1] = np.asarray(colcos, dtype=np.float64) * row_spacing
    lps[:3, 2] = np.asarray(rowcos, dtype=np.float64) * col_spacing
    lps[:3, 3] = origin_lps
    return LPS_TO_RAS @ lps
