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


def _colour_pairs(n: int = 20000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Random sRGB pairs, with greys, identical pairs, black and white among them."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 1, (n, 3))
    b = np.clip(a + rng.normal(0, 0.08, a.shape), 0, 1)
    a[:64] = np.linspace(0, 1, 64)[:, None]
    b[:32] = a[:32]
    b[32:64] = np.linspace(1, 0, 32)[:, None]
    return a, b


def test_lab_and_ciede2000_match_colour_science():
    from fab.colour import delta_e_2000, srgb_to_lab

    a, b = _colour_pairs()
    lab_a = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(a))
    lab_b = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(b))
    np.testing.assert_allclose(srgb_to_lab(a), lab_a, atol=1e-9)
    np.testing.assert_allclose(delta_e_2000(a, b), colour.delta_E(lab_a, lab_b, method="CIE 2000"), atol=1e-9)


def test_ciede2000_on_published_pairs():
    # Sharma, Wu and Dalal (2005), table 1: pairs 1, 7 (one chroma zero), 17 and 25
    from fab.colour import delta_e_2000_lab

    pairs = [((50.0, 2.6772, -79.7751), (50.0, 0.0, -82.7485), 2.0425),
             ((50.0, 0.0, 0.0), (50.0, -1.0, 2.0), 2.3669),
             ((50.0, 2.5, 0.0), (73.0, 25.0, -18.0), 27.1492),
             ((60.2574, -34.0099, 36.2677), (60.4626, -34.1751, 39.4387), 1.2644)]
    got = delta_e_2000_lab(np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs]))
    np.testing.assert_allclose(got, [p[2] for p in pairs], atol=5e-5)
    # symmetric, zero on itself
    np.testing.assert_allclose(delta_e_2000_lab(np.array([p[1] for p in pairs]), np.array([p[0] for p in pairs])),
                               got, atol=1e-12)
    assert np.all(delta_e_2000_lab(np.array([p[0] for p in pairs]), np.array([p[0] for p in pairs])) == 0)


def test_ssim_map_matches_scikit_image():
    from skimage.metrics import structural_similarity

    from fab.appearance.judge import ssim_map_gaussian

    rng = np.random.default_rng(3)
    a = rng.uniform(0, 100, (40, 57))
    b = np.clip(a * 0.7 + 10 + rng.normal(0, 5, a.shape), 0, 100)
    _, ref = structural_similarity(a, b, data_range=100.0, gaussian_weights=True, sigma=1.5,
                                   use_sample_covariance=False, full=True)
    np.testing.assert_allclose(ssim_map_gaussian(a, b, 100.0, 1.5), ref, atol=1e-10)
    np.testing.assert_allclose(ssim_map_gaussian(a, a, 100.0, 1.5), 1.0, atol=1e-12)


def test_in_place_conversion_band_by_band_is_the_whole_conversion():
    """Bands of rows (the last one short, and smaller than the table's threshold) convert to
    the whole array's values, table or formula as the whole array would take."""
    from fab.colour import linear_to_srgb_in_place

    rng = np.random.default_rng(3)
    for shape in ((1001, 7, 3), (5, 3, 3)):               # the table path, the formula path
        lin = rng.random(shape).astype(np.float32) * 1.1 - 0.05
        whole = linear_to_srgb(lin)
        np.testing.assert_array_equal(linear_to_srgb_in_place(lin.copy(), band_rows=100), whole)
