"""What a decoded ALPS job looks like once printed on acetate film: two simple optical models.

Both work per dot in linear RGB, from the decoded passes only (ink name + dot plane), and return
sRGB. The ink values are nominal, not measured: plausible thermal-transfer (wax/resin) ribbons.

``render_film``: **on a light table** (transmitted light). The table shines through the film
(clear film = 1.0, the table's white); every dot of every pass is a filter, so the light that
gets through is the product over passes of the ink's transmittance: CMYK from
:data:`RIBBON_TRANSMITTANCE`, white a neutral diffuser passing :data:`WHITE_TRANSMITTANCE`
(0.85 per pass: it shows as light grey-white; four passes 0.52).

``render_reflected``: **seen from the viewer's side** in front of the white underbase: what the
viewer of the multilayer model sees and what the layer colours were made for. Light enters
through the colour dots, is diffused back by the white (reflectance :data:`WHITE_REFLECTANCE`,
0.95) and leaves through the same dots, so each CMYK dot multiplies by its transmittance
squared. Where no white dot lies under the colour, ``background`` (what is behind the clear
film) replaces the white. The order of the passes does not matter in either model.

The separation (:mod:`drivers.raster.separation`) inverts ``render_reflected``'s model on
average, with these same ribbon values (see :func:`drivers.alps.plan.plan_layer`), so a printed
layer blurred over its halftone matches the layer's colour.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from drivers.alps.decoder import DecodedJob
from fab.colour import linear_to_srgb_in_place

__all__ = ["render_film", "render_reflected", "square_dpi", "RIBBON_TRANSMITTANCE",
           "WHITE_TRANSMITTANCE", "WHITE_REFLECTANCE", "WHITE_INKS"]

#: One pass of light through one dot of a colour ribbon, linear (R, G, B). Nominal values.
RIBBON_TRANSMITTANCE: dict[str, tuple[float, float, float]] = {
    "cyan": (0.05, 0.80, 0.95),
    "magenta": (0.92, 0.08, 0.60),
    "yellow": (0.97, 0.90, 0.05),
    "black": (0.03, 0.03, 0.03),
    "econo-black": (0.05, 0.05, 0.05),
}
WHITE_TRANSMITTANCE = 0.85   # one white pass on the light table (diffuse, neutral)
WHITE_REFLECTANCE = 0.95     # the white underbase seen from the front
WHITE_INKS = frozenset({"white", "based-white"})

Box = tuple[int, int, int, int]
_CHUNK_ROWS = 512


def _colour(ink: str) -> np.ndarray:
    try:
        return np.asarray(RIBBON_TRANSMITTANCE[ink], dtype=np.float32)
    except KeyError:
        raise ValueError(f"no optical model for ink {ink!r} (known: white, "
                         f"{', '.join(RIBBON_TRANSMITTANCE)})") from None


def square_dpi(decoded: DecodedJob) -> int:
    """The finest square-pixel resolution a job can be pictured at: its rows per inch.

    600 for 600 and 1200 x 600 jobs (a 1200 x 600 picture averages each pair of dots across),
    300 for 300 dpi jobs.
    """
    return min(decoded.row_dpi, decoded.col_dpi)


def _factors(decoded: DecodedJob, dpi_out: int | None) -> tuple[int, int]:
    """Dots per output pixel (down, across) for square pixels at ``dpi_out`` (None: 1, 1)."""
    if dpi_out is None:
        return 1, 1
    row_dpi, col_dpi = decoded.row_dpi, decoded.col_dpi
    if int(dpi_out) != dpi_out or not 0 < dpi_out <= row_dpi or row_dpi % dpi_out \
            or col_dpi % dpi_out:
        pitch = f"{col_dpi} x {row_dpi}" if col_dpi != row_dpi else f"{row_dpi}"
        raise ValueError(f"dpi_out must divide the job's {pitch} dpi in both directions (at "
                         f"most {row_dpi}), got {dpi_out}")
    return row_dpi // int(dpi_out), col_dpi // int(dpi_out)


def _render(decoded: DecodedJob, dpi_out: int | None, box: Box | None,
            colour: Callable[[list[str]], np.ndarray]) -> np.ndarray:
    """Render strip by strip: ``colour(inks present at a dot)`` gives its linear RGB.

    Every combination of passes is evaluated once into a table indexed by the dot's pass bits,
    then each strip is looked up, box-filtered (linear light) to ``dpi_out`` and stored, so a
    downsampled page never exists at full resolution; the result is turned into sRGB in place,
    strip by strip (the temporaries of one strip, not of the whole picture). Output pixels are square: a 1200 x 600
    job averages ``1200 / dpi_out`` dots across and ``600 / dpi_out`` rows down per pixel.
    """
    r0, c0, rows, cols = box or (0, 0, decoded.page_length_dots, decoded.page_width_dots)
    fy, fx = _factors(decoded, dpi_out)
    inks = [p.ink for p in decoded.passes]
    if len(inks) > 16:
        raise ValueError(f"{len(inks)} passes: the renderer handles at most 16")
    lut = np.array([colour([i for k, i in enumerate(inks) if code >> k & 1])
                    for code in range(1 << len(inks))], np.float32).reshape(-1, 3)
    rows, cols = (rows // fy) * fy, (cols // fx) * fx
    out = np.empty((rows // fy, cols // fx, 3), np.float32)
    step = max(1, _CHUNK_ROWS // fy) * fy
    for top in range(0, rows, step):
        n = min(step, rows - top)
        code = np.zeros((n, cols), np.uint16)
        for k, p in enumerate(decoded.passes):
            code |= p.rows(r0 + top, r0 + top + n)[:, c0:c0 + cols].astype(np.uint16) << k
        if fy * fx > 1:
            # per output pixel, count the dots of each pass combination, then mix the table:
            # the box filter without ever expanding the strip to RGB at full resolution
            br, bc = n // fy, cols // fx
            block = (np.arange(n)[:, None] // fy) * bc + (np.arange(cols)[None, :] // fx)
            counts = np.bincount((block * len(lut) + code).ravel(), minlength=br * bc * len(lut))
            lin = (counts.reshape(br * bc, len(lut)) @ lut / (fy * fx)).reshape(br, bc, 3)
        else:
            lin = lut[code]
        out[top // fy:(top + n) // fy] = lin
    return linear_to_srgb_in_place(out)


def render_film(decoded: DecodedJob, dpi_out: int | None = None, *,
                box: Box | None = None) -> np.ndarray:
    """The film on a light table (transmitted light).

    Parameters
    ----------
    decoded : DecodedJob
    dpi_out : int, optional
        Box-filter (in linear light) to square pixels at this resolution; it must divide the
        job's rows per inch and dots per inch across (600 and 1200 for a 1200 x 600 job). None:
        one pixel per dot (for 1200 x 600, dots twice as tall as wide).
    box : (row0, col0, rows, cols), optional
        Render only this part of the page (dots), e.g. a plan's ``tile_box_dots``.

    Returns
    -------
    (H, W, 3) float32 sRGB in [0, 1]; clear film is 1.0.
    """
    def colour(inks: list[str]) -> np.ndarray:
        light = np.ones(3)
        for ink in inks:
            light = light * (WHITE_TRANSMITTANCE if ink in WHITE_INKS else _colour(ink))
        return light

    return _render(decoded, dpi_out, box, colour)


def render_reflected(decoded: DecodedJob, dpi_out: int | None = None, *,
                     box: Box | None = None,
                     background: float | Sequence[float] = WHITE_REFLECTANCE) -> np.ndarray:
    """The print seen from the viewer's side, in front of its white underbase.

    Parameters
    ----------
    decoded : DecodedJob
    dpi_out : int, optional
        Box-filter (in linear light) to square pixels at this resolution; it must divide the
        job's rows per inch and dots per inch across (600 and 1200 for a 1200 x 600 job). None:
        one pixel per dot (for 1200 x 600, dots twice as tall as wide).
    box : (row0, col0, rows, cols), optional
        Render only this part of the page (dots).
    background : float or (3,) float
        Linear reflectance behind the clear film where no white dot is (default: a white card
        like the underbase; 0 shows the film over black and reveals the underbase).

    Returns
    -------
    (H, W, 3) float32 sRGB in [0, 1].
    """
    back = np.broadcast_to(np.asarray(background, np.float64), (3,))

    def colour(inks: list[str]) -> np.ndarray:
        out = np.full(3, WHITE_REFLECTANCE) if WHITE_INKS & set(inks) else back.copy()
        for ink in inks:
            if ink not in WHITE_INKS:
                out = out * _colour(ink).astype(np.float64) ** 2
        return out

    return _render(decoded, dpi_out, box, colour)
