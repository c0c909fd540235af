"""The look of a surface stack from one direction: each layer through the medium in front of it,
lit by the room light that gets past the layers in front (DESIGN 4.8, first order).

Seen along a ray at angle theta inside the medium, the printed linear colour K of layer k, whose
ink plane lies ``d_k = z_k - z_0`` behind the front face, looks like::

    light * (K E_k exp(-sigma d_k) t(theta, d_k) + A (1 - exp(-beta d_k)) v(theta, d_k))

with t and v the medium's oblique law: how the faces of the stack in front of the layer pass and
mirror more or less light at that angle than straight on (Fresnel; :class:`fab.absorption.ObliqueLaw`),
or, for a medium without one, the scattering medium's longer path ``d_k / cos theta`` in both
exponents. E_k the lit fraction (:mod:`fab.appearance.lit`), (A, sigma, beta) the tile's airlight model
and ``light`` the room light relative to the light the colours were made for. Layers composite
front to back by coverage; what the ray finds behind the last tile (``background``, lit by the
same room) is seen through the whole stack. Rays are those of :func:`fab.evaluate.composite_stack`:
output pixel (r, c) crosses the front plane at that pixel's centre, and each layer is sampled at
its nearest pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fab.absorption import AirlightModel
from fab.evaluate import layer_offsets, overlap_slices

__all__ = ["Room", "medium_terms", "render_look", "back_depth_mm"]


def _rgb(value, name: str) -> np.ndarray:
    v = np.asarray(value, np.float64)
    if v.ndim == 0:
        v = np.repeat(v, 3)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError(f"{name} must be one non-negative number or three, got {value!r}")
    return v


@dataclass(frozen=True)
class Room:
    """The room the stack is looked at in.

    Attributes
    ----------
    light : (3,) float
        Room light, linear RGB, relative to the light the model's colours and the tile's
        calibration assume (1: the same diffuse white).
    background : (3,) float
        Linear RGB albedo of what is behind the stack, lit by the same room (0: black).
    """

    light: np.ndarray = field(default_factory=lambda: np.ones(3))
    background: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        object.__setattr__(self, "light", _rgb(self.light, "room light"))
        object.__setattr__(self, "background", _rgb(self.background, "background"))


def medium_terms(model: AirlightModel | None, depth_mm: float,
                 theta_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(transmittance, airlight), each (3,): a colour K at ``depth_mm`` behind the front face,
    seen at ``theta_deg`` inside the medium, looks like ``K * transmittance + airlight``
    (clear air, ``(1, 0)``, when ``model`` is None).

    Straight on these are the model's ``exp(-sigma d)`` and ``A (1 - exp(-beta d))``. At an
    angle, the model's oblique law (the faces of its assembly, :class:`fab.absorption.ObliqueLaw`)
    scales them; a model without one lengthens the path to ``d / cos(theta)``."""
    if model is None:
        return np.ones(3), np.zeros(3)
    sigma = np.asarray(model.sigma_per_mm, np.float64)
    beta = np.asarray(model.beta_per_mm, np.float64)
    if model.oblique is None:
        path = float(depth_mm) / math.cos(math.radians(theta_deg))
        return np.exp(-sigma * path), np.asarray(model.A, np.float64) * (1.0 - np.exp(-beta * path))
    d = float(depth_mm)
    t_factor, v_factor = model.oblique.ratios(d, theta_deg)
    transmit = np.exp(-sigma * d) * t_factor
    air = np.asarray(model.A, np.float64) * (1.0 - np.exp(-beta * d)) * v_factor
    return transmit, air


def back_depth_mm(z_mm) -> float:
    """Depth of the stack's back face behind the front ink plane: one spacing behind the last
    layer (the last tile's thickness), or 0 for a single layer without a known spacing."""
    z = np.asarray(z_mm, np.float64)
    spacing = float(np.mean(np.diff(z))) if z.size > 1 else 0.0
    return float(z[-1] - z[0] + spacing)


def render_look(colour: np.ndarray, alpha: np.ndarray, lit: np.ndarray, z_mm, pitch_mm: float,
                theta_deg: float, phi_deg: float, model: AirlightModel | None,
                room: Room | None = None) -> tuple[np.ndarray, np.ndarray]:
    """What a viewer sees from (theta, phi): the stack through its medium, lit by the room.

    Parameters
    ----------
    colour : (L, H, W, 3) float
        Printed colour per layer, linear RGB in [0, 1].
    alpha : (L, H, W) float
        Ink coverage per layer in [0, 1].
    lit : (L, H, W) float
        Lit fraction per layer (1 everywhere for no shadows).
    z_mm : (L,) float
        Layer depths, mm.
    pitch_mm : float
        Pixel size of these arrays, mm.
    theta_deg, phi_deg : float
        View direction inside the medium, degrees (:func:`fab.evaluate.view_direction`).
    model : AirlightModel or None
        The medium; None sees the layers through clear air (no attenuation, no airlight).
    room : Room, optional
        Light and background; default white light, black background.

    Returns
    -------
    look : (H, W, 3) float32
        Linear RGB seen at each output pixel (the background where no ink is hit).
    coverage : (H, W) float32
        Accumulated ink coverage along each ray, in [0, 1].
    """
    room = room or Room()
    colour = np.asarray(colour, np.float32)
    alpha = np.asarray(alpha, np.float32)
    lit = np.asarray(lit, np.float32)
    L, h, w = alpha.shape
    if colour.shape != (L, h, w, 3) or lit.shape != (L, h, w):
        raise ValueError(f"colour {colour.shape}, alpha {alpha.shape} and lit {lit.shape} disagree")
    z = np.asarray(z_mm, np.float64)
    if z.shape != (L,):
        raise ValueError(f"{L} layers but {z.size} depths")
    if not 0.0 <= theta_deg < 90.0:
        raise ValueError(f"theta {theta_deg} deg: expected 0 <= theta < 90")
    light = room.light.astype(np.float32)
    look = np.zeros((h, w, 3), np.float32)
    acc = np.zeros((h, w), np.float32)
    for k, (dr, dc) in enumerate(layer_offsets(z, pitch_mm, theta_deg, phi_deg)):
        rows, cols = overlap_slices(h, int(dr)), overlap_slices(w, int(dc))
        if rows is None or cols is None:
            continue
        a_k = alpha[k, rows[1], cols[1]]
        weight = (1.0 - acc[rows[0], cols[0]]) * a_k
        transmit, air = medium_terms(model, z[k] - z[0], theta_deg)
        seen = colour[k, rows[1], cols[1]] * lit[k, rows[1], cols[1], None]
        seen *= (light * transmit.astype(np.float32))
        seen += (light * air.astype(np.float32))
        look[rows[0], cols[0]] += weight[..., None] * seen
        acc[rows[0], cols[0]] += weight
    transmit, air = medium_terms(model, back_depth_mm(z), theta_deg)
    behind = (room.background * transmit + air) * room.light
    look += (1.0 - acc)[..., None] * behind.astype(np.float32)
    return look, np.minimum(acc, 1.0)
