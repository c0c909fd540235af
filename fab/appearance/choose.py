"""Choosing the look correction's compression for one stack by measurement on the model.

Two choices trade against each other (:mod:`fab.appearance.correct`): the depth whose visible
range every layer is compressed into (deeper: every layer can show the dark colours, but the
whole object loses contrast and what is left of it is coarse in 8 bits) and the shadow level the
whole object is dimmed to (lower: shaded white still looks white, but everything is duller).
Which pair is best depends on where the object's pixels lie in depth and how much they are
shaded, so it is measured per stack: each candidate pair is applied to the layers on a coarse
grid, the printed colours are rounded to 8 bits as a stack folder stores them, and the look is
judged on the model from a few views against the colour every pixel was meant to show (adapted
CIEDE2000: what the medium and the light add, with misregistration left out). The pair with the
smallest weighted error on a coarse grid of pairs is then compared with its neighbours (halfway to
the next shadow levels, one layer deeper and shallower), and the best of all wins.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fab.absorption import AirlightModel
from fab.appearance.correct import LookCorrection, correct_for_look
from fab.appearance.judge import look_errors
from fab.appearance.lit import LitFraction  # noqa: F401  (type of ``lit``)
from fab.appearance.look import render_look
from fab.appearance.stack_look import LookLayers
from fab.colour import from_uint8, linear_to_srgb, srgb_to_linear, to_uint8

__all__ = ["Candidate", "choose_compression", "DEFAULT_SHADOW_LEVELS", "reference_candidates",
           "JUDGING_VIEWS"]

#: Shadow levels tried.
DEFAULT_SHADOW_LEVELS = (1.0, 0.7, 0.5, 0.35)
#: (theta, phi, weight) of the views the choice is judged from: straight on counts twice.
JUDGING_VIEWS = ((0.0, 0.0, 2.0), (30.0, 0.0, 1.0), (30.0, 180.0, 1.0))
#: Longer side of the grid the candidates are judged on, pixels.
JUDGING_PX = 256


@dataclass
class Candidate:
    """One pair tried and its measured error.

    Attributes
    ----------
    shadow_level, reference_layers : float
    error : float
        Weighted mean of the adapted CIEDE2000 over :data:`JUDGING_VIEWS`.
    per_view : list of float
    """

    shadow_level: float
    reference_layers: float
    error: float
    per_view: list


def reference_candidates(n_layers: int) -> tuple[float, ...]:
    """Reference depths tried, in spacings: 2, 3, 5 and the last layer's, those the stack has."""
    deepest = float(max(n_layers - 1, 0))
    return tuple(sorted({min(float(r), deepest) for r in (2.0, 3.0, 5.0, deepest)}))


def choose_compression(albedo: np.ndarray, alpha: np.ndarray, lit: LitFraction | None, z_mm, pitch_mm: float,
                       model: AirlightModel | None, base: LookCorrection,
                       shadow_levels=DEFAULT_SHADOW_LEVELS, references=None,
                       views=JUDGING_VIEWS, grid_px: int = JUDGING_PX) -> tuple[LookCorrection, list[Candidate]]:
    """The (shadow level, reference depth) pair with the smallest error on the model.

    Parameters
    ----------
    albedo : (L, H, W, 3) float
        Wanted linear colour per layer.
    alpha : (L, H, W) float
        Coverage.
    lit : LitFraction or None
    z_mm : (L,) float
    pitch_mm : float
    model : AirlightModel or None
    base : LookCorrection
        Everything else (design angle, switches) is taken from here.
    shadow_levels, references : sequences of float, optional
        The candidates (default :data:`DEFAULT_SHADOW_LEVELS`, :func:`reference_candidates`).
        A switched-off compensation does not vary its parameter.
    views : sequence of (theta, phi, weight)
    grid_px : int

    Returns
    -------
    best : LookCorrection
    tried : list of Candidate
        Every candidate, in the order tried (the grid, then the neighbours of its best).
    """
    z = np.asarray(z_mm, np.float64)
    grid = LookLayers(np.asarray(albedo, np.float32), np.asarray(alpha, np.float32), float(pitch_mm),
                      1.0).reduced(grid_px)
    colour, a, pitch = grid.colour, grid.alpha, grid.pitch_mm
    L, h, w = a.shape
    coarse_lit = None if lit is None else lit.on_grid(h, w)
    lit_img = coarse_lit.resampled() if coarse_lit is not None else np.ones_like(a)
    levels = tuple(shadow_levels) if base.shadows else (base.shadow_level,)
    refs = tuple(references if references is not None else reference_candidates(L)) if base.medium \
        else (base.reference_layers,)
    medium = model if base.medium else None
    ones = np.ones_like(a)
    intended = [render_look(colour, a, ones, z, pitch, t, p, None)[0] for t, p, _ in views]
    weights = np.array([wt for _, _, wt in views], np.float64)
    tried: list[Candidate] = []

    def measure(level: float, ref: float) -> Candidate:
        known = next((c for c in tried if c.shadow_level == level and c.reference_layers == ref), None)
        if known is not None:
            return known
        params = replace(base, shadow_level=float(level), reference_layers=float(ref))
        K = correct_for_look(colour, a, coarse_lit, z, model, params)
        K = srgb_to_linear(from_uint8(to_uint8(linear_to_srgb(K))))  # as the stack stores it
        per_view = []
        for (t, p, _), want in zip(views, intended):
            look, coverage = render_look(K, a, lit_img, z, pitch, t, p, medium)
            mask = coverage >= 0.5
            errors, _ = look_errors(look, want, mask, hue=False, raw=False) if mask.any() else (None, None)
            per_view.append(0.0 if errors is None else float(errors.adapted_mean))
        tried.append(Candidate(float(level), float(ref), float(np.dot(weights, per_view) / weights.sum()),
                               per_view))
        return tried[-1]

    for level in levels:
        for ref in refs:
            measure(level, ref)
    # then the neighbours of the best pair: halfway to the next levels, one layer either side
    best = min(tried, key=lambda c: c.error)
    if len(levels) > 1:
        ordered = sorted(levels)
        i = ordered.index(best.shadow_level)
        for j in (i - 1, i + 1):
            if 0 <= j < len(ordered):
                measure(round(0.5 * (ordered[i] + ordered[j]), 4), best.reference_layers)
    if len(refs) > 1:
        for ref in (best.reference_layers - 1.0, best.reference_layers + 1.0):
            if 0.0 <= ref <= max(L - 1, 0) and not any(c.reference_layers == ref for c in tried):
                measure(best.shadow_level, ref)
    best = min(tried, key=lambda c: c.error)
    return replace(base, shadow_level=best.shadow_level, reference_layers=best.reference_layers), tried
