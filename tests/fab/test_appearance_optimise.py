"""The optimisation over views: its gradients against finite differences, the lit fraction's
adjoint against the lit fraction itself, and the optimised stack judged by the judge (not by the
objective) on a real mesh."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fab.absorption import AirlightModel
from fab.appearance.lit import lit_fraction
from fab.appearance.lit_adjoint import lit_with_adjoint
from fab.appearance.optimise import (OptimiseOptions, StackObjective, ViewAim, optimisation_views,
                                     optimise_over_views, optimise_stack)
from testdata import EXAMPLE_SPOT, placed

MODEL = AirlightModel(np.full(3, 0.5), np.full(3, 0.04), np.full(3, 0.05))


def _directional_check(f, grad, x, rng, h):
    """(finite difference, analytic) of f along a random direction at x."""
    d = rng.normal(size=x.shape).astype(np.float32)
    return (f(x + h * d) - f(x - h * d)) / (2 * h), float(np.sum(grad.astype(np.float64) * d))


@pytest.fixture
def small_stack():
    rng = np.random.default_rng(7)
    L, H, W = 4, 14, 16
    z = np.array([0.5, 3.0, 5.5, 8.0])
    alpha = rng.uniform(0.1, 0.9, (L, H, W)).astype(np.float32)
    colour = rng.uniform(0.1, 0.9, (L, H, W, 3)).astype(np.float32)
    lit = rng.uniform(0.3, 1.0, (L, H, W)).astype(np.float32)
    covered = np.zeros((H, W), bool)
    covered[3:11, 3:13] = True
    aims = [ViewAim(0.0, 0.0, 1.0, rng.uniform(0.1, 0.8, (H, W, 3)).astype(np.float32), covered, ~covered),
            ViewAim(30.0, 60.0, 0.5, rng.uniform(0.1, 0.8, (H, W, 3)).astype(np.float32), covered, ~covered)]
    return rng, z, alpha, colour, lit, aims


def test_the_objective_gradient_matches_finite_differences(small_stack):
    rng, z, alpha, colour, lit, aims = small_stack
    objective = StackObjective(aims, z, 1.0, MODEL, alpha.shape, OptimiseOptions())
    _, g_alpha, g_colour, g_lit = objective.value_and_grad(alpha, colour, lit)
    for x, grad, call in ((alpha, g_alpha, lambda a: objective.value_and_grad(a, colour, lit)[0]),
                          (colour, g_colour, lambda k: objective.value_and_grad(alpha, k, lit)[0]),
                          (lit, g_lit, lambda e: objective.value_and_grad(alpha, colour, e)[0])):
        for _ in range(3):
            numeric, analytic = _directional_check(call, grad, x, rng, 1e-3)
            assert analytic == pytest.approx(numeric, rel=2e-2, abs=1e-6)


def test_the_lit_adjoint_is_the_lit_fraction_and_its_derivative():
    rng = np.random.default_rng(3)
    L, H, W = 5, 40, 44
    z = 0.5 + 2.0 * np.arange(L)
    alpha = np.zeros((L, H, W), np.float32)
    alpha[:, 10:30, 8:36] = rng.uniform(0.0, 1.0, (L, 20, 28))
    alpha[1, 15:20, 12:20] = 1.0  # fully opaque cells: the adjoint must not divide by their clear share
    reference = lit_fraction(alpha, z, 0.5, 0.7, directions=64, px_per_spacing=3).with_fill(0.15).resampled()
    light = lit_with_adjoint(alpha, z, 0.5, 0.7, 0.15, directions=64, px_per_spacing=3)
    np.testing.assert_allclose(light.lit, reference, atol=1e-6)
    weights = rng.normal(size=(L, H, W)).astype(np.float32)
    grad = light.coverage_gradient(weights)

    def f(a):
        return float(np.sum(weights * lit_with_adjoint(a, z, 0.5, 0.7, 0.15, directions=64, px_per_spacing=3).lit))

    for _ in range(3):
        numeric, analytic = _directional_check(f, grad, alpha, rng, 1e-3)
        assert analytic == pytest.approx(numeric, rel=2e-2)
    assert not grad[-1].any()  # the last layer shades nothing


def test_views_cover_the_cone_and_stay_inside_it():
    views = optimisation_views(OptimiseOptions(rings=((20.0, 4, 1.0), (50.0, 3, 2.0))), 42.0)
    assert views[0][:2] == (0.0, 0.0)
    assert [v[0] for v in views[1:]] == [20.0] * 4 + [42.0] * 3
    assert sum(v[2] for v in views[5:]) == pytest.approx(2.0)
    assert len({round(v[1], 3) for v in views[1:5]}) == 4


def test_a_binary_solve_gives_the_printers_whole_coverage(small_stack):
    _, z, alpha, colour, _, aims = small_stack

    def lit_of(a):
        return lit_with_adjoint(a, z, 1.0, 0.7, 0.15, directions=16, px_per_spacing=3)

    out = optimise_over_views(alpha, colour, aims, z, 1.0, MODEL, lit_of,
                              OptimiseOptions(iterations=5, polish_iterations=3))
    assert set(np.unique(out.alpha)) <= {0.0, 1.0}
    assert out.colour.min() >= 0.0 and out.colour.max() <= 1.0
    assert [s["name"] for s in out.record["stages"]] == ["coverage and colour", "colour on the binarised coverage"]


def test_the_optimised_spot_looks_better_to_the_judge_from_views_it_was_not_solved_for():
    """Spot, 9 layers at 96 px: judged by the appearance model (render_look and CIEDE2000 after the
    judge's adaptation) from views between the optimiser's azimuths, with the lit fraction of the
    new coverage at the judge's own resolution; no more cracks and no more salient seams than
    before."""
    from fab.appearance.lit import INTER_REFLECTION_FILL
    from fab.appearance.score import mesh_views, score_looks
    from fab.evaluate import score_view
    from fab.colour import linear_to_srgb
    from fab.surface.pipeline import SurfaceOptions, correct_layers
    from fab.surface.projection import project
    from profiles import load_tile

    mesh, g, _ = placed(EXAMPLE_SPOT, "+x", 96)
    tile = load_tile("borosilicate-4in")
    model = AirlightModel.from_profile(tile.airlight)
    cone = math.radians(tile.critical_angle_deg)
    proj = project("mean-view", mesh, g, SurfaceOptions().projection)
    options = SurfaceOptions(airlight=model, light_cone_rad=cone)
    colour = correct_layers(proj.alpha, proj.albedo, g, options)
    alpha1, colour1, record = optimise_stack(proj.alpha, colour, mesh, g.z_mm, g.pixel_pitch_mm, model, cone,
                                             INTER_REFLECTION_FILL, math.degrees(g.theta_max_rad),
                                             OptimiseOptions(iterations=25, polish_iterations=10),
                                             intended=proj.albedo)
    assert record["aims"] == "the stack's intended look"
    assert len(record["before"]) == len(record["after"]) == len(record["views"])
    judged = [(35.0, 22.5), (35.0, 112.5), (35.0, 202.5), (35.0, 292.5)]
    meshes = mesh_views(mesh, proj.alpha.shape[1:], g.pixel_pitch_mm, float(g.z_mm[0]), judged)

    def judge(a, k):
        lit = lit_fraction(a, g.z_mm, g.pixel_pitch_mm, cone).with_fill(INTER_REFLECTION_FILL).resampled()
        looks = score_looks(k, a, lit, g.z_mm, g.pixel_pitch_mm, meshes, model)
        rgba = np.concatenate([linear_to_srgb(k), a[..., None]], axis=-1)
        cracks = sum(score_view(rgba, g.z_mm, g.pixel_pitch_mm, mesh, t, p)[0].cracks for t, p in judged)
        return float(np.mean([v.errors.adapted_mean for v in looks])), cracks

    before, cracks_before = judge(proj.alpha, colour)
    after, cracks_after = judge(alpha1, colour1)
    assert after < before - 0.2
    assert cracks_after <= cracks_before
    # salient features stay on one layer: no more salient seams than the min-cut left
    from fab.evaluate import render_mesh
    from fab.surface.seams import salient_seams

    rgb, _ = render_mesh(mesh, g.height_px, g.width_px, g.pixel_pitch_mm, float(g.z_mm[0]), 0.0, 0.0)
    seams_before = salient_seams(proj.alpha, rgb)
    seams_after = salient_seams(alpha1, rgb, threshold=seams_before.threshold)
    assert record["salient_px_held"] > 0
    assert seams_after.salient_seam_px <= seams_before.salient_seam_px


def test_a_large_stack_is_optimised_on_a_coarse_grid_and_carried_back_to_its_pixels():
    from fab.appearance.lit import INTER_REFLECTION_FILL
    from fab.surface.pipeline import SurfaceOptions, correct_layers
    from fab.surface.projection import project

    mesh, g, _ = placed(EXAMPLE_SPOT, "+x", 64, layers=5)
    proj = project("mean-view", mesh, g, SurfaceOptions().projection)
    options = SurfaceOptions(airlight=MODEL, light_cone_rad=0.75)
    colour = correct_layers(proj.alpha, proj.albedo, g, options)
    alpha1, colour1, record = optimise_stack(proj.alpha, colour, mesh, g.z_mm, g.pixel_pitch_mm, MODEL, 0.75,
                                             INTER_REFLECTION_FILL, 40.0,
                                             OptimiseOptions(iterations=8, polish_iterations=4), max_px=32)
    assert record["grid_px"] == [32, 32]
    assert alpha1.shape == proj.alpha.shape and colour1.shape == colour.shape
    assert set(np.unique(alpha1)) <= {0.0, 1.0}
    assert 0.0 <= colour1.min() and colour1.max() <= 1.0
    # coverage changes come in whole coarse cells (2 x 2 print pixels)
    changed = alpha1 != proj.alpha
    cells = changed.reshape(5, 32, 2, 32, 2).any(axis=(2, 4))
    assert changed.sum() <= 4 * cells.sum()


def test_the_objective_is_the_look_of_render_look_judged_pixel_by_pixel():
    """The objective's value against one computed from render_look's looks (ink in a corner of
    the grid, so the objective's box around what matters is smaller than the grid)."""
    from scipy import ndimage

    from fab.appearance.look import render_look

    rng = np.random.default_rng(11)
    L, H, W = 4, 30, 36
    z = np.array([0.5, 3.0, 5.5, 8.0])
    alpha = np.zeros((L, H, W), np.float32)
    alpha[:, 4:14, 5:17] = rng.uniform(0.0, 1.0, (L, 10, 12))
    colour = rng.uniform(0.0, 1.0, (L, H, W, 3)).astype(np.float32)
    lit = rng.uniform(0.3, 1.0, (L, H, W)).astype(np.float32)
    covered = np.zeros((H, W), bool)
    covered[5:13, 6:16] = True
    outside = ~ndimage.binary_dilation(covered, iterations=2)
    options = OptimiseOptions()
    aims = [ViewAim(t, p, wt, rng.uniform(0.05, 0.8, (H, W, 3)).astype(np.float32), covered, outside)
            for t, p, wt in ((0.0, 0.0, 1.5), (30.0, 45.0, 0.5), (40.0, 200.0, 0.5))]
    value = StackObjective(aims, z, 0.5, MODEL, alpha.shape, options).value_and_grad(alpha, colour, lit)[0]
    expected = 0.0
    for aim in aims:
        look, acc = render_look(colour, alpha, lit, z, 0.5, aim.theta_deg, aim.phi_deg, MODEL)
        f = np.cbrt(look.astype(np.float64) + options.eps) - np.cbrt(aim.target.astype(np.float64) + options.eps)
        terms = (np.sum(f[covered] ** 2) + options.crack_weight * np.sum((1 - acc[covered]) ** 2)
                 + options.ghost_weight * np.sum(acc[outside] ** 2))
        expected += aim.weight / sum(a.weight for a in aims) / covered.sum() * terms
    assert value == pytest.approx(expected, rel=1e-4)
