"""The surface pipeline on real meshes (Spot, Bob), judged by the independent renderer.

9 layers on the 4 in borosilicate tile at 256 px (the issue's 1024 px figures are in
docs/benchmarks.md). The stack is composited along rays from 30 and 40 degrees inside the medium
and the mesh is ray-cast along the same rays (fab.evaluate, which shares no code with the
pipeline's caster).
"""

from __future__ import annotations

import numpy as np
import pytest

from testdata import placed
from fab.evaluate import render_mesh, score_view
from fab.surface.pipeline import SurfaceOptions, compute_surface_layers
from fab.surface.projection import ProjectionOptions
from fab.surface.seams import salient_seams

OBLIQUE = [(30, 0), (30, 90), (30, 180), (30, 270), (40, 0), (40, 90), (40, 180), (40, 270)]
RES = 256


@pytest.fixture(scope="module", params=["spot", "bob"])
def case(request, spot_path):
    if request.param == "spot":
        mesh, geometry, _ = placed(spot_path, "+x", RES)
    else:
        mesh, geometry, _ = placed(request.getfixturevalue("bob_path"), "+z", RES)
    stacks = {}
    for method in ("mean-view", "nearest", "alpha", "overdraw"):
        options = SurfaceOptions(method=method, shadow_correction=False, absorption=False)
        result = compute_surface_layers(mesh, geometry, options)
        stacks[method] = np.stack(result.images).astype(np.float32) / 255.0
    return request.param, mesh, geometry, stacks


def _score(stack, mesh, geometry, theta, phi):
    return score_view(stack, geometry.z_mm, geometry.pixel_pitch_mm, mesh, theta, phi)[0]


def test_mean_view_leaves_no_cracks_off_axis_and_nearest_does(case):
    name, mesh, geometry, stacks = case
    mean_cracks = nearest_cracks = 0
    for theta, phi in OBLIQUE:
        mv = _score(stacks["mean-view"], mesh, geometry, theta, phi)
        nn = _score(stacks["nearest"], mesh, geometry, theta, phi)
        assert mv.crack_fraction < 0.01, f"{name} {theta}/{phi}: {mv.crack_fraction:.2%} cracks"
        mean_cracks += mv.cracks
        nearest_cracks += nn.cracks
    assert nearest_cracks > 0
    assert nearest_cracks >= 10 * mean_cracks, (name, nearest_cracks, mean_cracks)


@pytest.mark.parametrize("method", ["mean-view", "nearest", "alpha", "overdraw"])
def test_straight_on_every_method_matches_the_mesh(case, method):
    name, mesh, geometry, stacks = case
    s = _score(stacks[method], mesh, geometry, 0, 0)
    assert s.delta_e_mean < 2.0, f"{name} {method}: mean dE00 {s.delta_e_mean:.2f}"
    assert s.crack_fraction < 0.005, f"{name} {method}: {s.crack_fraction:.2%} see-through straight on"


def test_min_cut_keeps_salient_features_whole(case):
    name, mesh, geometry, stacks = case
    rgb, _ = render_mesh(mesh, geometry.height_px, geometry.width_px, geometry.pixel_pitch_mm, 0.0, 0, 0)
    options = SurfaceOptions(method="mean-view", projection=ProjectionOptions(graphcut=False),
                             shadow_correction=False, absorption=False)
    without = compute_surface_layers(mesh, geometry, options).projection.alpha
    with_cut = stacks["mean-view"][..., 3]
    base = salient_seams(without, rgb)
    cut = salient_seams(with_cut, rgb, threshold=base.threshold)
    assert base.salient_seam_px > 0
    assert cut.salient_seam_px < 0.7 * base.salient_seam_px, (name, base, cut)


def test_corrections_change_colour_not_coverage(case):
    name, mesh, geometry, stacks = case
    from fab.absorption import AirlightModel

    airlight = AirlightModel(np.full(3, 0.5), np.full(3, 0.04), np.full(3, 0.04))
    full = compute_surface_layers(mesh, geometry, SurfaceOptions(airlight=airlight))
    alpha = np.stack(full.images)[..., 3]
    np.testing.assert_array_equal(alpha, (stacks["mean-view"][..., 3] * 255).round().astype(np.uint8))
    front = np.stack(full.images)[0]
    # the front layer is compressed into the fourth layer's range: its white is printed darker
    covered = front[..., 3] > 0
    plain = (stacks["mean-view"][0][..., :3] * 255)[covered]
    assert front[..., :3][covered].max() < plain.max() - 5
