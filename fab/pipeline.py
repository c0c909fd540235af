"""The surface pipeline: placed mesh in, layer images out (paper 3.1, DESIGN 4).

Stages, each timed: projection (view directions, ray casting, saliency, graph cut: see
:mod:`fab.projection`), then per layer shadow correction (:mod:`fab.shadow`) and absorption
compensation (:mod:`fab.absorption`), then encoding to 8-bit sRGB + alpha. Pure: arrays in,
arrays out; no files.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from fab.absorption import AirlightModel, compensate_absorption
from fab.colour import linear_to_srgb, to_uint8
from fab.mesh import ColoredMesh
from fab.placement import Placement, place_on_tile
from fab.projection import Geometry, LayerProjection, ProjectionOptions, project
from fab.shadow import correct_shadow
from fab.surface import OcclusionPlan

__all__ = ["SurfaceOptions", "SurfaceResult", "PlacedSurface", "place_surface", "compute_surface_layers",
           "correct_layers"]

Progress = Callable[[str, int, int], None]


@dataclass
class SurfaceOptions:
    """Everything that shapes a surface stack besides the mesh and the layer grid.

    Attributes
    ----------
    method : str
        A key of :data:`fab.projection.PROJECTIONS`.
    projection : ProjectionOptions
    shadow_correction : bool
    min_ao : float
        Floor on ambient occlusion in the shadow correction (gain at most 1 / min_ao).
    absorption : bool
    airlight : AirlightModel or None
        Required when ``absorption`` is on.
    compress_layers : int
        Layers in front of the reference layer whose gamut is compressed (paper: 3, so the
        reference is the fourth layer).
    """

    method: str = "mean-view"
    projection: ProjectionOptions = field(default_factory=ProjectionOptions)
    shadow_correction: bool = True
    min_ao: float = 0.25
    absorption: bool = True
    airlight: AirlightModel | None = None
    compress_layers: int = 3

    def describe(self) -> dict:
        """JSON-able record of the steps and their parameters (for ``stack.json``)."""
        steps = {"method": self.method}
        if self.method == "mean-view":
            p = asdict(self.projection)
            steps["graphcut"] = {"enabled": p.pop("graphcut"), "weight": p.pop("cut_weight"),
                                 "bias_spacings": p.pop("cut_bias"),
                                 "saliency_sigmas_px": list(p.pop("saliency_sigmas"))}
            steps.update(p)
        steps["shadow_correction"] = {"enabled": self.shadow_correction, "min_ao": self.min_ao}
        steps["absorption"] = {"enabled": self.absorption, "compress_layers": self.compress_layers}
        if self.absorption and self.airlight is not None:
            steps["absorption"].update({k: np.asarray(v).tolist() for k, v in asdict(self.airlight).items()})
        return steps


@dataclass
class SurfaceResult:
    """Layer images and what it took to make them.

    Attributes
    ----------
    images : list of (H, W, 4) uint8
        sRGB colour and alpha per layer, front to back.
    projection : LayerProjection
    seconds : dict
        Stage -> seconds.
    """

    images: list[np.ndarray]
    projection: LayerProjection
    seconds: dict


@dataclass
class PlacedSurface:
    """A mesh moved into stack millimetres with the layer grid it will be computed on."""

    mesh: ColoredMesh
    geometry: Geometry
    placement: Placement


def place_surface(mesh: ColoredMesh, rotation: np.ndarray, tile, layers: int, resolution_px: int | None = None,
                  dpi: float | None = None, theta_max_deg: float | None = None) -> PlacedSurface:
    """Place a model on a tile profile (:func:`fab.placement.place_on_tile`) and build the layer
    grid; ``theta_max_deg`` defaults to the tile's critical angle."""
    placement = place_on_tile(mesh.vertices, rotation, tile, layers, resolution_px, dpi)
    theta = tile.critical_angle_deg if theta_max_deg is None else float(theta_max_deg)
    geometry = Geometry.from_placement(placement, math.radians(theta))
    return PlacedSurface(mesh.transformed(placement.model_to_stack), geometry, placement)


def correct_layers(alpha: np.ndarray, albedo: np.ndarray, geometry: Geometry, options: SurfaceOptions,
                   plan: OcclusionPlan | None = None, seconds: dict | None = None) -> np.ndarray:
    """Apply shadow correction and absorption compensation to projected layers.

    Parameters
    ----------
    alpha : (L, H, W) float
    albedo : (L, H, W, 3) float
        Linear RGB wanted appearance.

    Returns
    -------
    (L, H, W, 3) float32
        Linear RGB to print.
    """
    seconds = {} if seconds is None else seconds
    out = np.array(albedo, dtype=np.float32, copy=True)
    L = alpha.shape[0]
    if options.shadow_correction and L > 1:
        t0 = time.perf_counter()
        plan = plan or OcclusionPlan(alpha.shape[1:], geometry.spacing_px, geometry.theta_max_rad)
        occluder = np.zeros(alpha.shape[1:], np.float32)
        for k in range(L):
            if k:
                out[k] = correct_shadow(out[k], plan.ambient_occlusion(occluder), options.min_ao)
            occluder = np.maximum(occluder, alpha[k])
        seconds["shadow correction"] = time.perf_counter() - t0
    if options.absorption:
        if options.airlight is None:
            raise ValueError("absorption is on but no airlight parameters were given")
        t0 = time.perf_counter()
        reference = options.compress_layers * geometry.spacing_mm
        for k in range(L):
            out[k] = compensate_absorption(out[k], float(geometry.z_mm[k]), options.airlight, reference)
        seconds["absorption"] = time.perf_counter() - t0
    return out


def compute_surface_layers(mesh_in_stack: ColoredMesh, geometry: Geometry, options: SurfaceOptions,
                           progress: Progress | None = None) -> SurfaceResult:
    """Run the whole surface pipeline on a mesh already placed in stack millimetres."""
    if not 0 < geometry.theta_max_rad < math.pi / 2:
        raise ValueError(f"theta_max must be in (0, 90) degrees, got {math.degrees(geometry.theta_max_rad):.1f}")
    plan = OcclusionPlan((geometry.height_px, geometry.width_px), geometry.spacing_px, geometry.theta_max_rad)
    proj = project(options.method, mesh_in_stack, geometry, options.projection, progress=progress, plan=plan)
    seconds = dict(proj.seconds)
    colour = correct_layers(proj.alpha, proj.albedo, geometry, options, plan, seconds)
    t0 = time.perf_counter()
    images = []
    for k in range(colour.shape[0]):
        rgba = np.zeros(colour.shape[1:3] + (4,), np.uint8)
        rgba[..., 3] = to_uint8(proj.alpha[k])
        inked = rgba[..., 3] > 0
        rgba[inked, :3] = to_uint8(linear_to_srgb(colour[k][inked]))
        images.append(rgba)
    seconds["encoding"] = time.perf_counter() - t0
    return SurfaceResult(images, proj, seconds)
