"""Bringing wanted colours into what a layer can show, in a perceptual space (Oklab).

What a pixel of layer k can look like is a box in linear RGB: printing K in [0, 1] per channel
gives ``lo + K (hi - lo)`` (its light through the medium plus the airlight, see
:mod:`fab.appearance.correct`). A wanted colour outside the box is not clipped per channel (that
turns a dark brown red, because the channel that overflows is lost and the others are kept).
Instead it moves in Oklab towards a neutral anchor of the same lightness: hue and lightness are
kept and chroma is given up first. Only when the lightness itself is out of reach does the anchor
move to the nearest lightness the box can show.

Oklab is Ottosson's (2020) perceptual space: linear sRGB -> LMS (matrix) -> cube root -> Lab
(matrix). The matrices are written out here because the mapping sits on the correction's hot
path; the tests check them against colour-science.
"""

from __future__ import annotations

import numpy as np

__all__ = ["linear_to_oklab", "oklab_to_linear", "map_into_box"]

_M1 = np.array([[0.4122214708, 0.5363325363, 0.0514459929],
                [0.2119034982, 0.6806995451, 0.1073969566],
                [0.0883024619, 0.2817188376, 0.6299787005]])
_M2 = np.array([[0.2104542553, 0.7936177850, -0.0040720468],
                [1.9779984951, -2.4285922050, 0.4505937099],
                [0.0259040371, 0.7827717662, -0.8086757660]])
_M1_INV = np.linalg.inv(_M1)
_M2_INV = np.linalg.inv(_M2)


def linear_to_oklab(rgb: np.ndarray) -> np.ndarray:
    """Linear sRGB (..., 3) -> Oklab (..., 3) (L in [0, 1] for [0, 1] input)."""
    lms = np.asarray(rgb, np.float64) @ _M1.T
    return np.cbrt(lms) @ _M2.T


def oklab_to_linear(lab: np.ndarray) -> np.ndarray:
    """Oklab (..., 3) -> linear sRGB (..., 3), not clipped."""
    lms = np.asarray(lab, np.float64) @ _M2_INV.T
    return (lms * lms * lms) @ _M1_INV.T


def _inside(rgb: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float) -> np.ndarray:
    return _within(rgb, lo - tol, hi + tol)


def _within(rgb: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) bool: every channel of (N, 3) ``rgb`` in [lo, hi] (the channels and'ed one by one:
    much faster than a reduction over a last axis of 3)."""
    ok = (rgb >= lo) & (rgb <= hi)
    return ok[:, 0] & ok[:, 1] & ok[:, 2]


def _columns(m: np.ndarray, v: np.ndarray) -> list[np.ndarray]:
    """``v @ m.T`` of (N, 3) ``v`` as three contiguous (N,) columns (elementwise: faster than a
    product with an inner dimension of 3)."""
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    return [m[i, 0] * x + m[i, 1] * y + m[i, 2] * z for i in range(3)]


def _neutral_anchor(lightness: np.ndarray, lo: np.ndarray, hi: np.ndarray, steps: int) -> np.ndarray:
    """The colour ``lo + u (hi - lo)`` (a neutral print) whose Oklab lightness is nearest the
    wanted one; (N, 3) linear RGB, always inside the box.

    LMS is linear in ``u``, so each bisection step is three multiply-adds, three cube roots and
    the lightness row of the second matrix."""
    base, slope = _columns(_M1, lo), _columns(_M1, hi - lo)
    u_lo = np.zeros(lightness.shape)
    u_hi = np.ones(lightness.shape)
    for _ in range(steps):
        u = 0.5 * (u_lo + u_hi)
        light = sum(_M2[0, j] * np.cbrt(base[j] + u * slope[j]) for j in range(3))
        darker = light < lightness
        u_lo = np.where(darker, u, u_lo)
        u_hi = np.where(darker, u_hi, u)
    u = 0.5 * (u_lo + u_hi)
    return lo + u[:, None] * (hi - lo)


def map_into_box(wanted: np.ndarray, lo: np.ndarray, hi: np.ndarray, steps: int = 18,
                 tol: float = 1e-6) -> np.ndarray:
    """Wanted linear colours brought inside per-pixel boxes ``[lo, hi]`` perceptually.

    Colours already inside are returned unchanged. For the others, the neutral anchor is the
    colour ``lo + u (hi - lo)`` with the wanted Oklab lightness (the nearest one the box has when
    the wanted lightness is beyond it); the result is the point farthest from the anchor, towards
    the wanted colour along the straight line in Oklab, that is still inside the box. With a
    neutral anchor that line keeps hue and lightness and lowers chroma.

    Parameters
    ----------
    wanted : (..., 3) float
        Linear RGB.
    lo, hi : (..., 3) float, broadcastable to ``wanted``
        The box per pixel, ``lo <= hi``.
    steps : int
        Bisection steps (2^-18 of the way is far below a print step).
    tol : float
        Slack of the inside test.

    Returns
    -------
    (..., 3) float32
        Inside ``[lo, hi]`` (up to ``tol``; the result is clipped to it).
    """
    wanted = np.asarray(wanted, np.float64)
    shape = wanted.shape
    lo = np.broadcast_to(np.asarray(lo, np.float64), shape).reshape(-1, 3)
    hi = np.broadcast_to(np.asarray(hi, np.float64), shape).reshape(-1, 3)
    flat = wanted.reshape(-1, 3)
    out = flat.copy()
    outside = ~_inside(flat, lo, hi, tol)
    if np.any(outside):
        w, l_, h_ = flat[outside], lo[outside], hi[outside]
        target = linear_to_oklab(np.maximum(w, 0.0))
        anchor_rgb = _neutral_anchor(target[:, 0], l_, h_, steps)
        anchor = linear_to_oklab(anchor_rgb)
        # the cube roots of LMS are linear along the line: each step cubes them and applies
        # the first matrix, channel by channel
        base, slope = _columns(_M2_INV, anchor), _columns(_M2_INV, target - anchor)
        lo_c = [l_[:, i] - tol for i in range(3)]
        hi_c = [h_[:, i] + tol for i in range(3)]
        s_in = np.zeros(w.shape[0])   # fraction of the way known to be inside
        s_out = np.ones(w.shape[0])   # known to be outside
        for _ in range(steps):
            s = 0.5 * (s_in + s_out)
            roots = [base[j] + s * slope[j] for j in range(3)]
            cubes = [r * r * r for r in roots]
            ok = None
            for i in range(3):
                c = _M1_INV[i, 0] * cubes[0] + _M1_INV[i, 1] * cubes[1] + _M1_INV[i, 2] * cubes[2]
                inside = (c >= lo_c[i]) & (c <= hi_c[i])
                ok = inside if ok is None else ok & inside
            s_in = np.where(ok, s, s_in)
            s_out = np.where(ok, s_out, s)
        out[outside] = oklab_to_linear(anchor + s_in[:, None] * (target - anchor))
    out = np.minimum(np.maximum(out, lo), hi)
    return out.reshape(shape).astype(np.float32)
