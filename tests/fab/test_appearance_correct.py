"""Corrections on the appearance model: synthetic cases with closed forms, and real meshes judged
by the appearance model against the uncorrected stack."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fab.absorption import AirlightModel
from fab.appearance.correct import LookCorrection, correct_for_look, layer_box, target_look
from fab.appearance.gamut import linear_to_oklab
from fab.appearance.judge import hue_difference_deg, lab
from fab.appearance.lit import LitFraction, lit_fraction
from fab.appearance.look import render_look
from fab.appearance.refine import RefineOptions, ViewTarget, refine_over_views, refinement_views

MODEL = AirlightModel(A=np.array([0.5, 0.5, 0.5]), sigma_per_mm=np.full(3, 0.0457),
                      beta_per_mm=np.full(3, 0.0457))
Z = np.arange(4) * 3.3


def _lit(values, shape=(8, 8)) -> LitFraction:
    """A LitFraction holding a constant per layer."""
    coarse = np.stack([np.full(shape, v, np.float32) for v in values])
    return LitFraction(coarse, shape, 1)


def test_every_layer_that_can_reach_the_target_looks_the_same():
    """Same albedo on four layers, lit 1, 0.9, 0.7, 0.6: at the design angle every layer shows
    ``a_ref + g * albedo`` exactly (reference 3 layers deep, shadow level 0.6)."""
    params = LookCorrection(shadow_level=0.6, reference_layers=3.0, design_theta_deg=20.0)
    albedo = np.broadcast_to(np.array([0.8, 0.5, 0.2], np.float32), (4, 8, 8, 3)).copy()
    alpha = np.ones((4, 8, 8), np.float32)
    lit = _lit([1.0, 0.9, 0.7, 0.6])
    K = correct_for_look(albedo, alpha, lit, Z, MODEL, params)
    want = target_look(albedo[0, 0, 0], 3.3, MODEL, params)
    path = 3 * 3.3 / math.cos(math.radians(20))
    np.testing.assert_allclose(want, 0.5 * (1 - math.exp(-0.0457 * path))
                               + 0.6 * math.exp(-0.0457 * path) * albedo[0, 0, 0], rtol=1e-5)
    for k, e in enumerate([1.0, 0.9, 0.7, 0.6]):
        lo, reach = layer_box(np.array(e), Z[k], MODEL, 20.0)
        np.testing.assert_allclose(lo + K[k, 0, 0] * reach, want, atol=1e-5)


def test_targets_out_of_reach_keep_their_hue_and_lose_chroma_first():
    """A deep, shaded layer cannot show a saturated orange: what it shows has the orange's hue."""
    params = LookCorrection(shadow_level=1.0, reference_layers=0.0, design_theta_deg=0.0)
    albedo = np.zeros((4, 4, 4, 3), np.float32)
    albedo[3] = (0.9, 0.35, 0.05)
    alpha = np.zeros((4, 4, 4), np.float32)
    alpha[3] = 1.0
    K = correct_for_look(albedo, alpha, _lit([1, 1, 1, 0.5], (4, 4)), Z, MODEL, params)
    lo, reach = layer_box(np.array(0.5), Z[3], MODEL, 0.0)
    shown = lo + K[3, 0, 0] * reach
    assert np.all(K[3] >= 0) and np.all(K[3] <= 1)
    ok_s, ok_a = linear_to_oklab(shown), linear_to_oklab(albedo[3, 0, 0])
    assert hue_difference_deg(ok_s[None, [0, 1, 2]], ok_a[None, [0, 1, 2]])[0] < 1.0  # Oklab hue kept
    assert hue_difference_deg(lab(shown), lab(albedo[3, 0, 0])) < 5.0  # and CIE LCh hue nearly
    assert np.hypot(*ok_s[1:]) < 0.5 * np.hypot(*ok_a[1:])  # chroma given up


def test_switches_turn_each_compensation_off():
    albedo = np.full((4, 4, 4, 3), 0.4, np.float32)
    alpha = np.ones((4, 4, 4), np.float32)
    lit = _lit([1, 0.5, 0.5, 0.5], (4, 4))
    off = LookCorrection(shadows=False, medium=False, shadow_level=1.0)
    np.testing.assert_allclose(correct_for_look(albedo, alpha, lit, Z, MODEL, off), albedo, atol=1e-6)
    shadow_only = correct_for_look(albedo, alpha, lit, Z, MODEL, LookCorrection(medium=False, shadow_level=1.0))
    np.testing.assert_allclose(shadow_only[1:], 0.8, atol=1e-5)  # 0.4 / lit 0.5


def test_refinement_is_the_least_squares_optimum_over_its_views():
    """Perturbing the refined colours never lowers the objective it minimises."""
    rng = np.random.default_rng(4)
    L, H, W = 3, 24, 24
    alpha = (rng.random((L, H, W)) > 0.5).astype(np.float32)
    alpha[-1] = 1.0
    albedo = rng.random((L, H, W, 3)).astype(np.float32) * 0.5 + 0.25
    z = np.array([0.0, 1.0, 2.0])
    lit = lit_fraction(alpha, z, 0.2, math.radians(42))
    params = LookCorrection(shadow_level=0.5, reference_layers=2.0, design_theta_deg=0.0)
    targets = []
    for theta, phi in [(0.0, 0.0), (25.0, 90.0), (35.0, 200.0)]:
        targets.append(ViewTarget(theta, phi, rng.random((H, W, 3)).astype(np.float32) * 0.5 + 0.25,
                                  np.ones((H, W), bool)))
    opts = RefineOptions(own_weight=0.5)
    K = refine_over_views(albedo, alpha, lit, z, 0.2, MODEL, params, targets, opts)
    full_lit = lit.resampled()

    def objective(colour):
        total = 0.0
        for k in range(L):
            lo, reach = layer_box(full_lit[k], z[k], MODEL, 0.0)
            own = target_look(albedo[k], 1.0, MODEL, params)
            total += opts.own_weight * float((alpha[k][..., None] * (lo + colour[k] * reach - own) ** 2).sum())
        for t in targets:
            look, cov = render_look(colour, alpha, full_lit, z, 0.2, t.theta_deg, t.phi_deg, MODEL)
            seen = cov > 0.5  # binary coverage: these rays end on ink, the background is hidden
            total += float(((look - target_look(t.albedo, 1.0, MODEL, params))[seen] ** 2).sum())
        return total

    best = objective(K)
    # the gamut mapping may move a few pixels off the unconstrained optimum: compare against
    # perturbations that stay inside [0, 1]
    for scale in (0.02, 0.05):
        worse = np.clip(K + rng.normal(0, scale, K.shape).astype(np.float32), 0, 1)
        assert objective(worse) > best
    plain = correct_for_look(albedo, alpha, lit, z, MODEL, params)
    assert objective(plain) > best


def test_refinement_views_span_the_cone():
    views = refinement_views(RefineOptions(thetas_deg=(20.0, 35.0), azimuths=4), 42.0)
    assert views[0] == (0.0, 0.0) and len(views) == 9
    assert {t for t, _ in views[1:]} == {20.0, 35.0}
    assert sorted(p for t, p in views if t == 35.0) == [45.0, 135.0, 225.0, 315.0]
    assert {t for t, _ in refinement_views(RefineOptions(), 30.0)[1:]} == {20.0, 30.0}


@pytest.fixture(scope="module", params=["spot", "bob"])
def judged(request, spot_path):
    """(uncorrected, corrected) per-view looks of a real mesh at 256 px, judged on the model."""
    from fab.appearance.score import mesh_views, score_looks
    from fab.colour import from_uint8, srgb_to_linear
    from fab.surface.pipeline import SurfaceOptions, compute_surface_layers
    from profiles import load_tile
    from testdata import placed

    path, view = (spot_path, "+x") if request.param == "spot" else (request.getfixturevalue("bob_path"), "-z")
    mesh, g, _ = placed(path, view, 256)
    tile = load_tile("borosilicate-4in")
    model = AirlightModel.from_profile(tile.airlight)
    cone = math.radians(tile.critical_angle_deg)
    views = [(0.0, 0.0), (30.0, 0.0), (30.0, 180.0)]
    meshes = mesh_views(mesh, (g.height_px, g.width_px), g.pixel_pitch_mm, 0.0, views)
    out = []
    for corrections_on in (False, True):
        options = SurfaceOptions(airlight=model, light_cone_rad=cone, shadow_correction=corrections_on,
                                 absorption=corrections_on)
        result = compute_surface_layers(mesh, g, options)
        rgba = np.stack(result.images)
        colour = srgb_to_linear(from_uint8(rgba[..., :3]))
        alpha = from_uint8(rgba[..., 3])
        lit = lit_fraction(alpha, g.z_mm, g.pixel_pitch_mm, cone).with_fill().resampled()
        intended = result.projection.albedo
        out.append(score_looks(colour, alpha, lit, g.z_mm, g.pixel_pitch_mm, meshes, model, intended=intended))
    return out


@pytest.mark.slow
def test_corrections_on_the_model_remove_much_of_what_light_and_medium_add_straight_on(judged):
    """Straight on, the corrected look is more uniform than the uncorrected one (adapted error
    lower), keeps at least 0.3 of the object's contrast through the shipped tile's heavy veil
    (the one-target default kept 0.13-0.2) and is structurally closer to the mesh (SSIM of
    lightness)."""
    plain, corrected = judged
    assert corrected[0].errors.adapted_mean < plain[0].errors.adapted_mean
    assert corrected[0].errors.contrast_kept >= 0.3
    assert corrected[0].errors.ssim_lightness > plain[0].errors.ssim_lightness


@pytest.mark.slow
def test_corrections_do_not_spoil_the_oblique_views(judged):
    """At 30 deg the corrected look is no less uniform than the uncorrected one (within 0.5)."""
    plain, corrected = judged
    for p, c in zip(plain[1:], corrected[1:]):
        assert c.errors.adapted_mean < p.errors.adapted_mean + 0.5


def test_refinement_targets_are_what_the_judge_sees(spot_path):
    """The pipeline's own ray casting of the views (Embree scene of fab.surface.raycast) against the
    judge's (trimesh's intersector in fab.evaluate): same silhouettes, same colours."""
    from fab.evaluate import render_mesh
    from fab.surface.raycast import SurfaceCaster
    from fab.appearance.refine import view_targets
    from fab.colour import srgb_to_linear
    from testdata import placed

    mesh, g, _ = placed(spot_path, "+x", 128)
    views = [(0.0, 0.0), (35.0, 45.0), (20.0, 270.0)]
    targets = view_targets(SurfaceCaster(mesh), (g.height_px, g.width_px), g.pixel_pitch_mm, 0.0, views)
    for t in targets:
        rgb, covered = render_mesh(mesh, g.height_px, g.width_px, g.pixel_pitch_mm, 0.0, t.theta_deg, t.phi_deg)
        assert covered.sum() > 1000
        assert np.mean(t.covered != covered) < 0.002
        both = t.covered & covered
        diff = np.abs(t.albedo[both] - srgb_to_linear(rgb[both])).max(axis=1)
        assert np.percentile(diff, 99) < 0.02


@pytest.mark.slow
def test_compute_refine_writes_what_it_did(tmp_path, spot_path):
    import json

    from commands import main

    out = tmp_path / "spot"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "5", "--resolution", "96",
                 "--view", "+x", "--refine", "--quiet"]) == 0
    steps = json.loads((out / "stack.json").read_text())["steps"]
    assert steps["corrections"] == "look" and steps["look"]["refine"]["azimuths"] == 4
    assert steps["look"]["targets"] == "graded"
    assert steps["look"]["measured"] == ["contrast_level", "grading"]
    assert len(steps["look"]["tried"]) > 4
    assert main(["compute", str(spot_path), "--out", str(tmp_path / "x"), "--corrections", "paper",
                 "--refine", "--quiet"]) == 2
