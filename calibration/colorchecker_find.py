"""Finding a ColorChecker Classic (4 x 6 patches) in a photograph, without given corners.

The design follows colour-science's ``colour-checker-detection`` (segmentation: square swatches,
clustered into the chart's grid), written with numpy/scipy because that package needs OpenCV
(and OpenImageIO), which this project does not carry:

1. Work on a copy at most :data:`WORK_PX` px on its long side (block means).
2. Swatches are flat: pixels whose colour gradient (Gaussian-smoothed Sobel of the sRGB values,
   all channels) is below a threshold, tried at a few levels relative to the image's own noise.
   Each connected flat region is a candidate; a swatch is nearly square: its area fills at least
   85% of its minimum-area rectangle (a disc fills 79%), the rectangle's sides are within 0.6-1
   of each other (perspective), and the region fills its convex hull (solidity >= 0.9).
3. Swatches of similar size whose centres are about one pitch apart are linked; the largest
   linked group is the chart. A lattice is grown from the swatch nearest its centre: every swatch
   gets integer grid coordinates, predicted through a homography refitted as the lattice grows
   (so perspective is followed).
4. The lattice must fit in 6 x 4 (or 4 x 6, the chart turned by 90 degrees). Every rotation and,
   when swatches are missing at an edge, every placement of the found lattice in the grid is a
   hypothesis; each is scored by how well one affine colour transform (3 x 3 and an offset, in
   linear light) maps its 24 sampled patches onto the reference colours. A colour cast or an
   exposure change is such a transform, so the score does not depend on either; only the order
   of the patches decides (colour-checker-detection's issue #73: a cast flipped its orientation).
   The best hypothesis must beat the next by a margin, or the chart is refused as ambiguous.

The result is the four outer corners of the patch grid in the order
:func:`calibration.colorchecker.read_colorchecker` takes them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .colorchecker import COLS, GRID_H, GRID_W, PATCH, ROWS, reference_srgb
from .detect import apply_homography, fit_homography
from .errors import ScanError

__all__ = ["ColorCheckerNotFound", "FoundChecker", "find_colorchecker", "WORK_PX"]

WORK_PX = 1440
_GRAD_LEVELS = (3.0, 5.0, 8.0, 12.0)   # flat: gradient below this many noise levels
_MIN_FILL, _MIN_ASPECT, _MIN_SOLIDITY = 0.85, 0.6, 0.9
_MARGIN = 0.8                          # best score must be below 0.8 x the next best


class ColorCheckerNotFound(ScanError):
    """No ColorChecker Classic in the image (the message says what was seen)."""


@dataclass(frozen=True)
class FoundChecker:
    """A ColorChecker found in an image.

    Attributes
    ----------
    corners_px : (4, 2) float
        Outer corners of the patch grid (x, y; pixel (0, 0) spans [0, 1)): top-left (dark
        skin), top-right (bluish green), bottom-right (black), bottom-left (white).
    swatches : int
        Swatches found (of 24).
    score, runner_up : float
        rms residual (linear) of the best orientation's colour fit, and of the next best.
    """

    corners_px: np.ndarray
    swatches: int
    score: float
    runner_up: float


def _work_copy(image: np.ndarray) -> tuple[np.ndarray, int]:
    h, w = image.shape[:2]
    f = max(1, int(np.ceil(max(h, w) / WORK_PX)))
    if f == 1:
        return image.astype(np.float32), 1
    hh, ww = h // f, w // f
    a = image[: hh * f, : ww * f].astype(np.float32).reshape(hh, f, ww, f, 3).mean(axis=(1, 3))
    return a, f


def _gradient(img: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    g = np.zeros(img.shape[:2], np.float32)
    for c in range(3):
        s = ndimage.gaussian_filter(img[..., c], 1.0)
        g += ndimage.sobel(s, 0) ** 2 + ndimage.sobel(s, 1) ** 2
    return np.sqrt(g) / 8.0   # sobel's gain is 8 for a unit ramp across its 3 x 3 window


def _min_area_rect(pts: np.ndarray) -> tuple[float, float, float]:
    """(area, short side, long side) of the minimum-area rectangle around points (k, 2)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = pts[ConvexHull(pts).vertices]
    except (QhullError, ValueError):
        return 0.0, 0.0, 0.0
    best = (np.inf, 0.0, 0.0)
    for k in range(len(hull)):
        e = hull[(k + 1) % len(hull)] - hull[k]
        n = np.hypot(*e)
        if n == 0:
            continue
        u = e / n
        p = hull @ np.array([[u[0], -u[1]], [u[1], u[0]]])
        a, b = np.ptp(p[:, 0]) + 1, np.ptp(p[:, 1]) + 1   # +1: pixels have size
        if a * b < best[0]:
            best = (a * b, min(a, b), max(a, b))
    return best


def _hull_area(pts: np.ndarray) -> float:
    from scipy.spatial import ConvexHull, QhullError

    try:
        return float(ConvexHull(pts).volume)
    except (QhullError, ValueError):
        return 0.0


def _swatches(img: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """Candidate swatches: (centre (x, y) in work px with pixel k spanning [k, k+1), side)."""
    from scipy import ndimage

    h, w = img.shape[:2]
    grad = _gradient(img)
    noise = float(np.median(grad)) + 1e-4
    found: list[tuple[np.ndarray, float]] = []
    min_area, max_area = 64, 0.08 * h * w
    for level in _GRAD_LEVELS:
        flat = ndimage.binary_opening(grad < level * noise, iterations=1)
        labels, n = ndimage.label(flat)
        if n == 0:
            continue
        areas = np.bincount(labels.ravel(), minlength=n + 1)
        objects = ndimage.find_objects(labels)
        for i in np.nonzero((areas >= min_area) & (areas <= max_area))[0]:
            if i == 0:
                continue
            sl = objects[i - 1]
            ys, xs = np.nonzero(labels[sl] == i)
            pts = np.c_[xs + sl[1].start, ys + sl[0].start].astype(np.float64)
            rect, short, long_ = _min_area_rect(pts)
            if rect <= 0 or areas[i] / rect < _MIN_FILL or short / long_ < _MIN_ASPECT:
                continue
            hull = _hull_area(pts + 0.5)
            if hull <= 0 or areas[i] / (hull + short + long_ + 1) < _MIN_SOLIDITY:
                continue
            c = pts.mean(axis=0) + 0.5
            side = float(np.sqrt(areas[i]))
            if any(np.hypot(*(c - fc)) < 0.5 * max(side, fs) for fc, fs in found):
                continue  # the same swatch at another level
            found.append((c, side))
    return found


def _linked_group(cands: list[tuple[np.ndarray, float]]) -> list[int]:
    """The largest group of similar-sized candidates about one pitch from a neighbour."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(cands)
    if n == 0:
        return []
    C = np.array([c for c, _ in cands])
    S = np.array([s for _, s in cands])
    D = np.hypot(*(C[:, None, :] - C[None, :, :]).transpose(2, 0, 1))
    ratio = S[:, None] / S[None, :]
    mean_s = (S[:, None] + S[None, :]) / 2
    link = (ratio > 0.7) & (ratio < 1.43) & (D > 0.95 * mean_s) & (D < 1.6 * mean_s)
    k, lab = connected_components(csr_matrix(link), directed=False)
    sizes = np.bincount(lab, minlength=k)
    best = int(np.argmax(sizes))
    return [i for i in range(n) if lab[i] == best]


def _grow_lattice(C: np.ndarray, pitch: float) -> dict[int, tuple[int, int]]:
    """Integer lattice coordinates for swatch centres C (m, 2), grown from the most central."""
    m = len(C)
    o = int(np.argmin(np.hypot(*(C - C.mean(axis=0)).T)))
    d = C - C[o]
    dist = np.hypot(*d.T)
    near = [j for j in np.argsort(dist) if j != o and dist[j] < 1.5 * pitch]
    if not near:
        return {o: (0, 0)}
    u = d[near[0]] / dist[near[0]]
    v = np.array([-u[1], u[0]])
    coords = {o: (0, 0)}
    for j in near:                                   # first ring: the local axes
        a, b = d[j] @ u / pitch, d[j] @ v / pitch
        if abs(a - round(a)) < 0.3 and abs(b - round(b)) < 0.3 and abs(round(a)) + abs(round(b)) == 1:
            coords[j] = (int(round(a)), int(round(b)))
    for _ in range(12):
        keys = list(coords)
        src = np.array([coords[k] for k in keys], float)
        dst = C[keys]
        if len(keys) >= 6 and np.linalg.matrix_rank(np.c_[src, np.ones(len(src))]) == 3:
            H = fit_homography(src, dst)
        else:                                        # affine from the axes until enough points
            H = np.array([[u[0] * pitch, v[0] * pitch, C[o][0]], [u[1] * pitch, v[1] * pitch, C[o][1]],
                          [0, 0, 1]])
        ii, jj = np.mgrid[-7:8, -7:8]
        grid = np.c_[ii.ravel(), jj.ravel()].astype(float)
        pred = apply_homography(H, grid)
        changed = False
        for k in range(m):
            dd = np.hypot(*(pred - C[k]).T)
            g = int(np.argmin(dd))
            local = pitch * 0.3
            if dd[g] < local:
                cell = (int(grid[g][0]), int(grid[g][1]))
                if coords.get(k) != cell and cell not in [coords[q] for q in coords if q != k]:
                    coords[k] = cell
                    changed = True
        if not changed:
            break
    return coords


def _sample_centres(img: np.ndarray, pts: np.ndarray, half: float) -> np.ndarray:
    """Mean colour of a (2 half + 1)^2 box at each point (x, y), (k, 3)."""
    h, w = img.shape[:2]
    out = np.zeros((len(pts), 3))
    r = max(1, int(half))
    for i, (x, y) in enumerate(pts):
        cx, cy = int(np.clip(np.floor(x), 0, w - 1)), int(np.clip(np.floor(y), 0, h - 1))
        box = img[max(0, cy - r): cy + r + 1, max(0, cx - r): cx + r + 1].reshape(-1, 3)
        out[i] = np.median(box, axis=0)
    return out


def _colour_residual(srgb: np.ndarray, ref_lin: np.ndarray) -> float:
    """rms residual of the best affine map (3 x 3 + offset, linear light) from the samples to
    the reference."""
    from fab.colour import srgb_to_linear

    X = np.c_[srgb_to_linear(np.clip(srgb, 0, 1)), np.ones(len(srgb))]
    coef, *_ = np.linalg.lstsq(X, ref_lin, rcond=None)
    return float(np.sqrt(np.mean((X @ coef - ref_lin) ** 2)))


def _hypotheses(lat: np.ndarray):
    """(name, map lattice (k, 2) -> chart (col, row)) for every rotation and placement."""
    lo = lat.min(axis=0)
    span = lat.max(axis=0) - lo + 1
    rel = lat - lo
    out = []
    for turned in (False, True):              # turned: lattice i runs along chart rows
        cols_span, rows_span = (span[1], span[0]) if turned else (span[0], span[1])
        if cols_span > COLS or rows_span > ROWS:
            continue
        for flip in (False, True):            # 180 degrees
            for oc in range(COLS - cols_span + 1):
                for orow in range(ROWS - rows_span + 1):
                    a, b = (rel[:, 1], rel[:, 0]) if turned else (rel[:, 0], rel[:, 1])
                    if turned:                 # 90 degrees: i down the rows, j against the columns
                        a = cols_span - 1 - a
                    if flip:
                        a, b = cols_span - 1 - a, rows_span - 1 - b
                    out.append(np.c_[a + oc, b + orow])
    return out


def find_colorchecker(image: np.ndarray, *, source: str = "image") -> FoundChecker:
    """Find a ColorChecker Classic in ``image`` ((H, W, 3) float sRGB in [0, 1]).

    Raises
    ------
    ColorCheckerNotFound
        "<source>: no ColorChecker found: ..." (too few swatches, a grid that is not 4 x 6, or an
        orientation the colours cannot settle).
    """
    from fab.colour import srgb_to_linear

    img = np.asarray(image, np.float32)[..., :3]
    work, f = _work_copy(img)
    cands = _swatches(work)
    group = _linked_group(cands)
    if len(group) < 12:
        raise ColorCheckerNotFound(f"{source}: no ColorChecker found: {len(group)} square swatches in "
                                   "a grid (at least 12 of the 24 must show; give --corners)")
    C = np.array([cands[i][0] for i in group])
    S = np.array([cands[i][1] for i in group])
    D = np.hypot(*(C[:, None, :] - C[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(D, np.inf)
    pitch = float(np.median(D.min(axis=1)))
    coords = _grow_lattice(C, pitch)
    keys = sorted(coords)
    lat = np.array([coords[k] for k in keys])
    if len(keys) < 12:
        raise ColorCheckerNotFound(f"{source}: no ColorChecker found: only {len(keys)} swatches "
                                   "line up in a grid (give --corners)")
    ref_lin = srgb_to_linear(reference_srgb())
    scored = []
    for chart_xy in _hypotheses(lat):
        H = fit_homography(chart_xy + PATCH / 2, C[keys])
        centres = apply_homography(H, np.array([[c + PATCH / 2, r + PATCH / 2]
                                                for r in range(ROWS) for c in range(COLS)]))
        srgb = _sample_centres(work, centres - 0.5, 0.2 * float(np.median(S)))
        scored.append((_colour_residual(srgb, ref_lin), H))
    if not scored:
        span = lat.max(axis=0) - lat.min(axis=0) + 1
        raise ColorCheckerNotFound(f"{source}: no ColorChecker found: the swatches form a "
                                   f"{span[0]} x {span[1]} grid, not 6 x 4 (give --corners)")
    scored.sort(key=lambda t: t[0])
    best, H = scored[0]
    second = scored[1][0] if len(scored) > 1 else np.inf
    if not best < _MARGIN * second:
        raise ColorCheckerNotFound(f"{source}: a 4 x 6 grid of swatches was found but its "
                                   f"orientation is ambiguous (colour fit {best:.3f} against "
                                   f"{second:.3f}); give --corners")
    corners = apply_homography(H, np.array([[0, 0], [GRID_W, 0], [GRID_W, GRID_H], [0, GRID_H]],
                                           float)) * f
    return FoundChecker(corners_px=corners, swatches=len(keys), score=best, runner_up=second)
