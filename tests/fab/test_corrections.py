"""Shadow correction and absorption compensation against analytic cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fab.absorption import AirlightModel, apparent_colour, compensate_absorption, visible_range
from fab.surface.shadow import correct_shadow
from fab.surface.mean_view import OcclusionPlan

MODEL = AirlightModel(A=np.array([0.55, 0.5, 0.45]), sigma_per_mm=np.array([0.05, 0.04, 0.06]),
                      beta_per_mm=np.array([0.03, 0.035, 0.04]))


def test_forward_model_matches_the_paper_formula():
    K = np.array([0.2, 0.7, 1.0])
    d = 6.6
    expected = K * np.exp(-MODEL.sigma_per_mm * d) + MODEL.A * (1 - np.exp(-MODEL.beta_per_mm * d))
    np.testing.assert_allclose(apparent_colour(MODEL, K, d), expected)
    lo, hi = visible_range(MODEL, 0.0)
    np.testing.assert_allclose(lo, 0)
    np.testing.assert_allclose(hi, 1)


@pytest.mark.parametrize("layer", [0, 1, 2, 3])
def test_round_trip_through_the_airlight_model(layer):
    """Printing the compensated colour and looking at it through the medium gives the wanted
    colour compressed into the reference layer's range, for every layer up to the reference."""
    spacing, ref_layers = 3.3, 3
    rng = np.random.default_rng(layer)
    wanted = rng.random((50, 3))
    K = compensate_absorption(wanted, layer * spacing, MODEL, ref_layers * spacing)
    assert K.min() >= 0 and K.max() <= 1
    seen = apparent_colour(MODEL, K, layer * spacing)
    d_ref = ref_layers * spacing
    lo = MODEL.A * (1 - np.exp(-MODEL.beta_per_mm * d_ref))
    hi = np.exp(-MODEL.sigma_per_mm * d_ref) + lo
    np.testing.assert_allclose(seen, lo + wanted * (hi - lo), atol=2e-6)


def test_every_layer_up_to_the_reference_looks_the_same():
    wanted = np.array([[0.1, 0.5, 0.9]])
    seen = [apparent_colour(MODEL, compensate_absorption(wanted, k * 3.0, MODEL, 9.0), k * 3.0)
            for k in range(4)]
    for s in seen[1:]:
        np.testing.assert_allclose(s, seen[0], atol=2e-6)


def test_deeper_layers_are_clipped_not_wrapped():
    K = compensate_absorption(np.array([[0.0, 1.0, 0.5]]), 30.0, MODEL, 9.0)
    assert np.all((K >= 0) & (K <= 1))


def test_shadow_correction_undoes_the_shadow_of_a_flat_occluder_edge():
    """Light on a layer under a half-plane occluder is AO times the unshadowed light; printing
    colour / AO makes every pixel appear at its wanted colour (where the gain is not capped)."""
    size, D = 120, 5.0
    opacity = np.zeros((size, size), np.float32)
    opacity[:, :60] = 1
    ao = OcclusionPlan((size, size), D, math.radians(40), ao_radius_factor=12).ambient_occlusion(opacity)
    wanted = np.full((size, size, 3), 0.4, np.float32)
    printed = correct_shadow(wanted, ao, min_ao=0.25)
    seen = printed * ao[..., None]
    lit = ao >= 0.4  # gain 1/AO <= 2.5 keeps 0.4 within [0, 1]
    np.testing.assert_allclose(seen[lit], wanted[lit], atol=1e-5)
    # analytic AO of the half plane well inside the clear side and at the edge
    a = 80 - 59.5
    assert ao[60, 80] == pytest.approx(0.5 + a / (2 * math.hypot(a, D)), abs=0.01)


def test_shadow_correction_keeps_hue_when_it_saturates():
    colour = np.array([[[0.6, 0.3, 0.15]]], np.float32)
    out = correct_shadow(colour, np.array([[0.3]], np.float32))
    assert out.max() == pytest.approx(1.0)
    np.testing.assert_allclose(out[0, 0] / out[0, 0, 0], colour[0, 0] / colour[0, 0, 0], rtol=1e-5)
