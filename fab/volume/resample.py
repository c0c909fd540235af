"""Forward projection of a volume onto L layers (paper section 3.2, Figure 12; DESIGN section 6).

The volume is an axis-aligned grid of voxels in stack coordinates (millimetres, x along image
columns, y along rows, z into the stack; see :mod:`fab.stack`). Each voxel carries an absorbance
coefficient ``mu`` per channel (decadic optical density per millimetre of *source* path) and
is spread onto the pixels and layers it overlaps with an anisotropic linear filter:

* **in the layer plane**, the voxel's own linear reconstruction: a tent of half-width one voxel
  spacing, integrated over each pixel's square (so pixels smaller than a voxel get the linearly
  interpolated field, pixels larger than a voxel its box average, and nothing aliases);
* **along z**, the voxel's slab (its thickness) weighted by the layer tent of half-width one
  layer spacing, centred on each layer plane. The end layers' tents are clamped to 1 beyond the
  first and last planes, so the weights of every voxel sum to 1 over the layers.

Layer k's optical density at pixel (r, c) is therefore

    A_k(r, c) = sum_v mu_v * dz_v * Wz[k, z_v] * Wy[r, y_v] * Wx[c, x_v]

with ``dz_v`` the voxel's source thickness in mm. Every weight family is a partition of unity,
so the total absorbance is conserved: every straight ray through the backlit stack sees the
volume's own line integral, and the stack's sum over pixels and layers equals the volume's.

The filter is separable, so the scatter of all voxels factors into three sparse matrices built
voxel by voxel (each voxel's column holds the pixels or layers its footprint overlaps): no
Python loop per voxel, and the cost is a few sparse products per layer.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
from scipy import sparse

__all__ = ["tent_cdf", "tent_box_integral", "pixel_weights", "layer_weights", "forward_project",
           "iter_projected_layers"]


def tent_cdf(u: np.ndarray) -> np.ndarray:
    """Integral from -inf to ``u`` of the unit tent ``max(0, 1 - |t|)`` (total mass 1).

    Parameters
    ----------
    u : array of float
        Position in units of the tent's half-width.

    Returns
    -------
    array of float64, same shape, in [0, 1]
    """
    u = np.clip(np.asarray(u, dtype=np.float64), -1.0, 1.0)
    return np.where(u <= 0.0, 0.5 * (1.0 + u) ** 2, 1.0 - 0.5 * (1.0 - u) ** 2)


def tent_box_integral(centre: np.ndarray, half_width: float, lo: np.ndarray,
                      hi: np.ndarray) -> np.ndarray:
    """``integral_lo^hi max(0, 1 - |x - centre| / half_width) dx`` (broadcasting), in mm."""
    h = float(half_width)
    return h * (tent_cdf((np.asarray(hi) - centre) / h) - tent_cdf((np.asarray(lo) - centre) / h))


def pixel_weights(centres_mm: np.ndarray, spacing_mm: float, n_pixels: int,
                  pitch_mm: float) -> sparse.csr_matrix:
    """In-plane weights along one axis: (n_pixels, n_voxels) sparse, ``W[p, i]``.

    ``W[p, i]`` is the mean over pixel p's interval ``[p * pitch, (p + 1) * pitch)`` of voxel i's
    tent (half-width ``spacing_mm``, peak 1): the voxel's contribution to the pixel's average of
    the linearly reconstructed field. Each column sums to ``spacing / pitch`` (the voxel's width
    in pixels) when the tent lies inside the image; mass falling outside the image is dropped.

    Parameters
    ----------
    centres_mm : (n_voxels,) float
        Voxel centres along the axis, stack mm.
    spacing_mm : float
        Voxel spacing along the axis in stack mm (the tent's half-width).
    n_pixels : int
        Image size along the axis.
    pitch_mm : float
        Pixel pitch, mm.
    """
    centres = np.asarray(centres_mm, dtype=np.float64)
    h, p = float(spacing_mm), float(pitch_mm)
    first = np.floor((centres - h) / p).astype(np.int64)
    last = np.floor((centres + h) / p).astype(np.int64)
    span = int((last - first).max()) + 1 if centres.size else 0
    offsets = np.arange(span)
    pix = first[:, None] + offsets[None, :]                      # (n_voxels, span)
    weight = tent_box_integral(centres[:, None], h, pix * p, (pix + 1) * p) / p
    keep = (pix >= 0) & (pix < n_pixels) & (pix <= last[:, None]) & (weight > 0.0)
    cols = np.broadcast_to(np.arange(centres.size)[:, None], pix.shape)
    return sparse.csr_matrix((weight[keep].astype(np.float32), (pix[keep], cols[keep])),
                             shape=(int(n_pixels), centres.size))


def layer_weights(slab_lo_mm: np.ndarray, slab_hi_mm: np.ndarray,
                  z_layers_mm: np.ndarray) -> np.ndarray:
    """Along-z weights: (L, n_slices), the mean of each layer's tent over each voxel slab.

    Layer k's tent has half-width equal to the layer spacing and peak 1 at ``z_k``; the first
    layer's tent is 1 in front of ``z_0`` and the last layer's 1 behind ``z_{L-1}``, so the tents
    sum to 1 everywhere and every column of the result sums to 1.

    Parameters
    ----------
    slab_lo_mm, slab_hi_mm : (n_slices,) float
        Front and back faces of each voxel slab, stack mm (``hi > lo``).
    z_layers_mm : (L,) float
        Layer planes, increasing and evenly spaced, stack mm.
    """
    lo = np.asarray(slab_lo_mm, dtype=np.float64)
    hi = np.asarray(slab_hi_mm, dtype=np.float64)
    z = np.asarray(z_layers_mm, dtype=np.float64)
    if z.size == 1:
        return np.ones((1, lo.size))
    s = float(np.mean(np.diff(z)))

    def antiderivative(k: int, x: np.ndarray) -> np.ndarray:
        """An antiderivative of layer k's (clamped) tent, continuous in x."""
        inside = s * tent_cdf((x - z[k]) / s)
        if k == 0:      # 1 in front of z_0: the tent's left half replaced by a constant
            return np.where(x < z[0], x - z[0], inside - 0.5 * s)
        if k == z.size - 1:
            return np.where(x > z[-1], 0.5 * s + (x - z[-1]), inside)
        return inside

    width = hi - lo
    return np.stack([(antiderivative(k, hi) - antiderivative(k, lo)) / width
                     for k in range(z.size)])


def iter_projected_layers(mu: np.ndarray, slab_thickness_src_mm: float, wz: np.ndarray,
                          wy: sparse.spmatrix, wx: sparse.spmatrix
                          ) -> Iterator[np.ndarray]:
    """Yield each layer's optical density, front to back: (H, W, C) float32.

    Each layer is a view whose channel planes are contiguous (``layer[..., c]``), which is how
    the encoder reads it; copy it (``np.ascontiguousarray``) for a pixel-interleaved array.

    Parameters
    ----------
    mu : (nz, ny, nx, C) float32
        Absorbance coefficient per voxel and channel, OD per mm of source path; axes in stack
        order (z into the stack, y rows, x columns).
    slab_thickness_src_mm : float
        Source path length through one voxel along z, mm (the voxel spacing along that axis).
    wz : (L, nz) float
        From :func:`layer_weights`.
    wy : (H, ny) sparse, wx : (W, nx) sparse
        From :func:`pixel_weights`.
    """
    mu = np.asarray(mu, dtype=np.float32)
    nz, ny, nx, channels = mu.shape
    # z first: it shrinks the data most (nz slices -> L layers) and is a small dense product.
    per_layer = (np.asarray(wz, np.float32) * np.float32(slab_thickness_src_mm)) @ mu.reshape(nz, -1)
    wy, wx = wy.tocsr(), wx.tocsr()
    height, width = wy.shape[0], wx.shape[0]
    for k in range(per_layer.shape[0]):
        plane = per_layer[k].reshape(ny, nx * channels)
        rows = np.asarray(wy @ plane, dtype=np.float32)                  # (H, nx * C)
        # channels first, then columns as the product's rows: (C H, nx); the sparse product is
        # fastest with the dense operand in Fortran order (its transpose here)
        planar = np.ascontiguousarray(rows.reshape(height, nx, channels).transpose(2, 0, 1))
        cols = wx @ planar.reshape(channels * height, nx).T               # (W, C H)
        image = np.asarray(cols, dtype=np.float32).T.reshape(channels, height, width)
        yield np.moveaxis(image, 0, -1)           # (H, W, C) view of contiguous channel planes


def forward_project(mu: np.ndarray, slab_thickness_src_mm: float, wz: np.ndarray,
                    wy: sparse.spmatrix, wx: sparse.spmatrix,
                    progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """All layers at once: (L, H, W, C) float32 optical density (see
    :func:`iter_projected_layers`; prefer that for print-size stacks, which it keeps one layer
    in memory at a time)."""
    layers = []
    total = np.asarray(wz).shape[0]
    for k, layer in enumerate(iter_projected_layers(mu, slab_thickness_src_mm, wz, wy, wx)):
        layers.append(layer)
        if progress is not None:
            progress(k + 1, total)
    return np.stack(layers)
