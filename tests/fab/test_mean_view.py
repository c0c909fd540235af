"""The mean visible view direction and ambient occlusion against brute-force integration.

The references integrate over the viewing cone (or hemisphere) in spherical coordinates, with
``sin(theta) d theta d phi`` weights, looking up the occluder drawn as pixel squares (nearest
pixel): an independent route to the same integral the FFT evaluates with tabulated kernels.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from fab.surface.kernels import check_cone_kernel, cone_kernel, cosine_kernel
from fab.surface.mean_view import OcclusionPlan, ambient_occlusion, mean_view_direction


def _lookup(opacity: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h, w = opacity.shape
    c = np.rint(x).astype(int)
    r = np.rint(y).astype(int)
    inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    out = np.zeros(x.shape, np.float64)
    out[inside] = opacity[r[inside], c[inside]]
    return out


def brute_force_mean_view(opacity, distance_px, theta_max, n_theta=120, n_phi=240):
    """Sum of visible unit directions over a (theta, phi) midpoint grid, per pixel."""
    h, w = opacity.shape
    rows, cols = np.mgrid[0:h, 0:w]
    theta = (np.arange(n_theta) + 0.5) * theta_max / n_theta
    phi = (np.arange(n_phi) + 0.5) * 2 * math.pi / n_phi
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    th, ph = th.ravel(), ph.ravel()
    weight = np.sin(th) * (theta_max / n_theta) * (2 * math.pi / n_phi)
    dirs = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], 1)
    off = distance_px * np.tan(th)
    total = np.zeros((h, w, 3))
    for chunk in np.array_split(np.arange(th.size), 60):
        x = cols[..., None] + (off[chunk] * np.cos(ph[chunk]))
        y = rows[..., None] + (off[chunk] * np.sin(ph[chunk]))
        visible = 1.0 - _lookup(opacity, x, y)
        total += np.einsum("hwn,n,nk->hwk", visible, weight[chunk], dirs[chunk])
    return total


def _angle_deg(a, b):
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))


def _occluders(size=40):
    rng = np.random.default_rng(3)
    blobs = ndimage.gaussian_filter(rng.random((size, size)), 3) > 0.5
    square_with_hole = np.zeros((size, size))
    square_with_hole[8:32, 8:32] = 1
    square_with_hole[17:23, 15:25] = 0
    half = np.zeros((size, size))
    half[:, : size // 2] = 1
    soft = ndimage.gaussian_filter(blobs.astype(float), 1.5)  # partial opacity
    return {"blobs": blobs.astype(float), "square_with_hole": square_with_hole, "half_plane": half,
            "soft": soft}


@pytest.mark.parametrize("name", ["blobs", "square_with_hole", "half_plane", "soft"])
@pytest.mark.parametrize("distance_px,theta_deg", [(3.5, 42.0), (6.0, 30.0)])
def test_mean_view_matches_brute_force(name, distance_px, theta_deg):
    opacity = _occluders()[name]
    theta = math.radians(theta_deg)
    fast = mean_view_direction(opacity, distance_px, theta)
    ref = brute_force_mean_view(opacity, distance_px, theta)
    open_ = np.linalg.norm(ref, axis=-1) > 1e-3 * math.pi * math.sin(theta) ** 2
    assert open_.sum() > 100
    err = _angle_deg(fast[open_], ref[open_])
    assert np.median(err) < 1.0, f"median angular error {np.median(err):.3f} deg"
    assert np.percentile(err, 90) < 3.0
    np.testing.assert_allclose(np.linalg.norm(fast, axis=-1), 1.0, atol=1e-5)


def test_unoccluded_and_fully_blocked_are_straight_on():
    theta = math.radians(42)
    clear = mean_view_direction(np.zeros((16, 16)), 3.0, theta)
    assert np.allclose(clear, [0, 0, 1])
    blocked = np.ones((40, 40))
    v = mean_view_direction(blocked, 3.0, theta)
    # far from the border every direction is blocked
    assert np.allclose(v[10:30, 10:30], [0, 0, 1])
    # at the border the view leans out of the image, towards the clear outside
    assert v[20, 0, 0] < -0.3 and v[0, 20, 1] < -0.3


def test_direction_leans_away_from_an_edge():
    """A half-plane occluder on the left (small x) tilts the view to +x, by the analytic amount.

    For the half-plane x' < -a at distance D, the blocked part of the cone is where
    D tan(theta) cos(phi) < -a; integrating the x and z components of the visible directions in
    closed form over phi gives the reference below.
    """
    size, D, theta_max = 64, 5.0, math.radians(40)
    opacity = np.zeros((size, size))
    edge = 30  # columns < 30 are opaque; pixel centre at column c has a = c - 29.5
    opacity[:, :edge] = 1
    v = mean_view_direction(opacity, D, theta_max)
    c = 32
    a = c - (edge - 0.5)
    # numeric 1-D integral over theta of the visible phi range (analytic in phi)
    th = (np.arange(4000) + 0.5) * theta_max / 4000
    dth = theta_max / 4000
    ratio = np.clip(-a / (D * np.tan(th)), -1, 1)
    phi0 = np.arccos(ratio)                       # blocked where |phi - pi| < pi - phi0
    vis_phi = 2 * phi0                            # visible |phi| < phi0
    vx = np.sum(np.sin(th) ** 2 * 2 * np.sin(phi0) * dth)
    vz = np.sum(np.sin(th) * np.cos(th) * vis_phi * dth)
    expected = math.degrees(math.atan2(vx, vz))
    got = math.degrees(math.atan2(v[32, c, 0], v[32, c, 2]))
    assert abs(v[32, c, 1]) < 1e-4
    assert got == pytest.approx(expected, abs=0.5)


@pytest.mark.parametrize("distance_px", [0.8, 2.0, 7.5, 33.0])
@pytest.mark.parametrize("theta_deg", [30.0, 42.2, 60.0])
def test_cone_kernel_self_checks(distance_px, theta_deg):
    g = cone_kernel(distance_px, math.radians(theta_deg))
    check_cone_kernel(g, math.radians(theta_deg))  # sum G_z = pi sin^2, odd x/y, symmetric


def test_cone_kernel_check_catches_a_wrong_kernel():
    g = cone_kernel(4.0, math.radians(40))
    bad = g.copy()
    bad[..., 2] *= 1.05
    with pytest.raises(AssertionError):
        check_cone_kernel(bad, math.radians(40))
    lopsided = g.copy()
    lopsided[0, :, 0] += 0.01
    with pytest.raises(AssertionError):
        check_cone_kernel(lopsided, math.radians(40))


def test_cosine_kernel_integrates_to_one_less_the_tail():
    D, R = 6.0, 60
    k = cosine_kernel(D, R)
    # closed form of the cosine-weighted fraction outside radius R: D^2 / (R^2 + D^2); the square
    # keeps a little more than the disc, so the sum lies between the disc value and 1
    disc = 1 - D * D / (R * R + D * D)
    assert disc - 1e-3 < k.sum() < 1.0


def brute_force_ao_half_plane(a: float, D: float, n=2000) -> float:
    """Cosine-weighted visible fraction of the hemisphere under the half plane x < -a at height
    D, by midpoint integration over (theta, phi)."""
    th = (np.arange(n) + 0.5) * (math.pi / 2) / n
    ph = (np.arange(2 * n) + 0.5) * math.pi / n
    T, P = np.meshgrid(th, ph, indexing="ij")
    blocked = D * np.tan(T) * np.cos(P) < -a
    w = np.cos(T) * np.sin(T) * (math.pi / 2 / n) * (math.pi / n) / math.pi
    return float(np.sum(w * ~blocked))


def test_ambient_occlusion_at_a_flat_occluder_edge():
    size, D = 200, 6.0
    opacity = np.zeros((size, size))
    edge = 100
    opacity[:, :edge] = 1
    plan = OcclusionPlan((size, size), D, math.radians(40), ao_radius_factor=12)
    ao = plan.ambient_occlusion(opacity)
    for c in (80, 97, 99, 100, 101, 104, 110, 130):
        a = c - (edge - 0.5)
        ref = brute_force_ao_half_plane(a, D)
        # closed form as a second opinion: 1/2 + a / (2 sqrt(a^2 + D^2))
        assert ref == pytest.approx(0.5 + a / (2 * math.hypot(a, D)), abs=2e-3)
        assert ao[100, c] == pytest.approx(ref, abs=0.012), f"column {c}"
    assert ambient_occlusion(np.zeros((8, 8)), 3.0).min() == 1.0
