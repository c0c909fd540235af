"""sRGB transfer function against colour-science (the independent reference)."""

import colour
import numpy as np

from fab.colour import linear_to_srgb, srgb_to_linear


def test_transfer_functions_match_colour_science():
    x = np.linspace(0, 1, 100_001)  # large: takes the table path
    ref = colour.cctf_encoding(x, function="sRGB")
    assert np.max(np.abs(linear_to_srgb(x) - ref)) < 3e-4
    small = x[::1000]
    np.testing.assert_allclose(linear_to_srgb(small), colour.cctf_encoding(small, function="sRGB"), atol=1e-6)
    np.testing.assert_allclose(srgb_to_linear(x), colour.cctf_decoding(x, function="sRGB"), atol=1e-6)
    # 8-bit round trip
    levels = np.arange(256) / 255
    back = np.rint(linear_to_srgb(np.repeat(srgb_to_linear(levels), 50)) * 255)[::50]
    np.testing.assert_array_equal(back, np.arange(256))


def test_srgb8_table_is_the_transfer_function_of_every_code():
    import numpy as np

    from fab.colour import srgb8_to_linear, srgb_to_linear

    codes = np.arange(256, dtype=np.uint8).reshape(16, 16)
    np.testing.assert_allclose(srgb8_to_linear(codes), srgb_to_linear(codes / 255.0), rtol=1e-6, atol=1e-9)


def test_in_place_conversion_band_by_band_is_the_whole_conversion():
    """Bands of rows (the last one short, and smaller than the table's threshold) convert to
    the whole array's values, table or formula as the whole array would take."""
    from fab.colour import linear_to_srgb_in_place

    rng = np.random.default_rng(3)
    for shape in ((1001, 7, 3), (5, 3, 3)):               # the table path, the formula path
        lin = rng.random(shape).astype(np.float32) * 1.1 - 0.05
        whole = linear_to_srgb(lin)
        np.testing.assert_array_equal(linear_to_srgb_in_place(lin.copy(), band_rows=100), whole)
