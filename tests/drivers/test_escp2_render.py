"""The nominal preview of a decoded ESC/P2 tile: alpha from white, subtractive colour over white."""

from __future__ import annotations

import numpy as np

from drivers.escp2.decoder import decode_job
from drivers.escp2.encoder import Escp2Job, encode_job
from drivers.escp2.render import INK_TRANSMITTANCE, WHITE_REFLECTANCE, render_printed, srgb_encode


def test_without_white_alpha_is_the_colour_coverage_and_inks_multiply():
    yellow = np.array([[0, 1, 2, 3]], np.uint8)
    magenta = np.array([[0, 0, 3, 3]], np.uint8)
    d = decode_job(encode_job(Escp2Job(720, 720, {"yellow": yellow, "magenta": magenta})))
    img = render_printed(d)
    assert img.shape == (1, 4, 4) and img.dtype == np.float32
    np.testing.assert_allclose(img[0, :, 3], [0, 1 / 3, 1, 1], atol=1e-6)
    np.testing.assert_allclose(img[0, 0, :3], srgb_encode(np.full(3, WHITE_REFLECTANCE)),
                               atol=1e-6)                        # bare: the white reflector
    y, m = (np.array(INK_TRANSMITTANCE[k]) for k in ("yellow", "magenta"))
    np.testing.assert_allclose(img[0, 3, :3], srgb_encode(WHITE_REFLECTANCE * y * m), atol=1e-6)
    half = WHITE_REFLECTANCE * (1 - 2 / 3 * (1 - y)) * m
    np.testing.assert_allclose(img[0, 2, :3], srgb_encode(half), atol=1e-6)


def test_one_bit_white_and_a_box_past_the_page():
    white = np.array([[1, 0], [0, 1]], np.uint8)
    d = decode_job(encode_job(Escp2Job(720, 720, {"white": white, "black": white}, bits=1,
                                       white_code=0x40)), white_code=0x40)
    img = render_printed(d, box=(1, 1, 3, 3))
    np.testing.assert_array_equal(img[..., 3], [[1, 0, 0], [0, 0, 0], [0, 0, 0]])
    assert (srgb_encode(np.array([1e-4, 0.5, 2.0])) <= 1).all()
