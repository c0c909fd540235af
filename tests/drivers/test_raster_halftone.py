"""Halftones keep the mean coverage, print nothing at 0 and everything at 1, and blue-noise
planes with different seeds do not correlate."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.raster.halftone import (HALFTONES, blue_noise_mask, blue_noise_threshold,
                                     error_diffuse, halftone)


@pytest.mark.parametrize("method", sorted(HALFTONES))
@pytest.mark.parametrize("level", [0.0, 0.03, 0.25, 0.5, 0.8, 1.0])
def test_mean_coverage(method, level):
    dots = halftone(np.full((192, 192), level), method, seed=5)
    assert dots.dtype == bool and dots.shape == (192, 192)
    assert abs(dots.mean() - level) < 0.01
    if level in (0.0, 1.0):
        assert dots.all() == bool(level) and dots.any() == bool(level)


def test_error_diffusion_never_prints_outside_the_coverage():
    cov = np.zeros((200, 300))
    cov[50:150, 100:200] = 0.45
    cov[60:70, 20:40] = 0.99
    dots = error_diffuse(cov)
    assert not dots[cov == 0].any()
    assert abs(dots[50:150, 100:200].mean() - 0.45) < 0.02


def test_error_diffusion_preserves_a_ramp_locally():
    ramp = np.tile(np.linspace(0, 1, 256), (128, 1))
    dots = error_diffuse(ramp)
    block = dots.reshape(128, 16, 16).mean(axis=(0, 2))
    assert np.abs(block - ramp.reshape(128, 16, 16).mean(axis=(0, 2))).max() < 0.02


def test_blue_noise_mask_is_a_permutation_with_little_low_frequency_power():
    m = blue_noise_mask()
    assert m.shape == (128, 128)
    assert np.array_equal(np.sort(m.ravel()), (np.arange(128 * 128) + 0.5) / 128 ** 2)
    f = np.fft.fftfreq(128)
    radius = np.hypot(f[:, None], f[None, :])
    for level in (0.1, 0.5):
        b = (m < level).astype(float)
        power = np.abs(np.fft.fft2(b - b.mean())) ** 2
        assert power[(radius > 0) & (radius < 0.08)].mean() < 0.1 * power[radius > 0.3].mean()


def test_blue_noise_is_deterministic_and_seeds_decorrelate():
    cov = np.full((256, 256), 0.5)
    a, a2, b = (blue_noise_threshold(cov, s) for s in (1, 1, 2))
    assert np.array_equal(a, a2)
    assert abs((a & b).mean() - 0.25) < 0.03          # independent: 0.5 * 0.5
    assert (a & a).mean() == pytest.approx(0.5, abs=0.01)


def test_unknown_method():
    with pytest.raises(ValueError, match="unknown halftone"):
        halftone(np.zeros((2, 2)), "ordered")


def test_every_method_has_a_banded_form():
    from drivers.raster.halftone import _BANDED

    assert set(_BANDED) == set(HALFTONES)


@pytest.mark.parametrize("method", sorted(HALFTONES))
def test_a_plane_halftoned_in_bands_is_the_whole_plane(method):
    """Any split into bands (1 row, sizes that do not divide the plane, the box starting and
    ending inside a band, blank rows between the inked ones) gives the whole plane's dots:
    blue noise by its row offset, error diffusion by its box and its carried error row."""
    from drivers.raster.halftone import halftone_bands

    rng = np.random.default_rng(7)
    cov = np.zeros((150, 97), np.float32)
    cov[23:120, 11:80] = rng.random((97, 69))
    cov[60:75] = 0.0                                     # blank rows inside the box
    cov[130:133, 90:95] = 0.9                            # an island outside the first box
    whole = halftone(cov, method, seed=4)
    assert whole.any()
    for step in (1, 2, 13, 64, 150, 400):
        bands = list(halftone_bands(lambda: (cov[r:r + step] for r in range(0, 150, step)),
                                    method, seed=4))
        assert [b.shape[0] for b in bands] == [len(range(r, min(r + step, 150)))
                                               for r in range(0, 150, step)]
        np.testing.assert_array_equal(np.concatenate(bands), whole, err_msg=f"{step}")
    with pytest.raises(ValueError, match="unknown halftone"):
        halftone_bands(lambda: [cov], "ordered")
