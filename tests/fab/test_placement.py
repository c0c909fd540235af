"""Placement: view specifications and the uniform fit into the tile and the stack depth."""

from __future__ import annotations

import numpy as np
import pytest

from fab.placement import ViewSpecError, parse_view, place_model


def _apply(matrix, points):
    return points @ matrix[:3, :3].T + matrix[:3, 3]


@pytest.mark.parametrize("spec", ["+z", "-z", "+x", "-x", "+y", "-y", "30,0,-15", "+x:10,20,30", "y"])
def test_views_are_proper_rotations(spec):
    r = parse_view(spec)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


@pytest.mark.parametrize("spec,toward_viewer", [("+z", [0, 0, 1]), ("-z", [0, 0, -1]), ("+x", [1, 0, 0]),
                                                ("-x", [-1, 0, 0]), ("+y", [0, 1, 0]), ("-y", [0, -1, 0])])
def test_axis_views_put_that_side_towards_the_viewer(spec, toward_viewer):
    r = parse_view(spec)
    # stack z runs into the stack, so the model side facing the viewer maps to -z
    np.testing.assert_allclose(r @ np.array(toward_viewer, float), [0, 0, -1], atol=1e-12)


def test_up_is_up_on_the_tile():
    for spec in ("+z", "-z", "+x", "-x"):
        r = parse_view(spec)
        np.testing.assert_allclose(r @ np.array([0, 1.0, 0]), [0, -1, 0], atol=1e-12)  # rows run down


def test_rotation_view_equals_rotating_the_model():
    r = parse_view("0,90,0")  # model turned 90 deg about y, then seen from +z
    np.testing.assert_allclose(r @ np.array([1.0, 0, 0]), [0, 0, 1], atol=1e-12)  # +x turned to -z: away from the viewer
    np.testing.assert_allclose(parse_view("0,0,0"), parse_view("+z"), atol=1e-12)


@pytest.mark.parametrize("spec", ["+w", "up", "1,2", "a,b,c", "+x:1,2", "nan,0,0"])
def test_bad_views_are_clear_errors(spec):
    with pytest.raises(ViewSpecError, match="--view"):
        parse_view(spec)


def test_fit_inside_tile_and_depth_with_uniform_scale():
    rng = np.random.default_rng(0)
    verts = rng.normal(size=(500, 3)) * [3.0, 1.0, 0.5] + [10, -4, 2]
    r = parse_view("+z")
    p = place_model(verts, r, width_mm=100, height_mm=80, margin_mm=5, spacing_mm=3.0, layers=9,
                    resolution_px=500)
    out = _apply(p.model_to_stack, verts)
    assert p.width_px == 500 and p.height_px == 400
    assert p.pixel_pitch_mm == pytest.approx(0.2)
    lo, hi = out.min(0), out.max(0)
    assert lo[0] >= 5 - 1e-9 and hi[0] <= 95 + 1e-9
    assert lo[1] >= 5 - 1e-9 and hi[1] <= 75 + 1e-9
    assert lo[2] >= -1.5 and hi[2] <= 8 * 3.0 + 1.5
    # one constraint binds exactly
    slack = min(5 - lo[0], hi[0] - 95, lo[1] - 5, 75 - hi[1])
    depth_used = (hi[2] - lo[2]) / (3.0 * (9 - 0.1))
    assert abs(slack) < 1e-6 or depth_used == pytest.approx(1.0)
    # uniform scale: distances scale by one factor
    d_model = np.linalg.norm(verts[1] - verts[0])
    assert np.linalg.norm(out[1] - out[0]) == pytest.approx(p.scale * d_model)
    np.testing.assert_allclose(p.z_mm, np.arange(9) * 3.0)


def test_dpi_sets_the_pitch():
    p = place_model(np.eye(3), np.eye(3), width_mm=101.6, height_mm=101.6, margin_mm=3, spacing_mm=3,
                    layers=2, dpi=300)
    assert p.pixel_pitch_mm == pytest.approx(25.4 / 300)
    assert p.width_px == 1200
    with pytest.raises(ValueError):
        place_model(np.eye(3), np.eye(3), width_mm=10, height_mm=10, margin_mm=1, spacing_mm=1, layers=0)
