"""Convolution kernels for occlusion by a flat occluder one layer spacing in front (DESIGN 4.2, 4.5).

A pixel sees the occluder plane at distance D (in pixels). A direction at polar angle theta and
azimuth phi crosses that plane at the offset ``(x, y) = D tan(theta) (cos phi, sin phi)``; the solid
angle of a plane element ``dx dy`` there is ``D dx dy / (r^2 + D^2)^(3/2)``. Hence

* the **cone kernel** (vector, for the mean view direction)::

      G(x, y) = D (x, y, D) / (r^2 + D^2)^2          for r <= D tan(theta_max), else 0

  whose z component sums to ``pi sin^2(theta_max)`` (the projected solid angle of the cone);
* the **cosine kernel** (scalar, for ambient occlusion under a constant environment)::

      K(x, y) = D^2 / (pi (r^2 + D^2)^2)            over the whole plane, integrating to 1.

Both are tabulated on the pixel grid as the *integral over each pixel cell* (supersampled), so a
discrete correlation with an occluder image equals the exact integral over the occluder drawn as
pixel squares. This matters at small D, where point sampling the peak at r = 0 is badly wrong.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["cone_kernel", "cosine_kernel", "cone_kernel_radius", "check_cone_kernel"]

_SUPERSAMPLE = 8


def cone_kernel_radius(distance_px: float, theta_max_rad: float) -> int:
    """Half-width in pixels of the cone kernel's support: ``ceil(D tan(theta_max)) + 1``."""
    return int(math.ceil(distance_px * math.tan(theta_max_rad))) + 1


def _cell_offsets(radius: int, supersample: int) -> tuple[np.ndarray, np.ndarray]:
    """Sub-sample positions for every cell of a (2R+1)^2 grid: arrays of shape (n, n, s*s)."""
    sub = (np.arange(supersample) + 0.5) / supersample - 0.5
    cells = np.arange(-radius, radius + 1, dtype=np.float64)
    x = cells[None, :, None, None] + sub[None, None, None, :]
    y = cells[:, None, None, None] + sub[None, None, :, None]
    n = 2 * radius + 1
    x = np.broadcast_to(x, (n, n, supersample, supersample)).reshape(n, n, -1)
    y = np.broadcast_to(y, (n, n, supersample, supersample)).reshape(n, n, -1)
    return x, y


def cone_kernel(distance_px: float, theta_max_rad: float,
                supersample: int | None = None) -> np.ndarray:
    """The vector cone kernel G integrated over each pixel cell.

    Parameters
    ----------
    distance_px : float
        Distance D from the layer to the occluder plane, in pixels (> 0).
    theta_max_rad : float
        Half angle of the viewing cone, radians, in (0, pi/2).
    supersample : int, optional
        Sub-samples per cell side; default ``max(8, ceil(64 / D))`` so that the cells the disc's
        rim cuts are resolved even when D is a pixel or two.

    Returns
    -------
    (2R+1, 2R+1, 3) float64
        ``G[R + dy, R + dx]`` for pixel offsets (dx along columns, dy along rows); components
        (x, y, z) with z towards the viewer. Units: steradian-weighted direction per cell.
    """
    if not distance_px > 0:
        raise ValueError(f"distance_px must be > 0, got {distance_px}")
    if not 0 < theta_max_rad < math.pi / 2:
        raise ValueError(f"theta_max_rad must be in (0, pi/2), got {theta_max_rad}")
    if supersample is None:
        supersample = max(_SUPERSAMPLE, int(math.ceil(64.0 / distance_px)))
    radius = cone_kernel_radius(distance_px, theta_max_rad)
    x, y = _cell_offsets(radius, supersample)
    d = float(distance_px)
    r2 = x * x + y * y
    inside = r2 <= (d * math.tan(theta_max_rad)) ** 2
    w = np.where(inside, d / (r2 + d * d) ** 2, 0.0) / (supersample * supersample)
    return np.stack([(w * x).sum(-1), (w * y).sum(-1), (w * d).sum(-1)], axis=-1)


def cosine_kernel(distance_px: float, radius_px: int, supersample: int = _SUPERSAMPLE,
                  exact_radius_px: int | None = None) -> np.ndarray:
    """The scalar cosine-weighted kernel K, truncated to a square of half-width ``radius_px``.

    Cells within ``exact_radius_px`` of the centre (default 4 D) are integrated by supersampling;
    farther cells, where K is smooth, are point-sampled. The part of K beyond the square (about
    ``D^2 / (R^2 + D^2)`` of the total) is not represented: callers treat it as unoccluded.

    Returns
    -------
    (2R+1, 2R+1) float64
        Fraction of the cosine-weighted hemisphere per cell (sums to just under 1).
    """
    if not distance_px > 0:
        raise ValueError(f"distance_px must be > 0, got {distance_px}")
    d = float(distance_px)
    cells = np.arange(-radius_px, radius_px + 1, dtype=np.float64)
    r2 = cells[None, :] ** 2 + cells[:, None] ** 2
    kernel = d * d / (math.pi * (r2 + d * d) ** 2)
    exact = int(min(radius_px, exact_radius_px if exact_radius_px is not None else math.ceil(4 * d) + 1))
    x, y = _cell_offsets(exact, supersample)
    core = (d * d / (math.pi * (x * x + y * y + d * d) ** 2)).mean(-1)
    c = radius_px
    kernel[c - exact:c + exact + 1, c - exact:c + exact + 1] = core
    return kernel


def check_cone_kernel(kernel: np.ndarray, theta_max_rad: float, rtol: float = 5e-3) -> None:
    """Self-checks of a tabulated cone kernel; raises AssertionError on failure.

    * the z components sum to ``pi sin^2(theta_max)``;
    * the x and y components cancel (the kernel is odd in x and y);
    * the kernel is symmetric under swapping x and y.
    """
    expected = math.pi * math.sin(theta_max_rad) ** 2
    total = float(kernel[..., 2].sum())
    if abs(total - expected) > rtol * expected:
        raise AssertionError(f"cone kernel: sum of G_z is {total:.6f}, expected pi sin^2 = {expected:.6f}")
    scale = np.abs(kernel[..., 2]).sum()
    for axis, name in ((0, "x"), (1, "y")):
        if abs(float(kernel[..., axis].sum())) > 1e-9 * scale:
            raise AssertionError(f"cone kernel: {name} components do not cancel")
    if not np.allclose(kernel[..., 0], kernel[..., 1].T, atol=1e-12 * scale):
        raise AssertionError("cone kernel: not symmetric under x <-> y")
