"""Projecting the surface onto the layers: the mean-view method and the paper's baselines.

Each method returns, per layer, a coverage (alpha in [0, 1]) and a linear-RGB albedo image;
corrections (shadow, absorption) come afterwards in :mod:`fab.surface.pipeline`. Methods are registered
by name in :data:`PROJECTIONS` so the command line and the benchmarks choose them the same way.

Methods
-------
``mean-view``
    The paper's method (3.1.2-3.1.3): front to back, the flattened occluder gives the mean visible
    view direction per pixel; the line along it picks the nearest front-facing surface point; a
    min-cut decides which hits stay on this layer.
``nearest``
    Every front-facing surface point straight behind a pixel goes to its nearest layer.
``alpha``
    Each point is split between the two nearest layers, with alpha falling off linearly.
``overdraw``
    Like ``nearest`` but every layer takes a 1.5x wider depth range (Schaufler 1998).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fab.colour import linear_to_srgb
from fab.surface.graphcut import cut_layer, saliency, threshold_layer
from fab.mesh import ColoredMesh, sample_albedo
from fab.surface.raycast import Hits, SurfaceCaster
from fab.surface.mean_view import OcclusionPlan

__all__ = ["Geometry", "ProjectionOptions", "LayerProjection", "PROJECTIONS", "project"]

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class Geometry:
    """The layer grid in stack millimetres.

    Attributes
    ----------
    height_px, width_px : int
    pixel_pitch_mm : float
    z_mm : (L,) float
    spacing_mm : float
    theta_max_rad : float
    """

    height_px: int
    width_px: int
    pixel_pitch_mm: float
    z_mm: np.ndarray
    spacing_mm: float
    theta_max_rad: float

    @property
    def spacing_px(self) -> float:
        return self.spacing_mm / self.pixel_pitch_mm

    @classmethod
    def from_placement(cls, placement, theta_max_rad: float) -> "Geometry":
        """The layer grid of a :class:`fab.placement.Placement` with a viewing cone."""
        return cls(placement.height_px, placement.width_px, placement.pixel_pitch_mm, placement.z_mm,
                   placement.spacing_mm, float(theta_max_rad))

    def pixel_centres(self, z: float) -> np.ndarray:
        """(H*W, 3) float64 centres of a layer's pixels at depth ``z``, row-major."""
        p = self.pixel_pitch_mm
        cols = (np.arange(self.width_px) + 0.5) * p
        rows = (np.arange(self.height_px) + 0.5) * p
        x, y = np.meshgrid(cols, rows)
        return np.stack([x.ravel(), y.ravel(), np.full(x.size, float(z))], axis=1)


@dataclass
class ProjectionOptions:
    """Parameters of the projection step (defaults chosen by measurement, see docs/method.md).

    Attributes
    ----------
    graphcut : bool
        Run the min-cut; False keeps the plain nearest-boundary threshold.
    cut_weight : float
        Weight of the saliency edges against the distance term, per pixel of layer spacing: the
        edge capacity is ``cut_weight * D_px * (S_i + S_j)``. The distance term is in spacings, so
        its slope per pixel is about 1 / D_px; scaling the edges by D_px makes the cut behave
        the same at any resolution.
    cut_bias : float
        Where the cut's distance term changes sign, in spacings behind the layer (0.5: halfway to
        the next layer, so without edges each point goes to its nearest layer; 0: the paper's
        literal weights, every point to the first layer at or in front of it).
    saliency_sigmas : (float, float)
        Difference-of-Gaussians sigmas in pixels.
    silhouette_fill : bool
        Where the line along the mean view direction misses the mesh and no earlier layer covers
        the pixel, fall back to the straight-on line (DESIGN 5, trap 2).
    silhouette_clip : bool
        Print nothing outside the model's straight-on silhouette: a line tilted along the mean
        view direction can graze the model from a pixel just outside it, which grows the
        silhouette seen straight on (a ghost rim).
    max_reach : float or None
        Ignore surface points farther than this many spacings from the layer along the line: a
        line tilted far enough reaches surfaces that belong to other layers and prints them where
        they show outside the silhouette from oblique views (ghosts). 2 measured best on Spot and
        Bob (docs/method.md); None keeps every hit.
    """

    graphcut: bool = True
    cut_weight: float = 0.125
    cut_bias: float = 0.5
    saliency_sigmas: tuple[float, float] = (5.0, 1.0)
    silhouette_fill: bool = True
    silhouette_clip: bool = True
    max_reach: float | None = 2.0


@dataclass
class LayerProjection:
    """Result of projecting the surface onto the layers.

    Attributes
    ----------
    alpha : (L, H, W) float32
        Coverage per layer.
    albedo : (L, H, W, 3) float32
        Linear RGB, meaningful where alpha > 0.
    seconds : dict
        Time spent per stage.
    stats : dict
        Per-layer counts for the summary.
    views : (L, H, W, 3) float32 or None
        Mean-view only, when asked for: the mean visible view direction every layer's lines
        were cast along (x along columns, y along rows, z towards the viewer).
    """

    alpha: np.ndarray
    albedo: np.ndarray
    seconds: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    views: np.ndarray | None = None


class _Clock:
    def __init__(self):
        self.seconds: dict[str, float] = {}

    def add(self, stage: str, start: float) -> float:
        now = time.perf_counter()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - start
        return now


def _colour(mesh: ColoredMesh, hits: Hits, sel: np.ndarray) -> np.ndarray:
    out = np.zeros((len(hits.face), 3), np.float32)
    if sel.any():
        out[sel] = sample_albedo(mesh, hits.face[sel], hits.bary[sel])
    return out


def project_mean_view(mesh: ColoredMesh, geometry: Geometry, options: ProjectionOptions,
                      caster: SurfaceCaster | None = None, plan: OcclusionPlan | None = None,
                      progress: Progress | None = None, keep_views: bool = False) -> LayerProjection:
    """The paper's projection, layer by layer, front to back (see module docstring);
    ``keep_views`` also returns every layer's mean view directions (``LayerProjection.views``)."""
    caster = caster or SurfaceCaster(mesh)
    H, W, L = geometry.height_px, geometry.width_px, len(geometry.z_mm)
    clock = _Clock()
    t0 = time.perf_counter()
    plan = plan or OcclusionPlan((H, W), geometry.spacing_px, geometry.theta_max_rad)
    t0 = clock.add("view directions", t0)
    alpha = np.zeros((L, H, W), np.float32)
    albedo = np.zeros((L, H, W, 3), np.float32)
    occluder = np.zeros((H, W), np.float32)
    views = np.zeros((L, H, W, 3), np.float32) if keep_views else None
    stats = {"kept_px": [], "filled_px": []}
    straight = np.array([0.0, 0.0, -1.0])
    inside = np.ones(H * W, bool)
    if options.silhouette_clip:
        t0 = time.perf_counter()
        front = geometry.pixel_centres(float(mesh.vertices[:, 2].min()) - 1.0)
        inside = caster.first_hits(front, np.broadcast_to(np.array([0.0, 0.0, 1.0]), front.shape)).hit
        t0 = clock.add("ray casting", t0)
    for k, z in enumerate(geometry.z_mm):
        t0 = time.perf_counter()
        v = plan.mean_view(occluder)
        if views is not None:
            views[k] = v
        v = v.reshape(-1, 3)
        toward_viewer = np.stack([v[:, 0], v[:, 1], -v[:, 2]], axis=1).astype(np.float64)
        t0 = clock.add("view directions", t0)
        points = geometry.pixel_centres(z)
        # only pixels inside the straight-on silhouette can be printed: cast just those
        cast = np.flatnonzero(inside)
        hits = Hits.empty(H * W)
        part = caster.nearest_facing(points[cast], toward_viewer[cast])
        hits.face[cast], hits.t[cast], hits.bary[cast] = part.face, part.t, part.bary
        hit = hits.hit
        colour = _colour(mesh, hits, hit)
        t0 = clock.add("ray casting", t0)
        filled = np.zeros(H * W, bool)
        if options.silhouette_fill:
            candidates = np.flatnonzero(~hit & inside & (occluder.ravel() < 0.5))
            if candidates.size:
                dirs = np.broadcast_to(straight, (candidates.size, 3))
                more = caster.nearest_facing(points[candidates], dirs)
                use = more.hit & ((more.t / geometry.spacing_mm + options.cut_bias >= 0) | (k == L - 1))
                idx = candidates[use]
                hits.face[idx], hits.t[idx], hits.bary[idx] = more.face[use], more.t[use], more.bary[use]
                colour[idx] = sample_albedo(mesh, more.face[use], more.bary[use])
                filled[idx] = True
                hit = hits.hit
            t0 = clock.add("ray casting", t0)
        s = (hits.t / geometry.spacing_mm + options.cut_bias).reshape(H, W)
        hit2 = hit.reshape(H, W)
        if options.max_reach is not None:
            hit2 = hit2 & (np.abs(hits.t.reshape(H, W)) <= options.max_reach * geometry.spacing_mm)
        if k == L - 1:
            keep = hit2  # nothing behind the last layer: it takes everything left
        elif options.graphcut and options.cut_weight > 0:
            sal = saliency(linear_to_srgb(colour.reshape(H, W, 3)), hit2, options.saliency_sigmas)
            t0 = clock.add("saliency", t0)
            keep = cut_layer(hit2, s, sal, options.cut_weight * geometry.spacing_px)
            t0 = clock.add("graph cut", t0)
        else:
            keep = threshold_layer(hit2, s)
        alpha[k] = keep
        albedo[k] = colour.reshape(H, W, 3) * keep[..., None]
        stats["kept_px"].append(int(keep.sum()))
        stats["filled_px"].append(int((filled.reshape(H, W) & keep).sum()))
        occluder = np.maximum(occluder, alpha[k])
        if progress:
            progress("mean-view", k + 1, L)
    return LayerProjection(alpha, albedo, clock.seconds, stats, views)


def _depth_peel(mesh: ColoredMesh, geometry: Geometry, caster: SurfaceCaster) -> tuple[list[Hits], np.ndarray]:
    """Front-facing hits straight behind every pixel, with their depths z (mm)."""
    lo = float(mesh.vertices[:, 2].min())
    start = lo - 1.0 - 0.01 * caster.diagonal
    points = geometry.pixel_centres(start)
    peel = caster.all_facing_along(points, np.array([0.0, 0.0, 1.0]), max_hits=12)
    return peel, np.stack([p.t + start for p in peel]) if peel else np.zeros((0, len(points)))


def _peel_projection(mesh, geometry, caster, weight: Callable, progress, name) -> LayerProjection:
    """Give the straight-on depth peel to the layers: per layer and pixel the frontmost point with
    ``weight(rel, k, L) > 0`` is used, with that weight as alpha; ``rel = (z - z_k) / spacing``."""
    caster = caster or SurfaceCaster(mesh)
    H, W, L = geometry.height_px, geometry.width_px, len(geometry.z_mm)
    clock = _Clock()
    t0 = time.perf_counter()
    peel, depth = _depth_peel(mesh, geometry, caster)
    t0 = clock.add("ray casting", t0)
    alpha = np.zeros((L, H * W), np.float32)
    albedo = np.zeros((L, H * W, 3), np.float32)
    for k, z in enumerate(geometry.z_mm):
        taken = np.zeros(H * W, bool)
        for layer, zs in zip(peel, depth):
            w = np.nan_to_num(weight((zs - z) / geometry.spacing_mm, k, L), nan=0.0)
            sel = layer.hit & ~taken & (w > 0)
            if sel.any():
                albedo[k, sel] = sample_albedo(mesh, layer.face[sel], layer.bary[sel])
                alpha[k, sel] = w[sel]
                taken |= sel
        if progress:
            progress(name, k + 1, L)
    clock.add("projection", t0)
    return LayerProjection(alpha.reshape(L, H, W), albedo.reshape(L, H, W, 3), clock.seconds, {})


def _slab(half_width: float) -> Callable:
    """Weight 1 inside ``z_k +- half_width`` spacings (unbounded beyond the first and last layer)."""
    def weight(rel, k, L):
        return (((rel >= -half_width) | (k == 0)) & ((rel < half_width) | (k == L - 1))).astype(np.float32)
    return weight


def _two_nearest(rel, k, L):
    """Alpha falling linearly to 0 one spacing away; 1 in front of the first and behind the last."""
    w = np.maximum(1.0 - np.abs(rel), 0.0)
    if k == 0:
        w = np.where(rel < 0, 1.0, w)
    if k == L - 1:
        w = np.where(rel > 0, 1.0, w)
    return w


def project_nearest(mesh, geometry, options=None, caster=None, plan=None, progress=None):
    """Each front-facing point straight behind a pixel to its nearest layer."""
    return _peel_projection(mesh, geometry, caster, _slab(0.5), progress, "nearest")


def project_overdraw(mesh, geometry, options=None, caster=None, plan=None, progress=None):
    """Nearest-layer projection with a 1.5x depth range per layer (slabs overlap)."""
    return _peel_projection(mesh, geometry, caster, _slab(0.75), progress, "overdraw")


def project_alpha(mesh, geometry, options=None, caster=None, plan=None, progress=None):
    """Each point split between its two nearest layers, alpha = 1 - |z - z_k| / D.

    Per layer and pixel the frontmost point within one spacing is used; in front of the first
    layer and behind the last, alpha is 1.
    """
    return _peel_projection(mesh, geometry, caster, _two_nearest, progress, "alpha")


PROJECTIONS: dict[str, Callable[..., LayerProjection]] = {
    "mean-view": project_mean_view,
    "nearest": project_nearest,
    "alpha": project_alpha,
    "overdraw": project_overdraw,
}


def project(method: str, mesh: ColoredMesh, geometry: Geometry, options: ProjectionOptions | None = None,
            progress: Progress | None = None, caster: SurfaceCaster | None = None,
            plan: OcclusionPlan | None = None) -> LayerProjection:
    """Run a projection method by name (see :data:`PROJECTIONS`)."""
    try:
        fn = PROJECTIONS[method]
    except KeyError:
        raise ValueError(f"unknown method {method!r}; choose from {', '.join(PROJECTIONS)}") from None
    return fn(mesh, geometry, options or ProjectionOptions(), caster=caster, plan=plan, progress=progress)
