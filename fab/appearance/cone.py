"""Directions of the room light inside the medium: the critical cone, cosine-weighted.

A diffuse room in front of the stack sends light over the whole hemisphere in air; refraction at a
tile's front face maps that hemisphere onto the critical cone ``theta <= asin(1 / n)`` inside the
tile, and cosine weighting in air is cosine weighting inside the cone (DESIGN 4.8). A set of
directions whose projections onto the tile plane are spread evenly over the disc of radius
``sin(theta_c)`` is therefore an equal-weight, cosine-weighted sample of the light (Malley's
method): each direction carries weight ``1 / N``.

Directions are returned as the lateral offset per millimetre of depth, ``o = tan(theta) (cos phi,
sin phi)``, of light travelling into the stack: light that reaches the point ``x`` of layer k
along ``o`` crossed layer j (in front of it) at ``x - (z_k - z_j) o``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["critical_angle_rad", "sunflower_offsets", "jittered_offsets"]

_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


def critical_angle_rad(refractive_index: float) -> float:
    """``asin(1 / n)``: the half angle of the cone the room light fills inside the medium."""
    n = float(refractive_index)
    if not n > 1.0:
        raise ValueError(f"refractive index must be > 1, got {refractive_index}")
    return math.asin(1.0 / n)


def _offsets(radius: np.ndarray, phi: np.ndarray, cone_rad: float) -> np.ndarray:
    sin_t = radius * math.sin(cone_rad)
    tan_t = sin_t / np.sqrt(1.0 - sin_t * sin_t)
    return np.stack([tan_t * np.cos(phi), tan_t * np.sin(phi)], axis=1)


def sunflower_offsets(n: int, cone_rad: float) -> np.ndarray:
    """``n`` equal-weight cosine-weighted directions in the cone, on a sunflower (Vogel) spiral.

    The spiral spreads the projected points evenly over the disc with no clumps and no
    preferred axis, which keeps the sampling error of a soft shadow small and unstructured.

    Parameters
    ----------
    n : int
        Number of directions (>= 1).
    cone_rad : float
        Cone half angle inside the medium, radians, in (0, pi/2).

    Returns
    -------
    (n, 2) float64
        ``tan(theta) (cos phi, sin phi)``: lateral offset (x along columns, y along rows) per unit
        of depth.
    """
    if n < 1:
        raise ValueError(f"need at least one direction, got {n}")
    if not 0.0 < cone_rad < math.pi / 2:
        raise ValueError(f"cone half angle must be in (0, pi/2) rad, got {cone_rad}")
    i = np.arange(n, dtype=np.float64)
    return _offsets(np.sqrt((i + 0.5) / n), i * _GOLDEN_ANGLE, cone_rad)


def jittered_offsets(per_side: int, cone_rad: float, rng: np.random.Generator) -> np.ndarray:
    """``per_side**2`` stratified, jittered cosine-weighted directions (the reference sampler).

    A jittered ``per_side x per_side`` grid on the unit square is mapped onto the disc by
    Shirley and Chiu's concentric map (area-preserving, so the strata keep equal weight), then
    scaled to radius ``sin(theta_c)``. Independent of :func:`sunflower_offsets` by construction.

    Returns
    -------
    (per_side**2, 2) float64
        As :func:`sunflower_offsets`.
    """
    if per_side < 1:
        raise ValueError(f"need at least one stratum per side, got {per_side}")
    cells = np.arange(per_side, dtype=np.float64)
    u = (cells[None, :] + rng.random((per_side, per_side))) / per_side
    v = (cells[:, None] + rng.random((per_side, per_side))) / per_side
    a, b = (2.0 * u.ravel() - 1.0), (2.0 * v.ravel() - 1.0)
    radius = np.where(np.abs(a) > np.abs(b), np.abs(a), np.abs(b))
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(np.abs(a) > np.abs(b),
                       (math.pi / 4) * (b / a) + np.where(a < 0, math.pi, 0.0),
                       (math.pi / 2) - (math.pi / 4) * (a / b) + np.where(b < 0, math.pi, 0.0))
    phi = np.where(radius == 0.0, 0.0, phi)
    return _offsets(radius, phi, cone_rad)
