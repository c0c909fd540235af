"""Lit fraction of every layer: how much of the room's light gets past the layers in front.

The room light reaching pixel ``x`` of layer k (DESIGN 4.8) is the cosine-weighted mean, over
directions ``o = tan(theta) u`` inside the critical cone, of the light let through by every layer
j in front of it at its own distance::

    E_k(x) = mean_o  prod_{j < k} (1 - alpha_j(x - (z_k - z_j) o))

This module evaluates that integral with a fixed set of directions (:mod:`fab.appearance.cone`)
on a coarse *working grid*, in a sheared frame that makes the cost linear in the number of
layers: for one direction, the line that reaches ``x`` on layer k crosses the front plane at
``y = x - z_k o`` and layer j at ``y + z_j o``, so the light let through to layer k along that
line is ``C_k(y) = prod_{j < k} (1 - alpha_j(y + z_j o))``, a running product over layers in
``y``. Each layer costs one resampling of its alpha into the sheared frame and one resampling of
``C`` back, whatever the layer's depth.

Why a coarse grid is enough: light reaching a layer from the layer one spacing D in front spreads
over a disc of radius ``D tan(theta_c)``, so the lit fraction is smooth on the scale of D. The
layers are area-averaged onto a grid with about ``px_per_spacing`` cells per spacing, the
integral is taken there, and the result is interpolated back (bilinearly) to any grid covering
the tile. The cost is then nearly independent of the print resolution. The brute-force reference
(:mod:`fab.appearance.lit_reference`) checks the whole approximation on real stacks.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy import sparse

from fab.appearance.cone import sunflower_offsets
from fab.area_resample import area_resize
from fab.cores import available_cores

__all__ = ["LitFraction", "lit_fraction", "DEFAULT_DIRECTIONS", "DEFAULT_PX_PER_SPACING",
           "INTER_REFLECTION_FILL"]

#: Directions of the fixed sample set, and working-grid cells per layer spacing. Against the brute
#: force on Spot and Bob at 512 px, the 95th percentile of the error over printed pixels is
#: 0.005 (0.007 with 8 cells per spacing, 0.008 with 640 directions); see docs/appearance.md.
DEFAULT_DIRECTIONS = 1024
DEFAULT_PX_PER_SPACING = 12.0
#: Share of the shadow that light reflected between the layers fills in: the lit fraction a
#: viewer's layer receives is ``fill + (1 - fill) E`` with E the first-order integral. Measured
#: against a Mitsuba 3 path tracing of Spot's 9-tile stack (docs/appearance_pathtrace.md): 0.15
#: with printed colours in front of a white underbase (0.23 for white ink throughout); the term
#: cuts the rms error of E from 0.125 to 0.06.
INTER_REFLECTION_FILL = 0.15

Progress = Callable[[str, int, int], None]


def linear_weights(n_out: int, n_in: int, cells_per_out: float, start: int = 0) -> sparse.csr_matrix:
    """(n_out, n_in) sparse float32 linear interpolation from a coarse grid of ``n_in`` cells to
    ``n_out`` cells, where one output cell spans ``cells_per_out`` coarse cells and both grids
    start at the same edge. Values beyond the first and last coarse centres are held constant.
    ``start`` makes the rows those of output cells ``start .. start + n_out - 1`` (a window)."""
    u = (np.arange(start, start + n_out) + 0.5) * cells_per_out - 0.5
    u = np.clip(u, 0.0, n_in - 1.0)
    i0 = np.minimum(np.floor(u).astype(np.int64), max(n_in - 2, 0))
    frac = (u - i0).astype(np.float32)
    rows = np.arange(n_out)
    if n_in == 1:
        return sparse.csr_matrix((np.ones(n_out, np.float32), (rows, np.zeros(n_out, np.int64))),
                                 shape=(n_out, 1))
    data = np.concatenate([1.0 - frac, frac])
    return sparse.csr_matrix((data, (np.concatenate([rows, rows]), np.concatenate([i0, i0 + 1]))),
                             shape=(n_out, n_in))


@dataclass
class LitFraction:
    """The lit fraction of every layer, held on the coarse working grid.

    Attributes
    ----------
    coarse : (L, h, w) float32
        Lit fraction in [0, 1] per working cell; layer 0 (nothing in front) is 1.
    shape : (H, W)
        Print grid the stack was given on.
    directions : int
        Directions in the sample set.
    fill : float
        Inter-reflection fill (:data:`INTER_REFLECTION_FILL`): what :meth:`layer` returns is
        ``fill + (1 - fill) * coarse``; 0 is the first-order integral alone.
    """

    coarse: np.ndarray
    shape: tuple[int, int]
    directions: int
    fill: float = 0.0

    def with_fill(self, fill: float = INTER_REFLECTION_FILL) -> "LitFraction":
        """The same lit fraction with an inter-reflection fill (0 <= fill < 1)."""
        if not 0.0 <= fill < 1.0:
            raise ValueError(f"inter-reflection fill must be in [0, 1), got {fill}")
        return LitFraction(self.coarse, self.shape, self.directions, float(fill))

    def on_grid(self, height: int, width: int) -> "LitFraction":
        """The same lit fraction, read by :meth:`layer` onto (height, width) by default."""
        return LitFraction(self.coarse, (int(height), int(width)), self.directions, self.fill)

    @property
    def n_layers(self) -> int:
        return int(self.coarse.shape[0])

    def _weights(self, height: int, width: int) -> tuple[sparse.csr_matrix, sparse.csr_matrix]:
        h, w = self.coarse.shape[1:]
        return linear_weights(height, h, h / height), linear_weights(width, w, w / width)

    def layer(self, k: int, height: int | None = None, width: int | None = None) -> np.ndarray:
        """Layer k's lit fraction on a grid of (height, width) cells covering the tile.

        Parameters
        ----------
        k : int
        height, width : int, optional
            Default: the print grid.

        Returns
        -------
        (height, width) float32 in [0, 1]
        """
        height = self.shape[0] if height is None else int(height)
        width = self.shape[1] if width is None else int(width)
        wy, wx = self._weights(height, width)
        out = np.clip(np.asarray(wy @ (wx @ self.coarse[k].T).T, np.float32), 0.0, 1.0)
        if self.fill:
            out = np.float32(self.fill) + np.float32(1.0 - self.fill) * out
        return out

    def window(self, k: int, r0: int, r1: int) -> np.ndarray:
        """Rows ``r0:r1`` of :meth:`layer` on the default grid, computed for those rows alone
        (the same sums in the same order, so the same values).

        Returns
        -------
        (r1 - r0, W) float32 in [0, 1]
        """
        height, width = self.shape
        wy, wx = self._weights(height, width)
        out = np.clip(np.asarray(wy[r0:r1] @ (wx @ self.coarse[k].T).T, np.float32), 0.0, 1.0)
        if self.fill:
            out = np.float32(self.fill) + np.float32(1.0 - self.fill) * out
        return out

    def resampled(self, height: int | None = None, width: int | None = None) -> np.ndarray:
        """(L, height, width) float32: every layer on one grid (default: the print grid)."""
        return np.stack([self.layer(k, height, width) for k in range(self.n_layers)])


def _slice(src: np.ndarray, oy: float, ox: float, h: int, w: int) -> np.ndarray:
    """``src`` at the nearest cell to rows ``i + oy`` and columns ``j + ox``, i < h, j < w (a view)."""
    iy, ix = int(math.floor(oy + 0.5)), int(math.floor(ox + 0.5))
    return src[iy:iy + h, ix:ix + w]


def working_grid(height: int, width: int, spacing_px: float,
                 px_per_spacing: float = DEFAULT_PX_PER_SPACING) -> tuple[int, int]:
    """(h, w) cells of the working grid over an (H, W) print grid: about ``px_per_spacing``
    cells per layer spacing, never finer than the print grid."""
    cell = max(1.0, float(spacing_px) / float(px_per_spacing))
    return max(1, int(round(height / cell))), max(1, int(round(width / cell)))



@dataclass
class ShearedFrame:
    """The working frame of the lit fraction's integral (shared with its adjoint).

    Attributes
    ----------
    offsets : (N, 2) float
        Directions, lateral offset per mm of depth.
    shift : (L, N, 2) float
        Each layer's shift per direction, working cells (x, y).
    reach, pad : int
        Margin of the sheared frame and of the padded clear frames, cells.
    region : (r0, r1, c0, c1)
        Working cells that can be shaded: those with ink in front, grown by the reach.
    clear : dict int -> (hh + 2 reach + 2 pad, ww + 2 reach + 2 pad) float32
        ``1 - alpha`` of every occluding layer on the padded frame.
    first : int
        The first occluding layer.
    """

    offsets: np.ndarray
    shift: np.ndarray
    reach: int
    pad: int
    region: tuple
    clear: dict
    first: int


def sheared_frame(coarse: np.ndarray, z: np.ndarray, pitch_mm: float, shape: tuple[int, int], cone_rad: float,
                  directions: int) -> ShearedFrame:
    """The frame of :func:`lit_fraction` for coverage ``coarse`` (L, h, w) on the working grid of a
    print grid of ``shape``; at least one layer in front of the last has ink."""
    L, h, w = coarse.shape
    H, W = shape
    ink = coarse[:-1].max(axis=0) > 0
    # only the region that has ink in front, grown by the farthest reach of a shadow, is dark
    offsets = sunflower_offsets(int(directions), float(cone_rad))
    cell_mm = np.array([W / w, H / h]) * float(pitch_mm)  # working cell size along x and y
    shift = (z - z[0])[:, None, None] * offsets[None, :, :] / cell_mm  # (L, N, 2) cells
    reach = int(math.ceil(float(np.abs(shift).max()))) + 2
    rows, cols = np.flatnonzero(ink.any(axis=1)), np.flatnonzero(ink.any(axis=0))
    r0, r1 = max(0, rows[0] - reach), min(h, rows[-1] + 1 + reach)
    c0, c1 = max(0, cols[0] - reach), min(w, cols[-1] + 1 + reach)
    hh, ww = r1 - r0, c1 - c0
    pad = reach + 1
    occluders = [k for k in range(L - 1) if coarse[k].any()]
    clear = {}
    for k in occluders:  # 1 - alpha on a frame padded so every sheared read stays inside
        t = np.ones((hh + 2 * reach + 2 * pad, ww + 2 * reach + 2 * pad), np.float32)
        t[reach + pad:reach + pad + hh, reach + pad:reach + pad + ww] -= coarse[k, r0:r1, c0:c1]
        clear[k] = t
    return ShearedFrame(offsets, shift, reach, pad, (r0, r1, c0, c1), clear, occluders[0])


def lit_fraction(alpha: np.ndarray, z_mm, pitch_mm: float, cone_rad: float,
                 directions: int = DEFAULT_DIRECTIONS, px_per_spacing: float = DEFAULT_PX_PER_SPACING,
                 progress: Progress | None = None) -> LitFraction:
    """Cosine-weighted fraction of the room light inside the critical cone that reaches each
    layer past every layer in front of it (DESIGN 4.8).

    Parameters
    ----------
    alpha : (L, H, W) float in [0, 1]
        Ink coverage per layer, front to back. Outside the image counts as clear.
    z_mm : (L,) float
        Depth of each layer's ink plane, mm, increasing.
    pitch_mm : float
        Print pixel size, mm.
    cone_rad : float
        Half angle of the light cone inside the medium (the critical angle), radians.
    directions : int
        Number of directions in the sample set.
    px_per_spacing : float
        Working-grid cells per layer spacing.
    progress : callable(stage, done, total), optional

    Returns
    -------
    LitFraction
    """
    alpha = np.asarray(alpha)
    if alpha.ndim != 3:
        raise ValueError(f"expected (L, H, W) coverage, got shape {alpha.shape}")
    L, H, W = alpha.shape
    z = np.asarray(z_mm, np.float64)
    if z.shape != (L,):
        raise ValueError(f"{L} layers but {z.size} depths")
    if L > 1 and not np.all(np.diff(z) > 0):
        raise ValueError("layer depths must increase from front to back")
    spacing_mm = float(np.mean(np.diff(z))) if L > 1 else float(pitch_mm)
    h, w = working_grid(H, W, spacing_mm / float(pitch_mm), px_per_spacing)
    lit = np.ones((L, h, w), np.float32)
    if L == 1 or not np.any(alpha[:-1]):
        return LitFraction(lit, (H, W), int(directions))
    coarse = np.stack([area_resize(alpha[k], h, w) for k in range(L)])
    frame = sheared_frame(coarse, z, pitch_mm, (H, W), cone_rad, directions)
    offsets, shift, reach, pad, clear = frame.offsets, frame.shift, frame.reach, frame.pad, frame.clear
    r0, r1, c0, c1 = frame.region
    hh, ww = r1 - r0, c1 - c0
    first = frame.first

    def accumulate(directions_range: range) -> np.ndarray:
        """The sum over some directions of the light getting through to every layer."""
        total = np.zeros((L, hh, ww), np.float32)
        for n in directions_range:
            through = None  # C on the sheared grid (hh + 2 reach, ww + 2 reach); None while all clear
            for k in range(first + 1, L):
                j = k - 1
                if j in clear:
                    sy, sx = shift[j, n, 1], shift[j, n, 0]
                    t = _slice(clear[j], pad + sy, pad + sx, hh + 2 * reach, ww + 2 * reach)
                    if through is None:
                        through = t.copy()
                    else:
                        through *= t
                sy, sx = shift[k, n, 1], shift[k, n, 0]
                total[k] += _slice(through, reach - sy, reach - sx, hh, ww)
        return total

    # the directions in chunks on every core (NumPy releases the GIL in the products and sums);
    # the chunks are summed in order, so the result does not depend on the number of threads
    count = offsets.shape[0]
    chunk = max(1, math.ceil(count / 16))
    chunks = [range(a, min(a + chunk, count)) for a in range(0, count, chunk)]
    total = np.zeros((L, hh, ww), np.float32)
    with ThreadPoolExecutor(max_workers=available_cores()) as pool:
        for i, part in enumerate(pool.map(accumulate, chunks)):
            total += part
            if progress is not None:
                progress("lit fraction", chunks[i].stop, count)
    lit[first + 1:, r0:r1, c0:c1] = total[first + 1:] / np.float32(offsets.shape[0])
    np.clip(lit, 0.0, 1.0, out=lit)
    return LitFraction(lit, (H, W), int(directions))
