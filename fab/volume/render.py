"""Backlit views of a volume stack and direct volume renderings of its source (paper Figure 16).

Both render what a viewer sees through a stack lit from behind by white light: linear
transmittance per channel. Views are given inside the medium (``theta`` from the principal
direction +z, ``phi`` from +x towards +y, as in :func:`fab.evaluate.view_direction`); the ray of
output pixel (r, c) passes through that pixel's centre on the front layer plane (z = z_0).

* :func:`backlit_view`: the product of the layers' transmittances along each ray. A layer's ink
  is a thin film, so a ray crossing it at ``theta`` sees ``T ** (1 / cos theta)``; layers are
  sampled at their nearest pixel (printed pixels are squares).
* :func:`direct_volume_render`: the reference, independent of the layers. It marches each ray
  through the *source* volume (trilinear interpolation of the raw values, then the transfer
  function) and integrates the optical density along the source path length, so it knows
  nothing of the forward projection, the layer tents or the 8-bit images.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy import ndimage

from fab.evaluate import layer_offsets, overlap_slices
from fab.volume.encoding import rgba_to_transmittance

__all__ = ["backlit_view", "direct_volume_render", "object_mask"]


def backlit_view(layers: Sequence[np.ndarray], z_mm, pitch_mm: float, theta_deg: float,
                 phi_deg: float) -> np.ndarray:
    """Transmittance of the backlit stack along the view (theta, phi).

    Parameters
    ----------
    layers : sequence of (H, W, 4) uint8, or (H, W, 3) float transmittance
        Front to back. uint8 images are decoded with
        :func:`fab.volume.encoding.rgba_to_transmittance` one at a time, so a print-size stack
        never has to be held as floats.
    z_mm : (L,) float
        Layer planes, mm.
    pitch_mm : float
    theta_deg, phi_deg : float
        View inside the medium, degrees.

    Returns
    -------
    (H, W, 3) float32
        Linear transmittance; rays leaving the tile's sides see clear medium.
    """
    if not 0.0 <= theta_deg < 90.0:
        raise ValueError(f"theta {theta_deg} deg: expected 0 <= theta < 90")
    if len(layers) != len(z_mm):
        raise ValueError(f"{len(layers)} layers but {len(z_mm)} depths")
    exponent = 1.0 / math.cos(math.radians(theta_deg))
    h, w = layers[0].shape[:2]
    out = np.ones((h, w, 3), np.float32)
    for layer, (dr, dc) in zip(layers, layer_offsets(z_mm, pitch_mm, theta_deg, phi_deg)):
        rows, cols = overlap_slices(h, int(dr)), overlap_slices(w, int(dc))
        if rows is None or cols is None:
            continue
        part = layer[rows[1], cols[1]]
        t = rgba_to_transmittance(part) if part.shape[-1] == 4 else np.asarray(part, np.float32)
        if exponent != 1.0:
            t = np.power(t, np.float32(exponent))
        out[rows[0], cols[0]] *= t
    return out


def direct_volume_render(values: np.ndarray, stack_to_index: np.ndarray,
                         stack_to_source_mm: np.ndarray,
                         absorbance: Callable[[np.ndarray], np.ndarray], background: float,
                         shape: tuple[int, int], pitch_mm: float, z_range_mm: tuple[float, float],
                         theta_deg: float, phi_deg: float, *, step_mm: float,
                         supersample: int = 1, rows_per_chunk: int = 16) -> np.ndarray:
    """Absorption-only ray casting of the source volume along the view (theta, phi).

    Parameters
    ----------
    values : (N0, N1, N2) float32
        The source volume in its own axis order and units.
    stack_to_index : (4, 4) float
        Stack mm -> fractional source array index (voxel centres at integers).
    stack_to_source_mm : (3, 3) float
        Maps a step along the ray in stack mm to the source path it stands for (its norm is the
        path length the optical density is integrated over): the linear part of stack ->
        world mm for the source's own geometry, or ``I / scale_z`` to render the placed volume
        as a solid object whose straight-on line integrals are the source's.
    absorbance : callable
        ``(...,) values -> (..., 3)`` optical density per mm of source path (the transfer
        function applied after interpolation).
    background : float
        Value outside the volume.
    shape : (h, w)
        Output size.
    pitch_mm : float
        Output pixel pitch, mm (the output covers ``w * pitch`` x ``h * pitch`` from the stack's
        origin).
    z_range_mm : (z_front, z_back)
        Stack depths between which the volume lies; the ray is sampled at the midpoints of equal
        steps of at most ``step_mm`` along z.
    theta_deg, phi_deg : float
        View inside the medium, degrees.
    step_mm : float
        Largest step along z, stack mm.
    supersample : int
        Rays per output pixel along each axis (their transmittances are averaged).
    rows_per_chunk : int
        Output rows cast together (bounds memory).

    Returns
    -------
    (h, w, 3) float32
        Linear transmittance ``10 ** -OD``.
    """
    h, w = int(shape[0]), int(shape[1])
    z0, z1 = float(z_range_mm[0]), float(z_range_mm[1])
    n_steps = max(1, int(math.ceil((z1 - z0) / float(step_mm) - 1e-9)))
    dz = (z1 - z0) / n_steps
    th, ph = math.radians(theta_deg), math.radians(phi_deg)
    slope = np.array([math.tan(th) * math.cos(ph), math.tan(th) * math.sin(ph), 1.0])
    step_source = float(np.linalg.norm(np.asarray(stack_to_source_mm, np.float64) @ (slope * dz)))
    m = np.asarray(stack_to_index, np.float64)
    k = max(1, int(supersample))
    sub_pitch = float(pitch_mm) / k
    # Sample (row, col, step) of the supersampled grid sits at stack
    #   x = (col + 0.5) * sub_pitch + slope_x * z,  y = (row + 0.5) * sub_pitch + slope_y * z,
    #   z = z0 + (step + 0.5) * dz,
    # an affine map of (row, col, step); composed with stack -> index it drives one
    # ndimage.affine_transform per chunk of rows (trilinear, no coordinate arrays).
    to_stack = np.array([[0.0, sub_pitch, slope[0] * dz],
                         [sub_pitch, 0.0, slope[1] * dz],
                         [0.0, 0.0, dz]])
    first = np.array([0.5 * sub_pitch, 0.5 * sub_pitch, 0.0]) + slope * (z0 + 0.5 * dz)
    matrix = m[:3, :3] @ to_stack
    values = np.asarray(values, np.float32)
    out = np.empty((h, w, 3), np.float32)
    for r0 in range(0, h, rows_per_chunk):
        r1 = min(h, r0 + rows_per_chunk)
        offset = m[:3, :3] @ (first + to_stack[:, 0] * (r0 * k)) + m[:3, 3]
        sampled = ndimage.affine_transform(values, matrix, offset=offset,
                                           output_shape=((r1 - r0) * k, w * k, n_steps),
                                           order=1, mode="grid-constant",
                                           cval=float(background), prefilter=False)
        od = absorbance(sampled).sum(axis=-2) * step_source               # (R k, C k, 3)
        t = np.power(10.0, -od.astype(np.float64))
        out[r0:r1] = t.reshape(r1 - r0, k, w, k, 3).mean(axis=(1, 3)).astype(np.float32)
    return out


def object_mask(*transmittances: np.ndarray, threshold: float = 0.98) -> np.ndarray:
    """(h, w) bool: pixels where any of the images absorbs (some channel below ``threshold``)."""
    mask = np.zeros(transmittances[0].shape[:2], bool)
    for t in transmittances:
        mask |= np.asarray(t).min(axis=-1) < threshold
    return mask
