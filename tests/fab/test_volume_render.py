"""Backlit stack views and the direct volume rendering, against analytic cases and each other."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from fab.placement import parse_view
from fab.volume.encoding import rgba_to_transmittance, transmittance_to_rgba
from fab.volume.pipeline import VolumeOptions, compute_volume_layers, prepare_volume
from fab.volume.render import backlit_view, direct_volume_render
from fab.volume.transfer import load_transfer

TILE = SimpleNamespace(width_mm=40.0, height_mm=40.0, margin_mm=2.0, layer_spacing_mm=3.0)


def _linear_grey(density):
    """r(v) = v on [0, 1]: the grey preset with the window [0, 1]."""
    return load_transfer("grey").with_window(0.5, 1.0).with_density(density)


def test_backlit_view_multiplies_the_layers_along_an_oblique_ray():
    h, w, pitch = 12, 16, 0.5
    z = np.array([0.0, 3.0])
    theta = math.degrees(math.atan(1.0 / 3.0))   # 3 mm deep -> 1 mm = 2 px sideways
    front = np.ones((h, w, 3))
    back = np.ones((h, w, 3))
    back[5, 9] = [0.2, 0.5, 0.9]
    front[5, 7] = [0.5, 0.5, 0.5]
    layers = [transmittance_to_rgba(front), transmittance_to_rgba(back)]
    t_front, t_back = rgba_to_transmittance(layers[0]), rgba_to_transmittance(layers[1])
    straight = backlit_view(layers, z, pitch, 0.0, 0.0)
    np.testing.assert_allclose(straight, t_front * t_back, rtol=1e-6)
    oblique = backlit_view(layers, z, pitch, theta, 0.0)
    film = 1.0 / math.cos(math.radians(theta))
    np.testing.assert_allclose(oblique[5, 7], (t_front[5, 7] * t_back[5, 9]) ** film, rtol=1e-5)
    assert np.all(oblique[5, 9] == 1.0)          # the back pixel is no longer behind (5, 9)
    down = backlit_view(layers, z, pitch, theta, 90.0)   # phi 90: rays run towards +y (rows)
    np.testing.assert_allclose(down[3, 9], t_back[5, 9] ** film, rtol=1e-5)


@pytest.mark.parametrize("theta, phi", [(0.0, 0.0), (30.0, 0.0), (25.0, 135.0), (40.0, 270.0)])
def test_direct_rendering_of_a_uniform_block_is_beer_lambert(theta, phi):
    """Rays that stay inside a uniform block see T = 10 ** -(mu * path), path = depth / cos."""
    n, value, density = 20, 0.5, 0.04
    values = np.full((n, n, n), value, np.float32)
    index_to_stack = np.diag([1.0, 1.0, 1.0, 1.0])
    index_to_stack[:3, 3] = 0.5                   # voxel boxes fill [0, 20] mm
    t = direct_volume_render(values, np.linalg.inv(index_to_stack), np.eye(3),
                             _linear_grey(density).absorbance, 0.0, (n, n), 1.0, (0.0, float(n)),
                             theta, phi, step_mm=1.0)   # samples on the slices' centres
    expected = 10.0 ** -(density * value * n / math.cos(math.radians(theta)))
    # rays whose whole path keeps half a voxel inside the side faces
    reach = n * math.tan(math.radians(theta))
    dx, dy = reach * math.cos(math.radians(phi)), reach * math.sin(math.radians(phi))
    centres = np.arange(n) + 0.5
    ok_x = (np.minimum(centres, centres + dx) >= 0.5) & (np.maximum(centres, centres + dx) <= n - 0.5)
    ok_y = (np.minimum(centres, centres + dy) >= 0.5) & (np.maximum(centres, centres + dy) <= n - 0.5)
    inside = ok_y[:, None] & ok_x[None, :]
    assert inside.sum() >= 9
    np.testing.assert_allclose(t[inside], expected, rtol=1e-5)


def test_supersampling_averages_transmittance_within_the_pixel():
    """A sharp edge half-way through a pixel: the pixel averages a clear and a dark half."""
    values = np.zeros((4, 8, 8), np.float32)     # (z, y, x), boxes from -2 mm in x and y
    values[:, :, 4:] = 1.0                        # dark from the voxel centred at x = 2.5 on
    index_to_stack = np.array([[0, 0, 1, -1.5], [0, 1, 0, -1.5], [1, 0, 0, 0.5], [0, 0, 0, 1.0]])
    t = direct_volume_render(values, np.linalg.inv(index_to_stack), np.eye(3),
                             _linear_grey(0.2).absorbance, 0.0, (2, 2), 2.0, (0.0, 4.0), 0.0, 0.0,
                             step_mm=1.0, supersample=4)
    # pixel column 1 covers x in [2, 4): sub-rays at 2.25 .. 3.75; the interpolant is 1 from
    # x = 2.5 on and 0.75 at x = 2.25 (between the centres 1.5 and 2.5)
    sub = np.array([2.25, 2.75, 3.25, 3.75])
    v = np.clip(sub - 1.5, 0, 1)
    expected = np.mean(10.0 ** -(0.2 * v * 4))
    np.testing.assert_allclose(t[:, 1], expected, rtol=1e-5)


def test_the_backlit_stack_straight_on_matches_the_rendering_of_its_source():
    """A smooth random volume through the whole pipeline: forward projection, 8-bit encoding,
    backlit view; against the direct rendering from the source, straight on."""
    from scipy import ndimage

    rng = np.random.default_rng(2)
    values = ndimage.gaussian_filter(rng.uniform(0, 1, (26, 30, 22)), 2.5).astype(np.float32)
    values = (values - values.min()) / (values.max() - values.min())
    affine = np.diag([1.2, 0.9, 1.5, 1.0])
    tf = load_transfer("grey").with_window(0.5, 1.0)
    options = VolumeOptions(layers=5, resolution_px=120, crop=False, peak_od=1.2)
    prepared = prepare_volume(values, affine, tf, parse_view("+z"), TILE, options)
    layers = compute_volume_layers(prepared, options)
    p = prepared.placement
    lit = backlit_view(layers.images, p.z_mm, p.pixel_pitch_mm, 0.0, 0.0)
    index_to_stack = p.index_to_stack()
    stack_to_index = np.linalg.inv(index_to_stack)
    corners = index_to_stack @ np.array([[-0.5, -0.5, -0.5, 1], [25.5, 29.5, 21.5, 1]]).T
    rendered = direct_volume_render(values, stack_to_index, affine[:3, :3] @ stack_to_index[:3, :3],
                                    prepared.transfer.absorbance, 0.0, lit.shape[:2],
                                    p.pixel_pitch_mm, (corners[2].min(), corners[2].max()), 0.0,
                                    0.0, step_mm=0.2, supersample=2)
    inside = rendered.min(axis=-1) < 0.999
    od_lit, od_ref = -np.log10(lit[inside]), -np.log10(rendered[inside])
    assert od_ref.max() > 0.5
    # 8-bit layers and a different reconstruction (filter vs. trilinear): within 3 % of the OD
    assert np.abs(od_lit - od_ref).max() < 0.03 * od_ref.max() + 0.01
    assert abs(od_lit.mean() - od_ref.mean()) < 0.01 * od_ref.mean() + 0.002


def test_backlit_view_needs_a_depth_per_layer():
    with pytest.raises(ValueError):
        backlit_view([np.zeros((2, 2, 4), np.uint8)], [0.0, 1.0], 0.1, 0.0, 0.0)
