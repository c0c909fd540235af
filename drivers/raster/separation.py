"""Colour separation: sRGB colour -> area coverage per ink (CMY or CMYK ribbons).

The separation inverts the same print model the film renderer uses
(:func:`drivers.alps.film.render_reflected`), so that printing a separation and looking at it
gives back the colour asked for, to first order and, inside the gamut, exactly:

* **Print model.** A dot of ink ``i`` filters the light that goes through it twice (in, then back
  out after the white underbase of reflectance ``base``), so it multiplies the reflected linear
  RGB by ``T_i**2``. Dots of different inks are placed independently (decorrelated halftones),
  so the expected reflectance of coverages ``a`` is the Demichel / Neugebauer average
  ``R_ch = base_ch * prod_i (1 - a_i k_i,ch)`` with ``k = 1 - T**2``.
* **First order: linear-light complement.** Expanding the product to first order gives the
  linear system ``sum_i a_i k_i,ch = 1 - R_ch / base_ch``; for ideal block dyes (cyan absorbs
  red only, ...) it is exact and is the plain per-channel complement ``a = 1 - R / base`` in
  linear light (not sRGB: the eye averages the halftone's light, and light adds linearly).
* **Exact inside the gamut.** A few projected Newton steps on the product equations (3 x 3 per
  pixel, vectorised) remove the cross-talk of real ribbons (cyan also absorbs some green ...)
  and the second-order overlap terms. Colours brighter than the base are scaled down to it as
  a whole (keeping their hue and saturation ratios, which costs far less CIEDE2000 than
  clipping the channel); other out-of-gamut targets are clipped to ``[0, 1]`` coverage.
* **Black (optional): grey-component replacement.** With a black ribbon, a fraction ``gcr`` of
  the grey component ``min(c, m, y)`` is printed as black and C, M, Y are solved again with the
  black fixed. Thermal-transfer inks are wax/resin layers: three stacked ribbons for a grey
  transfer and fix worse than one, show C/M/Y misregistration and ribbon-lot casts as coloured
  fringes and tints, and use three ribbons instead of one; black for the grey part avoids all
  that while the re-solve keeps the colour the same.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from fab.colour import srgb_to_linear

__all__ = ["separate", "separate_uint8", "per_distinct_colour", "BLOCK_DYES", "expected_reflectance"]

RGB = tuple[float, float, float]

#: Ideal block dyes (transmittance per linear R, G, B): each colour ink absorbs one third of the
#: spectrum completely. The default model only; printers pass their ribbons' values.
BLOCK_DYES: dict[str, RGB] = {"cyan": (0.0, 1.0, 1.0), "magenta": (1.0, 0.0, 1.0),
                              "yellow": (1.0, 1.0, 0.0), "black": (0.0, 0.0, 0.0)}
_CMY = ("cyan", "magenta", "yellow")
_FLOOR = 1e-6


def _absorb(transmittance: Mapping[str, Sequence[float]], inks: Sequence[str]) -> np.ndarray:
    """(n_inks, 3) ``k = 1 - T**2``: the fraction of light one full dot removes, per channel."""
    return np.array([[1.0 - float(t) ** 2 for t in transmittance[i]] for i in inks])


def expected_reflectance(coverage: Mapping[str, np.ndarray],
                         transmittance: Mapping[str, Sequence[float]] = BLOCK_DYES,
                         base: float | Sequence[float] = 0.95) -> np.ndarray:
    """Linear RGB reflectance of independent halftones of the given coverages.

    Parameters
    ----------
    coverage : mapping ink -> (...) float in [0, 1]
    transmittance : mapping ink -> (3,) float
        One pass of light through one dot, linear R, G, B.
    base : float or (3,) float
        Reflectance of the white underbase.

    Returns
    -------
    (..., 3) float64, linear RGB.
    """
    inks = list(coverage)
    k = _absorb(transmittance, inks)
    out = np.ones(np.shape(coverage[inks[0]]) + (3,)) * np.asarray(base, dtype=float)
    for i, ink in enumerate(inks):
        out *= 1.0 - np.asarray(coverage[ink], dtype=float)[..., None] * k[i]
    return out


def _solve_cmy(target: np.ndarray, k: np.ndarray, iterations: int) -> np.ndarray:
    """Coverages (n, 3) with ``prod_i (1 - a_i k_i,ch) = target_ch`` (n, 3), projected on [0, 1]."""
    a = np.clip(np.linalg.solve(k.T, (1.0 - target).T).T, 0.0, 1.0)   # first order
    others = ([1, 2], [0, 2], [0, 1])
    for _ in range(iterations):
        fac = 1.0 - a[:, :, None] * k[None]                             # (n, ink, ch)
        f = fac.prod(axis=1) - target                                   # (n, ch)
        excl = np.stack([fac[:, o].prod(axis=1) for o in others], axis=1)
        jac = -(k[None] * excl).transpose(0, 2, 1) + np.eye(3) * 1e-12  # (n, ch, ink)
        a = np.clip(a - np.linalg.solve(jac, f[..., None])[..., 0], 0.0, 1.0)
    return a


def separate(rgb: np.ndarray, inks: Sequence[str] = _CMY,
             transmittance: Mapping[str, Sequence[float]] = BLOCK_DYES,
             base: float | Sequence[float] = 0.95, gcr: float = 0.5,
             iterations: int = 6) -> dict[str, np.ndarray]:
    """Ink coverage that reproduces ``rgb`` under the print model of the module docstring.

    Parameters
    ----------
    rgb : (..., 3) float
        sRGB-encoded colour in [0, 1].
    inks : sequence of str
        ``cyan``, ``magenta``, ``yellow`` and optionally ``black``, in any order.
    transmittance : mapping ink -> (3,) float
        Per-ink transmittance of one pass of light, linear RGB (e.g.
        :data:`drivers.alps.film.RIBBON_TRANSMITTANCE`).
    base : float or (3,) float
        Reflectance of the white underbase; colours brighter than it get no ink.
    gcr : float
        Fraction of the grey component printed with black (ignored without black).
    iterations : int
        Newton steps after the first-order solution.

    Returns
    -------
    dict ink -> (...) float32 coverage in [0, 1], keyed in the order of ``inks``.
    """
    if set(_CMY) - set(inks) or set(inks) - set(_CMY) - {"black"}:
        raise ValueError(f"separation needs cyan, magenta, yellow (+ black), got {tuple(inks)}")
    rgb = np.asarray(rgb, dtype=np.float64)
    shape = rgb.shape[:-1]
    base = np.broadcast_to(np.asarray(base, dtype=float), (3,))
    k = _absorb(transmittance, _CMY)
    lo = np.prod(1.0 - k, axis=0)                                   # darkest reachable
    target = srgb_to_linear(rgb).reshape(-1, 3).astype(np.float64) / base
    target /= np.maximum(target.max(axis=1, keepdims=True), 1.0)   # brighter than the base
    a = _solve_cmy(np.clip(target, lo, 1.0), k, iterations)
    out = {}
    if "black" in inks:
        kk = _absorb(transmittance, ["black"])[0]
        black = np.clip(gcr, 0.0, 1.0) * a.min(axis=1)
        rest = target / np.maximum(1.0 - black[:, None] * kk, _FLOOR)
        a = _solve_cmy(np.clip(rest, lo, 1.0), k, iterations)
        out["black"] = black
    out.update(zip(_CMY, a.T))
    return {ink: out[ink].reshape(shape).astype(np.float32) for ink in inks}


def separate_uint8(rgb: np.ndarray, inks: Sequence[str] = _CMY,
                   transmittance: Mapping[str, Sequence[float]] = BLOCK_DYES,
                   base: float | Sequence[float] = 0.95, gcr: float = 0.5,
                   iterations: int = 6) -> dict[str, np.ndarray]:
    """:func:`separate` of 8-bit sRGB colour, solved once per distinct colour.

    The separation of a pixel depends on its colour alone, and a layer holds far fewer
    distinct colours than pixels (a 2400 x 2400 Spot layer: about 4000), so each distinct
    colour is separated once, by :func:`separate` itself on ``colour / 255``, and the result
    is gathered back to the pixels. Every solve is per colour, so the result is bit for bit
    the result of ``separate(rgb / 255.0, ...)``, only faster (5.9 s -> 0.03 s for a million
    pixels of a Spot layer).

    Parameters
    ----------
    rgb : (..., 3) uint8
        sRGB-encoded colour.
    inks, transmittance, base, gcr, iterations
        As for :func:`separate`.

    Returns
    -------
    dict ink -> (...) float32 coverage in [0, 1], keyed in the order of ``inks``.
    """
    def solve(distinct: np.ndarray) -> np.ndarray:
        cov = separate(distinct / 255.0, inks, transmittance, base, gcr, iterations)
        return np.stack([cov[ink] for ink in inks], axis=-1)

    cov = per_distinct_colour(rgb, solve)
    return {ink: cov[..., k] for k, ink in enumerate(inks)}


def per_distinct_colour(rgb: np.ndarray, solve) -> np.ndarray:
    """``solve`` evaluated once per distinct 8-bit colour and gathered back to the pixels.

    Parameters
    ----------
    rgb : (..., 3) uint8
    solve : callable (k, 3) uint8 -> (k, n) float
        A per-colour function (each result depends on its colour alone).

    Returns
    -------
    (..., n)
        ``solve`` of every pixel's colour, bit for bit.
    """
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.shape[-1:] != (3,):
        raise ValueError(f"the separation takes (..., 3) uint8 colour, got {rgb.shape} {rgb.dtype}")
    flat = rgb.reshape(-1, 3)
    code = (flat[:, 0].astype(np.int32) << 16) | (flat[:, 1].astype(np.int32) << 8) | flat[:, 2]
    present = np.zeros(1 << 24, bool)
    present[code] = True
    colours = np.flatnonzero(present).astype(np.int32)           # sorted distinct codes
    slot = np.empty(1 << 24, np.int32)
    slot[colours] = np.arange(colours.size, dtype=np.int32)
    distinct = np.stack([colours >> 16, (colours >> 8) & 0xFF, colours & 0xFF], axis=1).astype(np.uint8)
    out = np.asarray(solve(distinct))
    return out[slot[code]].reshape(rgb.shape[:-1] + out.shape[1:])
