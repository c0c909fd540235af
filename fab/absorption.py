"""Light absorbed and scattered by the medium: the airlight model and gamut compression (4.6).

An opaque pixel of linear colour K seen through depth d of medium looks like::

    K' = K exp(-sigma d) + A (1 - exp(-beta d))          per channel, d in mm

so at depth d the printable range of apparent colours is ``[lo(d), hi(d)]`` with
``lo = A (1 - exp(-beta d))`` and ``hi = exp(-sigma d) + lo``. Following the paper, the wanted
colours are compressed linearly into the range visible at the reference depth (the
``compress_layers``-th layer behind the front, the paper's fourth layer for 3), and for each layer
the K that produces that apparent colour is solved for and clipped to [0, 1]. Layers in front of
the reference reach their target exactly; deeper layers come as close as their range allows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ObliqueLaw", "AirlightModel", "apparent_colour", "visible_range", "compensate_absorption"]


@dataclass(frozen=True, eq=False)
class ObliqueLaw:
    """How a medium's veil and transmittance change with the view angle, relative to straight on.

    A scattering medium lengthens the path by ``1 / cos(theta)``; a stack of tiles does not: its
    veil is the room mirrored by the faces in front, and Fresnel's reflectance of those faces
    changes with the angle (less at 30 deg inside glass, where p-polarised light passes, much
    more towards the critical angle). The law is a table of factors on the straight-on terms, per
    view angle and depth, interpolated bilinearly and held at its ends.

    Attributes
    ----------
    theta_deg : (T,) float
        View angles inside the medium, degrees, increasing from 0.
    depth_mm : (D,) float
        Depths behind the front ink plane, mm, increasing from 0.
    veil_ratio, transmit_ratio : (T, D) float
        Veil and transmittance at (theta, depth) over their straight-on values (1 at theta 0).
    source : str
        One line saying where the table comes from.
    """

    theta_deg: np.ndarray
    depth_mm: np.ndarray
    veil_ratio: np.ndarray
    transmit_ratio: np.ndarray
    source: str = ""

    def __post_init__(self):
        th = np.asarray(self.theta_deg, np.float64)
        d = np.asarray(self.depth_mm, np.float64)
        veil = np.asarray(self.veil_ratio, np.float64)
        transmit = np.asarray(self.transmit_ratio, np.float64)
        if th.ndim != 1 or d.ndim != 1 or th.size < 2 or d.size < 2:
            raise ValueError("an oblique law needs at least two angles and two depths")
        if veil.shape != (th.size, d.size) or transmit.shape != veil.shape:
            raise ValueError(f"oblique law tables {veil.shape} and {transmit.shape} do not match "
                             f"{th.size} angles x {d.size} depths")
        if not (np.all(np.diff(th) > 0) and np.all(np.diff(d) > 0) and th[0] == 0 and d[0] >= 0):
            raise ValueError("oblique law angles must rise from 0 and depths rise from >= 0")
        if not (np.all(np.isfinite(veil)) and np.all(np.isfinite(transmit))
                and np.all(veil >= 0) and np.all(transmit >= 0)):
            raise ValueError("oblique law factors must be finite and >= 0")
        for name, v in (("theta_deg", th), ("depth_mm", d), ("veil_ratio", veil), ("transmit_ratio", transmit)):
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    def record(self) -> dict:
        """A JSON-able record (lists), read back by :meth:`from_record`."""
        return {"theta_deg": self.theta_deg.tolist(), "depth_mm": self.depth_mm.tolist(),
                "veil_ratio": self.veil_ratio.tolist(), "transmit_ratio": self.transmit_ratio.tolist(),
                "source": self.source}

    @classmethod
    def from_record(cls, record: dict) -> "ObliqueLaw":
        """From :meth:`record`'s dict (ValueError when it is not one)."""
        try:
            return cls(*(np.asarray(record[k], np.float64) for k in
                         ("theta_deg", "depth_mm", "veil_ratio", "transmit_ratio")), str(record.get("source", "")))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not an oblique law record: {exc}") from None

    @classmethod
    def of(cls, record: dict | None) -> "ObliqueLaw | None":
        """:meth:`from_record`, or None for None."""
        return None if record is None else cls.from_record(record)

    def ratios(self, depth_mm: float, theta_deg: float) -> tuple[float, float]:
        """(transmittance factor, veil factor) at ``depth_mm`` seen at ``theta_deg``."""
        def locate(grid, x):
            x = min(max(float(x), float(grid[0])), float(grid[-1]))
            i = min(int(np.searchsorted(grid, x, side="right")) - 1, grid.size - 2)
            return i, (x - grid[i]) / (grid[i + 1] - grid[i])

        i, u = locate(self.theta_deg, abs(theta_deg))
        j, v = locate(self.depth_mm, depth_mm)

        def lerp(t):
            return float((1 - u) * ((1 - v) * t[i, j] + v * t[i, j + 1])
                         + u * ((1 - v) * t[i + 1, j] + v * t[i + 1, j + 1]))

        return lerp(self.transmit_ratio), lerp(self.veil_ratio)


@dataclass(frozen=True)
class AirlightModel:
    """Per-channel airlight parameters (linear RGB).

    Attributes
    ----------
    A : (3,) float
        Airlight colour in [0, 1].
    sigma_per_mm, beta_per_mm : (3,) float
        Attenuation and in-scattering coefficients, 1/mm, >= 0.
    oblique : ObliqueLaw or None
        How the terms change with the view angle (the faces of the assembly); None: the path
        law of a scattering medium, ``d / cos(theta)``.
    """

    A: np.ndarray
    sigma_per_mm: np.ndarray
    beta_per_mm: np.ndarray
    oblique: ObliqueLaw | None = None

    @classmethod
    def from_profile(cls, airlight) -> "AirlightModel":
        """From a profile's airlight record (any object with A, sigma_per_mm, beta_per_mm, and
        optionally ``oblique``, an oblique law's record)."""
        return cls(np.asarray(airlight.A, np.float64), np.asarray(airlight.sigma_per_mm, np.float64),
                   np.asarray(airlight.beta_per_mm, np.float64), ObliqueLaw.of(getattr(airlight, "oblique", None)))

    def with_surround(self, surround: float) -> "AirlightModel":
        """The same medium in a room whose mirrored surround is ``surround`` times as bright.

        The airlight is the room mirrored by the faces of the stack (DESIGN 4.8), so it scales
        with the brightness of what the glass mirrors relative to the light falling on the stack.
        The tile's A is for a surround of 1 (a uniformly lit white room, or the calibration's
        room for a calibrated tile); attenuation does not change.
        """
        s = float(surround)
        if not (np.isfinite(s) and s >= 0.0):
            raise ValueError(f"surround must be a finite number >= 0, got {surround!r}")
        return AirlightModel(np.asarray(self.A, np.float64) * s, self.sigma_per_mm, self.beta_per_mm,
                             self.oblique)

    def with_oblique(self, law: ObliqueLaw | None) -> "AirlightModel":
        """The same straight-on terms with another oblique law."""
        return AirlightModel(self.A, self.sigma_per_mm, self.beta_per_mm, law)

    def record(self) -> dict:
        """A JSON-able record: A, sigma_per_mm, beta_per_mm as lists and the oblique law's
        source (``"1 / cos(theta) path"`` without one)."""
        return {"A": np.asarray(self.A).tolist(), "sigma_per_mm": np.asarray(self.sigma_per_mm).tolist(),
                "beta_per_mm": np.asarray(self.beta_per_mm).tolist(),
                "oblique": self.oblique.source if self.oblique is not None else "1 / cos(theta) path"}


def apparent_colour(model: AirlightModel, K: np.ndarray, depth_mm: float | np.ndarray) -> np.ndarray:
    """Forward model: apparent linear colour of printed colour ``K`` (..., 3) at ``depth_mm``."""
    d = np.asarray(depth_mm, np.float64)[..., None]
    return np.asarray(K) * np.exp(-model.sigma_per_mm * d) + model.A * (1 - np.exp(-model.beta_per_mm * d))


def visible_range(model: AirlightModel, depth_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``, each (3,): apparent colours of K = 0 and K = 1 at ``depth_mm``."""
    lo = apparent_colour(model, np.zeros(3), depth_mm)
    hi = apparent_colour(model, np.ones(3), depth_mm)
    return lo, hi


def compensate_absorption(colour: np.ndarray, depth_mm: float, model: AirlightModel,
                          reference_depth_mm: float) -> np.ndarray:
    """The colour to print so a layer at ``depth_mm`` looks like ``colour`` compressed into the
    range visible at ``reference_depth_mm``.

    Parameters
    ----------
    colour : (..., 3) float
        Wanted apparent colour, linear RGB in [0, 1].
    depth_mm : float
        Medium between the viewer and this layer.
    model : AirlightModel
    reference_depth_mm : float
        Depth whose visible range every layer is compressed into.

    Returns
    -------
    (..., 3) float32
        Linear RGB to print, in [0, 1].
    """
    lo_ref, hi_ref = visible_range(model, reference_depth_mm)
    lo, hi = visible_range(model, depth_mm)
    # K = (lo_ref + C (hi_ref - lo_ref) - lo) / (hi - lo): one scale and offset per channel
    gain = ((hi_ref - lo_ref) / (hi - lo)).astype(np.float32)
    offset = ((lo_ref - lo) / (hi - lo)).astype(np.float32)
    K = np.asarray(colour, np.float32) * gain + offset
    return np.clip(K, 0.0, 1.0, out=K)
