"""Depth-graded targets: the look every layer is aimed at.

A layer's *target* is an affine map of the albedo, ``T_k(c) = offset_k + gain_k * c`` (linear RGB,
per channel): what a pixel of albedo c on layer k should look like through the medium and in the
room's light. The printed colour that gives it is solved by :mod:`fab.appearance.correct`.

**The reference look** (:class:`ReferenceLook`) is what the whole stack is built on: the albedo
under a grey veil and dimmed by one grey gain (the light level that shaded pixels can still be
lit to). It is fitted per stack (:mod:`fab.appearance.reference`): the veil the deep layers
cannot avoid and the shadows they cannot light, against the contrast that is kept.

**Aerial perspective** (:func:`graded_targets`). Deeper layers may look a little hazier, as
distance does in the real world. Layer k is aimed at the reference look seen through ``e_k`` mm
more of the medium itself::

    T_k(c) = M(c) t(e_k) + a(e_k)        t(e) = exp(-sigma e),  a(e) = A (1 - exp(-beta e))

* *What its own depth and light can show.* ``need_k`` is the least extra haze that brings a
  share (:data:`REACHED_SHARE`) of the layer's visible pixels inside what they can show: above
  the veil of their own depth and below the light that reaches them.
* *Blended.* ``e_k = grading * need_k``, front to back, but changed from one layer to the next by
  no more than the haze that moves the colours where the two layers meet by one just-noticeable
  difference (:data:`JND`, CIEDE2000 units, measured in Oklab as 100 x the distance). A jump is then
  spread over the boundaries it crosses instead of seen at one of them. ``grading`` 0 aims every
  layer at the reference look itself; 1 lets every layer be as hazy as it needs, within the JND
  steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fab.absorption import AirlightModel
from fab.appearance.gamut import linear_to_oklab
from fab.appearance.look import medium_terms

__all__ = ["LayerTargets", "ReferenceLook", "graded_targets", "haze_needed", "jnd_haze_steps", "JND",
           "REACHED_SHARE"]

#: A just-noticeable difference, CIEDE2000 units (taken as 100 x the Oklab distance).
JND = 1.0
#: Share of a layer's visible pixels its haze should bring inside what they can show.
REACHED_SHARE = 0.9
#: Haze increment (mm) over which the rate of colour change is measured.
_PROBE_MM = 0.25


@dataclass(frozen=True)
class LayerTargets:
    """Per-layer affine targets: layer k is aimed at ``offset[k] + gain[k] * albedo``.

    Attributes
    ----------
    offset, gain : (L, 3) float64
        Linear RGB.
    """

    offset: np.ndarray
    gain: np.ndarray

    @classmethod
    def uniform(cls, n_layers: int, offset, gain) -> "LayerTargets":
        """The same target for every layer."""
        o = np.broadcast_to(np.asarray(offset, np.float64), (3,))
        g = np.broadcast_to(np.asarray(gain, np.float64), (3,))
        return cls(np.tile(o, (n_layers, 1)), np.tile(g, (n_layers, 1)))

    @property
    def n_layers(self) -> int:
        return int(self.offset.shape[0])

    def look(self, k: int, albedo: np.ndarray) -> np.ndarray:
        """Layer k's target for albedo (..., 3), linear RGB float32."""
        return (self.offset[k] + self.gain[k] * np.asarray(albedo, np.float64)).astype(np.float32)

    def describe(self) -> dict:
        """JSON-able record (rounded)."""
        return {"offset": np.round(self.offset, 4).tolist(), "gain": np.round(self.gain, 4).tolist()}


@dataclass(frozen=True)
class ReferenceLook:
    """The look the stack is built on: ``veil + gain * albedo``.

    Attributes
    ----------
    veil : (3,) float
        Linear RGB offset (grey): the airlight every layer shows over.
    gain : float
        Grey gain in (0, 1]: the light level the whole object is shown at.
    """

    veil: np.ndarray
    gain: float

    def __call__(self, albedo: np.ndarray) -> np.ndarray:
        return np.asarray(self.veil, np.float64) + float(self.gain) * np.asarray(albedo, np.float64)

    def describe(self) -> dict:
        return {"veil": [round(float(v), 4) for v in self.veil], "gain": round(float(self.gain), 4)}


def _hazed(reference: ReferenceLook, model: AirlightModel | None, e_mm: float, theta_deg: float):
    """(offset, gain), each (3,), of the reference look seen through ``e_mm`` more medium."""
    t, a = medium_terms(model, e_mm, theta_deg)
    return np.asarray(reference.veil, np.float64) * t + a, float(reference.gain) * t


def haze_needed(reference: ReferenceLook, colours: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                model: AirlightModel | None, theta_deg: float = 0.0, max_mm: float = 30.0,
                share: float = REACHED_SHARE, steps: int = 16) -> float:
    """The least extra haze (mm) that brings ``share`` of the pixels inside their boxes.

    Parameters
    ----------
    reference : ReferenceLook
    colours : (N, 3) float
        Albedo of one layer's visible pixels.
    lo, hi : (N, 3) float
        What each can show (its veil, and its veil plus its light times its transmittance).
    model : AirlightModel or None
    theta_deg : float
        Design angle.
    max_mm : float
        Most haze considered (returned when even that is not enough).
    share : float
    steps : int
        Bisection steps.

    Returns
    -------
    float, mm (0 when the reference look already fits; the haze that brings the most inside when
    none brings ``share``; NaN for no pixels or no medium).
    """
    colours = np.asarray(colours, np.float64)
    if colours.shape[0] == 0 or model is None:
        return float("nan")

    def inside(e):
        off, gain = _hazed(reference, model, e, theta_deg)
        t = off + gain * colours
        return float(np.mean(np.all((t >= lo - 1e-4) & (t <= hi + 1e-4), axis=1)))

    if inside(0.0) >= share:
        return 0.0
    # too much haze can overshoot the light as too little misses the veil: scan, then bisect
    grid = np.linspace(0.0, float(max_mm), 33)
    shares = [inside(e) for e in grid]
    first = next((i for i, v in enumerate(shares) if v >= share), None)
    if first is None:
        return float(grid[int(np.argmax(shares))])
    a, b = float(grid[first - 1]), float(grid[first])
    for _ in range(steps):
        m = 0.5 * (a + b)
        a, b = (a, m) if inside(m) >= share else (m, b)
    return b


def jnd_haze_steps(reference: ReferenceLook, meeting_colours: list[np.ndarray], haze_mm: np.ndarray,
                   model: AirlightModel | None, theta_deg: float = 0.0, jnd: float = JND,
                   percentile: float = 90.0) -> np.ndarray:
    """Per boundary k | k + 1: the most haze the two layers' targets may differ by so that the
    colours where they meet move by no more than ``jnd`` (``percentile`` of them).

    Parameters
    ----------
    reference : ReferenceLook
    meeting_colours : list of (N_k, 3) arrays
        Albedo where layers k and k + 1 meet (empty: no constraint).
    haze_mm : (L,) float
        Haze of the front layer of each boundary at which the rate is measured.
    model, theta_deg, jnd, percentile

    Returns
    -------
    (L - 1,) float, mm (inf where the layers do not meet).
    """
    out = np.full(len(meeting_colours), np.inf)
    if model is None:
        return out
    for k, colours in enumerate(meeting_colours):
        if colours.shape[0] == 0:
            continue
        e = float(haze_mm[k])
        o0, g0 = _hazed(reference, model, e, theta_deg)
        o1, g1 = _hazed(reference, model, e + _PROBE_MM, theta_deg)
        moved = 100.0 * np.linalg.norm(linear_to_oklab(np.maximum(o1 + g1 * colours, 0.0))
                                       - linear_to_oklab(np.maximum(o0 + g0 * colours, 0.0)), axis=1)
        rate = float(np.percentile(moved, percentile)) / _PROBE_MM
        out[k] = jnd / rate if rate > 1e-9 else np.inf
    return out


def graded_targets(reference: ReferenceLook, needs_mm: np.ndarray, meeting_colours: list[np.ndarray],
                   model: AirlightModel | None, grading: float, theta_deg: float = 0.0,
                   jnd: float = JND) -> tuple[LayerTargets, np.ndarray]:
    """The depth-graded targets (module docstring).

    Parameters
    ----------
    reference : ReferenceLook
    needs_mm : (L,) float
        :func:`haze_needed` per layer (NaN: no visible pixels, the layer follows the one in front).
    meeting_colours : list of L - 1 arrays
        Albedo where consecutive layers meet.
    model : AirlightModel or None
    grading : float in [0, 1]
    theta_deg, jnd : float

    Returns
    -------
    targets : LayerTargets
    haze_mm : (L,) float
        The extra haze each layer is aimed at.
    """
    if not 0.0 <= grading <= 1.0:
        raise ValueError(f"grading must be in [0, 1], got {grading}")
    L = len(needs_mm)
    haze = np.zeros(L)
    if model is not None and grading > 0:
        for k in range(L):
            prev = haze[k - 1] if k else 0.0
            want = grading * needs_mm[k] if np.isfinite(needs_mm[k]) else prev
            if k == 0:
                haze[k] = max(0.0, want)
                continue
            step = jnd_haze_steps(reference, [meeting_colours[k - 1]], haze[k - 1:k], model, theta_deg, jnd)[0]
            haze[k] = float(np.clip(want, max(0.0, prev - step), prev + step))
    offset = np.zeros((L, 3))
    gain = np.zeros((L, 3))
    for k in range(L):
        offset[k], gain[k] = _hazed(reference, model, float(haze[k]), theta_deg)
    return LayerTargets(offset, gain), haze
