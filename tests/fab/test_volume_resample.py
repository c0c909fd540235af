"""Forward projection of voxels onto layers against an independent per-pixel gather.

The reference integrates the filter over the volume pixel by pixel: the in-plane field is
scipy's trilinear interpolant of the zero-padded slices (exact by 2-point Gauss quadrature on
each piece between voxel centres), the layer tents are written out from their definition and
integrated over each slab by the same quadrature. It shares no code with
:mod:`fab.volume.resample`.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from fab.volume.resample import forward_project, layer_weights, pixel_weights, tent_cdf

GAUSS = (0.5 - 0.5 / np.sqrt(3.0), 0.5 + 0.5 / np.sqrt(3.0))   # 2-point Gauss on [0, 1]


def _gauss_points(lo: float, hi: float, breaks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points and weights integrating a piecewise-linear function on [lo, hi] exactly."""
    cuts = np.unique(np.concatenate([[lo, hi], breaks[(breaks > lo) & (breaks < hi)]]))
    pts, wts = [], []
    for a, b in zip(cuts[:-1], cuts[1:]):
        for g in GAUSS:
            pts.append(a + g * (b - a))
            wts.append(0.5 * (b - a))
    return np.array(pts), np.array(wts)


def _tent(z: np.ndarray, k: int, z_layers: np.ndarray) -> np.ndarray:
    """Layer k's tent (peak 1, half-width one spacing), clamped to 1 beyond the end planes."""
    if len(z_layers) == 1:
        return np.ones_like(z)
    s = z_layers[1] - z_layers[0]
    t = np.maximum(0.0, 1.0 - np.abs(z - z_layers[k]) / s)
    if k == 0:
        t = np.where(z <= z_layers[0], 1.0, t)
    if k == len(z_layers) - 1:
        t = np.where(z >= z_layers[-1], 1.0, t)
    return t


def gather_reference(mu, origin, size, dz_src, z_layers, shape, pitch):
    """(L, H, W, C): per pixel and layer, the filter integrated over the volume (mean over the
    pixel of the source-path optical density weighted by the layer tent)."""
    nz, ny, nx, channels = mu.shape
    xc = origin[0] + (np.arange(nx) + 0.5) * size[0]
    yc = origin[1] + (np.arange(ny) + 0.5) * size[1]
    # zero-padded grid: the linear interpolant then falls to 0 one voxel beyond the outer centres
    xg = np.concatenate([[xc[0] - size[0]], xc, [xc[-1] + size[0]]])
    yg = np.concatenate([[yc[0] - size[1]], yc, [yc[-1] + size[1]]])
    padded = np.zeros((nz, ny + 2, nx + 2, channels))
    padded[:, 1:-1, 1:-1] = mu
    interpolants = [RegularGridInterpolator((yg, xg), padded[j], bounds_error=False, fill_value=0.0)
                    for j in range(nz)]
    # z: integral of each layer's tent over each slab, times the source length per stack mm
    s = z_layers[1] - z_layers[0] if len(z_layers) > 1 else 1.0
    breaks_z = np.concatenate([z_layers - s, z_layers, z_layers + s])
    slab_weight = np.zeros((len(z_layers), nz))
    for j in range(nz):
        lo = origin[2] + j * size[2]
        zp, zw = _gauss_points(lo, lo + size[2], breaks_z)
        for k in range(len(z_layers)):
            slab_weight[k, j] = np.sum(zw * _tent(zp, k, z_layers)) * dz_src / size[2]
    h, w = shape
    out = np.zeros((len(z_layers), h, w, channels))
    for r in range(h):
        yp, yw = _gauss_points(r * pitch, (r + 1) * pitch, yg)
        for c in range(w):
            xp, xw = _gauss_points(c * pitch, (c + 1) * pitch, xg)
            gy, gx = np.meshgrid(yp, xp, indexing="ij")
            weight = (yw[:, None] * xw[None, :]).ravel() / pitch ** 2
            points = np.stack([gy.ravel(), gx.ravel()], axis=1)
            mean = np.stack([weight @ interpolants[j](points) for j in range(nz)])   # (nz, C)
            out[:, r, c] = slab_weight @ mean
    return out


def _project(mu, origin, size, dz_src, z_layers, shape, pitch):
    nz, ny, nx, _ = mu.shape
    xc = origin[0] + (np.arange(nx) + 0.5) * size[0]
    yc = origin[1] + (np.arange(ny) + 0.5) * size[1]
    lo = origin[2] + np.arange(nz) * size[2]
    wx = pixel_weights(xc, size[0], shape[1], pitch)
    wy = pixel_weights(yc, size[1], shape[0], pitch)
    wz = layer_weights(lo, lo + size[2], z_layers)
    return forward_project(mu.astype(np.float32), dz_src, wz, wy, wx)


CASES = {
    # voxels larger than pixels (the print case), volume reaching past both end planes
    "upsample": dict(nvox=(7, 6, 5), size=(0.73, 0.61, 0.9), origin=(0.37, 0.52, -1.1),
                     dz_src=1.7, layers=4, spacing=1.5, shape=(14, 16), pitch=0.29),
    # voxels smaller than pixels, anisotropic, thin slabs inside the stack
    "downsample": dict(nvox=(9, 11, 13), size=(0.23, 0.31, 0.41), origin=(0.41, 0.27, 0.33),
                       dz_src=0.5, layers=3, spacing=1.2, shape=(7, 8), pitch=0.57),
    # slabs thicker than the layer spacing, a single channel
    "thick-slabs": dict(nvox=(3, 5, 4), size=(0.8, 0.7, 2.9), origin=(0.6, 0.45, -0.4),
                        dz_src=5.0, layers=5, spacing=1.1, shape=(12, 11), pitch=0.33,
                        channels=1),
    "one-layer": dict(nvox=(4, 5, 6), size=(0.5, 0.6, 0.7), origin=(0.5, 0.4, -1.0),
                      dz_src=1.0, layers=1, spacing=3.0, shape=(10, 9), pitch=0.4),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_forward_projection_matches_the_gather_reference(name):
    case = CASES[name]
    rng = np.random.default_rng(sum(map(ord, name)))
    nx, ny, nz = case["nvox"]
    mu = rng.uniform(0.0, 1.0, (nz, ny, nx, case.get("channels", 3)))
    z_layers = np.arange(case["layers"]) * case["spacing"]
    args = (mu, np.array(case["origin"]), np.array(case["size"]), case["dz_src"], z_layers,
            case["shape"], case["pitch"])
    got = _project(*args)
    want = gather_reference(*args)
    assert got.shape == want.shape
    scale = np.abs(want).max()
    assert scale > 0
    assert np.abs(got - want).max() <= 1e-3 * scale
    significant = want > 0.05 * scale
    assert np.all(np.abs(got - want)[significant] <= 1e-3 * want[significant])


@pytest.mark.parametrize("name", sorted(CASES))
def test_total_absorbance_is_conserved(name):
    case = CASES[name]
    rng = np.random.default_rng(7)
    nx, ny, nz = case["nvox"]
    mu = rng.uniform(0.0, 2.0, (nz, ny, nx, 3))
    z_layers = np.arange(case["layers"]) * case["spacing"]
    size, pitch, origin = np.array(case["size"]), case["pitch"], np.array(case["origin"])
    # an image large enough to hold every voxel's tent (one voxel beyond its outer centres)
    reach = origin[:2] + (np.array([nx, ny]) + 1) * size[:2]
    shape = (int(np.ceil(reach[1] / pitch)) + 1, int(np.ceil(reach[0] / pitch)) + 1)
    got = _project(mu, origin, size, case["dz_src"], z_layers, shape, pitch)
    # each voxel: OD mu * dz_src over its in-plane area size_x * size_y
    volume_total = mu.sum(axis=(0, 1, 2)) * case["dz_src"] * size[0] * size[1]
    stack_total = got.sum(axis=(0, 1, 2)).astype(np.float64) * pitch ** 2
    np.testing.assert_allclose(stack_total, volume_total, rtol=1e-5)


def test_straight_ray_through_a_uniform_block_sees_its_thickness_split_evenly():
    """Analytic case: a uniform block filling the L layer slabs exactly. Away from its edges each
    layer holds 1/L of the column's optical density mu * (number of slices) * dz_src."""
    layers, spacing, nz = 4, 3.0, 12
    size = np.array([0.5, 0.5, layers * spacing / nz])
    origin = np.array([1.0, 1.0, -spacing / 2])
    mu = np.full((nz, 10, 10, 3), 0.25)
    got = _project(mu, origin, size, 0.8, np.arange(layers) * spacing, (14, 14), 0.5)
    column = 0.25 * nz * 0.8
    np.testing.assert_allclose(got[:, 5:9, 5:9], column / layers, rtol=1e-6)
    np.testing.assert_allclose(got.sum(axis=0)[5:9, 5:9], column, rtol=1e-6)
    assert np.all(got[:, :1] == 0) and np.all(got[:, :, :1] == 0)   # outside the block: clear


def test_tent_cdf_is_the_integral_of_the_tent():
    u = np.linspace(-1.5, 1.5, 301)
    fine = np.linspace(-1.0, 1.0, 200001)
    tent = np.maximum(0.0, 1.0 - np.abs(fine))
    cumulative = np.concatenate([[0.0], np.cumsum((tent[1:] + tent[:-1]) / 2 * np.diff(fine))])
    np.testing.assert_allclose(tent_cdf(u), np.interp(u, fine, cumulative, left=0.0, right=1.0),
                               atol=1e-8)


def test_layer_weights_sum_to_one_for_every_slab():
    lo = np.linspace(-4.0, 12.0, 37)
    w = layer_weights(lo, lo + 0.43, np.arange(4) * 3.0)
    np.testing.assert_allclose(w.sum(axis=0), 1.0, atol=1e-12)
    assert np.all(w >= -1e-15)
