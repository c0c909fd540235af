"""Keeping salient features on one layer: the min-cut of paper 3.1.3 (DESIGN 4.4).

One node per pixel that the line along the mean view direction hit, 4-connected. With ``s`` the
signed distance to the surface point in **layer spacings**, offset so that ``s = 0`` is the plane
half a spacing behind the layer (the boundary between this layer's slab and the next one's)::

    source capacity  (keep on this layer)      = s    where s >= 0
    sink capacity    (leave to a later layer)  = -s   where s < 0
    edge i - j                                 = weight * (S_i + S_j)

S is the saliency map: the magnitude of the layer's colour image convolved with a difference of
Gaussians (sigma 5 and 1 px by default). Without the edges the cut keeps exactly the pixels whose
surface point lies in front of the boundary (nearest-layer assignment); the edges move the
boundary off salient features, at a cost in depth error. Solved with Boykov-Kolmogorov
(PyMaxflow).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

__all__ = ["saliency", "cut_layer", "threshold_layer"]


def saliency(srgb: np.ndarray, mask: np.ndarray, sigmas: tuple[float, float] = (5.0, 1.0)) -> np.ndarray:
    """Difference-of-Gaussians saliency of a partially defined colour image.

    Parameters
    ----------
    srgb : (H, W, 3) float
        Colour (sRGB-encoded, [0, 1]) where ``mask`` is set; anything elsewhere.
    mask : (H, W) bool
        Pixels that have a colour. Blurs are normalised by the blurred mask, so the background
        does not make the silhouette look salient.
    sigmas : (wide, narrow)
        Gaussian standard deviations in pixels.

    Returns
    -------
    (H, W) float32
        Euclidean norm over channels of (narrow blur - wide blur); 0 outside ``mask``.
    """
    out = np.zeros(mask.shape, np.float32)
    if not mask.any():
        return out
    # work on the bounding box of the mask plus the wide Gaussian's reach
    pad = int(np.ceil(4 * max(sigmas)))
    rows, cols = np.nonzero(mask)
    r0, r1 = max(rows.min() - pad, 0), min(rows.max() + pad + 1, mask.shape[0])
    c0, c1 = max(cols.min() - pad, 0), min(cols.max() + pad + 1, mask.shape[1])
    m = mask[r0:r1, c0:c1].astype(np.float32)
    c = np.asarray(srgb, np.float32)[r0:r1, c0:c1] * m[..., None]
    blurs = []
    for sigma in sigmas:
        wsum = ndimage.gaussian_filter(m, sigma, mode="constant", truncate=3.0)
        blur = ndimage.gaussian_filter(c, (sigma, sigma, 0), mode="constant", truncate=3.0)
        blurs.append(blur / np.maximum(wsum, 1e-6)[..., None])
    dog = blurs[1] - blurs[0]
    out[r0:r1, c0:c1] = np.sqrt(np.einsum("ijk,ijk->ij", dog, dog)) * m
    return out


def threshold_layer(hit: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The cut without smoothness: keep hit pixels with ``s >= 0``."""
    return hit & (np.nan_to_num(s, nan=-1.0) >= 0)


def cut_layer(hit: np.ndarray, s: np.ndarray, sal: np.ndarray, weight: float) -> np.ndarray:
    """Min-cut layer assignment.

    Parameters
    ----------
    hit : (H, W) bool
        Pixels whose line met the surface.
    s : (H, W) float
        Signed distance in spacings (see module docstring); ignored where not ``hit``.
    sal : (H, W) float
        Saliency S.
    weight : float
        Weight of the edge term against the distance term (0: plain threshold).

    Returns
    -------
    (H, W) bool
        True: keep on this layer (source side).
    """
    if weight <= 0 or not hit.any():
        return threshold_layer(hit, s)
    import maxflow

    rows, cols = np.nonzero(hit)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    h = hit[r0:r1, c0:c1]
    sv = np.where(h, np.nan_to_num(s[r0:r1, c0:c1], nan=0.0), 0.0)
    sl = np.where(h, sal[r0:r1, c0:c1], 0.0).astype(np.float64)
    graph = maxflow.Graph[float]()
    nodes = graph.add_grid_nodes(h.shape)
    right = np.zeros_like(sl)
    right[:, :-1] = weight * (sl[:, :-1] + sl[:, 1:]) * (h[:, :-1] & h[:, 1:])
    down = np.zeros_like(sl)
    down[:-1, :] = weight * (sl[:-1, :] + sl[1:, :]) * (h[:-1, :] & h[1:, :])
    graph.add_grid_edges(nodes, weights=right, structure=np.array([[0, 0, 0], [0, 0, 1], [0, 0, 0]]), symmetric=True)
    graph.add_grid_edges(nodes, weights=down, structure=np.array([[0, 0, 0], [0, 0, 0], [0, 1, 0]]), symmetric=True)
    graph.add_grid_tedges(nodes, np.maximum(sv, 0.0), np.maximum(-sv, 0.0))
    graph.maxflow()
    sink = graph.get_grid_segments(nodes)
    keep = np.zeros_like(hit)
    keep[r0:r1, c0:c1] = h & ~sink
    # a hit pixel with s == 0 exactly and no edges is free either way: keep it (threshold rule)
    return keep
