"""The min-cut against its own definition: exhaustive search on small graphs, and a feature
straddling the layer boundary."""

from __future__ import annotations

import itertools

import numpy as np

from fab.surface.graphcut import cut_layer, saliency, threshold_layer


def _energy(keep, hit, s, sal, weight):
    e = np.sum(np.where(keep, np.maximum(-s, 0), np.maximum(s, 0))[hit])
    for axis in (0, 1):
        a, b = [slice(None)] * 2, [slice(None)] * 2
        a[axis], b[axis] = slice(0, -1), slice(1, None)
        both = hit[tuple(a)] & hit[tuple(b)]
        differ = keep[tuple(a)] != keep[tuple(b)]
        e += weight * np.sum(((sal[tuple(a)] + sal[tuple(b)]) * (both & differ)))
    return e


def test_min_cut_is_the_global_minimum_on_small_grids():
    rng = np.random.default_rng(0)
    for trial in range(6):
        shape = (3, 4)
        hit = rng.random(shape) > 0.15
        s = rng.normal(0, 1, shape)
        sal = rng.random(shape)
        weight = [0.3, 1.0, 3.0][trial % 3]
        keep = cut_layer(hit, s, sal, weight)
        best = min(
            _energy(np.array(bits, bool).reshape(shape) & hit, hit, s, sal, weight)
            for bits in itertools.product([0, 1], repeat=hit.size))
        assert _energy(keep, hit, s, sal, weight) <= best + 1e-9
        assert not keep[~hit].any()


def test_without_edges_the_cut_is_the_threshold():
    rng = np.random.default_rng(1)
    hit = rng.random((20, 20)) > 0.2
    s = rng.normal(0, 1, (20, 20))
    np.testing.assert_array_equal(cut_layer(hit, s, np.zeros((20, 20)), 1.0), threshold_layer(hit, s))
    np.testing.assert_array_equal(cut_layer(hit, s, np.ones((20, 20)), 0.0), threshold_layer(hit, s))


def test_a_salient_feature_straddling_the_boundary_stays_whole():
    """A dark eye on a flat surface that crosses the layer boundary: the threshold splits the eye,
    the cut moves the boundary around it."""
    h, w = 100, 60
    s = np.tile(np.linspace(2.0, -2.0, w), (h, 1))  # boundary (s = 0) at the middle column
    colour = np.full((h, w, 3), 0.8, np.float32)
    yy, xx = np.mgrid[0:h, 0:w]
    eye = (yy - 50) ** 2 + (xx - 30) ** 2 <= 36
    colour[eye] = 0.05
    hit = np.ones((h, w), bool)
    sal = saliency(colour, hit)
    split = threshold_layer(hit, s)
    assert 0 < split[eye].sum() < eye.sum()
    keep = cut_layer(hit, s, sal, weight=8.0)
    assert keep[eye].all() or not keep[eye].any()
    # far from the eye the boundary is where the distances put it
    np.testing.assert_array_equal(keep[:10], split[:10])


def test_saliency_ignores_the_background():
    h, w = 30, 30
    mask = np.zeros((h, w), bool)
    mask[5:25, 5:25] = True
    flat = np.zeros((h, w, 3), np.float32)
    flat[mask] = 0.6
    sal = saliency(flat, mask)
    assert sal.max() < 1e-5  # a flat colour has no saliency, even at the silhouette
    assert not sal[~mask].any()
