"""Colour corrections on the appearance model: the printed colour that makes every layer look
like its target, through the medium and in the shadow of the layers in front.

The targets are per layer (:class:`fab.appearance.targets.LayerTargets`: the depth-graded targets
of :mod:`fab.appearance.targets` by default, :func:`correct_to_targets`). The one-target
correction below (:class:`LookCorrection`, :func:`correct_for_look`) is the earlier default and
what ``--shadow-level`` and ``--compress-layers`` fix.

By the model of :mod:`fab.appearance.look`, printed colour K on layer k, seen at the design angle
``theta_d``, looks like ``K E_k t_k + a_k`` with E_k the lit fraction, ``t_k = exp(-sigma d_k /
cos theta_d)`` and ``a_k = A (1 - exp(-beta d_k / cos theta_d))``. So layer k can show the box
``[a_k, a_k + E_k t_k]`` per channel. Every layer is aimed at one *target* look::

    T = a_ref + g * albedo,     g = shadow_level * t_ref

the albedo compressed into what a pixel ``reference_layers`` spacings deep, lit at
``shadow_level``, can show. A uniform gain and offset of the whole object is what the eye forgives
(adapted CIEDE2000, DESIGN 4.8); differences between parts are what it does not. Printing
``K = (T - a_k) / (E_k t_k)`` then makes every pixel with enough light and depth to spare look the
same as any other of the same albedo. A target a pixel cannot reach (too deep, or in too much
shadow) is brought into its box in Oklab (:func:`fab.appearance.gamut.map_into_box`): hue and
lightness are kept, chroma goes first, and only then lightness. (Lifting what lies below the veil
channel by channel instead scores a little better under the per-channel adaptation, but turns
hues: a saturated orange under a grey veil becomes salmon.)

``shadow_level`` is the dimming: 1 keeps the full brightness of the front layer and leaves
shadowed white as grey; lower values dim the whole object so that white in that much shadow still
looks like the lit white. ``reference_layers`` plays the same part for the medium (the paper's
compression into the fourth layer is 3). The pipeline chooses both per stack by measurement on
the model (:mod:`fab.appearance.choose`); the defaults here are the best fixed pair over the
meshes of ``docs/quality.md``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fab.absorption import AirlightModel
from fab.appearance.gamut import map_into_box
from fab.appearance.lit import LitFraction
from fab.appearance.look import medium_terms
from fab.appearance.targets import LayerTargets

__all__ = ["LookCorrection", "layer_box", "target_look", "correct_for_look", "correct_to_targets",
           "correct_layer_to_target", "uniform_targets", "print_for_look"]

#: Smallest light-times-transmittance a print is solved for; below it a pixel shows only airlight.
_MIN_REACH = 1e-4


@dataclass(frozen=True)
class LookCorrection:
    """Parameters of the look correction (see the module docstring).

    Attributes
    ----------
    shadow_level : float in (0, 1]
        Lit fraction down to which white is still shown as white (the whole object is dimmed to
        that level).
    reference_layers : float >= 0
        Depth, in layer spacings, whose visible range the target is compressed into.
    design_theta_deg : float in [0, 90)
        View angle inside the medium the depth compensation is made for.
    shadows : bool
        Compensate the lit fraction (False: treat every pixel as fully lit).
    medium : bool
        Compensate the medium (False: no attenuation, no airlight).
    """

    shadow_level: float = 0.5
    reference_layers: float = 3.0
    design_theta_deg: float = 0.0
    shadows: bool = True
    medium: bool = True

    def __post_init__(self):
        if not 0.0 < self.shadow_level <= 1.0:
            raise ValueError(f"shadow level must be in (0, 1], got {self.shadow_level}")
        if not self.reference_layers >= 0.0:
            raise ValueError(f"reference layers must be >= 0, got {self.reference_layers}")
        if not 0.0 <= self.design_theta_deg < 90.0:
            raise ValueError(f"design angle must be in [0, 90) degrees, got {self.design_theta_deg}")

    def describe(self) -> dict:
        """JSON-able record for ``stack.json``."""
        return asdict(self)


def layer_box(lit: np.ndarray, depth_mm: float, model: AirlightModel | None,
              theta_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(lo, reach): printing K on a pixel with lit fraction ``lit`` at ``depth_mm`` looks like
    ``lo + K * reach``; lo (3,), reach (..., 3)."""
    transmit, air = medium_terms(model, depth_mm, theta_deg)
    return air, np.asarray(lit, np.float64)[..., None] * transmit


def target_look(albedo: np.ndarray, spacing_mm: float, model: AirlightModel | None,
                params: LookCorrection) -> np.ndarray:
    """The look every layer is aimed at: ``a_ref + g * albedo`` (linear RGB, same shape)."""
    medium = model if params.medium else None
    transmit, air = medium_terms(medium, params.reference_layers * float(spacing_mm), params.design_theta_deg)
    level = params.shadow_level if params.shadows else 1.0
    return (air + level * transmit * np.asarray(albedo, np.float64)).astype(np.float32)


def correct_for_look(albedo: np.ndarray, alpha: np.ndarray, lit: LitFraction | None, z_mm,
                     model: AirlightModel | None, params: LookCorrection = LookCorrection()) -> np.ndarray:
    """Printed colours that aim every layer at the one target of ``params`` (module docstring);
    see :func:`correct_to_targets` for the arguments."""
    return correct_to_targets(albedo, alpha, lit, z_mm, model, uniform_targets(params, z_mm, model),
                              params.design_theta_deg, shadows=params.shadows, medium=params.medium)


def uniform_targets(params: LookCorrection, z_mm, model: AirlightModel | None) -> LayerTargets:
    """The one target of ``params`` (:func:`target_look`) for every layer of a stack at ``z_mm``."""
    z = np.asarray(z_mm, np.float64)
    spacing = float(np.mean(np.diff(z))) if z.size > 1 else 0.0
    medium = model if params.medium else None
    transmit, air = medium_terms(medium, params.reference_layers * spacing, params.design_theta_deg)
    level = params.shadow_level if params.shadows else 1.0
    return LayerTargets.uniform(z.size, air, level * transmit)


def correct_to_targets(albedo: np.ndarray, alpha: np.ndarray, lit: LitFraction | None, z_mm,
                       model: AirlightModel | None, targets: LayerTargets, design_theta_deg: float = 0.0,
                       shadows: bool = True, medium: bool = True) -> np.ndarray:
    """Printed colours that make every layer look like its target.

    Parameters
    ----------
    albedo : (L, H, W, 3) float
        Wanted colour per layer, linear RGB in [0, 1].
    alpha : (L, H, W) float
        Ink coverage; only covered pixels are corrected (the others keep the albedo).
    lit : LitFraction or None
        Lit fraction of the layers (None, or ``shadows`` off: fully lit).
    z_mm : (L,) float
        Layer depths, mm.
    model : AirlightModel or None
        The medium (None, or ``medium`` off: clear).
    targets : LayerTargets
        What each layer is aimed at.
    design_theta_deg : float
        View angle inside the medium the depth compensation is made for.
    shadows, medium : bool
        Compensate the lit fraction, the medium.

    Returns
    -------
    (L, H, W, 3) float32
        Linear RGB to print, in [0, 1].
    """
    albedo = np.asarray(albedo, np.float32)
    alpha = np.asarray(alpha)
    z = np.asarray(z_mm, np.float64)
    L = alpha.shape[0]
    if targets.n_layers != L:
        raise ValueError(f"{targets.n_layers} layer targets for {L} layers")
    out = np.array(albedo, np.float32, copy=True)
    for k in range(L):
        inked = alpha[k] > 0
        if not inked.any():
            continue
        if lit is not None and shadows:
            e = lit.layer(k)[inked]
        else:
            e = np.ones(int(inked.sum()), np.float32)
        out[k][inked] = correct_layer_to_target(k, albedo[k][inked], e, float(z[k] - z[0]), model, targets,
                                                design_theta_deg, medium)
    return out


def correct_layer_to_target(k: int, albedo: np.ndarray, lit: np.ndarray, depth_mm: float,
                            model: AirlightModel | None, targets: LayerTargets, design_theta_deg: float = 0.0,
                            medium: bool = True) -> np.ndarray:
    """The printed colours of some of layer k's pixels (:func:`correct_to_targets` for one layer).

    Parameters
    ----------
    k : int
    albedo : (N, 3) float
        Wanted colour, linear RGB.
    lit : (N,) float
        Lit fraction of those pixels (ones: fully lit).
    depth_mm : float
        The layer's depth behind the front layer.
    model, targets, design_theta_deg, medium
        As :func:`correct_to_targets`.

    Returns
    -------
    (N, 3) float32
        Linear RGB to print, in [0, 1].
    """
    lo, reach = layer_box(lit, depth_mm, model if medium else None, design_theta_deg)
    return print_for_look(targets.look(k, albedo), lo, reach)


def print_for_look(wanted: np.ndarray, lo: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """The printed colour K in [0, 1] whose look ``lo + K * reach`` is the wanted look brought into
    the box perceptually (:func:`fab.appearance.gamut.map_into_box`).

    Parameters
    ----------
    wanted : (N, 3) float
        Wanted look, linear RGB.
    lo : (3,) or (N, 3) float
    reach : (N, 3) float

    Returns
    -------
    (N, 3) float32
    """
    shown = map_into_box(wanted, lo, lo + reach)
    return np.clip((shown - lo) / np.maximum(reach, _MIN_REACH), 0.0, 1.0).astype(np.float32)
