"""Halftoning: ink coverage in [0, 1] -> bool dot planes (True = deposit).

Two methods, chosen by name through :data:`HALFTONES` (``printer.halftone``):

``"error-diffusion"``
    Floyd-Steinberg with serpentine scanning (alternate rows run right to left, which removes
    the diagonal "worms" of raster order). Keeps the finest detail and the lowest noise at every
    scale. Row by row: the sequential part (the 7/16 carried to the next pixel) is a tight
    scalar loop over Python floats, the 3/16, 5/16, 1/16 spread to the next row is numpy; only
    the bounding box of the nonzero coverage is diffused (its edge absorbs error, as the image
    edge does) and rows with neither coverage nor incoming error are skipped. About 2 s for
    3600 x 3600 of full coverage.
``"blue-noise"`` (the module default, :data:`DEFAULT`)
    A threshold against a 128 x 128 void-and-cluster mask (Ulichney 1993, Gaussian sigma 1.5,
    generated once per process with a fixed seed, under 1 s, and tiled). Each dot depends
    only on its own coverage and position, so the result is deterministic, trivially parallel
    (a band of rows, given its first row ``row0``, is those rows of the whole plane) and free
    of error diffusion's start-up delay at the edges of small shapes (the thin rings and
    islands of multilayer layers); each ink gets its own toroidal shift and symmetry of the
    mask (``seed``), so the C, M, Y dots do not correlate. That independence is what the
    separation's Demichel model assumes (:mod:`drivers.raster.separation`), and it makes the
    colour insensitive to a few dots of misregistration between passes.

Blue noise is the default because of those two properties; error diffusion is the choice for
fine texture on large smooth areas.

**Bands.** :func:`halftone_bands` halftones a plane given as bands of rows, top to bottom, and
gives exactly the dots :func:`halftone` makes of the whole plane, so a sheet can be made a band
at a time in bounded memory: blue noise thresholds each band against its rows of the whole
plane's tiled mask (``row0``); error diffusion (:class:`ErrorDiffusion`) first reads the bands
once for the plane's nonzero box, then diffuses them in order with the error row carried from
one band to the next.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from functools import lru_cache

import numpy as np

__all__ = ["error_diffuse", "ErrorDiffusion", "nonzero_box", "blue_noise_threshold",
           "blue_noise_levels", "blue_noise_mask", "halftone", "halftone_bands", "HALFTONES",
           "DEFAULT"]

DEFAULT = "blue-noise"


def error_diffuse(coverage: np.ndarray) -> np.ndarray:
    """Floyd-Steinberg error diffusion with serpentine scanning.

    Parameters
    ----------
    coverage : (H, W) float
        Ink coverage in [0, 1] (values outside are clipped).

    Returns
    -------
    (H, W) bool
        True where a dot is deposited; the mean follows the coverage. Where coverage is 0 no dot
        is ever set (the incoming error stays below the 0.5 threshold).
    """
    full = _clipped(coverage)
    return ErrorDiffusion(nonzero_box([full])).rows(full)


def _clipped(coverage: np.ndarray) -> np.ndarray:
    """Coverage as error diffusion reads it: float64, clipped to [0, 1]."""
    return np.clip(np.asarray(coverage, dtype=np.float64), 0.0, 1.0)


Box = tuple[int, int, int, int]


def nonzero_box(bands: Iterable[np.ndarray]) -> Box | None:
    """The bounding box of the nonzero (clipped) coverage of a plane given as bands of rows.

    Parameters
    ----------
    bands : iterable of (n_k, W) float
        The plane's rows, top to bottom.

    Returns
    -------
    (row0, row1, col0, col1) or None
        Rows ``row0:row1`` and columns ``col0:col1`` of the plane hold all its nonzero values;
        None when there is none.
    """
    top, first, last, cols = 0, None, None, None
    for band in bands:
        nonzero = _clipped(band) != 0
        rows = np.flatnonzero(nonzero.any(1))
        if rows.size:
            first = top + int(rows[0]) if first is None else first
            last = top + int(rows[-1])
            any_col = nonzero.any(0)
            cols = any_col if cols is None else cols | any_col
        top += band.shape[0]
    if first is None:
        return None
    c = np.flatnonzero(cols)
    return first, last + 1, int(c[0]), int(c[-1]) + 1


class ErrorDiffusion:
    """Floyd-Steinberg with serpentine scanning, fed a plane's rows top to bottom in bands.

    Only the plane's nonzero box is diffused (its edge absorbs error, as the image edge does),
    so the box of the whole plane must be known first (:func:`nonzero_box`); the error carried
    to the next row is kept between bands, so any split into bands gives the dots of the
    whole plane. Row by row: the sequential part (the 7/16 carried to the next pixel) is a
    tight scalar loop over Python floats, the 3/16, 5/16, 1/16 spread to the next row is
    numpy; rows with neither coverage nor incoming error are skipped.

    Parameters
    ----------
    box : (row0, row1, col0, col1) or None
        The nonzero box of the whole plane (None: no dots at all).
    """

    def __init__(self, box: Box | None):
        self.box, self.next_row = box, 0
        w = 0 if box is None else box[3] - box[2]
        self.carry = np.zeros(w)              # error spread to the next row, box columns
        self._values = [0.0] * w

    def rows(self, coverage: np.ndarray) -> np.ndarray:
        """The dots of the plane's next ``n`` rows.

        Parameters
        ----------
        coverage : (n, W) float
            Coverage of the rows that follow the last band given (values outside [0, 1] are
            clipped).

        Returns
        -------
        (n, W) bool
        """
        cov = _clipped(coverage)
        out = np.zeros(cov.shape, bool)
        top, self.next_row = self.next_row, self.next_row + cov.shape[0]
        if self.box is None:
            return out
        r0, r1, c0, c1 = self.box
        for y in range(max(r0, top), min(r1, self.next_row)):
            out[y - top, c0:c1] = self._row(cov[y - top, c0:c1], bool((y - r0) & 1))
        return out

    def _row(self, coverage: np.ndarray, reverse: bool) -> np.ndarray:
        """Diffuse one row of the box (right to left when ``reverse``); returns its dots."""
        row = coverage + self.carry
        if not row.any():
            self.carry = np.zeros(row.size)
            return np.zeros(row.size, bool)
        src = (row[::-1] if reverse else row).tolist()
        values, c = self._values, 0.0
        for x in range(len(src)):   # the sequential part: v = input + 7/16 of the last error
            v = src[x] + c
            values[x] = v
            c = (v - 1.0 if v >= 0.5 else v) * 0.4375
        v = np.array(values)
        dots = v >= 0.5
        err = v - dots
        nxt = 0.3125 * err          # straight down 5/16; behind 3/16; ahead 1/16 (scan direction)
        nxt[:-1] += 0.1875 * err[1:]
        nxt[1:] += 0.0625 * err[:-1]
        if reverse:
            dots, nxt = dots[::-1], nxt[::-1]
        self.carry = nxt
        return dots


@lru_cache(maxsize=4)
def blue_noise_mask(size: int = 128, sigma: float = 1.5, seed: int = 0) -> np.ndarray:
    """Void-and-cluster rank mask.

    Parameters
    ----------
    size : int
        Side of the (toroidal) mask, pixels.
    sigma : float
        Gaussian filter of the cluster / void energy, pixels.
    seed : int
        Seed of the initial random pattern.

    Returns
    -------
    (size, size) float32
        Thresholds ``(rank + 0.5) / size**2`` in (0, 1), each value once; read-only.
    """
    n, total = size, size * size
    d = np.minimum(np.arange(n), n - np.arange(n))
    g = np.exp(-d.astype(float) ** 2 / (2 * sigma ** 2))
    kernel = np.tile(np.outer(g, g), (2, 2))                     # shifted views, no copies

    # score = energy + BIG * bit: argmax is the tightest cluster of ones, argmin the largest void
    rng = np.random.default_rng(seed)
    ones = np.zeros((n, n), bool)
    ones.flat[rng.choice(total, total // 10, replace=False)] = True
    energy = np.real(np.fft.ifft2(np.fft.fft2(ones) * np.fft.fft2(kernel[:n, :n])))
    big = 1e6
    score = energy + big * ones

    def toggle(sc: np.ndarray, p: int, on: bool) -> None:
        r, c = divmod(p, n)
        view = kernel[n - r:2 * n - r, n - c:2 * n - c]
        if on:
            sc += view
            sc.flat[p] += big
        else:
            sc -= view
            sc.flat[p] -= big

    while True:                                   # settle: tightest cluster -> largest void
        c = int(np.argmax(score))
        toggle(score, c, False)
        v = int(np.argmin(score))
        toggle(score, v, True)
        if v == c:
            break
    n_ones = int((score > big / 2).sum())
    rank = np.zeros(total, dtype=np.int64)
    sc = score.copy()
    for r in range(n_ones - 1, -1, -1):           # phase 1: remove clusters, rank down
        c = int(np.argmax(sc))
        toggle(sc, c, False)
        rank[c] = r
    for r in range(n_ones, total):                # phases 2-3: fill voids, rank up (the void of
        v = int(np.argmin(score))                 # the ones is the cluster of the zeros)
        toggle(score, v, True)
        rank[v] = r
    mask = ((rank + 0.5) / total).reshape(n, n).astype(np.float32)
    mask.flags.writeable = False
    return mask


def _tiled_mask(shape: tuple[int, int], seed: int, row0: int = 0) -> np.ndarray:
    """The blue-noise mask tiled over ``shape``, with the toroidal shift and symmetry of ``seed``.

    ``row0``: the first row's index in a taller plane, so that a band of rows ``row0 ..`` gets
    those rows of the whole plane's mask (the mask depends on the position only).
    """
    rng = np.random.default_rng(seed)
    m = blue_noise_mask()
    sym = int(rng.integers(8))
    m = np.rot90(m.T if sym & 4 else m, sym & 3)
    n = m.shape[0]
    dy, dx = (int(v) for v in rng.integers(n, size=2))
    rows = (np.arange(row0, row0 + shape[0]) + dy) % n
    cols = (np.arange(shape[1]) + dx) % n
    return np.take(np.take(m, rows, axis=0), cols, axis=1)     # = m[rows[:, None], cols]


def blue_noise_threshold(coverage: np.ndarray, seed: int = 0, row0: int = 0) -> np.ndarray:
    """Threshold coverage against the tiled blue-noise mask.

    Parameters
    ----------
    coverage : (H, W) float
        Ink coverage in [0, 1].
    seed : int
        Picks the mask's toroidal shift and one of its 8 symmetries: give every ink its own
        seed so the planes do not correlate.
    row0 : int
        Row of a taller plane that ``coverage``'s row 0 is (a band of rows ``row0 .. row0 + H``):
        the result is those rows of the whole plane's.

    Returns
    -------
    (H, W) bool
        ``coverage > threshold``: none at 0, all at 1.
    """
    cov = np.asarray(coverage, dtype=np.float32)
    return cov > _tiled_mask(cov.shape, seed, row0)


def blue_noise_levels(coverage: np.ndarray, levels: int, seed: int = 0,
                      row0: int = 0) -> np.ndarray:
    """Multi-level blue-noise halftone: coverage in [0, 1] -> dot sizes 0 .. ``levels``.

    Each dot takes ``floor(coverage * levels + 1 - t)`` for the mask threshold ``t`` in
    (0, 1), clipped to [0, levels]: between two dot sizes the larger one is chosen with the
    probability of the fraction, so the mean dot size is ``coverage * levels`` (for
    variable-dot printers, ``levels = 3``: small, medium, large; 1 is an on/off halftone like
    :func:`blue_noise_threshold`).

    Parameters
    ----------
    coverage : (H, W) float
        Ink coverage in [0, 1].
    levels : int
        The largest dot size (>= 1).
    seed : int
        As :func:`blue_noise_threshold`.
    row0 : int
        As :func:`blue_noise_threshold`: a band of rows ``row0 .. row0 + H`` of a taller plane
        gets exactly those rows of the whole plane's dots.

    Returns
    -------
    (H, W) uint8
    """
    if levels < 1:
        raise ValueError(f"levels must be >= 1, got {levels}")
    cov = np.clip(np.asarray(coverage, dtype=np.float32), 0.0, 1.0)
    t = _tiled_mask(cov.shape, seed, row0)
    return np.clip(np.floor(cov * levels + 1.0 - t), 0, levels).astype(np.uint8)


#: Name -> function(coverage, seed) -> bool plane.
HALFTONES: dict[str, Callable[[np.ndarray, int], np.ndarray]] = {
    "error-diffusion": lambda coverage, seed=0: error_diffuse(coverage),
    "blue-noise": blue_noise_threshold,
}


def halftone(coverage: np.ndarray, method: str = DEFAULT, seed: int = 0) -> np.ndarray:
    """Halftone by method name (a key of :data:`HALFTONES`); see the module docstring."""
    try:
        fn = HALFTONES[method]
    except KeyError:
        raise ValueError(f"unknown halftone {method!r}; known: {', '.join(HALFTONES)}") from None
    return fn(coverage, seed)


CoverageBands = Callable[[], Iterable[np.ndarray]]


def _blue_noise_bands(coverage_bands: CoverageBands, seed: int) -> Iterator[np.ndarray]:
    """Each band thresholded against its rows of the whole plane's mask."""
    row0 = 0
    for band in coverage_bands():
        yield blue_noise_threshold(band, seed, row0)
        row0 += band.shape[0]


def _error_diffusion_bands(coverage_bands: CoverageBands, seed: int) -> Iterator[np.ndarray]:
    """Two passes over the bands: the nonzero box, then the diffusion with its error carried."""
    diffusion = ErrorDiffusion(nonzero_box(coverage_bands()))
    for band in coverage_bands():
        yield diffusion.rows(band)


#: Name -> function(coverage bands, seed) -> dot bands, the same methods as :data:`HALFTONES`.
_BANDED: dict[str, Callable[[CoverageBands, int], Iterator[np.ndarray]]] = {
    "error-diffusion": _error_diffusion_bands,
    "blue-noise": _blue_noise_bands,
}


def halftone_bands(coverage_bands: CoverageBands, method: str = DEFAULT,
                   seed: int = 0) -> Iterator[np.ndarray]:
    """Halftone a plane given as bands of rows: the dots :func:`halftone` makes of the whole.

    Parameters
    ----------
    coverage_bands : callable () -> iterable of (n_k, W) float
        Each call gives the plane's coverage afresh, band by band, top to bottom (error
        diffusion reads it twice: once for the nonzero box, once to diffuse).
    method, seed
        As for :func:`halftone`.

    Yields
    ------
    (n_k, W) bool
        The dots of each band, in order.
    """
    try:
        fn = _BANDED[method]
    except KeyError:
        raise ValueError(f"unknown halftone {method!r}; known: {', '.join(_BANDED)}") from None
    return fn(coverage_bands, seed)
