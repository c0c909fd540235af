"""A volume to L layer images: orient, classify, crop, place, forward-project, encode.

Pure computation (arrays in, images out); the command line and the stack folder live in
:mod:`commands.compute_volume` and :mod:`fab.exchange.stack_folder`.

1. The voxel grid is matched to the view (:func:`fab.volume.placement.grid_axes_for_view`) and
   reordered to stack order (z, y, x).
2. The transfer function maps every voxel to relative absorbance per channel; its window is
   resolved from the data when automatic.
3. The grid is cropped to the voxels that absorb and placed on the tile.
4. The ink density (OD per mm of source) is the transfer function's, or, when automatic, the one
   that gives the darkest straight-on ray (99.9th percentile of the voxel columns) ``peak_od``.
5. Each layer's optical density comes from :func:`fab.volume.resample.iter_projected_layers`,
   is clipped to what one tile can hold (``max_layer_od``) and encoded as a transmittance image
   (:mod:`fab.volume.encoding`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fab.volume.encoding import ENCODING, optical_density_to_rgba
from fab.volume.placement import (VolumePlacement, content_box, grid_axes_for_view,
                                  place_volume, reorder_to_stack)
from fab.volume.resample import iter_projected_layers, layer_weights, pixel_weights

__all__ = ["VolumeOptions", "PreparedVolume", "VolumeLayers", "prepare_volume",
           "compute_volume_layers", "describe", "FILTER_DESCRIPTION"]

FILTER_DESCRIPTION = ("forward projection; in-plane: voxel tent (half-width one voxel) averaged "
                      "over each pixel; along z: voxel slab weighted by the layer tent "
                      "(half-width one layer spacing, end layers clamped)")

#: Relative absorbance below which a voxel counts as clear when cropping.
CROP_THRESHOLD = 1e-3


@dataclass(frozen=True)
class VolumeOptions:
    """Choices that shape a volume stack.

    Attributes
    ----------
    layers : int
        Number of layers L.
    resolution_px, dpi : optional
        Pixels along the tile's long side (default 1024), or pixels per inch.
    depth : {"fill", "proportional"}
        See :mod:`fab.volume.placement`.
    crop : bool
        Crop the grid to the voxels that absorb before scaling.
    peak_od : float
        Target optical density of the darkest straight-on ray when the density is automatic.
    max_layer_od : float
        Most optical density one tile's ink can hold; layers are clipped to it.
    """

    layers: int = 9
    resolution_px: int | None = None
    dpi: float | None = None
    depth: str = "fill"
    crop: bool = True
    peak_od: float = 1.5
    max_layer_od: float = 2.0

    def __post_init__(self):
        if self.layers < 1:
            raise ValueError(f"layers must be at least 1, got {self.layers}")
        if not (self.peak_od > 0 and np.isfinite(self.peak_od)):
            raise ValueError(f"peak optical density must be > 0, got {self.peak_od}")
        if not (self.max_layer_od > 0 and np.isfinite(self.max_layer_od)):
            raise ValueError(f"maximum layer optical density must be > 0, got {self.max_layer_od}")


@dataclass
class PreparedVolume:
    """Everything the forward projection needs, after orientation, classification and placement.

    Attributes
    ----------
    mu : (nz, ny, nx, 3) float32
        OD per mm of source path for every kept voxel, stack order.
    placement : VolumePlacement
    transfer : TransferFunction
        With window and density resolved.
    peak_column_od : float
        The 99.9th-percentile straight-on column optical density of ``mu``.
    seconds : dict
    """

    mu: np.ndarray
    placement: VolumePlacement
    transfer: Any
    peak_column_od: float
    seconds: dict[str, float] = field(default_factory=dict)


@dataclass
class VolumeLayers:
    """The result: images front to back and what the layers hold.

    Attributes
    ----------
    images : list of (H, W, 4) uint8
    layer_max_od : list of float
        Largest optical density of each layer (after clipping).
    clipped_px : list of int
        Pixels of each layer whose density was clipped to ``max_layer_od``.
    seconds : dict
    """

    images: list[np.ndarray]
    layer_max_od: list[float]
    clipped_px: list[int]
    seconds: dict[str, float]


def _peak_column_od(relative: np.ndarray, slab_src_mm: float) -> float:
    columns = relative.sum(axis=0).max(axis=-1) * slab_src_mm          # (ny, nx)
    hit = columns[columns > 0]
    return float(np.percentile(hit, 99.9)) if hit.size else 0.0


def prepare_volume(values: np.ndarray, index_to_world: np.ndarray, transfer, rotation: np.ndarray,
                   tile, options: VolumeOptions) -> PreparedVolume:
    """Orient, classify, crop and place a volume.

    Parameters
    ----------
    values : (N0, N1, N2) float
        The volume in its file's axis order and units.
    index_to_world : (4, 4) float
        Array index -> world mm.
    transfer : TransferFunction
        From :func:`fab.volume.transfer.load_transfer` (window and density may be automatic).
    rotation : (3, 3) float
        World -> stack frame, :func:`fab.placement.parse_view`.
    tile : TileProfile
    options : VolumeOptions

    Raises
    ------
    ValueError
        When nothing in the volume absorbs under this transfer function and window.
    """
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    grid = grid_axes_for_view(index_to_world, rotation)
    ordered = reorder_to_stack(values, grid)
    transfer = transfer.resolve_window(np.asarray(values))
    relative = transfer.relative_absorbance(ordered)                    # (nz, ny, nx, 3)
    seconds["classify"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    absorbs = relative.max(axis=-1) > CROP_THRESHOLD
    if not absorbs.any():
        w = transfer.window
        raise ValueError(f"nothing in the volume absorbs: every value maps to clear under "
                         f"transfer function {transfer.name} (window level {w.level:g}, width "
                         f"{w.width:g} {transfer.units}); choose another --window or --transfer")
    crop = content_box(absorbs) if options.crop else tuple((0, n) for n in ordered.shape)
    relative = np.ascontiguousarray(relative[tuple(slice(lo, hi) for lo, hi in crop)])
    placement = place_volume(grid, crop, np.shape(values), tile, options.layers,
                             resolution_px=options.resolution_px, dpi=options.dpi,
                             depth=options.depth)
    slab_src = grid.spacing_src_mm[0]
    peak = _peak_column_od(relative, slab_src)
    if transfer.density_od_per_mm is None:
        transfer = transfer.with_density(options.peak_od / peak)
    mu = relative
    mu *= np.float32(transfer.density_od_per_mm)
    seconds["crop_place"] = time.perf_counter() - t0
    return PreparedVolume(mu, placement, transfer, peak * transfer.density_od_per_mm, seconds)


def compute_volume_layers(prepared: PreparedVolume, options: VolumeOptions,
                          progress: Callable[[str, int, int], None] | None = None) -> VolumeLayers:
    """Forward-project the prepared volume and encode the layers, front to back."""
    p = prepared.placement
    t0 = time.perf_counter()
    size = p.voxel_size_mm
    wx = pixel_weights(p.centres_mm("x"), size[0], p.width_px, p.pixel_pitch_mm)
    wy = pixel_weights(p.centres_mm("y"), size[1], p.height_px, p.pixel_pitch_mm)
    wz = layer_weights(*p.slab_bounds_mm(), p.z_mm)
    images, maxima, clipped = [], [], []
    project = encode = 0.0
    total = len(p.z_mm)
    layers = iter_projected_layers(prepared.mu, p.grid.spacing_src_mm[0], wz, wy, wx)
    for k in range(total):
        t1 = time.perf_counter()
        od = next(layers)
        t2 = time.perf_counter()
        peak = float(od.max())
        clipped.append(0)
        if peak > options.max_layer_od:
            clipped[-1] = int((od.max(axis=-1) > options.max_layer_od).sum())
            np.minimum(od, np.float32(options.max_layer_od), out=od)
            peak = options.max_layer_od
        maxima.append(peak)
        images.append(optical_density_to_rgba(od))
        t3 = time.perf_counter()
        project += t2 - t1
        encode += t3 - t2
        if progress is not None:
            progress("resample", k + 1, total)
    seconds = dict(prepared.seconds)
    seconds["weights"] = (time.perf_counter() - t0) - project - encode
    seconds["project"] = project
    seconds["encode"] = encode
    return VolumeLayers(images, maxima, clipped, seconds)


def describe(prepared: PreparedVolume, options: VolumeOptions) -> dict[str, Any]:
    """The manifest's ``steps.volume`` entry: enough to redo the stack and to render its source."""
    p = prepared.placement
    return {
        "transfer": prepared.transfer.describe(),
        "filter": FILTER_DESCRIPTION,
        "depth": options.depth,
        "crop": options.crop,
        "peak_od": options.peak_od,
        "max_layer_od": options.max_layer_od,
        "encoding": ENCODING,
        "grid_axes": list(p.grid.axes),
        "grid_flips": list(p.grid.flips),
        "grid_tilt_deg": p.grid.tilt_deg,
        "crop_box": [list(c) for c in p.crop],
        "scale_xy": p.scale_xy,
        "scale_z": p.scale_z,
        "index_to_stack": p.index_to_stack(),
    }
