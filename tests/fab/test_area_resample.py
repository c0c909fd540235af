"""Area-averaging resampling against hand-worked overlaps and block means."""

from __future__ import annotations

import numpy as np

from fab.area_resample import area_resize


def test_area_resize_averages_areas():
    image = np.arange(36, dtype=np.float32).reshape(6, 6, 1).repeat(3, axis=2)
    small = area_resize(image, 2, 3)
    np.testing.assert_allclose(small[..., 0], image[..., 0].reshape(2, 3, 3, 2).mean(axis=(1, 3)),
                               rtol=1e-6)


def test_area_resize_weighs_partly_covered_samples_by_their_overlap():
    """6 samples onto 4 cells (1.5 samples per cell): cell 0 is sample 0 plus half of sample 1,
    over 1.5 (worked by hand); 3 samples onto 5 cells: each cell lies within one sample, or
    straddles two with the overlap fractions."""
    row = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    image = np.tile(row[None, :, None], (2, 1, 3))
    np.testing.assert_allclose(area_resize(image, 2, 4)[0, :, 0], [2 / 3, 0.0, 2 / 3, 0.0],
                               rtol=1e-6)
    up = area_resize(np.array([3.0, 6.0, 9.0])[None, :, None], 1, 5)[0, :, 0]
    # cell width 0.6 samples: [0, .6) [.6, 1.2) [1.2, 1.8) [1.8, 2.4) [2.4, 3)
    expected = [3.0, (0.4 * 3 + 0.2 * 6) / 0.6, 6.0, (0.2 * 6 + 0.4 * 9) / 0.6, 9.0]
    np.testing.assert_allclose(up, expected, rtol=1e-6)


def test_banded_resize_in_any_band_order_is_the_whole_resize():
    from fab.area_resample import BandedAreaResize, area_resize

    rng = np.random.default_rng(2)
    image = rng.random((203, 131, 4)).astype(np.float32)
    banded = BandedAreaResize(203, 131, 37, 60, 4)
    for r0 in (150, 0, 64, 13, 100):  # unequal bands, out of order
        r1 = {150: 203, 0: 13, 64: 100, 13: 64, 100: 150}[r0]
        banded.add(r0, image[r0:r1])
    np.testing.assert_allclose(banded.result, area_resize(image, 37, 60), atol=1e-6)
