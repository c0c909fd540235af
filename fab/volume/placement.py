"""Placing a volume in the stack: view axis, voxel order, crop and scale (DESIGN sections 3, 6).

The viewer stands on one side of the volume (a ``--view`` as for meshes, :func:`fab.placement.
parse_view`, applied to the volume's world frame, RAS millimetres for DICOM and NIfTI). The layers
are parallel to the voxel slices that face the viewer, so the voxel grid's axes are matched to
the stack's axes (the nearest signed permutation; a grid tilted from the view is snapped to it
and the tilt reported). The volume is then cropped to its visible content, scaled to the tile's
printable area and spread over the stack's depth:

* ``depth="fill"`` (default): x and y share one scale that fits the printable area; z is scaled
  so the content fills the L layer slabs (``L * spacing`` deep), which for most medical volumes
  compresses depth (the paper's 17 tiles of 3 mm hold a whole brain).
* ``depth="proportional"``: one scale for all three axes, the smallest that fits.

Voxel (kz, ky, kx) of the reordered, cropped grid covers the box ``origin + [k, k + 1) * size``
in stack mm, ``size = spacing_src * (scale_z, scale_xy, scale_xy)``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from fab.placement import tile_pixels

__all__ = ["VolumePlacement", "grid_axes_for_view", "reorder_to_stack", "content_box",
           "place_volume"]

DEPTH_MODES = ("fill", "proportional")


@dataclass(frozen=True)
class GridAxes:
    """Which source array axis runs along each stack axis.

    Attributes
    ----------
    axes : (3,) int
        Source array axis along stack z, y, x (that order).
    flips : (3,) bool
        Whether that source axis runs against the stack axis.
    spacing_src_mm : (3,) float
        Source voxel spacing along stack z, y, x, mm.
    tilt_deg : float
        Largest angle between a source axis and the stack axis it was matched to (0 for a grid
        aligned with the view).
    """

    axes: tuple[int, int, int]
    flips: tuple[bool, bool, bool]
    spacing_src_mm: tuple[float, float, float]
    tilt_deg: float


def grid_axes_for_view(index_to_world: np.ndarray, rotation: np.ndarray) -> GridAxes:
    """Match the voxel grid's axes to the stack's.

    Parameters
    ----------
    index_to_world : (4, 4) float
        Array index -> world mm.
    rotation : (3, 3) float
        World -> stack frame (unscaled), from :func:`fab.placement.parse_view`.
    """
    linear = np.asarray(rotation, np.float64) @ np.asarray(index_to_world, np.float64)[:3, :3]
    spacing = np.linalg.norm(linear, axis=0)
    if np.any(spacing <= 0) or not np.all(np.isfinite(spacing)):
        raise ValueError(f"index_to_world has a degenerate axis (spacing {spacing.tolist()})")
    unit = linear / spacing                       # columns: source axes in stack coordinates
    best, best_score = None, -1.0
    for perm in itertools.permutations(range(3)):  # perm[a]: source axis along stack axis a (x, y, z)
        score = sum(abs(unit[a, perm[a]]) for a in range(3))
        if score > best_score:
            best, best_score = perm, score
    cosines = [abs(unit[a, best[a]]) for a in range(3)]
    tilt = math.degrees(math.acos(min(1.0, min(cosines))))
    order = (2, 1, 0)                               # stack z, y, x
    axes = tuple(int(best[a]) for a in order)
    flips = tuple(bool(unit[a, best[a]] < 0) for a in order)
    return GridAxes(axes, flips, tuple(float(spacing[best[a]]) for a in order), tilt)


def reorder_to_stack(data: np.ndarray, grid: GridAxes) -> np.ndarray:
    """The source array as (z, y, x) in stack order, front slice first (a view, no copy)."""
    out = np.transpose(np.asarray(data), grid.axes)
    flip = tuple(slice(None, None, -1) if f else slice(None) for f in grid.flips)
    return out[flip]


def content_box(mask: np.ndarray, margin: int = 1) -> tuple[tuple[int, int], ...]:
    """Bounding box ``((z0, z1), (y0, y1), (x0, x1))`` (half-open) of True voxels, grown by
    ``margin`` voxels and clipped to the array; the whole array if nothing is True."""
    mask = np.asarray(mask, bool)
    if not mask.any():
        return tuple((0, n) for n in mask.shape)
    box = []
    for axis in range(mask.ndim):
        other = tuple(a for a in range(mask.ndim) if a != axis)
        hit = np.flatnonzero(mask.any(axis=other))
        box.append((max(0, int(hit[0]) - margin), min(mask.shape[axis], int(hit[-1]) + 1 + margin)))
    return tuple(box)


@dataclass(frozen=True)
class VolumePlacement:
    """Where the reordered, cropped voxel grid sits in the stack.

    Attributes
    ----------
    grid : GridAxes
    crop : ((z0, z1), (y0, y1), (x0, x1))
        Half-open index ranges of the reordered grid that are kept.
    source_shape : (3,) int
        Shape of the source array (its own axis order).
    scale_xy, scale_z : float
        Stack mm per source mm in the layer plane and along z.
    width_px, height_px : int
    pixel_pitch_mm : float
    z_mm : (L,) float
        Layer planes, ``k * spacing_mm``.
    spacing_mm : float
        Layer spacing (the tile's), mm.
    origin_mm : (3,) float
        Stack (x, y, z) of the cropped grid's front top-left corner.
    """

    grid: GridAxes
    crop: tuple[tuple[int, int], tuple[int, int], tuple[int, int]]
    source_shape: tuple[int, int, int]
    scale_xy: float
    scale_z: float
    width_px: int
    height_px: int
    pixel_pitch_mm: float
    z_mm: np.ndarray
    spacing_mm: float
    origin_mm: np.ndarray

    @property
    def shape_zyx(self) -> tuple[int, int, int]:
        return tuple(hi - lo for lo, hi in self.crop)

    @property
    def voxel_size_mm(self) -> np.ndarray:
        """(3,) stack size of one voxel along x, y, z."""
        sz, sy, sx = self.grid.spacing_src_mm
        return np.array([sx * self.scale_xy, sy * self.scale_xy, sz * self.scale_z])

    def centres_mm(self, axis: str) -> np.ndarray:
        """Voxel centres along stack axis ``"x"``, ``"y"`` or ``"z"``, mm."""
        a = "xyz".index(axis)
        n = self.shape_zyx[2 - a]
        return self.origin_mm[a] + (np.arange(n) + 0.5) * self.voxel_size_mm[a]

    def slab_bounds_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Front and back faces of each voxel slab along z, stack mm."""
        n = self.shape_zyx[0]
        lo = self.origin_mm[2] + np.arange(n) * self.voxel_size_mm[2]
        return lo, lo + self.voxel_size_mm[2]

    def index_to_stack(self) -> np.ndarray:
        """(4, 4): source array index (its own axis order) -> stack mm of that voxel's centre."""
        # source index -> reordered, cropped index (a signed permutation plus offset)
        to_grid = np.zeros((4, 4))
        to_grid[3, 3] = 1.0
        for row, (axis, flip, (lo, _)) in enumerate(zip(self.grid.axes, self.grid.flips, self.crop)):
            n = self.source_shape[axis]
            to_grid[row, axis] = -1.0 if flip else 1.0
            to_grid[row, 3] = (n - 1 - lo) if flip else -lo
        # reordered index (kz, ky, kx) -> stack (x, y, z) of the voxel centre
        size = self.voxel_size_mm
        to_stack = np.zeros((4, 4))
        to_stack[3, 3] = 1.0
        for a in range(3):                 # stack axis a (x, y, z) comes from grid row 2 - a
            to_stack[a, 2 - a] = size[a]
            to_stack[a, 3] = self.origin_mm[a] + 0.5 * size[a]
        return to_stack @ to_grid


def place_volume(grid: GridAxes, crop, source_shape, tile, layers: int, *,
                 resolution_px: int | None = None, dpi: float | None = None,
                 depth: str = "fill") -> VolumePlacement:
    """Scale and centre the cropped grid on the tile's printable area and the stack's depth.

    Parameters
    ----------
    grid : GridAxes
    crop : ((z0, z1), (y0, y1), (x0, x1))
        Kept ranges of the reordered grid.
    source_shape : (3,) int
    tile : TileProfile
        Needs ``width_mm, height_mm, margin_mm, layer_spacing_mm``.
    layers : int
        L >= 1.
    resolution_px, dpi : optional
        Pixels along the tile's long side (default 1024), or pixels per inch.
    depth : {"fill", "proportional"}
    """
    if layers < 1:
        raise ValueError(f"layers must be >= 1, got {layers}")
    if depth not in DEPTH_MODES:
        raise ValueError(f"depth must be one of {', '.join(DEPTH_MODES)}, got {depth!r}")
    pitch, width_px, height_px = tile_pixels(tile.width_mm, tile.height_mm, resolution_px, dpi)
    n = np.array([hi - lo for lo, hi in crop], dtype=np.float64)          # z, y, x
    extent = n * np.asarray(grid.spacing_src_mm)                           # source mm
    spacing = float(tile.layer_spacing_mm)
    stack_depth = layers * spacing
    scale_xy = min((tile.width_mm - 2 * tile.margin_mm) / extent[2],
                   (tile.height_mm - 2 * tile.margin_mm) / extent[1])
    scale_z = stack_depth / extent[0]
    if depth == "proportional":
        scale_xy = scale_z = min(scale_xy, scale_z)
    size = np.array([extent[2] * scale_xy, extent[1] * scale_xy, extent[0] * scale_z])
    centre = np.array([width_px * pitch / 2, height_px * pitch / 2, spacing * (layers - 1) / 2])
    z = np.arange(layers, dtype=np.float64) * spacing
    return VolumePlacement(grid, tuple(tuple(int(v) for v in c) for c in crop),
                           tuple(int(s) for s in source_shape), float(scale_xy), float(scale_z),
                           width_px, height_px, pitch, z, spacing, centre - size / 2)
