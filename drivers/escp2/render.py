"""What a decoded ESC/P2 tile looks like: a simple subtractive preview (nominal, not measured).

Model, per pixel (all numbers are **nominal** round values chosen for a readable preview, not
measurements of any ink):

- each ink's coverage is its dot level ``value / (2**bits - 1)`` (0..1);
- a colour ink at coverage ``c`` multiplies the linear light by ``1 - c * (1 - t)`` per channel,
  with the transmittances ``t`` of :data:`INK_TRANSMITTANCE`; light passes the colour inks over
  the white ink, whose linear reflectance is :data:`WHITE_REFLECTANCE` (0.9), so
  ``RGB_linear = 0.9 * prod_i (1 - c_i * (1 - t_i))``, then the sRGB transfer function;
- alpha = the white ink's coverage when the job has a white plane (a clear tile is see-through
  where there is no white), otherwise the largest colour coverage (any colour ink is opaque
  enough to show); RGB is not premultiplied.

The same image serves for the tile on a light table and in reflection: this preview does not
model the difference.
"""

from __future__ import annotations

import numpy as np

from .decoder import DecodedEscp2
from .opcodes import WHITE

__all__ = ["render_printed", "INK_TRANSMITTANCE", "WHITE_REFLECTANCE", "srgb_encode"]

#: Nominal linear transmittance (R, G, B) of a full-coverage dot layer of each colour ink.
INK_TRANSMITTANCE: dict[str, tuple[float, float, float]] = {
    "black": (0.05, 0.05, 0.05),
    "light-black": (0.45, 0.45, 0.45),
    "cyan": (0.10, 0.80, 0.95),
    "light-cyan": (0.55, 0.90, 0.97),
    "magenta": (0.90, 0.10, 0.60),
    "light-magenta": (0.95, 0.55, 0.80),
    "yellow": (0.95, 0.90, 0.08),
    "red": (0.90, 0.15, 0.08),
    "blue": (0.12, 0.10, 0.85),
    "light-light-black": (0.75, 0.75, 0.75),
}
#: Nominal linear reflectance of the white ink under the colour inks.
WHITE_REFLECTANCE = 0.9


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer function of linear values in 0..1 (same shape, float32)."""
    x = np.clip(np.asarray(linear, dtype=np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x,
                    1.055 * np.power(x, 1.0 / 2.4) - 0.055).astype(np.float32)


def render_printed(decoded: DecodedEscp2, box: tuple[int, int, int, int] | None = None
                   ) -> np.ndarray:
    """Preview of the printed page (or a window of it).

    Parameters
    ----------
    decoded : DecodedEscp2
        From :func:`drivers.escp2.decoder.decode_job`.
    box : (top, left, rows, cols), optional
        Window in page dots; default the whole page.

    Returns
    -------
    (rows, cols, 4) float32
        sRGB in 0..1 and alpha (see the module docstring).

    Raises
    ------
    ValueError
        An ink without a transmittance in :data:`INK_TRANSMITTANCE`.
    """
    if box is None:
        box = (0, 0, decoded.page_length_dots, decoded.page_width_dots)
    top, left, rows, cols = (int(v) for v in box)
    levels = float(2 ** (decoded.bits or 1) - 1)

    def coverage(plane: np.ndarray) -> np.ndarray:
        window = np.zeros((rows, cols), np.float32)
        part = plane[top:top + rows, left:left + cols]
        window[:part.shape[0], :part.shape[1]] = part
        return window / levels

    light = np.full((rows, cols, 3), WHITE_REFLECTANCE, np.float32)
    opacity = np.zeros((rows, cols), np.float32)
    for ink, plane in decoded.planes.items():
        if ink == WHITE:
            continue
        if ink not in INK_TRANSMITTANCE:
            raise ValueError(f"no preview transmittance for ink {ink!r}")
        c = coverage(plane)
        light *= 1.0 - c[..., None] * (1.0 - np.asarray(INK_TRANSMITTANCE[ink], np.float32))
        np.maximum(opacity, c, out=opacity)
    if WHITE in decoded.planes:
        opacity = coverage(decoded.planes[WHITE])
    out = np.empty((rows, cols, 4), np.float32)
    out[..., :3] = srgb_encode(light)
    out[..., 3] = opacity
    return out
