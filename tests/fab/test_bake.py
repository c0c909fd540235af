"""Tests for fab.surface.bake: ambient occlusion against geometry with a known answer.

The reference for the floor-and-wall case is a numerical integral over the hemisphere written
here (scipy.integrate.quad), independent of the ray caster; the closed form
(1 - a / sqrt(a^2 + h^2)) / 2 for an infinitely wide wall is a cross-check of the integral.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy import integrate

from fab.surface.bake import bake_ambient_occlusion, vertex_ambient_occlusion
from fab.mesh import ColoredMesh, Material

MESHES = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "meshes"


def plain_mesh(vertices, faces, colour=1.0) -> ColoredMesh:
    faces = np.asarray(faces, dtype=np.int64)
    return ColoredMesh(
        vertices=np.asarray(vertices, dtype=np.float64),
        faces=faces,
        materials=[Material(factor=np.ones(3, np.float32))],
        face_material=np.zeros(len(faces), np.int32),
        corner_colour=np.full((len(faces), 3, 3), colour, np.float32),
        source="test",
        warnings=["kept"],
    )


def floor_and_wall(a: float, h: float, half_width: float) -> ColoredMesh:
    """Floor patch around the origin (vertex 0, normal +z) and a wall x = a, 0 <= z <= h."""
    s = a / 2
    vertices = [[0, 0, 0], [s, s, 0], [-s, s, 0], [-s, -s, 0], [s, -s, 0],
                [a, -half_width, 0], [a, half_width, 0], [a, half_width, h], [a, -half_width, h]]
    faces = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [5, 6, 7], [5, 7, 8]]
    return plain_mesh(vertices, faces)


def wall_fraction(a: float, h: float, half_width: float, weight: str) -> float:
    """Fraction of directions from the origin (hemisphere about +z) that hit the wall.

    A direction (theta, phi) hits the plane x = a at height a cot(theta) / cos(phi) and lateral
    offset a tan(phi); it hits the wall if cos(phi) > 0, |a tan phi| <= half_width and the height
    is <= h, i.e. theta >= atan(a / (h cos phi)).
    """
    density = {"cosine": lambda t: np.cos(t) * np.sin(t) / np.pi,
               "uniform": lambda t: np.sin(t) / (2 * np.pi)}[weight]
    phi_max = np.arctan(half_width / a)

    def over_theta(phi):
        theta0 = np.arctan(a / (h * np.cos(phi)))
        return integrate.quad(density, theta0, np.pi / 2)[0]

    return integrate.quad(over_theta, -phi_max, phi_max, limit=200)[0]


def test_reference_integral_matches_closed_form():
    occluded = wall_fraction(1.0, 1.0, 1e4, "cosine")
    assert occluded == pytest.approx(0.5 * (1 - 1 / np.sqrt(2)), abs=1e-4)


@pytest.mark.parametrize("a, h", [(1.0, 1.0), (1.0, 3.0), (2.0, 0.5)])
def test_floor_next_to_wall_matches_cosine_weighted_integral(a, h):
    half_width = 5.0  # wide enough to matter; the reference integrates the same finite wall
    n_rays = 32768
    ao, vertex_to_position = vertex_ambient_occlusion(floor_and_wall(a, h, half_width),
                                                      n_rays=n_rays, seed=3)
    got = ao[vertex_to_position[0]]
    expected = 1.0 - wall_fraction(a, h, half_width, "cosine")
    sigma = np.sqrt(expected * (1 - expected) / n_rays)
    assert abs(got - expected) < 4 * sigma + 1e-3
    # a uniform-hemisphere (not cosine) sampler would be visibly off
    uniform = 1.0 - wall_fraction(a, h, half_width, "uniform")
    assert abs(got - uniform) > 10 * sigma


def test_convex_sphere_is_unoccluded_and_inside_out_sphere_fully_occluded():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    outside = bake_ambient_occlusion(plain_mesh(sphere.vertices, sphere.faces), n_rays=64)
    assert np.all(outside.corner_colour > 0.99)
    inside = bake_ambient_occlusion(plain_mesh(sphere.vertices, sphere.faces[:, ::-1]),
                                    n_rays=64)
    assert np.all(inside.corner_colour < 0.01)


def test_split_vertices_at_one_position_get_the_same_ao():
    # a box corner region: every face has its own three vertices (as UV seams would make)
    box = trimesh.creation.box()
    tris = box.vertices[box.faces]
    floor = trimesh.creation.box(extents=[5, 5, 0.1], transform=trimesh.transformations
                                 .translation_matrix([0, 0, -0.55]))
    tris = np.concatenate([tris, floor.vertices[floor.faces]])
    mesh = plain_mesh(tris.reshape(-1, 3), np.arange(len(tris) * 3).reshape(-1, 3))
    baked = bake_ambient_occlusion(mesh, n_rays=256, seed=1)
    corners = mesh.triangles.reshape(-1, 3)
    ao = baked.corner_colour[..., 0].reshape(-1)
    _, group = np.unique(corners, axis=0, return_inverse=True)
    group = group.reshape(-1)
    for g in np.unique(group):
        assert np.ptp(ao[group == g]) == 0.0
    assert ao.min() < 0.9  # the box on the floor does occlude the floor near it


@pytest.mark.skipif(not (MESHES / "spot").is_dir(), reason="shared mesh data not available")
def test_spot_bake_keeps_everything_but_colour():
    from fab.exchange.mesh_files import load_mesh

    mesh = load_mesh(MESHES / "spot" / "spot_triangulated.obj")
    before = mesh.corner_colour.copy()
    baked = bake_ambient_occlusion(mesh, n_rays=16, seed=0)
    assert np.array_equal(mesh.corner_colour, before)  # input untouched
    assert baked.corner_colour.dtype == np.float32
    assert np.array_equal(baked.vertices, mesh.vertices)
    assert np.array_equal(baked.faces, mesh.faces)
    assert np.array_equal(baked.corner_uv, mesh.corner_uv)
    assert baked.materials[0] is mesh.materials[0] and baked.warnings == mesh.warnings
    ratio = baked.corner_colour / before
    assert np.all((ratio >= 0) & (ratio <= 1))
    assert np.allclose(ratio[..., 0], ratio[..., 2])  # one factor per corner
    # spot is mostly convex but the legs, ears and neck occlude
    assert 0.7 < ratio.mean() < 0.99 and ratio.min() < 0.5
    # seams: corners at one position share a value
    corners = mesh.triangles.reshape(-1, 3)
    _, group = np.unique(corners, axis=0, return_inverse=True)
    r = ratio[..., 0].reshape(-1)
    lo = np.full(group.max() + 1, np.inf)
    hi = np.full(group.max() + 1, -np.inf)
    np.minimum.at(lo, group.reshape(-1), r)
    np.maximum.at(hi, group.reshape(-1), r)
    assert np.all(hi - lo == 0)
    # deterministic given the seed
    again = bake_ambient_occlusion(mesh, n_rays=16, seed=0)
    assert np.array_equal(again.corner_colour, baked.corner_colour)


def test_colour_is_multiplied_not_replaced():
    sphere = trimesh.creation.icosphere(subdivisions=1)
    mesh = plain_mesh(sphere.vertices, sphere.faces[:, ::-1], colour=0.25)  # inside out
    half = plain_mesh(sphere.vertices, sphere.faces, colour=0.25)
    assert np.allclose(bake_ambient_occlusion(half, n_rays=8).corner_colour, 0.25)
    assert np.allclose(bake_ambient_occlusion(mesh, n_rays=8).corner_colour, 0.0)
    assert bake_ambient_occlusion(half).warnings == ["kept"]
