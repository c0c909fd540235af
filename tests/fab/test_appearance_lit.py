"""The lit fraction (DESIGN 4.8): the fast sheared model against brute force and analytic cases.

The brute force (:mod:`fab.appearance.lit_reference`) follows every ray pixel by pixel through
every layer in front, with thousands of jittered stratified directions and no working grid; the
analytic cases integrate the cosine-weighted cone on a dense grid of the projected disc.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fab.appearance.cone import critical_angle_rad, jittered_offsets, sunflower_offsets
from fab.appearance.lit import lit_fraction
from fab.appearance.lit_reference import lit_fraction_reference

CONE = critical_angle_rad(1.473)


def _disc_grid(n: int = 1201):
    """Projected-disc points (cosine-weighted directions, equal weight) and their tan offsets."""
    u = (np.arange(n) + 0.5) / n * 2 - 1
    px, py = np.meshgrid(u, u)
    inside = px * px + py * py <= 1.0
    p = np.stack([px[inside], py[inside]], 1) * math.sin(CONE)
    cos_t = np.sqrt(1.0 - (p * p).sum(1))
    return p / cos_t[:, None]


def test_direction_sets_are_cosine_weighted_inside_the_cone():
    for offsets in (sunflower_offsets(4096, CONE), jittered_offsets(64, CONE, np.random.default_rng(0))):
        tan_t = np.hypot(offsets[:, 0], offsets[:, 1])
        theta = np.arctan(tan_t)
        assert theta.max() <= CONE + 1e-12
        # cosine weighting: sin^2(theta) / sin^2(theta_c) is uniform on [0, 1]
        s = np.sin(theta) ** 2 / math.sin(CONE) ** 2
        assert abs(s.mean() - 0.5) < 0.01 and abs((s ** 2).mean() - 1 / 3) < 0.01
        assert abs(offsets[:, 0].mean()) < 0.01 and abs(offsets[:, 1].mean()) < 0.01


def test_nothing_in_front_is_fully_lit():
    alpha = np.zeros((3, 40, 50), np.float32)
    alpha[2, 10:20, 10:20] = 1  # the last layer shades nothing
    lit = lit_fraction(alpha, [0.0, 3.0, 6.0], 0.2, CONE)
    np.testing.assert_array_equal(lit.resampled(), 1.0)


@pytest.mark.parametrize("a_px", [-12.0, -4.0, 0.0, 3.0, 9.0])
def test_half_plane_occluder_matches_the_cone_integral(a_px):
    """A layer covered for x < 0, one spacing D in front: the light at signed distance a from
    its edge is the cosine-weighted share of cone directions whose offset D o_x stays below a."""
    D, pitch = 24.0, 1.0
    w = 400
    alpha = np.zeros((2, 60, w), np.float32)
    alpha[0, :, : w // 2] = 1.0
    lit = lit_fraction(alpha, [0.0, D * pitch], pitch, CONE, px_per_spacing=24)
    col = w // 2 + int(a_px)
    a = col + 0.5 - w / 2  # signed distance of the pixel centre from the edge, px
    # light along offset o crossed the occluder plane at x - D o_x: blocked where that is < edge
    expected = float(np.mean(_disc_grid()[:, 0] * D <= a))
    assert lit.layer(1)[30, col] == pytest.approx(expected, abs=0.01)


def test_full_cover_far_from_the_edges_is_dark_and_depth_matters():
    """A layer covering everything blocks all light; a small square shadows less from farther."""
    alpha = np.zeros((3, 200, 200), np.float32)
    alpha[0, 95:105, 95:105] = 1.0
    lit = lit_fraction(alpha, [0.0, 2.0, 6.0], 0.25, CONE, px_per_spacing=16).resampled()
    offsets = _disc_grid(801)
    for k, depth in ((1, 2.0), (2, 6.0)):
        crossing = 100.5 - depth * offsets / 0.25  # where the light crossed layer 0, px
        blocked = np.all((crossing >= 95) & (crossing < 105), axis=1)
        assert lit[k, 100, 100] == pytest.approx(1.0 - blocked.mean(), abs=0.01)
    assert lit[1, 100, 100] < lit[2, 100, 100]
    full = np.ones((2, 80, 80), np.float32)
    dark = lit_fraction(full, [0.0, 1.0], 0.25, CONE).resampled()
    assert dark[1, 30:50, 30:50].max() < 1e-6


def test_shadows_fall_away_from_the_light_side():
    """An occluder to the left of a pixel (smaller x) shades it; the same occluder to its
    right shades a pixel on the other side equally: the model is not mirrored."""
    alpha = np.zeros((2, 80, 240), np.float32)
    alpha[0, :, 100:110] = 1.0
    lit = lit_fraction(alpha, [0.0, 4.0], 0.25, CONE, px_per_spacing=16).layer(1)
    ref = lit_fraction_reference(alpha, [0.0, 4.0], 0.25, CONE, 1, np.array([40, 40, 40]),
                                 np.array([90, 105, 125]), per_side=64)
    np.testing.assert_allclose(lit[40, [90, 105, 125]], ref, atol=0.01)
    assert ref[1] < ref[0] and ref[1] < ref[2]


def _stack_alpha(mesh_path, view, res):
    from fab.surface.pipeline import SurfaceOptions, compute_surface_layers
    from testdata import placed

    mesh, geometry, _ = placed(mesh_path, view, res)
    result = compute_surface_layers(mesh, geometry, SurfaceOptions(shadow_correction=False, absorption=False))
    return result.projection.alpha, geometry


@pytest.fixture(scope="module", params=["spot", "bob"])
def real_stack(request, spot_path):
    if request.param == "spot":
        return _stack_alpha(spot_path, "+x", 512)
    return _stack_alpha(request.getfixturevalue("bob_path"), "-z", 512)


@pytest.mark.slow
def test_lit_fraction_matches_brute_force_on_real_stacks(real_stack):
    """p95 of |fast - brute force| over printed pixels of every shaded layer is within 0.01."""
    alpha, g = real_stack
    lit = lit_fraction(alpha, g.z_mm, g.pixel_pitch_mm, CONE)
    rng = np.random.default_rng(7)
    errors, values = [], []
    for k in range(1, alpha.shape[0]):
        rows, cols = np.nonzero(alpha[k] > 0)
        if rows.size == 0:
            continue
        pick = rng.choice(rows.size, min(120, rows.size), replace=False)
        ref = lit_fraction_reference(alpha, g.z_mm, g.pixel_pitch_mm, CONE, k, rows[pick], cols[pick],
                                     per_side=64, seed=k)
        errors.append(np.abs(lit.layer(k)[rows[pick], cols[pick]] - ref))
        values.append(ref)
    errors = np.concatenate(errors)
    values = np.concatenate(values)
    assert values.min() < 0.3 and values.max() > 0.9  # real shadows, deep and shallow, are tested
    assert np.percentile(errors, 95) < 0.01
    assert errors.max() < 0.04


def test_lit_fraction_on_other_grids_interpolates_the_same_field():
    alpha = np.zeros((2, 120, 90), np.float32)
    alpha[0, 40:80, 30:60] = 1.0
    lit = lit_fraction(alpha, [0.0, 3.0], 0.2, CONE)
    full = lit.layer(1)
    half = lit.layer(1, 60, 45)
    coarse_of_full = full.reshape(60, 2, 45, 2).mean(axis=(1, 3))
    assert np.abs(half - coarse_of_full).max() < 0.03
    assert full.shape == (120, 90) and half.dtype == np.float32


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="depths"):
        lit_fraction(np.zeros((2, 4, 4)), [0.0], 0.1, CONE)
    with pytest.raises(ValueError, match="increase"):
        lit_fraction(np.zeros((2, 4, 4)), [1.0, 0.0], 0.1, CONE)
    with pytest.raises(ValueError, match="refractive index"):
        critical_angle_rad(0.9)


def test_inter_reflection_fill_lifts_shadows_and_leaves_full_light():
    alpha = np.zeros((2, 60, 60), np.float32)
    alpha[0, :, :30] = 1.0
    plain = lit_fraction(alpha, [0.0, 3.0], 0.25, CONE)
    filled = plain.with_fill(0.2)
    a, b = plain.layer(1), filled.layer(1)
    np.testing.assert_allclose(b, 0.2 + 0.8 * a, atol=1e-6)
    assert b.min() >= 0.2 - 1e-6 and np.allclose(filled.layer(0), 1.0)
    with pytest.raises(ValueError, match="fill"):
        plain.with_fill(1.0)
