"""Separation inverts the print model: reflected(separate(rgb)) == rgb inside the gamut."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.alps.film import RIBBON_TRANSMITTANCE as T
from drivers.raster.separation import BLOCK_DYES, expected_reflectance, separate, separate_uint8
from fab.colour import delta_e_2000, linear_to_srgb, srgb_to_linear

CMY = ("cyan", "magenta", "yellow")


def test_in_gamut_colours_come_back():
    rng = np.random.default_rng(3)
    cov = {i: rng.random(2000) for i in CMY}
    rgb = linear_to_srgb(expected_reflectance(cov, T, 0.95))
    back = separate(rgb, CMY, T, 0.95)
    for i in CMY:
        assert np.abs(back[i] - cov[i]).max() < 0.01
    again = linear_to_srgb(expected_reflectance(back, T, 0.95))
    assert delta_e_2000(rgb, again).max() < 0.5


def test_first_order_is_the_linear_light_complement():
    grey = np.array([[0.2, 0.2, 0.2], [0.5, 0.5, 0.5], [0.9, 0.9, 0.9]])
    cov = separate(grey, CMY, BLOCK_DYES, base=1.0)
    expected = 1.0 - srgb_to_linear(grey)[:, 0]
    for i in CMY:
        np.testing.assert_allclose(cov[i], expected, atol=1e-4)


def test_white_gets_no_ink_and_bright_colours_keep_their_hue():
    cov = separate(np.array([[1.0, 1.0, 1.0], [1.0, 0.93, 0.9]]), CMY, T, 0.95)
    assert all(float(cov[i][0]) < 1e-6 for i in CMY)
    seen = linear_to_srgb(expected_reflectance(cov, T, 0.95))[1]
    assert delta_e_2000(np.array([1.0, 0.93, 0.9]), seen) < 2.0


@pytest.mark.parametrize("gcr", [0.0, 0.5, 1.0])
def test_black_replaces_grey_without_changing_the_colour(gcr):
    inks = CMY + ("black",)
    rgb = np.array([[0.4, 0.4, 0.4], [0.3, 0.5, 0.2], [0.8, 0.6, 0.5]])
    cov = separate(rgb, inks, T, 0.95, gcr=gcr)
    seen = linear_to_srgb(expected_reflectance(cov, T, 0.95))
    assert delta_e_2000(rgb, seen).max() < 1.0
    if gcr == 0.0:
        assert np.all(cov["black"] == 0)
    else:
        assert cov["black"][0] > 0.05
        cmy_only = separate(rgb, CMY, T, 0.95)
        assert cov["cyan"][0] < cmy_only["cyan"][0]


def test_needs_cmy():
    with pytest.raises(ValueError, match="cyan, magenta, yellow"):
        separate(np.zeros((2, 3)), ("cyan", "magenta"), T)


# ------------------------------------------------------------- the per-colour (fast) path
def _texture_pixels(spot_path, n: int = 60_000) -> np.ndarray:
    """n pixels of Spot's real texture (many distinct colours), as (n, 3) uint8."""
    from PIL import Image

    with Image.open(spot_path.parent / "spot_texture.png") as im:
        rgb = np.asarray(im.convert("RGB")).reshape(-1, 3)
    return rgb[np.random.default_rng(7).choice(len(rgb), n, replace=False)]


@pytest.mark.parametrize("inks", [CMY, CMY + ("black",)])
def test_per_colour_separation_is_bit_identical_to_the_per_pixel_one(spot_path, inks):
    rgb = np.concatenate([_texture_pixels(spot_path),                 # a real texture
                          np.random.default_rng(1).integers(0, 256, (20_000, 3), np.uint8)])
    assert len(np.unique(rgb, axis=0)) > 20_000
    old = separate(rgb / 255.0, inks, T, 0.95)
    new = separate_uint8(rgb, inks, T, 0.95)
    assert list(new) == list(inks)
    for i in inks:
        assert new[i].dtype == np.float32 and new[i].shape == (len(rgb),)
        assert np.array_equal(new[i], old[i]), i
    image = rgb[:3000].reshape(50, 60, 3)                          # any leading shape
    assert np.array_equal(separate_uint8(image, inks, T)["cyan"],
                          separate(image / 255.0, inks, T)["cyan"])


def test_per_colour_separation_solves_each_distinct_colour_once(monkeypatch):
    import drivers.raster.separation as sep

    sizes = []
    real = sep.separate
    monkeypatch.setattr(sep, "separate", lambda rgb, *a, **k: sizes.append(len(rgb)) or real(rgb, *a, **k))
    rgb = np.repeat(np.array([[10, 20, 30], [200, 100, 0], [10, 20, 31]], np.uint8), 5000, axis=0)
    out = separate_uint8(rgb, CMY, T)
    assert sizes == [3] and out["cyan"].shape == (15000,)
    with pytest.raises(ValueError, match="uint8"):
        separate_uint8(rgb.astype(float), CMY, T)
