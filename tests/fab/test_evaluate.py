"""Tests of the stack judge (fab.evaluate) against hand-made stacks and analytic meshes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from fab import evaluate as ev
from fab.mesh import ColoredMesh, Material
from fab.stack import Stack


def srgb_encode(linear):
    """Independent sRGB encoding (colour-science)."""
    import colour
    return np.asarray(colour.cctf_encoding(np.asarray(linear, dtype=np.float64)))


def quad_mesh(x0, x1, y0, y1, z, left_rgb=(0.5, 0.5, 0.5), right_rgb=None, flip=False):
    """Flat quad at depth z (two triangles), colour linear in x from left_rgb to right_rgb."""
    right_rgb = left_rgb if right_rgb is None else right_rgb
    vertices = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    if flip:
        faces = faces[:, ::-1].copy()
    vcol = np.array([left_rgb, right_rgb, right_rgb, left_rgb], dtype=np.float32)
    return ColoredMesh(vertices=vertices, faces=faces, materials=[Material(np.ones(3))],
                       face_material=np.zeros(2, np.int32), corner_colour=vcol[faces])


def merge(*meshes):
    vs, fs, cc, off = [], [], [], 0
    for m in meshes:
        vs.append(m.vertices)
        fs.append(m.faces + off)
        cc.append(m.corner_colour)
        off += len(m.vertices)
    faces = np.concatenate(fs)
    return ColoredMesh(np.concatenate(vs), faces, [Material(np.ones(3))],
                       np.zeros(len(faces), np.int32), np.concatenate(cc))


# ------------------------------------------------------------------ view direction and band


def test_view_direction():
    np.testing.assert_allclose(ev.view_direction(0, 123), [0, 0, 1], atol=1e-15)
    d = ev.view_direction(30, 90)
    np.testing.assert_allclose(d, [0, 0.5, math.sqrt(3) / 2], atol=1e-12)
    assert abs(np.linalg.norm(ev.view_direction(41, 217)) - 1) < 1e-12


@pytest.mark.parametrize("spacing, theta, expected",
                         [(12, 0, 0), (12, 30, 4), (12, 40, 6), (30, 40, 13), (1, 45, 1)])
def test_band_px(spacing, theta, expected):
    assert ev.band_px(spacing, theta) == expected


def test_silhouette_bands_match_binary_morphology_with_a_disc():
    rng = np.random.default_rng(3)
    covered = ndimage.binary_opening(rng.random((60, 70)) > 0.35, iterations=2)
    covered[:, :5] = True  # touching the border
    for band in (1, 2, 4, 7):
        yy, xx = np.mgrid[-band:band + 1, -band:band + 1]
        disc = xx ** 2 + yy ** 2 <= band ** 2
        eroded, dilated = ev.silhouette_bands(covered, band)
        np.testing.assert_array_equal(eroded, ndimage.binary_erosion(covered, disc, border_value=0))
        np.testing.assert_array_equal(dilated, ndimage.binary_dilation(covered, disc))


# ------------------------------------------------------------------ composite


def three_layers():
    """20 x 24 px, three layers with opaque squares of known colours."""
    h, w = 20, 24
    rgba = np.zeros((3, h, w, 4), np.float32)
    rgba[0, 2:6, 2:6] = (1, 0, 0, 1)      # red, front
    rgba[1, 4:10, 4:10] = (0, 1, 0, 1)    # green, partly behind red
    rgba[2, 12:16, 14:18] = (0, 0, 1, 1)  # blue, alone
    return rgba, np.array([0.0, 1.5, 3.0]), 0.5


def test_composite_straight_on_shows_front_square_first():
    rgba, z, p = three_layers()
    out = ev.composite_stack(rgba, z, p, 0, 0)
    assert out.shape == (20, 24, 4)
    np.testing.assert_allclose(out[3, 3], [1, 0, 0, 1])       # red in front of green
    np.testing.assert_allclose(out[5, 5], [1, 0, 0, 1])
    np.testing.assert_allclose(out[7, 7], [0, 1, 0, 1])       # green where red is clear
    np.testing.assert_allclose(out[5, 8], [0, 1, 0, 1])
    np.testing.assert_allclose(out[13, 15], [0, 0, 1, 1])
    expected_alpha = (rgba[..., 3].max(axis=0) > 0)
    np.testing.assert_array_equal(out[..., 3] > 0, expected_alpha)
    np.testing.assert_array_equal(out[~expected_alpha], 0)


@pytest.mark.parametrize("theta, phi", [(30, 0), (30, 90), (30, 180), (30, 270), (40, 0),
                                        (20, 90)])
def test_composite_oblique_shift_is_analytic(theta, phi):
    rgba, z, p = three_layers()
    rgba = rgba[:, :, :].copy()
    rgba[0] = 0  # leave only the blue square on layer 2 (and green on layer 1)
    out = ev.composite_stack(rgba, z, p, theta, phi)
    shift = round(z[2] * math.tan(math.radians(theta)) / p)
    dc = shift * round(math.cos(math.radians(phi)))
    dr = shift * round(math.sin(math.radians(phi)))
    blue = (out[..., 2] == 1) & (out[..., 3] == 1)
    expected = np.zeros_like(blue)
    r0, r1, c0, c1 = 12 - dr, 16 - dr, 14 - dc, 18 - dc
    expected[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = True
    np.testing.assert_array_equal(blue, expected)


def test_composite_outside_the_image_is_transparent():
    h, w = 10, 10
    rgba = np.zeros((2, h, w, 4), np.float32)
    rgba[1, :, :] = (0.2, 0.4, 0.6, 1)  # back layer fully opaque
    z, p = np.array([0.0, 4.0]), 1.0
    out = ev.composite_stack(rgba, z, p, 30, 0)  # shift round(2.31) = 2 columns to the right
    assert (out[:, 8:, 3] == 0).all()
    assert (out[:, :8, 3] == 1).all()


def test_over_of_two_half_transparent_layers_matches_closed_form():
    c1, a1 = np.array([0.9, 0.2, 0.1]), 0.5
    c2, a2 = np.array([0.1, 0.3, 0.8]), 0.6
    rgba = np.zeros((2, 4, 4, 4), np.float32)
    rgba[0, ..., :3], rgba[0, ..., 3] = c1, a1
    rgba[1, ..., :3], rgba[1, ..., 3] = c2, a2
    out = ev.composite_stack(rgba, [0.0, 1.0], 1.0, 0, 0)
    alpha = a1 + (1 - a1) * a2
    colour = (a1 * c1 + (1 - a1) * a2 * c2) / alpha
    np.testing.assert_allclose(out[..., 3], alpha, rtol=1e-6)
    np.testing.assert_allclose(out[..., :3], np.broadcast_to(colour, (4, 4, 3)), rtol=1e-5)
    # the order matters: swapping the layers gives the other closed form
    out_swapped = ev.composite_stack(rgba[::-1].copy(), [0.0, 1.0], 1.0, 0, 0)
    colour_swapped = (a2 * c2 + (1 - a2) * a1 * c1) / alpha
    np.testing.assert_allclose(out_swapped[0, 0, :3], colour_swapped, rtol=1e-5)


def test_composite_accepts_uint8():
    rgba, z, p = three_layers()
    as_u8 = np.rint(rgba * 255).astype(np.uint8)
    np.testing.assert_allclose(ev.composite_stack(as_u8, z, p, 30, 90),
                               ev.composite_stack(rgba, z, p, 30, 90), atol=1e-6)


# ------------------------------------------------------------------ mesh renderer


@pytest.mark.parametrize("theta, phi", [(0, 0), (30, 0), (30, 90), (30, 180), (35, 270)])
def test_render_flat_quad_footprint_and_colour(theta, phi):
    h, w, p = 40, 48, 0.5
    x0, x1, y0, y1, zq = 6.1, 17.3, 5.2, 14.9, 5.0
    left, right = np.array([0.05, 0.2, 0.9]), np.array([0.8, 0.6, 0.1])
    mesh = quad_mesh(x0, x1, y0, y1, zq, left, right)
    rgb, covered = ev.render_mesh(mesh, h, w, p, 0.0, theta, phi)
    th, ph = math.radians(theta), math.radians(phi)
    xs = (np.arange(w) + 0.5) * p + zq * math.tan(th) * math.cos(ph)
    ys = (np.arange(h) + 0.5) * p + zq * math.tan(th) * math.sin(ph)
    inside = ((ys[:, None] >= y0) & (ys[:, None] <= y1)) & ((xs[None, :] >= x0) & (xs[None, :] <= x1))
    np.testing.assert_array_equal(covered, inside)
    t = (xs - x0) / (x1 - x0)
    expected = srgb_encode(left[None, :] + t[:, None] * (right - left)[None, :])  # (w, 3)
    expected = np.broadcast_to(expected[None], (h, w, 3))
    np.testing.assert_allclose(rgb[covered], expected[covered], atol=2e-4)
    assert (rgb[~covered] == 0).all()


def test_render_takes_first_hit_whatever_its_facing_and_sees_in_front_of_z0():
    h, w, p = 16, 16, 1.0
    front = quad_mesh(2.2, 13.7, 2.2, 13.7, -1.0, (1.0, 0.0, 0.0), flip=True)  # faces away
    back = quad_mesh(0.1, 15.9, 0.1, 15.9, 4.0, (0.0, 0.0, 1.0))
    rgb, covered = ev.render_mesh(merge(back, front), h, w, p, 0.0, 0, 0)
    assert covered.all()
    np.testing.assert_allclose(rgb[8, 8], [1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(rgb[0, 0], [0, 0, 1], atol=1e-6)


# ------------------------------------------------------------------ cracks, ghosts, colour


def quad_case(print_layer):
    """A quad at true depth 0; the stack prints its exact straight-on image on ``print_layer``."""
    h = w = 120
    p, spacing = 0.25, 3.0
    z = np.arange(5) * spacing
    colour_lin = np.array([0.3, 0.5, 0.2])
    mesh = quad_mesh(10.1, 19.9, 10.1, 19.9, 0.0, colour_lin)  # covers pixels 40..79 both ways
    rgba = np.zeros((5, h, w, 4), np.float32)
    rgba[print_layer, 40:80, 40:80, :3] = srgb_encode(colour_lin)
    rgba[print_layer, 40:80, 40:80, 3] = 1.0
    return rgba, z, p, mesh


def test_exact_stack_has_no_cracks_no_ghosts_and_no_colour_error():
    rgba, z, p, mesh = quad_case(0)
    for theta, phi in [(0, 0), (30, 0), (40, 90)]:
        score, images = ev.score_view(rgba, z, p, mesh, theta, phi)
        assert score.object_px > 0
        assert score.cracks == 0 and score.ghosts == 0
        assert score.raw_crack_fraction == 0
        assert score.delta_e_mean < 0.05
        assert np.isnan(images["delta_e"][0, 0]) and not np.isnan(images["delta_e"][60, 60])


def test_quad_on_a_layer_three_spacings_behind_cracks_and_ghosts_analytically():
    rgba, z, p, mesh = quad_case(3)
    spacing_px = (z[1] - z[0]) / p                              # 12 px
    band = math.ceil(0.5 * spacing_px * math.tan(math.radians(30)))   # 4 px
    shift = round(z[3] * math.tan(math.radians(30)) / p)          # 21 px
    side = 40
    score, images = ev.score_view(rgba, z, p, mesh, 30, 0)
    assert score.band_px == band
    assert score.object_px == (side - 2 * band) ** 2
    assert score.cracks == (shift - band) * (side - 2 * band)
    assert score.ghosts == (shift - band) * side
    assert score.raw_crack_fraction == pytest.approx(shift * side / side ** 2)
    assert score.crack_fraction == pytest.approx(score.cracks / score.object_px)
    assert score.ghost_fraction == pytest.approx(score.ghosts / score.object_px)
    # cracks along the right edge (the image moved left), ghosts left of the quad
    cols_cracked = np.flatnonzero(images["cracks"].any(axis=0))
    cols_ghost = np.flatnonzero(images["ghosts"].any(axis=0))
    assert cols_cracked.min() == 40 + side - shift and cols_cracked.max() == 79 - band
    assert cols_ghost.min() == 40 - shift and cols_ghost.max() == 40 - band - 1
    # straight on, the same stack is perfect
    score0, _ = ev.score_view(rgba, z, p, mesh, 0, 0)
    assert score0.cracks == 0 and score0.ghosts == 0 and score0.band_px == 0


def test_colour_error_is_ciede2000_of_the_two_colours():
    import colour
    rgba, z, p, mesh = quad_case(0)
    wrong = np.array([0.6, 0.3, 0.3], np.float32)
    rgba[0, 40:80, 40:80, :3] = wrong
    score, _ = ev.score_view(rgba, z, p, mesh, 0, 0)
    lab = lambda c: colour.XYZ_to_Lab(colour.sRGB_to_XYZ(np.asarray(c, dtype=np.float64)))
    expected = float(colour.delta_E(lab(wrong), lab(srgb_encode([0.3, 0.5, 0.2])), method="CIE 2000"))
    assert score.delta_e_mean == pytest.approx(expected, rel=1e-3)
    assert score.delta_e_median == pytest.approx(expected, rel=1e-3)
    assert score.delta_e_p95 == pytest.approx(expected, rel=1e-3)


def test_score_stack_uses_model_to_stack_and_the_given_views():
    rgba, z, p, mesh_stack = quad_case(0)
    # the same quad in model units: model = (stack - 5 mm) / 10
    m2s = np.diag([10.0, 10.0, 10.0, 1.0])
    m2s[:3, 3] = 5.0
    model = ColoredMesh((mesh_stack.vertices - 5.0) / 10.0, mesh_stack.faces,
                        mesh_stack.materials, mesh_stack.face_material, mesh_stack.corner_colour)
    stack = Stack(kind="surface", images=[np.rint(im * 255).astype(np.uint8) for im in rgba],
                  z_mm=z, pixel_pitch_mm=p, theta_max_deg=42.0, model_to_stack=m2s)
    moved = ev.mesh_in_stack_coordinates(stack, model)
    np.testing.assert_allclose(moved.vertices, mesh_stack.vertices, atol=1e-12)
    scores = ev.score_stack(stack, moved, views=((0, 0), (30, 180)))
    assert [(s.theta_deg, s.phi_deg) for s in scores] == [(0, 0), (30, 180)]
    assert all(s.cracks == 0 and s.ghosts == 0 for s in scores)
    assert len(ev.score_stack(stack, moved)) == 9


def test_a_one_pixel_band_forgives_a_silhouette_one_cell_off():
    """Layers averaged onto a coarser grid can put a silhouette cell either side of the 0.5
    threshold: with min_band_px=1 a one-pixel shift is neither crack nor ghost, a two-pixel one
    still counts."""
    rgba, z, p, mesh = quad_case(0)
    one = np.roll(rgba, 1, axis=2)
    assert ev.score_view(one, z, p, mesh, 0, 0)[0].ghosts > 0
    score, _ = ev.score_view(one, z, p, mesh, 0, 0, min_band_px=1)
    assert score.band_px == 1 and score.cracks == 0 and score.ghosts == 0
    assert ev.score_view(np.roll(rgba, 2, axis=2), z, p, mesh, 0, 0, min_band_px=1)[0].ghosts > 0
