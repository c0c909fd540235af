"""A surface stack's layers ready for the appearance model: linear colour and coverage at a bounded
resolution, and the medium and light cone its tile describes.

Large stacks (a 2400 x 2400 px ALPS stack is 9 x 23 MB of RGBA) are previewed on a coarser grid:
each layer's premultiplied linear colour and coverage are area-averaged onto it
(:func:`fab.area_resample.area_resize`), so a cell shows the mean light of the printed pixels it
covers, as the eye at that distance sees it.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from fab.absorption import AirlightModel
from fab.area_resample import BandedAreaResize, area_resize
from fab.colour import from_uint8, linear_to_srgb, srgb8_to_linear, to_uint8
from fab.cores import available_cores

__all__ = ["LookLayers", "look_layers", "tile_airlight", "tile_light_cone_rad", "printed_rgba", "printed_rgba8"]


@dataclass
class LookLayers:
    """Layers of a surface stack on the grid the look is computed on.

    Attributes
    ----------
    colour : (L, h, w, 3) float32
        Printed colour, linear RGB (straight, not premultiplied; 0 where nothing is printed).
    alpha : (L, h, w) float32
        Ink coverage in [0, 1].
    pitch_mm : float
        Cell size, mm.
    factor : float
        Print pixels per cell (1: the print grid itself).
    """

    colour: np.ndarray
    alpha: np.ndarray
    pitch_mm: float
    factor: float

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.alpha.shape[1]), int(self.alpha.shape[2])

    def reduced(self, max_px: int | None) -> "LookLayers":
        """The same layers area-averaged onto a grid of at most ``max_px`` (premultiplied), or
        these layers when they already fit. An integer factor from a grid that was itself an
        area average of the print keeps every cell an exact area average of the print."""
        h, w = self.shape
        gh, gw = preview_grid(h, w, max_px)
        if (gh, gw) == (h, w):
            return self
        alpha = np.stack([area_resize(a, gh, gw) for a in self.alpha])
        premult = np.stack([area_resize(c * a[..., None], gh, gw) for c, a in zip(self.colour, self.alpha)])
        colour = np.where(alpha[..., None] > 0, premult / np.maximum(alpha, 1e-12)[..., None], 0.0)
        return LookLayers(np.clip(colour, 0.0, 1.0).astype(np.float32), alpha.astype(np.float32),
                          self.pitch_mm * w / gw, self.factor * w / gw)


def preview_grid(height: int, width: int, max_px: int | None) -> tuple[int, int]:
    """(h, w) of a grid whose longer side is at most ``max_px`` (None: the stack's own)."""
    if max_px is None or max(height, width) <= max_px:
        return int(height), int(width)
    f = max_px / max(height, width)
    return max(1, int(round(height * f))), max(1, int(round(width * f)))


#: Print rows decoded at once when a large layer is area-averaged onto a smaller grid.
_BAND_ROWS = 512
#: Layers with more pixels than this are area-averaged band by band (bounded memory).
_BANDED_PX = 1 << 22


def look_layers(images, pitch_mm: float, max_px: int | None = None,
                size_px: tuple[int, int] | None = None) -> LookLayers:
    """Decode RGBA layer images (sRGB colour, alpha coverage) onto a grid of at most ``max_px``.

    Parameters
    ----------
    images : sequence of (H, W, 4) uint8
        Read one at a time (a :class:`fab.exchange.stack_folder.LayerImages` decodes each when
        it is asked for); a large layer is area-averaged in bands of rows, so memory holds one
        decoded layer and the small grid.
    pitch_mm : float
        Print pixel size, mm.
    max_px : int or None
        Longer side of the grid; None keeps the print grid.
    size_px : (H, W), optional
        The images' size, when it is known without decoding one.

    Returns
    -------
    LookLayers
    """
    H, W = size_px if size_px is not None else images[0].shape[:2]
    h, w = preview_grid(H, W, max_px)
    L = len(images)
    colour = np.zeros((L, h, w, 3), np.float32)
    alpha = np.zeros((L, h, w), np.float32)

    def decode(k: int) -> None:
        if (h, w) != (H, W) and H * W > _BANDED_PX:
            bands = images.bands(k, _BAND_ROWS) if hasattr(images, "bands") else _bands_of(images[k])
            premult, a = _premultiplied_banded(bands, H, W, h, w)
            if not a.any():
                return
        else:
            image = images[k]
            a = from_uint8(image[..., 3])
            if not a.any():
                return
            premult = srgb8_to_linear(image[..., :3]) * a[..., None]
            if (h, w) != (H, W):
                premult = area_resize(premult, h, w)
                a = area_resize(a, h, w)
            del image
        alpha[k] = a
        np.divide(premult, np.maximum(a, 1e-12)[..., None], out=colour[k])
        colour[k][a <= 0] = 0.0

    if H * W > _BANDED_PX:  # large layers: decoded on every core (zlib and NumPy release the GIL)
        with ThreadPoolExecutor(max_workers=available_cores()) as pool:
            list(pool.map(decode, range(L)))
    else:
        for k in range(L):
            decode(k)
    np.clip(colour, 0.0, 1.0, out=colour)
    return LookLayers(colour, alpha, float(pitch_mm) * W / w, W / w)


def _bands_of(image: np.ndarray):
    """(r0, rows) bands of a whole (H, W, 4) image, :data:`_BAND_ROWS` rows each."""
    for r0 in range(0, image.shape[0], _BAND_ROWS):
        yield r0, image[r0:r0 + _BAND_ROWS]


def _premultiplied_banded(bands, H: int, W: int, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Premultiplied linear colour (h, w, 3) and coverage (h, w) of an (H, W, 4) uint8 layer
    given as bands of rows ``(r0, rows)``, area-averaged onto (h, w) band by band
    (:class:`fab.area_resample.BandedAreaResize`): the layer is never whole in memory when
    its bands are read from the file (:meth:`fab.exchange.stack_folder.LayerImages.bands`)."""
    average = BandedAreaResize(H, W, h, w, 4)
    for r0, band in bands:
        a = from_uint8(band[..., 3])
        if a.any():
            average.add(r0, np.concatenate([srgb8_to_linear(band[..., :3]) * a[..., None], a[..., None]], axis=2))
    out = average.result
    return out[..., :3], out[..., 3]


def printed_rgba8(layers: LookLayers) -> list[np.ndarray]:
    """Per layer, (h, w, 4) uint8 sRGB colour and coverage: :func:`printed_rgba` made a layer at
    a time (the whole stack's float conversion held several times its size in temporaries)."""
    out = []
    for k in range(layers.alpha.shape[0]):
        rgba = np.empty(layers.alpha.shape[1:] + (4,), np.float32)
        rgba[..., :3] = linear_to_srgb(layers.colour[k])
        rgba[..., 3] = layers.alpha[k]
        out.append(to_uint8(rgba))
    return out


def printed_rgba(layers: LookLayers) -> np.ndarray:
    """(L, h, w, 4) float32: sRGB colour and coverage, as :func:`fab.evaluate.composite_stack`
    and :func:`fab.evaluate.score_view` take them."""
    rgba = np.empty(layers.alpha.shape + (4,), np.float32)
    rgba[..., :3] = linear_to_srgb(layers.colour)
    rgba[..., 3] = layers.alpha
    return rgba


def tile_airlight(tile: dict) -> AirlightModel | None:
    """The airlight model a stack's tile record carries (None when it has none)."""
    record = (tile or {}).get("airlight") if isinstance(tile, dict) else None
    if not isinstance(record, dict):
        return None
    try:
        return AirlightModel(np.asarray(record["A"], np.float64), np.asarray(record["sigma_per_mm"], np.float64),
                             np.asarray(record["beta_per_mm"], np.float64))
    except (KeyError, TypeError, ValueError):
        return None


def tile_light_cone_rad(tile: dict, theta_max_deg: float) -> float:
    """Half angle of the room light's cone inside the tile: the critical angle of its medium
    (from ``critical_angle_deg`` or ``refractive_index``), else the stack's viewing cone."""
    tile = tile if isinstance(tile, dict) else {}
    angle = tile.get("critical_angle_deg")
    if isinstance(angle, (int, float)) and 0 < angle < 90:
        return math.radians(float(angle))
    n = tile.get("refractive_index")
    if isinstance(n, (int, float)) and n > 1:
        return math.asin(1.0 / float(n))
    return math.radians(float(theta_max_deg))
