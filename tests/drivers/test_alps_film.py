"""The film models on hand-checked dots: light table (transmitted) and viewer side (reflected)."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.alps.decoder import decode_job
from drivers.alps.encoder import encode_job
from drivers.alps.film import (RIBBON_TRANSMITTANCE, WHITE_REFLECTANCE, WHITE_TRANSMITTANCE,
                               render_film, render_reflected)
from drivers.alps.job import AlpsJob, Pass
from fab.colour import linear_to_srgb, srgb_to_linear

C = np.array(RIBBON_TRANSMITTANCE["cyan"])
Y = np.array(RIBBON_TRANSMITTANCE["yellow"])


def decoded(order=("white", "cyan", "yellow"), dpi=600):
    """Dots (row 0): clear, white, cyan, white+cyan, white+cyan+yellow, then 3 clear."""
    planes = {i: np.zeros((2, 8), bool) for i in ("white", "cyan", "yellow")}
    planes["white"][0, [1, 3, 4]] = True
    planes["cyan"][0, [2, 3, 4]] = True
    planes["yellow"][0, 4] = True
    return decode_job(encode_job(AlpsJob(dpi, "ohp", "a4", 8, 2,
                                         [Pass(i, planes[i]) for i in order])))


def lin(img):
    return srgb_to_linear(img[0, :5]).astype(float)


def test_light_table_multiplies_transmittances():
    got = lin(render_film(decoded()))
    w = WHITE_TRANSMITTANCE
    expected = np.array([[1, 1, 1], [w] * 3, C, w * C, w * C * Y])
    np.testing.assert_allclose(got, expected, atol=2e-3)


def test_viewer_side_squares_the_colour_over_the_white():
    got = lin(render_reflected(decoded(), background=0.0))
    b = WHITE_REFLECTANCE
    expected = np.array([[0, 0, 0], [b] * 3, [0, 0, 0], b * C ** 2, b * (C * Y) ** 2])
    np.testing.assert_allclose(got, expected, atol=2e-3)
    default = lin(render_reflected(decoded()))           # a white card behind clear film
    np.testing.assert_allclose(default[2], b * C ** 2, atol=2e-3)


def test_pass_order_does_not_matter():
    a, b = decoded(), decoded(order=("yellow", "cyan", "white"))
    assert np.array_equal(render_reflected(a), render_reflected(b))
    assert np.array_equal(render_film(a), render_film(b))


def test_downsampling_averages_light_and_crops():
    d = decoded()
    full = srgb_to_linear(render_film(d))
    half = srgb_to_linear(render_film(d, dpi_out=300))
    assert half.shape == (1, 4, 3)
    np.testing.assert_allclose(half[0, 1], full[:, 2:4].mean(axis=(0, 1)), atol=2e-3)
    box = render_film(d, box=(0, 2, 1, 3))
    assert box.shape == (1, 3, 3)
    np.testing.assert_allclose(box, render_film(d)[0:1, 2:5], atol=1e-6)
    with pytest.raises(ValueError, match="divide"):
        render_film(d, dpi_out=250)


def test_unknown_ink_has_no_model():
    job = AlpsJob(600, "ohp", "a4", 8, 1, [Pass("metallic-gold", np.ones((1, 8), bool))])
    with pytest.raises(ValueError, match="no optical model"):
        render_film(decode_job(encode_job(job)))


def test_linear_to_srgb_round_trip_sanity():
    assert float(linear_to_srgb(np.array([WHITE_REFLECTANCE]))[0]) > 0.97


def test_a_1200_x_600_job_is_pictured_with_square_pixels():
    """Rows of a 1200 dpi job are at 600 lines per inch: a 1/6 in black square (100 rows x 200
    dots) is a 100 x 100 px square at 600 dpi and 25 x 25 at 150, not squashed 2x."""
    plane = np.zeros((300, 600), bool)
    plane[100:200, 200:400] = True
    d = decode_job(encode_job(AlpsJob(1200, "ohp", "a4", 600, 300, [Pass("black", plane)])))
    for dpi, side in ((600, 100), (150, 25)):
        for picture in (render_reflected(d, dpi), render_film(d, dpi)):
            assert picture.shape == (300 * dpi // 600, 600 * dpi // 1200, 3)
            dark = picture.mean(axis=2) < 0.5
            assert dark.sum() == side * side
            rr, cc = np.flatnonzero(dark.any(1)), np.flatnonzero(dark.any(0))
            assert rr.size == cc.size == side
    assert render_reflected(d).shape == (300, 600, 3)            # None: one pixel per dot
    with pytest.raises(ValueError, match="must divide"):
        render_reflected(d, 1200)                                 # finer than the rows
    with pytest.raises(ValueError, match="must divide"):
        render_film(d, 700)
