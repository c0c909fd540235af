"""Finding the chart in a scan from its fiducial discs: geometry only, never patch colour.

1. Grey image (mean of the sRGB channels), lightly smoothed.
2. Adaptive threshold: a pixel is dark when it lies below ``(1 - f)`` times the local white (the
   smoothed local maximum over a large window, a fifth of the frame: the underbase around the
   discs), for several fractions ``f`` from 8% to 45%; so uneven light and the airlight haze (which
   lifts the discs towards grey but keeps them darker than the white around them) are handled by
   relative levels, and a dark background next to the chart does not set the level. Blobs found at
   several levels are merged (the roundest is kept); each blob's radius is then re-measured at the
   level halfway between its inside and the white around it.
3. Connected components (scipy.ndimage); keep the round ones: moderate eccentricity and no pixel
   beyond the equivalent ellipse (a square's corners stick out by 22%), and standing alone in a
   white ring (the fiducials' quiet zone; small blurred patches have neighbours close by).
4. Match the layout's fiducial pattern: the biggest disc and the one farthest from it fix a
   similarity (no mirror: a scan is not mirrored); the other discs must be found where predicted;
   a normalised DLT homography through all of them must reproject within a fraction of a disc
   radius, and every disc's size must agree with the homography's local scale (that is what tells
   the rotations apart). The best-scoring hypothesis wins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ScanError

__all__ = ["ChartNotFound", "Located", "locate_chart", "fit_homography", "apply_homography",
           "local_scale_px_per_mm", "find_dark_blobs"]

_FRACTIONS = (0.08, 0.14, 0.22, 0.32, 0.45)  # dark: below (1 - f) x the local white
_MIN_AREA_PX = 20
_MAX_ECC = 0.35          # smallest eigenvalue ratio (minor/major axis 0.59): perspective squashes
_MAX_RING_DARK = 0.2      # fiducials: at most this much of the ring around them is dark
_MAX_ELLIPSE_D = 2.25    # max Mahalanobis distance of a blob pixel (ellipse edge: 2.0, square: 2.45)


class ChartNotFound(ScanError):
    """The chart's fiducial pattern is not in the scan."""


@dataclass
class Located:
    """Where the chart is in a scan.

    Attributes
    ----------
    homography : (3, 3)
        Chart mm (x, y, 1) -> scan pixel (col, row, 1); pixel centres at integer coordinates.
    fiducials_px : (n, 2)
        Found centres (col, row), in the layout's fiducial order.
    residual_px : float
        RMS reprojection error of the fiducials through ``homography``.
    """

    homography: np.ndarray
    fiducials_px: np.ndarray
    residual_px: float


# --- homography ---------------------------------------------------------------------------------

def _normaliser(p: np.ndarray) -> np.ndarray:
    c = p.mean(axis=0)
    d = np.sqrt(((p - c) ** 2).sum(axis=1)).mean()
    s = np.sqrt(2) / d if d > 0 else 1.0
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1]], np.float64)


def fit_homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares homography src -> dst (each (n >= 4, 2)) by the normalised DLT (Hartley)."""
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    Ts, Td = _normaliser(src), _normaliser(dst)
    s = np.c_[src, np.ones(len(src))] @ Ts.T
    d = np.c_[dst, np.ones(len(dst))] @ Td.T
    rows = []
    for (x, y, _), (u, v, _) in zip(s, d):
        rows.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        rows.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
    _, _, vt = np.linalg.svd(np.asarray(rows))
    Hn = vt[-1].reshape(3, 3)
    H = np.linalg.inv(Td) @ Hn @ Ts
    return H / H[2, 2]


def apply_homography(H: np.ndarray, pts) -> np.ndarray:
    """Map (..., 2) points through H."""
    pts = np.asarray(pts, np.float64)
    q = np.concatenate([pts, np.ones(pts.shape[:-1] + (1,))], axis=-1) @ np.asarray(H).T
    return q[..., :2] / q[..., 2:3]


def local_scale_px_per_mm(H: np.ndarray, xy_mm) -> float:
    """sqrt |det J| of the homography at a chart point: px per mm there."""
    x, y = float(xy_mm[0]), float(xy_mm[1])
    e = 1e-3
    p = apply_homography(H, np.array([[x, y], [x + e, y], [x, y + e]]))
    J = np.c_[p[1] - p[0], p[2] - p[0]] / e
    return float(np.sqrt(abs(np.linalg.det(J))))


# --- blobs --------------------------------------------------------------------------------------

def find_dark_blobs(scan: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (m, 2) (col, row) and equivalent radii (m,) of round dark blobs in a scan."""
    from scipy import ndimage

    scan = np.asarray(scan, np.float32)
    H, W = scan.shape[:2]
    grey = scan.mean(axis=2) if scan.ndim == 3 else scan
    grey = ndimage.gaussian_filter(grey, 1.0)
    win = max(15, min(H, W) // 5) | 1
    # local white: the brightest level around (the chart's underbase between patches), smoothed
    white = ndimage.uniform_filter(ndimage.maximum_filter(grey, win, mode="nearest"), win // 2 | 1)
    rr, cc = np.mgrid[0:H, 0:W]
    found_c: list[np.ndarray] = []
    found_r: list[float] = []
    found_q: list[float] = []
    for f in _FRACTIONS:
        mask = grey < white * (1.0 - f)
        labels, n = ndimage.label(mask)
        if n == 0:
            continue
        idx = labels.ravel()
        area = np.bincount(idx, minlength=n + 1).astype(np.float64)
        keep = (area >= _MIN_AREA_PX) & (area <= 0.05 * H * W)
        keep[0] = False
        if not keep.any():
            continue
        sel = keep[labels]
        lab = labels[sel]
        x, y = cc[sel].astype(np.float64), rr[sel].astype(np.float64)
        sx = np.bincount(lab, x, n + 1)
        sy = np.bincount(lab, y, n + 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            mx, my = sx / area, sy / area
            dx, dy = x - mx[lab], y - my[lab]
            cxx = np.bincount(lab, dx * dx, n + 1) / area + 1 / 12
            cyy = np.bincount(lab, dy * dy, n + 1) / area + 1 / 12
            cxy = np.bincount(lab, dx * dy, n + 1) / area
            det = cxx * cyy - cxy ** 2
            # Mahalanobis distance of every pixel from its blob's centre
            d2 = (cyy[lab] * dx * dx - 2 * cxy[lab] * dx * dy + cxx[lab] * dy * dy) / det[lab]
        dmax = np.zeros(n + 1)
        np.maximum.at(dmax, lab, d2)
        dmax = np.sqrt(dmax)
        tr = cxx + cyy
        disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0))
        l1, l2 = tr / 2 + disc, tr / 2 - disc
        for i in np.nonzero(keep)[0]:
            if l2[i] <= 0 or l2[i] / l1[i] < _MAX_ECC or dmax[i] > _MAX_ELLIPSE_D:
                continue
            c = np.array([mx[i], my[i]])
            r = float(np.sqrt(area[i] / np.pi))
            # the same blob seen at another threshold: keep the roundest
            dup = [j for j, cj in enumerate(found_c) if np.hypot(*(cj - c)) < 0.5 * max(r, found_r[j])]
            if dup:
                j = dup[0]
                if dmax[i] < found_q[j]:
                    found_c[j], found_r[j], found_q[j] = c, r, float(dmax[i])
                continue
            found_c.append(c)
            found_r.append(r)
            found_q.append(float(dmax[i]))
    if not found_c:
        return np.zeros((0, 2)), np.zeros(0)
    centres = np.array(found_c)
    radii = np.array([_half_level_radius(grey, c, r) for c, r in zip(centres, found_r)])
    # the fiducials stand alone in a white quiet zone (at least 0.7 radius wide); patches blurred
    # into round blobs in a small scan have their neighbours at a gutter's distance
    alone = np.array([_ring_dark_fraction(grey, white, c, r) <= _MAX_RING_DARK
                      for c, r in zip(centres, radii)], bool)
    return centres[alone], radii[alone]


def _ring_dark_fraction(grey, white, c, r) -> float:
    """Fraction of the ring 1.4 r .. 1.65 r around a blob darker than 75% of the local white."""
    H, W = grey.shape
    x0, x1 = max(0, int(c[0] - 1.7 * r)), min(W, int(c[0] + 1.7 * r) + 2)
    y0, y1 = max(0, int(c[1] - 1.7 * r)), min(H, int(c[1] + 1.7 * r) + 2)
    yy, xx = np.mgrid[y0:y1, x0:x1]
    d = np.hypot(xx - c[0], yy - c[1])
    ring = (d >= 1.4 * r) & (d <= 1.65 * r)
    if ring.sum() < 8:
        return 1.0
    return float(np.mean(grey[y0:y1, x0:x1][ring] < 0.75 * white[y0:y1, x0:x1][ring]))


def _half_level_radius(grey: np.ndarray, c: np.ndarray, r: float) -> float:
    """Radius of a dark disc at the level halfway between its inside and the white around it, so
    that it does not depend on which threshold found the blob (the discs' contrast differs with
    light and haze)."""
    H, W = grey.shape
    for _ in range(2):
        x0, x1 = max(0, int(c[0] - 1.8 * r)), min(W, int(c[0] + 1.8 * r) + 2)
        y0, y1 = max(0, int(c[1] - 1.8 * r)), min(H, int(c[1] + 1.8 * r) + 2)
        g = grey[y0:y1, x0:x1]
        yy, xx = np.mgrid[y0:y1, x0:x1]
        d = np.hypot(xx - c[0], yy - c[1])
        inner, ring = g[d < 0.5 * r], g[(d > 1.25 * r) & (d < 1.7 * r)]
        if inner.size < 3 or ring.size < 3:
            return r
        mid = 0.5 * (np.median(inner) + np.percentile(ring, 75))
        n = np.count_nonzero((g < mid) & (d < 1.35 * r))
        r_new = float(np.sqrt(n / np.pi))
        if not 0.6 * r < r_new < 1.6 * r:
            return r
        r = r_new
    return r


# --- matching -----------------------------------------------------------------------------------

def _match(P: np.ndarray, rad: np.ndarray, Q: np.ndarray, R: np.ndarray):
    """Best assignment of candidates (P, rad) to layout fiducials (Q mm, R mm), or None."""
    n, m = len(Q), len(P)
    i0 = int(np.argmax(R))
    i1 = int(np.argmax(np.hypot(*(Q - Q[i0]).T)))
    others = [i for i in range(n) if i not in (i0, i1)]
    qa, qb = complex(*Q[i0]), complex(*Q[i1])
    best = None
    for a in range(m):
        for b in range(m):
            if a == b:
                continue
            ratio = (rad[a] / rad[b]) / (R[i0] / R[i1])
            if not 0.5 < ratio < 2.0:
                continue
            pa, pb = complex(*P[a]), complex(*P[b])
            z = (pb - pa) / (qb - qa)          # rotation + scale (no mirror)
            s = abs(z)
            if not 0.5 < rad[a] / (R[i0] * s) < 2.0:
                continue
            tol = 0.2 * abs(pb - pa)
            assign = {i0: a, i1: b}
            used = {a, b}
            for i in others:
                pred = pa + z * (complex(*Q[i]) - qa)
                d = np.hypot(P[:, 0] - pred.real, P[:, 1] - pred.imag)
                d[list(used)] = np.inf
                rel = rad / (R[i] * s)
                d[(rel < 0.5) | (rel > 2.0)] = np.inf     # a mark of the wrong size
                j = int(np.argmin(d))
                if d[j] > tol:
                    break
                assign[i] = j
                used.add(j)
            else:
                idx = np.array([assign[i] for i in range(n)])
                Hm = fit_homography(Q, P[idx])
                proj = apply_homography(Hm, Q)
                res = float(np.sqrt(((proj - P[idx]) ** 2).sum(axis=1).mean()))
                scales = np.array([local_scale_px_per_mm(Hm, q) for q in Q])
                size = rad[idx] / (R * scales)
                r_px = float(np.min(R * scales))
                if res > max(1.5, 0.15 * r_px) or size.min() < 0.65 or size.max() > 1.5 \
                        or size.max() / size.min() > 1.35 or not _proper(Hm, Q):
                    continue
                score = res / r_px + abs(np.log(size.max() / size.min()))
                if best is None or score < best[0]:
                    best = (score, Hm, idx, res)
    return best


def _proper(H: np.ndarray, Q: np.ndarray) -> bool:
    """The homography keeps orientation (no mirror) and stays finite over the fiducials' hull:
    w > 0 and det J > 0 at every fiducial and at the centre."""
    pts = np.vstack([Q, Q.mean(axis=0)])
    w = np.c_[pts, np.ones(len(pts))] @ H[2]
    if not (np.all(w > 0) or np.all(w < 0)):
        return False
    e = 1e-3
    for x, y in pts:
        p = apply_homography(H, np.array([[x, y], [x + e, y], [x, y + e]]))
        if np.linalg.det(np.c_[p[1] - p[0], p[2] - p[0]]) <= 0:
            return False
    return True


def locate_chart(scan: np.ndarray, layout: dict, *, source: str = "scan") -> Located:
    """Find the chart described by ``layout`` in ``scan`` ((H, W, 3) sRGB in [0, 1]).

    ``source`` names the scan (its file) in errors. Raises :class:`ChartNotFound`
    ("<source>: no chart found: ...") when the fiducial pattern is absent.
    """
    scan = np.asarray(scan, np.float32)
    if scan.ndim != 3 or scan.shape[2] < 3 or min(scan.shape[:2]) < 16:
        raise ChartNotFound(f"{source}: no chart found: not an (H, W, 3) image")
    Q = np.array([f["centre_mm"] for f in layout["fiducials"]], np.float64)
    R = np.array([f["radius_mm"] for f in layout["fiducials"]], np.float64)
    P, rad = find_dark_blobs(scan[..., :3])
    if len(P) < len(Q):
        raise ChartNotFound(f"{source}: no chart found: {len(P)} round dark marks, the chart has "
                            f"{len(Q)} fiducial discs")
    if len(P) > 80:  # keep the biggest: the fiducials are the largest round marks on the chart
        keep = np.argsort(-rad)[:80]
        P, rad = P[keep], rad[keep]
    best = _match(P, rad, Q, R)
    if best is None:
        raise ChartNotFound(f"{source}: no chart found: {len(P)} round dark marks but none match "
                            "the fiducial pattern (sizes and spacing)")
    _, Hm, idx, res = best
    found = P[idx].copy()
    # refine: under perspective a disc's image is an ellipse whose centroid is not the image of the
    # disc's centre; take the offset from the current fit and refit (twice is plenty)
    target = found
    for _ in range(2):
        bias = np.array([_projected_disc_centroid(Hm, q, r) for q, r in zip(Q, R)]) \
            - apply_homography(Hm, Q)
        target = found - bias
        Hm = fit_homography(Q, target)
    res = float(np.sqrt(((apply_homography(Hm, Q) - target) ** 2).sum(axis=1).mean()))
    return Located(homography=Hm, fiducials_px=found, residual_px=res)


def _projected_disc_centroid(H: np.ndarray, centre, radius: float, n: int = 90) -> np.ndarray:
    """Area centroid of the image of a disc (centre, radius in mm) through H, px."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    p = apply_homography(H, np.c_[centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)])
    x, y = p[:, 0], p[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cr = x * y1 - x1 * y
    a = cr.sum() / 2
    return np.array([((x + x1) * cr).sum(), ((y + y1) * cr).sum()]) / (6 * a)
