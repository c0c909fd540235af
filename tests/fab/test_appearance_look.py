"""The look through the medium, its judge (raw and adapted CIEDE2000, hue) and the Oklab gamut
mapping, against closed forms and colour-science."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fab.absorption import AirlightModel
from fab.appearance.gamut import linear_to_oklab, map_into_box, oklab_to_linear
from fab.appearance.judge import fit_gain_offset, hue_difference_deg, lab, look_errors
from fab.appearance.look import Room, back_depth_mm, render_look
from fab.colour import _colour_science

MODEL = AirlightModel(A=np.array([0.55, 0.5, 0.45]), sigma_per_mm=np.array([0.05, 0.04, 0.06]),
                      beta_per_mm=np.array([0.03, 0.035, 0.04]))


def _layers(L=3, h=20, w=30):
    return np.zeros((L, h, w, 3), np.float32), np.zeros((L, h, w), np.float32), np.ones((L, h, w), np.float32)


@pytest.mark.parametrize("theta", [0.0, 30.0, 40.0])
def test_one_opaque_layer_follows_the_airlight_model_along_the_slanted_path(theta):
    colour, alpha, lit = _layers()
    colour[2] = (0.8, 0.4, 0.1)
    alpha[2] = 1.0
    lit[2] = 0.7
    z = [0.0, 3.0, 6.0]
    look, coverage = render_look(colour, alpha, lit, z, 1.0, theta, 0.0, MODEL)
    path = 6.0 / math.cos(math.radians(theta))
    expected = np.array([0.8, 0.4, 0.1]) * 0.7 * np.exp(-MODEL.sigma_per_mm * path) \
        + MODEL.A * (1 - np.exp(-MODEL.beta_per_mm * path))
    shift = int(math.floor(0.5 + 6.0 * math.tan(math.radians(theta))))
    np.testing.assert_allclose(look[10, 5], expected, rtol=1e-5)
    assert coverage[10, 5] == 1.0
    # rays that leave the side of the layer see the background through the whole stack
    assert coverage[10, 29] == (0.0 if shift > 0 else 1.0)


def test_background_and_light_of_the_room():
    colour, alpha, lit = _layers()
    room = Room(light=[0.5, 1.0, 2.0], background=[0.2, 0.4, 0.6])
    look, coverage = render_look(colour, alpha, lit, [0.0, 3.0, 6.0], 1.0, 0.0, 0.0, MODEL, room)
    depth = back_depth_mm([0.0, 3.0, 6.0])
    assert depth == pytest.approx(9.0)
    expected = (np.array([0.2, 0.4, 0.6]) * np.exp(-MODEL.sigma_per_mm * 9.0)
                + MODEL.A * (1 - np.exp(-MODEL.beta_per_mm * 9.0))) * np.array([0.5, 1.0, 2.0])
    np.testing.assert_allclose(look[3, 3], expected, rtol=1e-5)
    assert coverage.max() == 0.0
    with pytest.raises(ValueError, match="background"):
        Room(background=[1.0, -1.0, 0.0])


def test_coverage_composites_front_to_back():
    colour, alpha, lit = _layers(L=2)
    colour[0], alpha[0] = (1.0, 0.0, 0.0), 0.25
    colour[1], alpha[1] = (0.0, 1.0, 0.0), 1.0
    look, coverage = render_look(colour, alpha, lit, [0.0, 2.0], 1.0, 0.0, 0.0, None)
    np.testing.assert_allclose(look[5, 5], [0.25, 0.75, 0.0], atol=1e-6)
    assert coverage[5, 5] == pytest.approx(1.0)


def test_adapted_error_forgives_a_uniform_gain_and_offset_but_not_bands():
    rng = np.random.default_rng(2)
    albedo = rng.random((40, 40, 3)).astype(np.float32) * 0.9 + 0.05
    mask = np.ones((40, 40), bool)
    duller = albedo * np.array([0.3, 0.35, 0.25]) + np.array([0.3, 0.28, 0.32])
    errors, maps = look_errors(duller, albedo, mask)
    assert errors.raw_mean > 10
    assert errors.adapted_mean < 0.05
    np.testing.assert_allclose(errors.gain, 1 / np.array([0.3, 0.35, 0.25]), rtol=1e-4)
    banded = duller.copy()
    banded[:, ::4] *= 0.8  # one part of the object darker than the rest
    assert look_errors(banded, albedo, mask)[0].adapted_mean > 2.0


def test_gain_and_offset_fit_is_least_squares():
    rng = np.random.default_rng(5)
    look = rng.random((500, 3))
    albedo = 2.0 * look - 0.3 + rng.normal(0, 0.05, (500, 3))
    gain, offset = fit_gain_offset(look, albedo)
    for c in range(3):
        ref = np.polyfit(look[:, c], albedo[:, c], 1)
        assert gain[c] == pytest.approx(ref[0]) and offset[c] == pytest.approx(ref[1])


def test_hue_difference_wraps_round_the_circle():
    a = np.array([[50.0, 10.0, 0.1]])
    b = np.array([[50.0, 10.0, -0.1]])
    assert hue_difference_deg(a, b)[0] == pytest.approx(2 * math.degrees(math.atan(0.01)), rel=1e-6)
    assert hue_difference_deg(np.array([[50, 1.0, 0]]), np.array([[50, -1.0, 0]]))[0] == pytest.approx(180)


def test_oklab_matches_colour_science():
    colour = _colour_science()
    rng = np.random.default_rng(1)
    rgb = rng.random((200, 3))
    xyz = colour.RGB_to_XYZ(rgb, colour.RGB_COLOURSPACES["sRGB"], apply_cctf_decoding=False)
    np.testing.assert_allclose(linear_to_oklab(rgb), colour.XYZ_to_Oklab(xyz), atol=2e-3)
    np.testing.assert_allclose(oklab_to_linear(linear_to_oklab(rgb)), rgb, atol=1e-9)
    # the reference white maps to L = 1, a = b = 0
    np.testing.assert_allclose(linear_to_oklab(np.ones(3)), [1.0, 0.0, 0.0], atol=1e-4)


def test_gamut_mapping_keeps_colours_inside_and_hue_of_the_others():
    rng = np.random.default_rng(3)
    lo = np.full(3, 0.2)
    hi = np.full(3, 0.6)
    wanted = rng.random((2000, 3))
    out = map_into_box(wanted, lo, hi)
    assert np.all(out >= lo - 1e-6) and np.all(out <= hi + 1e-6)
    inside = np.all((wanted >= lo) & (wanted <= hi), axis=1)
    np.testing.assert_allclose(out[inside], wanted[inside], atol=1e-6)
    lab_w, lab_o = linear_to_oklab(wanted), linear_to_oklab(out)
    chroma_w = np.hypot(lab_w[:, 1], lab_w[:, 2])
    chroma_o = np.hypot(lab_o[:, 1], lab_o[:, 2])
    reachable = (lab_w[:, 0] > linear_to_oklab(lo)[0] + 0.01) & (lab_w[:, 0] < linear_to_oklab(hi)[0] - 0.01)
    moved = ~inside & reachable & (chroma_o > 0.01)
    hue = np.degrees(np.abs(np.angle(np.exp(1j * (np.arctan2(lab_o[:, 2], lab_o[:, 1])
                                                   - np.arctan2(lab_w[:, 2], lab_w[:, 1]))))))
    assert np.percentile(hue[moved], 99) < 1.0  # hue kept
    np.testing.assert_allclose(lab_o[moved, 0], lab_w[moved, 0], atol=2e-3)  # lightness kept
    assert np.all(chroma_o[~inside] <= chroma_w[~inside] + 1e-6)  # chroma given up


def test_a_brown_that_does_not_fit_stays_brown_not_red():
    """Per-channel clipping of a brightened brown turns it red; the Oklab mapping keeps its hue."""
    brown = np.array([0.45, 0.2, 0.08]) * 3.0  # the shadow correction's wish for a shaded brown
    clipped = np.clip(brown, 0.0, 1.0)
    mapped = map_into_box(brown, np.zeros(3), np.ones(3))
    h_brown = lab(np.array([0.45, 0.2, 0.08]))
    assert hue_difference_deg(lab(clipped), h_brown) > 4.0
    assert hue_difference_deg(lab(mapped.astype(np.float64)), h_brown) < 2.0


def test_large_layers_are_area_averaged_in_bands_as_whole():
    """A layer past the banding threshold gives the look grid of the whole-layer average."""
    import fab.appearance.stack_look as stack_look

    rng = np.random.default_rng(5)
    images = [rng.integers(0, 256, (1100, 700, 4), dtype=np.uint8) for _ in range(2)]
    images[0][..., 3] = np.where(images[0][..., 3] > 100, 255, 0)
    images[1][:600, :, 3] = 0
    whole = stack_look.look_layers(images, 0.05, 256)
    saved = stack_look._BANDED_PX
    try:
        stack_look._BANDED_PX = 0
        banded = stack_look.look_layers(images, 0.05, 256, size_px=(1100, 700))
    finally:
        stack_look._BANDED_PX = saved
    assert banded.shape == whole.shape == (256, 163)
    np.testing.assert_allclose(banded.alpha, whole.alpha, atol=1e-6)
    np.testing.assert_allclose(banded.colour, whole.colour, atol=1e-5)
