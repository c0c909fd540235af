"""What a viewer sees first along each ray: the front-most printed pixel per output pixel and view.

The look's corrections are chosen on the pixels a viewer actually sees. Along the rays of
:func:`fab.evaluate.composite_stack` (output pixel (r, c) crosses the front plane at its centre;
each layer is sampled at its nearest pixel), the first layer whose coverage reaches one half is
what the eye takes the colour of. This module lists those pixels per view, with the layer each
comes from, and the boundaries where the visible layer changes from k to k + 1 between
neighbouring output pixels: where two layers *meet* in the view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fab.evaluate import layer_offsets, overlap_slices

__all__ = ["VisiblePixels", "visible_pixels", "layer_meetings"]

#: Coverage from which a printed pixel hides what is behind it.
OPAQUE = 0.5


@dataclass
class VisiblePixels:
    """The front-most printed pixel of every output pixel of one view.

    Attributes
    ----------
    theta_deg, phi_deg : float
    layer : (H, W) int
        Index of the visible layer, -1 where nothing printed is hit.
    rows, cols : (H, W) int
        The pixel of that layer (undefined where ``layer`` is -1).
    """

    theta_deg: float
    phi_deg: float
    layer: np.ndarray
    rows: np.ndarray
    cols: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """(H, W) bool: where a printed pixel is seen."""
        return self.layer >= 0


def visible_pixels(alpha: np.ndarray, z_mm, pitch_mm: float, theta_deg: float, phi_deg: float) -> VisiblePixels:
    """The front-most pixel with coverage of at least :data:`OPAQUE` along every ray of a view.

    Parameters
    ----------
    alpha : (L, H, W) float
        Coverage per layer.
    z_mm : (L,) float
        Layer depths, mm.
    pitch_mm : float
        Pixel size, mm.
    theta_deg, phi_deg : float
        View inside the medium (:func:`fab.evaluate.view_direction`).

    Returns
    -------
    VisiblePixels
    """
    L, h, w = alpha.shape
    layer = np.full((h, w), -1, np.int64)
    rows = np.zeros((h, w), np.int64)
    cols = np.zeros((h, w), np.int64)
    r_idx, c_idx = np.mgrid[0:h, 0:w]
    for k, (dr, dc) in enumerate(layer_offsets(z_mm, pitch_mm, theta_deg, phi_deg)):
        rs, cs = overlap_slices(h, int(dr)), overlap_slices(w, int(dc))
        if rs is None or cs is None:
            continue
        opaque = alpha[k, rs[1], cs[1]] >= OPAQUE
        free = layer[rs[0], cs[0]] < 0
        new = opaque & free
        layer[rs[0], cs[0]][new] = k
        rows[rs[0], cs[0]][new] = (r_idx[rs[0], cs[0]] + int(dr))[new]
        cols[rs[0], cs[0]][new] = (c_idx[rs[0], cs[0]] + int(dc))[new]
    return VisiblePixels(float(theta_deg), float(phi_deg), layer, rows, cols)


def layer_meetings(seen: VisiblePixels, n_layers: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Where layers k and k + 1 meet in a view: neighbouring output pixels (4-connected) of which
    one shows layer k and the other layer k + 1.

    Returns
    -------
    list of (layer, rows, cols), one per k in 0 .. n_layers - 2
        Every layer pixel on either side of such a meeting (``layer`` k or k + 1), possibly
        repeated; empty arrays where the two layers do not meet.
    """
    lay = seen.layer
    out = []
    pairs = [(lay[:, :-1], lay[:, 1:], (slice(None), slice(0, -1)), (slice(None), slice(1, None))),
             (lay[:-1, :], lay[1:, :], (slice(0, -1), slice(None)), (slice(1, None), slice(None)))]
    for k in range(n_layers - 1):
        ks, rs, cs = [], [], []
        for a, b, sa, sb in pairs:
            meet = ((a == k) & (b == k + 1)) | ((a == k + 1) & (b == k))
            if not meet.any():
                continue
            for sl in (sa, sb):
                ks.append(lay[sl][meet])
                rs.append(seen.rows[sl][meet])
                cs.append(seen.cols[sl][meet])
        if ks:
            out.append((np.concatenate(ks), np.concatenate(rs), np.concatenate(cs)))
        else:
            empty = np.zeros(0, np.int64)
            out.append((empty, empty, empty))
    return out
