"""The surface pipeline: placed mesh in, layer images out (paper 3.1, DESIGN 4).

Stages, each timed: projection (view directions, ray casting, saliency, graph cut: see
:mod:`fab.surface.projection`), then the colour corrections, then encoding to 8-bit sRGB + alpha. The
corrections are by default those of the appearance model (:mod:`fab.appearance.correct`: the
physical lit fraction of every layer, the medium along the viewing path, depth-graded targets
chosen per stack by the judge, :mod:`fab.appearance.choose`, gamut mapping in Oklab);
``corrections="paper"`` keeps the paper's (ambient occlusion under the flattened occluder,
:mod:`fab.surface.shadow`, and linear compression into the fourth layer's range, :mod:`fab.absorption`)
as the yardstick. Pure: arrays in, arrays out; no files.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import numpy as np

from fab.absorption import AirlightModel, compensate_absorption
from fab.appearance.choose import (CONTRAST_CAP, DEFAULT_GRADINGS, DEFAULT_SHADOW_LEVELS, EXCHANGE, JUDGING_VIEWS,
                                   choose_compression, choose_targets)
from fab.appearance.correct import LookCorrection, correct_to_targets, uniform_targets
from fab.appearance.targets import LayerTargets
from fab.appearance.lit import INTER_REFLECTION_FILL, LitFraction, lit_fraction
from fab.appearance.optimise import OPTIMISE_MODES, OptimiseOptions, optimise_stack
from fab.appearance.refine import RefineOptions, refine_over_views, refinement_views, view_targets
from fab.colour import linear_to_srgb, to_uint8
from fab.mesh import ColoredMesh
from fab.placement import Placement, place_on_tile
from fab.surface.projection import Geometry, LayerProjection, ProjectionOptions, project
from fab.surface.shadow import correct_shadow
from fab.surface.mean_view import OcclusionPlan

__all__ = ["SurfaceOptions", "SurfaceResult", "PlacedSurface", "place_surface", "compute_surface_layers",
           "correct_layers", "choose_look", "CORRECTIONS", "TARGETS"]

#: The colour corrections: on the appearance model (default), or the paper's.
CORRECTIONS = ("look", "paper")
#: The look corrections' targets: depth-graded and chosen by the judge (default), or one target
#: for every layer (what ``--shadow-level`` and ``--compress-layers`` fix).
TARGETS = ("graded", "uniform")

Progress = Callable[[str, int, int], None]


@dataclass
class SurfaceOptions:
    """Everything that shapes a surface stack besides the mesh and the layer grid.

    Attributes
    ----------
    method : str
        A key of :data:`fab.surface.projection.PROJECTIONS`.
    projection : ProjectionOptions
    corrections : {"look", "paper"}
        Which corrections: on the appearance model, or the paper's.
    shadow_correction : bool
        Compensate the shadows of the layers in front.
    min_ao : float
        Paper's correction: floor on ambient occlusion (gain at most 1 / min_ao).
    absorption : bool
        Compensate the medium.
    airlight : AirlightModel or None
        Required when ``absorption`` is on.
    compress_layers : int
        Depth, in spacings, whose visible range every layer is compressed into (paper: 3, so the
        reference is the fourth layer).
    look : LookCorrection
        The look correction's other parameters (its ``reference_layers``, ``shadows`` and
        ``medium`` are taken from ``compress_layers``, ``shadow_correction`` and ``absorption``).
    light_cone_rad : float or None
        Half angle of the room light's cone inside the medium (the tile's critical angle); None
        takes the viewing cone.
    measured : tuple of str
        Look corrections: the parameters chosen per stack by measurement on the model
        (:func:`fab.appearance.choose.choose_compression`) rather than taken as given, of
        ``"shadow_level"`` and ``"reference_layers"``.
    refine : RefineOptions or None
        Look corrections: refine the printed colours over a set of views across the cone
        (:mod:`fab.appearance.refine`); None keeps the design-angle correction.
    targets : {"graded", "uniform"}
        Look corrections: depth-graded targets chosen per stack by the judge
        (:func:`fab.appearance.choose.choose_targets`), or one target for every layer (``look``,
        ``compress_layers`` and ``measured``).
    contrast : float or None
        Graded targets: the contrast level the reference look is fitted for, instead of choosing
        it among :data:`fab.appearance.reference.DEFAULT_KAPPAS`.
    grading : float or None
        Graded targets: the strength of the aerial perspective in [0, 1], instead of choosing it.
    optimise : {"none", "views"}
        Look corrections: after them, optimise where every layer prints and what it prints over
        a set of views across the cone (:mod:`fab.appearance.optimise`), or not.
    optimisation : OptimiseOptions
        The optimisation's parameters.
    optimise_max_px : int
        Longest side of the grid the optimisation runs on (larger stacks are area-averaged onto
        it and the result carried back to the print pixels).
    """

    method: str = "mean-view"
    projection: ProjectionOptions = field(default_factory=ProjectionOptions)
    corrections: str = "look"
    shadow_correction: bool = True
    min_ao: float = 0.25
    absorption: bool = True
    airlight: AirlightModel | None = None
    compress_layers: int = 3
    look: LookCorrection = field(default_factory=LookCorrection)
    light_cone_rad: float | None = None
    measured: tuple = ("shadow_level", "reference_layers")
    refine: RefineOptions | None = None
    targets: str = "graded"
    contrast: float | None = None
    grading: float | None = None
    optimise: str = "none"
    optimisation: OptimiseOptions = field(default_factory=OptimiseOptions)
    optimise_max_px: int = 512

    def look_parameters(self) -> LookCorrection:
        """The look correction with this stack's switches and reference depth."""
        return replace(self.look, reference_layers=float(self.compress_layers),
                       shadows=self.shadow_correction, medium=self.absorption)

    def _describe_graded(self, chosen: dict) -> dict:
        """``steps.look`` for depth-graded targets: what was chosen and every candidate judged."""
        look = {"targets": "graded",
                "contrast_level": chosen.get("kappa", self.contrast),
                "grading": chosen.get("grading", self.grading),
                "measured": [name for name, fixed in (("contrast_level", self.contrast), ("grading", self.grading))
                             if fixed is None],
                "reference_look": chosen.get("reference"),
                "haze_mm": chosen.get("haze_mm"),
                "layer_targets": chosen.get("layer_targets"),
                "design_theta_deg": self.look.design_theta_deg,
                "light_cone_deg": None if self.light_cone_rad is None else math.degrees(self.light_cone_rad),
                "lit_fraction": "cosine-weighted critical cone, every front layer at its own distance",
                "inter_reflection_fill": INTER_REFLECTION_FILL,
                "gamut_mapping": "Oklab: hue and lightness kept, chroma given up first",
                "judge": {"views": [list(v) for v in JUDGING_VIEWS],
                          "rule": "the best score; within 0.005 of it, the most contrast kept",
                          "score": f"min(contrast kept, {CONTRAST_CAP:g}) + SSIM of lightness - adapted CIEDE2000 / "
                                   f"{EXCHANGE:g}",
                          "adapted": "per-channel gain and offset",
                          "chosen": chosen.get("judged")}}
        if self.refine is not None:
            look["refine"] = {**asdict(self.refine), "thetas_deg": list(self.refine.thetas_deg)}
        if "tried" in chosen:
            look["tried"] = chosen["tried"]
        return look

    def describe(self, notes: dict | None = None) -> dict:
        """JSON-able record of the steps and their parameters (for ``stack.json``); ``notes`` from
        :func:`correct_layers` adds what the look correction chose."""
        steps = {"method": self.method}
        if self.method == "mean-view":
            p = asdict(self.projection)
            steps["graphcut"] = {"enabled": p.pop("graphcut"), "weight": p.pop("cut_weight"),
                                 "bias_spacings": p.pop("cut_bias"),
                                 "saliency_sigmas_px": list(p.pop("saliency_sigmas"))}
            steps.update(p)
        steps["corrections"] = self.corrections
        steps["shadow_correction"] = {"enabled": self.shadow_correction}
        steps["absorption"] = {"enabled": self.absorption, "compress_layers": self.compress_layers}
        if self.corrections == "paper":
            steps["shadow_correction"]["min_ao"] = self.min_ao
        elif (self.shadow_correction or self.absorption) and self.targets == "graded":
            steps["look"] = self._describe_graded((notes or {}).get("look", {}))
            steps["absorption"].pop("compress_layers", None)
        elif self.shadow_correction or self.absorption:
            chosen = (notes or {}).get("look", {})
            look = {"shadow_level": chosen.get("shadow_level", self.look.shadow_level),
                    "reference_layers": chosen.get("reference_layers", float(self.compress_layers)),
                    "design_theta_deg": self.look.design_theta_deg,
                    "measured": list(self.measured),
                    "light_cone_deg": None if self.light_cone_rad is None else math.degrees(self.light_cone_rad),
                    "lit_fraction": "cosine-weighted critical cone, every front layer at its own distance",
                    "inter_reflection_fill": INTER_REFLECTION_FILL,
                    "gamut_mapping": "Oklab: hue and lightness kept, chroma given up first"}
            if self.refine is not None:
                look["refine"] = {**asdict(self.refine), "thetas_deg": list(self.refine.thetas_deg)}
            if "tried" in chosen:
                look["tried"] = [{k: (round(v, 4) if isinstance(v, float) else v) for k, v in c.items()
                                  if k != "per_view"} for c in chosen["tried"]]
            steps["look"] = look
            steps["absorption"]["compress_layers"] = look["reference_layers"]
        if self.corrections == "look":
            steps["optimise"] = {"mode": self.optimise}
            if self.optimise == "views":
                o = asdict(self.optimisation)
                o["rings"] = [list(r) for r in self.optimisation.rings]
                steps["optimise"].update(o, max_px=self.optimise_max_px, **(notes or {}).get("optimise", {}))
        if self.absorption and self.airlight is not None:
            steps["absorption"].update(self.airlight.record())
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
    notes : dict
        What the corrections chose (see :func:`correct_layers`).
    """

    images: list[np.ndarray]
    projection: LayerProjection
    seconds: dict
    notes: dict = field(default_factory=dict)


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
                   plan: OcclusionPlan | None = None, seconds: dict | None = None,
                   notes: dict | None = None, caster=None) -> np.ndarray:
    """Apply the colour corrections to projected layers.

    Parameters
    ----------
    alpha : (L, H, W) float
    albedo : (L, H, W, 3) float
        Linear RGB wanted appearance.
    plan : OcclusionPlan, optional
        The paper's correction reuses the projection's kernels.
    seconds : dict, optional
        Stage -> seconds, filled in.
    notes : dict, optional
        Filled in with what the look correction chose (``"look"``: the parameters used and
        every candidate measured).
    caster : fab.surface.raycast.SurfaceCaster, optional
        The placed mesh, needed by the refinement over views (``options.refine``).

    Returns
    -------
    (L, H, W, 3) float32
        Linear RGB to print.
    """
    seconds = {} if seconds is None else seconds
    if options.corrections not in CORRECTIONS:
        raise ValueError(f"unknown corrections {options.corrections!r}: expected one of {', '.join(CORRECTIONS)}")
    if options.absorption and options.airlight is None:
        raise ValueError("absorption is on but no airlight parameters were given")
    if options.corrections == "paper":
        return _paper_corrections(alpha, albedo, geometry, options, plan, seconds)
    params, lit, targets = choose_look(alpha, albedo, geometry, options, seconds, notes)
    if targets is None:
        return np.array(albedo, dtype=np.float32, copy=True)
    return _print_colours(alpha, albedo, geometry, options, params, lit, seconds, caster, targets)


def choose_look(alpha: np.ndarray, albedo: np.ndarray, geometry: Geometry, options: SurfaceOptions,
                seconds: dict | None = None, notes: dict | None = None
                ) -> tuple[LookCorrection, LitFraction | None, LayerTargets | None]:
    """The look corrections' decisions on projected layers, before any colour is printed: the
    lit fraction of every layer and what each layer is aimed at.

    Parameters
    ----------
    alpha, albedo, geometry, options, seconds, notes
        As :func:`correct_layers` (``options.corrections`` must be ``"look"``).

    Returns
    -------
    params : LookCorrection
        The look correction's parameters (measured ones filled in).
    lit : LitFraction or None
        None without shadow correction (or with one layer).
    targets : LayerTargets or None
        None when neither shadows nor the medium are corrected: the albedo is printed as it is.
    """
    seconds = {} if seconds is None else seconds
    if options.corrections != "look":
        raise ValueError(f"choose_look makes the look corrections, not {options.corrections!r}")
    if options.absorption and options.airlight is None:
        raise ValueError("absorption is on but no airlight parameters were given")
    params = options.look_parameters()
    if not (options.shadow_correction or options.absorption):
        return params, None, None
    lit = None
    if options.shadow_correction and alpha.shape[0] > 1:
        t0 = time.perf_counter()
        cone = geometry.theta_max_rad if options.light_cone_rad is None else options.light_cone_rad
        lit = lit_fraction(alpha, geometry.z_mm, geometry.pixel_pitch_mm, cone).with_fill(INTER_REFLECTION_FILL)
        seconds["lit fraction"] = time.perf_counter() - t0
    if options.targets == "graded":
        return params, lit, _graded_targets(alpha, albedo, geometry, options, params, lit, seconds, notes)
    if options.targets != "uniform":
        raise ValueError(f"unknown targets {options.targets!r}: expected one of {', '.join(TARGETS)}")
    if options.measured:
        t0 = time.perf_counter()
        levels = DEFAULT_SHADOW_LEVELS if "shadow_level" in options.measured else (params.shadow_level,)
        refs = None if "reference_layers" in options.measured else (params.reference_layers,)
        params, tried = choose_compression(albedo, alpha, lit, geometry.z_mm, geometry.pixel_pitch_mm,
                                           options.airlight, params, levels, refs)
        seconds["compression choice"] = time.perf_counter() - t0
        if notes is not None:
            notes["look"] = {"shadow_level": params.shadow_level, "reference_layers": params.reference_layers,
                             "tried": [asdict(c) for c in tried]}
    elif notes is not None:
        notes["look"] = {"shadow_level": params.shadow_level, "reference_layers": params.reference_layers}
    return params, lit, uniform_targets(params, geometry.z_mm, options.airlight)


def _print_colours(alpha: np.ndarray, albedo: np.ndarray, geometry: Geometry, options: SurfaceOptions,
                   params: LookCorrection, lit, seconds: dict, caster, targets: LayerTargets) -> np.ndarray:
    """The printed colours that aim every layer at its target, refined over views when asked."""
    t0 = time.perf_counter()
    if options.refine is not None and caster is not None:
        views = refinement_views(options.refine, math.degrees(geometry.theta_max_rad))
        view_aims = view_targets(caster, alpha.shape[1:], geometry.pixel_pitch_mm, float(geometry.z_mm[0]), views)
        seconds["refinement targets"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        out = refine_over_views(albedo, alpha, lit, geometry.z_mm, geometry.pixel_pitch_mm, options.airlight,
                                params, view_aims, options.refine, layer_targets=targets)
        seconds["refinement"] = time.perf_counter() - t0
        return out
    out = correct_to_targets(albedo, alpha, lit, geometry.z_mm, options.airlight, targets, params.design_theta_deg,
                             params.shadows, params.medium)
    seconds["look correction"] = time.perf_counter() - t0
    return out


def _graded_targets(alpha: np.ndarray, albedo: np.ndarray, geometry: Geometry, options: SurfaceOptions,
                    params: LookCorrection, lit, seconds: dict, notes: dict | None) -> LayerTargets:
    """Depth-graded targets chosen by the judge (or fixed by ``options.contrast`` and
    ``options.grading``)."""
    t0 = time.perf_counter()
    kappas = None if options.contrast is None else (float(options.contrast),)
    gradings = DEFAULT_GRADINGS if options.grading is None else (float(options.grading),)
    targets, best, tried = choose_targets(albedo, alpha, lit, geometry.z_mm, geometry.pixel_pitch_mm,
                                          options.airlight, params.design_theta_deg, params.shadows, params.medium,
                                          kappas, gradings)
    seconds["target choice"] = time.perf_counter() - t0
    if notes is not None:
        def rounded(c):
            return {"contrast_level": c.kappa, "grading": c.grading, "reference_look": c.reference,
                    "adapted_error": round(c.error, 3), "contrast_kept": round(c.contrast_kept, 3),
                    "ssim_lightness": round(c.ssim_lightness, 3), "straight_on_kept": round(c.straight_on_kept, 3),
                    "score": round(c.score, 4)}

        notes["look"] = {"kappa": best.kappa, "grading": best.grading, "reference": best.reference,
                         "haze_mm": best.haze_mm, "layer_targets": targets.describe(), "judged": rounded(best),
                         "tried": [rounded(c) for c in tried]}
    return targets


def _paper_corrections(alpha: np.ndarray, albedo: np.ndarray, geometry: Geometry, options: SurfaceOptions,
                       plan: OcclusionPlan | None, seconds: dict) -> np.ndarray:
    """The paper's shadow correction (divide by flattened-occluder AO) and absorption compensation
    (linear compression into the reference layer's range, clipped beyond it)."""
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
    notes: dict = {}
    caster = None
    if options.refine is not None and options.corrections == "look":
        from fab.surface.raycast import SurfaceCaster

        caster = SurfaceCaster(mesh_in_stack)
    colour = correct_layers(proj.alpha, proj.albedo, geometry, options, plan, seconds, notes, caster)
    alpha = proj.alpha
    if options.optimise not in OPTIMISE_MODES:
        raise ValueError(f"unknown optimise mode {options.optimise!r}: expected one of {', '.join(OPTIMISE_MODES)}")
    if options.optimise == "views" and options.corrections == "look" and alpha.shape[0] > 1:
        t0 = time.perf_counter()
        cone = geometry.theta_max_rad if options.light_cone_rad is None else options.light_cone_rad
        alpha, colour, record = optimise_stack(
            alpha, colour, mesh_in_stack, geometry.z_mm, geometry.pixel_pitch_mm,
            options.airlight if options.absorption else None, cone, INTER_REFLECTION_FILL,
            math.degrees(geometry.theta_max_rad), options.optimisation, options.optimise_max_px, progress,
            intended=proj.albedo)
        notes["optimise"] = record
        seconds["optimisation over views"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    images = []
    for k in range(colour.shape[0]):
        rgba = np.zeros(colour.shape[1:3] + (4,), np.uint8)
        rgba[..., 3] = to_uint8(alpha[k])
        inked = rgba[..., 3] > 0
        rgba[inked, :3] = to_uint8(linear_to_srgb(colour[k][inked]))
        images.append(rgba)
    seconds["encoding"] = time.perf_counter() - t0
    return SurfaceResult(images, proj, seconds, notes)
