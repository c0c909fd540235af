"""Volume layer images: transmittance <-> RGBA, checked against PIL's own compositing."""

from __future__ import annotations

import numpy as np
from PIL import Image

from fab.volume.encoding import (optical_density_to_rgba, rgba_to_transmittance,
                                 transmittance_to_rgba)


def _srgb(linear):
    linear = np.asarray(linear, np.float64)
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)


def _random_transmittance(seed=3, shape=(64, 48, 3)):
    rng = np.random.default_rng(seed)
    t = rng.uniform(0.0, 1.0, shape) ** 2
    t[:8] = 1.0                       # clear glass
    t[8:12] = rng.uniform(0.0, 1.0, (4, shape[1], 1))   # neutral greys
    return t


def test_the_image_over_white_is_the_transmittance():
    """PIL composites the layer over a white backlight: the result is sRGB(T) to one step."""
    t = _random_transmittance()
    rgba = transmittance_to_rgba(t)
    white = Image.new("RGBA", (t.shape[1], t.shape[0]), (255, 255, 255, 255))
    seen = np.asarray(Image.alpha_composite(white, Image.fromarray(rgba, "RGBA")))[..., :3]
    assert np.abs(seen.astype(float) - _srgb(t) * 255).max() <= 1.6


def test_clear_pixels_have_no_ink_and_dark_ones_full_alpha():
    t = _random_transmittance()
    t[20, :5] = 0.0
    rgba = transmittance_to_rgba(t)
    assert np.all(rgba[:8, :, 3] == 0)
    assert np.all(rgba[20, :5, 3] == 255) and np.all(rgba[20, :5, :3] == 0)
    # alpha is set by the darkest channel
    expect = np.rint((1 - _srgb(t).min(axis=-1)) * 255)
    assert np.abs(rgba[..., 3].astype(float) - expect).max() <= 1


def test_decoding_inverts_encoding_to_within_an_8_bit_step():
    t = _random_transmittance(seed=11)
    back = rgba_to_transmittance(transmittance_to_rgba(t))
    assert back.dtype == np.float32 and back.shape == t.shape
    assert np.abs(_srgb(back) - _srgb(t)).max() <= 1.6 / 255


def test_optical_density_encodes_ten_to_the_minus_od():
    rng = np.random.default_rng(5)
    od = rng.uniform(0.0, 2.5, (40, 30, 3))
    od[0] = 0.0
    via_od = rgba_to_transmittance(optical_density_to_rgba(od))
    assert np.abs(_srgb(via_od) - _srgb(10.0 ** -od)).max() <= 1.6 / 255
    assert np.all(optical_density_to_rgba(od)[0, :, 3] == 0)
    assert np.all(optical_density_to_rgba(np.full((2, 2, 3), 9.0))[..., 3] == 255)
