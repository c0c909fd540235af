"""The thermal printer's inks as :class:`fab.ink_model.InkModel`: the nominal ribbons, and what
a model makes of colours.

:func:`nominal_inks` is the driver's assumed ribbons (:mod:`drivers.alps.film`) in that form:
primaries ``white * prod T_i**2`` (each dot filters twice), no dot gain, ``n_yn = 1``; it gives
exactly :func:`drivers.raster.separation.expected_reflectance`. :func:`as_printed` is a colour
separated and printed by a model.
"""

from __future__ import annotations

import numpy as np

from fab.ink_model import InkModel

__all__ = ["nominal_inks", "as_printed", "InkModel"]


def as_printed(model: InkModel, srgb8: np.ndarray) -> np.ndarray:
    """What the inks make of 8-bit sRGB colours (..., 3) uint8: separated, then printed,
    as 8-bit sRGB (each distinct colour solved once). Inside the gamut it is the colour
    itself; outside, the nearest the inks reach; white becomes the bare underbase."""
    from drivers.raster.separation import per_distinct_colour
    from fab.colour import linear_to_srgb, to_uint8

    def printed(distinct: np.ndarray) -> np.ndarray:
        return to_uint8(linear_to_srgb(model.reflectance(model.separate(distinct / 255.0)).astype(np.float32)))

    return per_distinct_colour(np.ascontiguousarray(srgb8, dtype=np.uint8), printed)


def nominal_inks(inks: tuple[str, ...] = ("cyan", "magenta", "yellow")) -> InkModel:
    """The driver's assumed ribbons (:data:`drivers.alps.film.RIBBON_TRANSMITTANCE` over the
    :data:`~drivers.alps.film.WHITE_REFLECTANCE` underbase) as an :class:`InkModel`."""
    from drivers.alps.film import RIBBON_TRANSMITTANCE, WHITE_REFLECTANCE

    n = len(inks)
    t2 = np.array([np.asarray(RIBBON_TRANSMITTANCE[i], np.float64) ** 2 for i in inks])
    prim = np.full((2 ** n, 3), WHITE_REFLECTANCE, np.float64)
    for p in range(2 ** n):
        for k in range(n):
            if p >> k & 1:
                prim[p] *= t2[k]
    return InkModel(tuple(inks), prim, 1.0, source="nominal")
