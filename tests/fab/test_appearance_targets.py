"""Depth-graded targets: the visible pixels, the reference look, the aerial perspective and the
choice by the judge, each against an independent reference or a closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fab.absorption import AirlightModel
from fab.appearance.gamut import linear_to_oklab
from fab.appearance.reference import gather_samples, fit_reference_path, surrogate
from fab.appearance.targets import JND, ReferenceLook, graded_targets, haze_needed
from fab.appearance.visible import layer_meetings, visible_pixels

MODEL = AirlightModel(A=np.full(3, 0.7), sigma_per_mm=np.full(3, 0.04), beta_per_mm=np.full(3, 0.06))


def test_visible_pixels_follow_each_ray_to_the_first_opaque_pixel():
    """Against a walk of every ray written from the geometry: output pixel (r, c) crosses layer k
    at x = (c + 0.5) p + (z_k - z_0) tan(theta) cos(phi) (and y likewise); the pixel there is
    floor(x / p)."""
    rng = np.random.default_rng(3)
    L, h, w, pitch = 5, 14, 17, 0.5
    alpha = (rng.random((L, h, w)) < 0.35).astype(np.float32)
    z = np.arange(L) * 1.3
    for theta, phi in ((0.0, 0.0), (30.0, 60.0), (40.0, 200.0)):
        seen = visible_pixels(alpha, z, pitch, theta, phi)
        t = math.tan(math.radians(theta))
        for r in range(h):
            for c in range(w):
                want = (-1, None, None)
                for k in range(L):
                    x = (c + 0.5) * pitch + (z[k] - z[0]) * t * math.cos(math.radians(phi))
                    y = (r + 0.5) * pitch + (z[k] - z[0]) * t * math.sin(math.radians(phi))
                    col, row = math.floor(round(x / pitch, 9)), math.floor(round(y / pitch, 9))
                    if 0 <= row < h and 0 <= col < w and alpha[k, row, col] >= 0.5:
                        want = (k, row, col)
                        break
                assert seen.layer[r, c] == want[0], (theta, phi, r, c)
                if want[0] >= 0:
                    assert (seen.rows[r, c], seen.cols[r, c]) == want[1:]


def test_layers_meet_where_the_visible_layer_changes():
    alpha = np.zeros((3, 6, 8), np.float32)
    alpha[0, :, :3] = 1.0      # layer 0 on the left, layer 1 behind everywhere
    alpha[1] = 1.0
    seen = visible_pixels(alpha, [0.0, 1.0, 2.0], 1.0, 0.0, 0.0)
    meetings = layer_meetings(seen, 3)
    ks, rs, cs = meetings[0]
    assert set(ks.tolist()) == {0, 1}
    assert set(cs[ks == 0].tolist()) == {2} and set(cs[ks == 1].tolist()) == {3}
    assert len(set(rs.tolist())) == 6
    assert meetings[1][0].size == 0  # layer 2 is never seen


def test_no_grading_aims_every_layer_at_the_reference_look():
    ref = ReferenceLook(np.full(3, 0.2), 0.6)
    targets, haze = graded_targets(ref, np.array([0.0, 3.0, 8.0, 12.0]), [np.zeros((0, 3))] * 3, MODEL, 0.0)
    assert np.all(haze == 0)
    for k in range(4):
        np.testing.assert_allclose(targets.look(k, np.array([0.3, 0.5, 0.9])), ref(np.array([0.3, 0.5, 0.9])),
                                   atol=1e-6)


def test_graded_layers_that_meet_differ_by_at_most_a_jnd_where_they_meet():
    """Every layer needs much more haze than the one in front; the steps are capped so that the
    colours where two layers meet move by at most one JND (90th percentile), measured here
    directly in Oklab from the medium's own formula."""
    rng = np.random.default_rng(5)
    ref = ReferenceLook(np.full(3, 0.1), 0.7)
    meeting = [rng.random((50, 3)) for _ in range(4)]
    needs = np.array([0.0, 6.0, 12.0, 18.0, 24.0])
    targets, haze = graded_targets(ref, needs, meeting, MODEL, 1.0)
    assert np.all(np.diff(haze) > 0) and haze[-1] < needs[-1]  # the steps bind

    def look(e, c):
        t = np.exp(-MODEL.sigma_per_mm * e)
        a = MODEL.A * (1 - np.exp(-MODEL.beta_per_mm * e))
        return ref(c) * t + a

    for k in range(4):
        moved = 100 * np.linalg.norm(linear_to_oklab(look(haze[k + 1], meeting[k]))
                                     - linear_to_oklab(look(haze[k], meeting[k])), axis=1)
        assert np.percentile(moved, 90) <= JND * 1.1
        np.testing.assert_allclose(targets.look(k + 1, meeting[k]), look(haze[k + 1], meeting[k]), atol=1e-5)
    # layers that never meet may jump straight to what they need
    free, free_haze = graded_targets(ref, needs, [np.zeros((0, 3))] * 4, MODEL, 1.0)
    np.testing.assert_allclose(free_haze, needs)


def test_haze_needed_is_the_least_that_brings_the_share_inside():
    rng = np.random.default_rng(7)
    colours = rng.random((400, 3))
    lo = np.full((400, 3), 0.25)          # a veil the reference look does not reach
    hi = lo + rng.uniform(0.4, 0.8, (400, 1))
    ref = ReferenceLook(np.zeros(3), 0.5)
    e = haze_needed(ref, colours, lo, hi, MODEL, max_mm=60.0)

    def share(x):
        t = np.exp(-MODEL.sigma_per_mm * x)
        a = MODEL.A * (1 - np.exp(-MODEL.beta_per_mm * x))
        v = ref(colours) * t + a
        return np.mean(np.all((v >= lo - 1e-4) & (v <= hi + 1e-4), axis=1))

    assert 0 < e < 60 and share(e) >= 0.9 and share(0.95 * e) < 0.9


def test_reference_path_keeps_what_it_was_asked_for():
    """On a synthetic layer set: each level keeps at least its contrast (surrogate), the error
    grows with the contrast asked, and in clear air with full light the look keeps everything
    (veil 0, gain 1: the albedo itself, error 0)."""
    rng = np.random.default_rng(11)
    L, h, w = 4, 24, 24
    alpha = np.ones((L, h, w), np.float32)
    for k in range(1, L):
        alpha[k - 1][rng.random((h, w)) < 0.4] = 0.0
    albedo = rng.random((L, h, w, 3)).astype(np.float32) ** 2
    lit = np.clip(rng.uniform(0.4, 1.0, (L, h, w)), 0, 1).astype(np.float32)
    lit[0] = 1.0
    z = np.arange(L) * 3.3
    seen = [(visible_pixels(alpha, z, 1.0, 0.0, 0.0), 1.0)]
    samples = gather_samples(seen, albedo, lit, z, MODEL)
    path = fit_reference_path(samples, (0.3, 0.5, 0.7))
    kept = [s[1] for _, _, s in path]
    errors = [s[0] for _, _, s in path]
    for (kappa, _, (_, k)) in path:
        assert k >= kappa - 0.02
    assert errors[0] <= errors[1] + 0.05 <= errors[2] + 0.1
    assert kept == sorted(kept)
    clear = gather_samples(seen, albedo, np.ones_like(lit), z, None)
    (_, ref, (err, k)), = fit_reference_path(clear, (1.0,))
    assert ref.veil[0] < 0.02 and ref.gain > 0.97 and err < 0.3 and k > 0.98
    assert surrogate(ReferenceLook(np.zeros(3), 1.0), clear)[0] < 0.3


@pytest.fixture(scope="module")
def spot_choice(spot_path):
    """Spot at 128 px on borosilicate-4in: the depth-graded choice and the one-target one, judged
    against the mesh straight on by the scorer (not by the choice's own judge)."""
    from fab.appearance.choose import choose_compression, choose_targets
    from fab.appearance.correct import LookCorrection, correct_for_look, correct_to_targets
    from fab.appearance.lit import lit_fraction
    from fab.appearance.score import mesh_views, score_looks
    from fab.surface.pipeline import SurfaceOptions
    from fab.surface.projection import project
    from profiles import load_tile
    from testdata import placed

    mesh, g, _ = placed(spot_path, "+x", 128)
    tile = load_tile("borosilicate-4in")
    model = AirlightModel.from_profile(tile.airlight)
    proj = project("mean-view", mesh, g, SurfaceOptions().projection)
    lit = lit_fraction(proj.alpha, g.z_mm, g.pixel_pitch_mm, math.radians(tile.critical_angle_deg)).with_fill()
    targets, best, tried = choose_targets(proj.albedo, proj.alpha, lit, g.z_mm, g.pixel_pitch_mm, model)
    graded = correct_to_targets(proj.albedo, proj.alpha, lit, g.z_mm, model, targets)
    params, _ = choose_compression(proj.albedo, proj.alpha, lit, g.z_mm, g.pixel_pitch_mm, model, LookCorrection())
    uniform = correct_for_look(proj.albedo, proj.alpha, lit, g.z_mm, model, params)
    views = mesh_views(mesh, (g.height_px, g.width_px), g.pixel_pitch_mm, 0.0, [(0.0, 0.0)])
    lit_img = lit.resampled()
    judged = [score_looks(c, proj.alpha, lit_img, g.z_mm, g.pixel_pitch_mm, views, model)[0]
              for c in (graded, uniform, proj.albedo)]
    return best, tried, judged


@pytest.mark.slow
def test_the_choice_keeps_the_contrast_the_one_target_choice_crushed(spot_choice):
    best, tried, (graded, uniform, plain) = spot_choice
    assert graded.errors.contrast_kept >= 0.45
    assert graded.errors.contrast_kept > 2.0 * uniform.errors.contrast_kept
    assert graded.errors.ssim_lightness > plain.errors.ssim_lightness
    assert graded.errors.adapted_mean < plain.errors.adapted_mean


def test_the_choice_takes_the_best_score_it_measured(spot_choice):
    from fab.appearance.choose import CONTRAST_CAP, EXCHANGE

    best, tried, _ = spot_choice
    assert len({c.kappa for c in tried}) >= 5 and len({c.grading for c in tried}) >= 2
    for c in tried:
        weights = np.array([2.0, 1.0, 1.0])
        error = float(np.dot(weights, [v["error"] for v in c.per_view]) / weights.sum())
        kept = float(np.dot(weights, [v["contrast_kept"] for v in c.per_view]) / weights.sum())
        ssim = float(np.dot(weights, [v["ssim_lightness"] for v in c.per_view]) / weights.sum())
        assert c.score == pytest.approx(min(kept, CONTRAST_CAP) + ssim - error / EXCHANGE, abs=1e-9)
    top = max(c.score for c in tried)
    assert best.score >= top - 0.005
