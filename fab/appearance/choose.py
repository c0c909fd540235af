"""Choosing the look correction for one stack by measurement on the model.

**Depth-graded targets** (the default, :func:`choose_targets`). The reference look is fitted for
a path of contrast levels (:func:`fab.appearance.reference.fit_reference_path`), each with and
without aerial perspective (:func:`fab.appearance.targets.graded_targets`). Every candidate is
applied to the layers on a coarse grid, rounded to 8 bits as a stack folder stores it, and judged
on the model from the judging views against the colour every pixel was meant to show:

* its *error*, the adapted CIEDE2000 (a per-channel gain and offset forgiven: what is not
  uniform);
* its *contrast kept* (L* spread over the albedo's) and SSIM of lightness: what the adaptation
  forgives and the eye does not.

The chosen candidate has the best ``score = min(contrast kept, CONTRAST_CAP) + SSIM - error /
EXCHANGE`` (each a weighted mean over the judging views): up to ``CONTRAST_CAP`` of the object's
contrast, a tenth of it is worth ``EXCHANGE / 10`` CIEDE2000 of non-uniformity (beyond that,
more contrast buys nothing), and so is a tenth of structural similarity of lightness, which sees
lost local contrast and a lifted mean as well as structure that disagrees. Between scores within
0.005 of the best, the one that keeps the most contrast wins. The levels are judged in increasing order until the
score has fallen twice in a row below its best (or the reference look cannot keep the level), so
a medium that allows more contrast is judged further; the other gradings are then judged at the
two best levels. Every candidate's figures go to
``stack.json``.

**One target for every layer** (:func:`choose_compression`, what ``--shadow-level`` and
``--compress-layers`` fix). Two choices trade against each other (:mod:`fab.appearance.correct`): the depth whose visible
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
from fab.appearance.correct import LookCorrection, correct_for_look, correct_to_targets
from fab.appearance.judge import look_errors
from fab.appearance.lit import LitFraction  # noqa: F401  (type of ``lit``)
from fab.appearance.look import render_look
from fab.appearance.reference import DEFAULT_KAPPAS, fit_reference_path, gather_samples
from fab.appearance.stack_look import LookLayers
from fab.appearance.targets import LayerTargets, graded_targets, haze_needed
from fab.appearance.visible import layer_meetings, visible_pixels
from fab.colour import from_uint8, linear_to_srgb, srgb_to_linear, to_uint8

__all__ = ["Candidate", "choose_compression", "DEFAULT_SHADOW_LEVELS", "reference_candidates",
           "JUDGING_VIEWS", "GradedCandidate", "choose_targets", "DEFAULT_GRADINGS", "EXCHANGE", "CONTRAST_CAP"]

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


# --------------------------------------------------------------------------- depth-graded targets

#: Gradings (strength of the aerial perspective): the first is tried at every contrast level, the
#: others at the best level.
DEFAULT_GRADINGS = (0.0, 1.0)
#: CIEDE2000 of adapted error that one unit of contrast kept is worth in the choice.
EXCHANGE = 12.0
#: Contrast kept beyond which more contrast is not worth any non-uniformity.
CONTRAST_CAP = 0.62


@dataclass
class GradedCandidate:
    """One depth-graded candidate and what the judge measured of it.

    Attributes
    ----------
    kappa : float
        Contrast level its reference look was fitted for.
    grading : float
        Strength of the aerial perspective.
    reference : dict
        The reference look (:meth:`fab.appearance.targets.ReferenceLook.describe`).
    haze_mm : list of float
        Extra haze each layer is aimed at.
    error, contrast_kept, ssim_lightness : float
        Weighted means over the judging views of the adapted CIEDE2000, the contrast kept and
        the SSIM of lightness.
    straight_on_kept : float
        Contrast kept from the straight-on judging views (the floor's figure).
    score : float
        ``min(contrast_kept, CONTRAST_CAP) + ssim_lightness - error / EXCHANGE``.
    per_view : list of dict
        The same per view.
    """

    kappa: float
    grading: float
    reference: dict
    haze_mm: list
    error: float
    contrast_kept: float
    ssim_lightness: float
    score: float
    per_view: list
    straight_on_kept: float = float("nan")


def choose_targets(albedo: np.ndarray, alpha: np.ndarray, lit: LitFraction | None, z_mm, pitch_mm: float,
                   model: AirlightModel | None, design_theta_deg: float = 0.0, shadows: bool = True,
                   medium: bool = True, kappas=None, gradings=DEFAULT_GRADINGS, views=JUDGING_VIEWS,
                   grid_px: int = JUDGING_PX):
    """The depth-graded targets with the best score on the model (module docstring).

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
    design_theta_deg : float
    shadows, medium : bool
        Compensate the lit fraction, the medium.
    kappas : sequence of float, optional
        Contrast levels (default :data:`fab.appearance.reference.DEFAULT_KAPPAS`); one value
        fixes it.
    gradings : sequence of float in [0, 1]
    views : sequence of (theta, phi, weight)
    grid_px : int

    Returns
    -------
    targets : LayerTargets
        On the print grid's layers (the targets do not depend on the grid).
    best : GradedCandidate
    tried : list of GradedCandidate
    """
    z = np.asarray(z_mm, np.float64)
    grid = LookLayers(np.asarray(albedo, np.float32), np.asarray(alpha, np.float32), float(pitch_mm),
                      1.0).reduced(grid_px)
    colour, a, pitch = grid.colour, grid.alpha, grid.pitch_mm
    L, h, w = a.shape
    use_lit = lit if shadows else None
    coarse_lit = None if use_lit is None else use_lit.on_grid(h, w)
    lit_img = coarse_lit.resampled() if coarse_lit is not None else np.ones_like(a)
    medium_model = model if medium else None
    seen = [(visible_pixels(a, z, pitch, t, p), wt) for t, p, wt in views]
    samples = gather_samples(seen, colour, lit_img, z, medium_model, design_theta_deg)
    meetings = [[] for _ in range(max(L - 1, 0))]
    for view, _ in seen:
        for k, (ks, rs, cs) in enumerate(layer_meetings(view, L)):
            if ks.size:
                meetings[k].append(colour[ks, rs, cs])
    meeting_colours = [np.concatenate(m).astype(np.float64) if m else np.zeros((0, 3)) for m in meetings]
    ones = np.ones_like(a)
    intended = [render_look(colour, a, ones, z, pitch, t, p, None)[0] for t, p, _ in views]
    weights = np.array([wt for _, _, wt in views], np.float64)
    path = fit_reference_path(samples, DEFAULT_KAPPAS if kappas is None else tuple(kappas))
    depth_max = float(z[-1] - z[0]) + (float(np.mean(np.diff(z))) if L > 1 else 0.0)
    tried: list[tuple[GradedCandidate, LayerTargets]] = []

    def judge(kappa: float, reference, grading: float) -> None:
        needs = np.array([haze_needed(reference, s.albedo, s.lo, s.hi, medium_model, design_theta_deg, depth_max)
                          for s in (samples.of_layer(k) for k in range(L))])
        targets, haze = graded_targets(reference, needs, meeting_colours, medium_model, float(grading),
                                       design_theta_deg)
        K = correct_to_targets(colour, a, coarse_lit, z, model, targets, design_theta_deg, shadows, medium)
        K = srgb_to_linear(from_uint8(to_uint8(linear_to_srgb(K))))  # as the stack stores it
        per_view = []
        for (t, p, _), want in zip(views, intended):
            look, coverage = render_look(K, a, lit_img, z, pitch, t, p, medium_model)
            mask = coverage >= 0.5
            if not mask.any():
                per_view.append({"error": 0.0, "contrast_kept": 1.0, "ssim_lightness": 1.0})
                continue
            errors, _ = look_errors(look, want, mask, hue=False, raw=False)
            kept = errors.contrast_kept if np.isfinite(errors.contrast_kept) else 1.0
            ssim = errors.ssim_lightness if np.isfinite(errors.ssim_lightness) else 1.0
            per_view.append({"error": float(errors.adapted_mean), "contrast_kept": float(kept),
                             "ssim_lightness": float(ssim)})
        mean = {key: float(np.dot(weights, [v[key] for v in per_view]) / weights.sum())
                for key in ("error", "contrast_kept", "ssim_lightness")}
        score = min(mean["contrast_kept"], CONTRAST_CAP) + mean["ssim_lightness"] - mean["error"] / EXCHANGE
        front = [v["contrast_kept"] for (t, _, _), v in zip(views, per_view) if t == 0.0] or \
            [v["contrast_kept"] for v in per_view]
        tried.append((GradedCandidate(float(kappa), float(grading), reference.describe(),
                                      [round(float(e), 3) for e in haze], mean["error"],
                                      mean["contrast_kept"], mean["ssim_lightness"], float(score), per_view,
                                      float(np.mean(front))),
                      targets))

    worse = 0
    for kappa, reference, (_, kept) in path:  # the contrast levels in turn, with the first grading
        if tried and kept < kappa - 0.1:
            break  # the surrogate cannot keep that much: neither can the higher levels
        judge(kappa, reference, float(gradings[0]))
        worse = worse + 1 if tried[-1][0].score < max(c.score for c, _ in tried) else 0
        if worse == 2:
            break  # past the best score twice in a row
    # then the other gradings at the two best levels: grading moves a level's score by more than
    # the levels' scores differ, so the best level without it need not be the best with it
    levels = sorted({c.kappa: c.score for c, _ in tried}.items(), key=lambda kv: -kv[1])[:2]
    for kappa, _ in levels:
        reference = next(r for k, r, _ in path if k == kappa)
        for grading in gradings[1:]:
            judge(kappa, reference, float(grading))
    best, targets = _best(tried)
    return targets, best, [c for c, _ in tried]


def _best(tried: list) -> tuple:
    """The (candidate, targets) pair with the highest score; between scores within 0.005 of it,
    the one that keeps the most contrast."""
    top = max(c.score for c, _ in tried)
    return max((pair for pair in tried if pair[0].score >= top - 0.005), key=lambda pair: pair[0].contrast_kept)
