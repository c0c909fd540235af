"""The lit fraction and its adjoint: how an objective on the light every layer receives changes
with the coverage of the layers in front.

The forward pass is :func:`fab.appearance.lit.lit_fraction` on its working grid (the same
sheared frame, the same direction set), read onto the print grid with the inter-reflection fill.
For one direction, in the sheared frame, the light let through to layer k is the running product
``C_k = prod_{j<k} c_j`` of the clear fractions ``c_j = 1 - alpha_j`` read at each layer's shift.
For an objective ``sum_k <G_k, C_k>`` the derivative in ``c_j`` is ``C_j U_j`` with
``U_j = G_{j+1} + c_{j+1} U_{j+1}`` (``U_{L-1} = 0``), accumulated back to front without dividing
by a clear fraction that may be zero. The resampling steps (area average onto the working grid,
bilinear reading back) are linear, and their adjoints are their transposes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fab.appearance.lit import DEFAULT_PX_PER_SPACING, linear_weights, _slice, sheared_frame, working_grid
from fab.area_resample import area_weights

__all__ = ["LitWithAdjoint", "lit_with_adjoint"]


def _window(oy: float, ox: float, h: int, w: int) -> tuple[slice, slice]:
    """The slices :func:`fab.appearance.lit._slice` reads."""
    iy, ix = int(math.floor(oy + 0.5)), int(math.floor(ox + 0.5))
    return slice(iy, iy + h), slice(ix, ix + w)


@dataclass
class LitWithAdjoint:
    """A lit fraction on the print grid and the means to pull a gradient back to the coverage.

    Attributes
    ----------
    lit : (L, H, W) float32
        ``fill + (1 - fill) E`` on the print grid.
    """

    lit: np.ndarray
    _state: dict

    def coverage_gradient(self, grad_lit: np.ndarray) -> np.ndarray:
        """(L, H, W) float32: d objective / d alpha, given ``grad_lit`` = d objective / d lit
        (L, H, W) on the print grid."""
        s = self._state
        L, H, W = s["shape"]
        out = np.zeros((L, H, W), np.float32)
        if s.get("trivial"):
            return out
        wy, wx, ay, ax = s["wy"], s["wx"], s["ay"], s["ax"]
        g = np.asarray(grad_lit, np.float32) * np.float32(1.0 - s["fill"])
        r0, r1, c0, c1 = s["region"]
        hh, ww = r1 - r0, c1 - c0
        reach, pad, shift, n_dir = s["reach"], s["pad"], s["shift"], s["n_dir"]
        first, clear = s["first"], s["clear"]
        # onto the working grid (transpose of the bilinear reading), then of the mean over directions
        g_coarse = np.stack([np.asarray(wy.T @ (wx.T @ g[k].T).T, np.float32) for k in range(L)])
        g_region = g_coarse[:, r0:r1, c0:c1] / np.float32(n_dir)
        g_clear = {j: np.zeros_like(t) for j, t in clear.items()}
        SH, SW = hh + 2 * reach, ww + 2 * reach
        for n in range(n_dir):
            # forward again for this direction: the clear fraction c_j and the product C_k
            c = [None] * L
            C = [None] * L
            through = None
            for k in range(first + 1, L):
                j = k - 1
                if j in clear:
                    t = _slice(clear[j], pad + shift[j, n, 1], pad + shift[j, n, 0], SH, SW)
                    c[j] = t
                    through = t.copy() if through is None else through * t
                C[k] = through
            # back to front: U_j = G_{j+1} + c_{j+1} U_{j+1}
            U = None
            for j in range(L - 2, first - 1, -1):
                k = j + 1
                Gk = np.zeros((SH, SW), np.float32)
                rows, cols = _window(reach - shift[k, n, 1], reach - shift[k, n, 0], hh, ww)
                Gk[rows, cols] = g_region[k]
                if U is None:
                    U = Gk
                else:
                    if c[k] is not None:
                        U = U * c[k]
                    U = U + Gk
                if j in clear:
                    Cj = C[j] if C[j] is not None else None
                    contrib = U if Cj is None else U * Cj
                    rows, cols = _window(pad + shift[j, n, 1], pad + shift[j, n, 0], SH, SW)
                    g_clear[j][rows, cols] += contrib
        h, w = s["coarse_shape"]
        for j, gc in g_clear.items():
            g_alpha_coarse = np.zeros((h, w), np.float32)
            g_alpha_coarse[r0:r1, c0:c1] = -gc[reach + pad:reach + pad + hh, reach + pad:reach + pad + ww]
            out[j] = np.asarray(ay.T @ (ax.T @ g_alpha_coarse.T).T, np.float32)
        return out


def lit_with_adjoint(alpha: np.ndarray, z_mm, pitch_mm: float, cone_rad: float, fill: float,
                     directions: int = 256, px_per_spacing: float = DEFAULT_PX_PER_SPACING) -> LitWithAdjoint:
    """The lit fraction of :func:`fab.appearance.lit.lit_fraction` (with the fill, read onto the
    print grid), ready to pull gradients back to the coverage.

    Parameters
    ----------
    alpha : (L, H, W) float in [0, 1]
    z_mm : (L,) float
    pitch_mm : float
    cone_rad : float
    fill : float
        Inter-reflection fill.
    directions : int
        Directions of the sample set (fewer than the preview's: the optimisation needs the trend).
    px_per_spacing : float

    Returns
    -------
    LitWithAdjoint
    """
    alpha = np.asarray(alpha, np.float32)
    L, H, W = alpha.shape
    z = np.asarray(z_mm, np.float64)
    spacing_mm = float(np.mean(np.diff(z))) if L > 1 else float(pitch_mm)
    h, w = working_grid(H, W, spacing_mm / float(pitch_mm), px_per_spacing)
    state: dict = {"shape": (L, H, W), "fill": float(fill), "coarse_shape": (h, w)}
    if L == 1 or not np.any(alpha[:-1]):
        lit = np.full((L, H, W), 1.0, np.float32)
        state["trivial"] = True
        return LitWithAdjoint(lit, state)
    ay, ax = area_weights(H, h), area_weights(W, w)
    coarse = np.stack([np.asarray(ay @ (ax @ alpha[k].T).T, np.float32) for k in range(L)])
    frame = sheared_frame(coarse, z, pitch_mm, (H, W), cone_rad, directions)
    offsets, shift, reach, pad, clear, first = (frame.offsets, frame.shift, frame.reach, frame.pad, frame.clear,
                                                frame.first)
    r0, r1, c0, c1 = frame.region
    hh, ww = r1 - r0, c1 - c0
    total = np.zeros((L, hh, ww), np.float32)
    SH, SW = hh + 2 * reach, ww + 2 * reach
    for n in range(offsets.shape[0]):
        through = None
        for k in range(first + 1, L):
            j = k - 1
            if j in clear:
                t = _slice(clear[j], pad + shift[j, n, 1], pad + shift[j, n, 0], SH, SW)
                through = t.copy() if through is None else through * t
            total[k] += _slice(through, reach - shift[k, n, 1], reach - shift[k, n, 0], hh, ww)
    E = np.ones((L, h, w), np.float32)
    E[first + 1:, r0:r1, c0:c1] = total[first + 1:] / np.float32(offsets.shape[0])
    wy = linear_weights(H, h, h / H)
    wx = linear_weights(W, w, w / W)
    lit = np.stack([np.asarray(wy @ (wx @ E[k].T).T, np.float32) for k in range(L)])
    lit = np.float32(fill) + np.float32(1.0 - fill) * lit
    state.update(wy=wy, wx=wx, ay=ay, ax=ax, region=(r0, r1, c0, c1), reach=reach, pad=pad, shift=shift,
                 n_dir=int(offsets.shape[0]), first=first, clear=clear)
    return LitWithAdjoint(lit, state)
