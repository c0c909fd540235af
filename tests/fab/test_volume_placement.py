"""Placing a voxel grid in the stack: axis matching, crop, scale, and the index -> stack map."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from fab.placement import parse_view
from fab.volume.placement import (content_box, grid_axes_for_view, place_volume,
                                  reorder_to_stack)

TILE = SimpleNamespace(width_mm=100.0, height_mm=100.0, margin_mm=3.0, layer_spacing_mm=3.0)


def _affine(perm, signs, spacing, origin=(10.0, -20.0, 5.0)):
    """index -> world: array axis j runs along world axis perm[j] with sign signs[j]."""
    m = np.eye(4)
    m[:3, :3] = 0.0
    for j in range(3):
        m[perm[j], j] = signs[j] * spacing[j]
    m[:3, 3] = origin
    return m


def test_ras_volume_seen_from_above_puts_superior_in_front_and_anterior_up():
    grid = grid_axes_for_view(_affine((0, 1, 2), (1, 1, 1), (1.0, 1.0, 1.0)), parse_view("+z"))
    # stack z (into the stack) runs towards inferior: array axis 2, reversed; rows run towards
    # posterior: axis 1 reversed; columns towards the subject's right (+x): axis 0.
    assert grid.axes == (2, 1, 0) and grid.flips == (True, True, False)
    assert grid.tilt_deg == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("perm", list(itertools.permutations(range(3))))
def test_index_to_stack_puts_every_voxel_at_its_box_centre(perm):
    rng = np.random.default_rng(sum(perm))
    signs = tuple(rng.choice([-1.0, 1.0], 3))
    spacing = (0.8, 1.3, 2.1)
    shape = (5, 6, 7)
    affine = _affine(perm, signs, spacing)
    grid = grid_axes_for_view(affine, parse_view("+y"))
    crop = ((1, 4), (0, 5), (2, 6))
    placed = place_volume(grid, crop, shape, TILE, 4, resolution_px=200)
    data = np.arange(np.prod(shape)).reshape(shape)
    ordered = reorder_to_stack(data, grid)[tuple(slice(a, b) for a, b in crop)]
    matrix = placed.index_to_stack()
    xs, ys = placed.centres_mm("x"), placed.centres_mm("y")
    zlo, zhi = placed.slab_bounds_mm()
    for kz, ky, kx in itertools.product(*(range(n) for n in ordered.shape)):
        source = np.unravel_index(int(ordered[kz, ky, kx]), shape)   # which voxel this is
        got = matrix @ np.array([*source, 1.0])
        np.testing.assert_allclose(got[:3], [xs[kx], ys[ky], (zlo[kz] + zhi[kz]) / 2], atol=1e-9)


def test_model_to_stack_follows_the_view_in_world_coordinates():
    """World +z (superior) seen from +y (anterior): superior is up on the tile (rows decrease)."""
    affine = _affine((2, 0, 1), (1, -1, 1), (0.5, 0.7, 0.9))
    grid = grid_axes_for_view(affine, parse_view("+y"))
    placed = place_volume(grid, ((0, 4), (0, 4), (0, 4)), (4, 4, 4), TILE, 3)
    world_to_stack = placed.index_to_stack() @ np.linalg.inv(affine)
    up = world_to_stack[:3, :3] @ [0, 0, 1.0]
    toward_viewer = world_to_stack[:3, :3] @ [0, 1.0, 0]
    assert up[1] < 0 and abs(up[0]) < 1e-12 and abs(up[2]) < 1e-12
    assert toward_viewer[2] < 0            # anterior is nearest the viewer (small z)


def test_fill_spreads_the_content_over_all_layer_slabs_and_fits_the_printable_area():
    grid = grid_axes_for_view(_affine((0, 1, 2), (1, 1, 1), (1.0, 1.0, 1.0)), parse_view("+z"))
    placed = place_volume(grid, ((0, 80), (0, 120), (0, 60)), (60, 120, 80), TILE, 17)
    lo, hi = placed.slab_bounds_mm()
    assert lo[0] == pytest.approx(-1.5) and hi[-1] == pytest.approx(16 * 3.0 + 1.5)
    xs, ys = placed.centres_mm("x"), placed.centres_mm("y")
    half = placed.voxel_size_mm / 2
    assert ys[0] - half[1] == pytest.approx(3.0) and ys[-1] + half[1] == pytest.approx(97.0)
    assert (xs[0] - half[0] + xs[-1] + half[0]) / 2 == pytest.approx(50.0)
    assert placed.scale_z == pytest.approx(51.0 / 80.0) and placed.scale_xy == pytest.approx(94 / 120)


def test_proportional_uses_one_scale():
    grid = grid_axes_for_view(_affine((0, 1, 2), (1, 1, 1), (1.0, 1.0, 1.0)), parse_view("+z"))
    placed = place_volume(grid, ((0, 80), (0, 120), (0, 60)), (60, 120, 80), TILE, 17,
                          depth="proportional")
    assert placed.scale_xy == placed.scale_z == pytest.approx(51.0 / 80.0)


def test_a_tilted_grid_is_snapped_and_its_tilt_reported():
    angle = np.radians(10.0)
    rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    affine = np.eye(4)
    affine[:3, :3] = rot
    grid = grid_axes_for_view(affine, parse_view("+z"))
    assert grid.tilt_deg == pytest.approx(10.0, abs=1e-6)
    assert grid.axes == (2, 1, 0)


def test_content_box_is_the_bounding_box_plus_margin():
    mask = np.zeros((10, 12, 14), bool)
    mask[3, 4:7, 2] = True
    mask[5, 5, 9] = True
    assert content_box(mask) == ((2, 7), (3, 8), (1, 11))
    assert content_box(np.zeros((3, 4, 5), bool)) == ((0, 3), (0, 4), (0, 5))


def test_volumes_seen_from_the_side_have_superior_up_and_anterior_to_the_right():
    """A viewer on the subject's right (+x in RAS), facing the left: superior is up on the tile
    (rows run towards inferior) and anterior is to the viewer's right (columns)."""
    rotation = parse_view("+x", up="z")
    np.testing.assert_allclose(rotation @ [0, 0, 1.0], [0, -1, 0], atol=1e-12)   # superior: up
    np.testing.assert_allclose(rotation @ [0, 1.0, 0], [1, 0, 0], atol=1e-12)    # anterior: right
    np.testing.assert_allclose(rotation @ [1.0, 0, 0], [0, 0, -1], atol=1e-12)   # right: near
    # looking down from superior, anterior is up as in radiological axial images
    np.testing.assert_allclose(parse_view("+z", up="z") @ [0, 1.0, 0], [0, -1, 0], atol=1e-12)
    # meshes keep y up
    np.testing.assert_allclose(parse_view("+x") @ [0, 1.0, 0], [0, -1, 0], atol=1e-12)
