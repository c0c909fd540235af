"""A simulated printer's own ribbons: what its dots do on the film, dot by dot.

The driver assumes ideal ribbons (:mod:`drivers.alps.film`): each dot a sharp filter of the
nominal transmittance, light in and out through the same dot. A real thermal-transfer printer
differs in four ways, and this module simulates each one physically on the decoded dot planes,
so that ``sim://alps-md5500?inks=FILE`` prints with inks the driver does not know and the
calibration routine has something real to measure:

* *out-of-band absorption*: each ribbon's transmittance per linear R, G, B
  (``[transmittance]``), e.g. a cyan that also takes 25% of green;
* *dot gain*: a dot's ink spreads: the ink of a plane is the dot plane blurred by a Gaussian of
  ``spread_dots`` and scaled by ``spread_gain`` (clipped to full cover), so an isolated dot covers
  more than its cell and a solid stays solid;
* *trapping*: a ribbon transfers less onto earlier ink: where earlier passes cover a fraction
  ``q`` of a dot, a later ribbon's ink is cut by ``trap * q``;
* *light scattering* (the Yule-Nielsen effect): light enters the ink, is diffused by the white
  underbase over a Gaussian of ``scatter_dots`` and leaves through the ink of another place:
  ``R(x) = T(x) * [PSF * (W T)](x)``, with ``T`` the single-pass transmittance of the ink at
  ``x`` (``prod_i (1 - q_i (1 - t_i))``) and ``W`` the white's reflectance there
  (``white_reflectance``; the ``background`` where no white dot lies).

With no spread (0, gain 1), no trap and no scattering this is exactly
:func:`drivers.alps.film.render_reflected` (tested). The picture is made in strips of rows (each
with the halo its blurs need) and box-filtered in linear light to square pixels.

File format (``inks=FILE``, TOML)::

    kind = "simulated-ribbons"
    white_reflectance = [0.90, 0.90, 0.88]
    spread_dots = 0.7
    spread_gain = 1.3
    trap = 0.1
    scatter_dots = 2.5
    [transmittance]
    cyan = [0.08, 0.72, 0.90]
    magenta = [0.85, 0.10, 0.62]
    yellow = [0.95, 0.86, 0.08]
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.alps.film import WHITE_INKS, WHITE_REFLECTANCE, _factors

__all__ = ["SimulatedRibbons", "read_simulated_ribbons", "render_reflected_physical"]

_STRIP_ROWS = 512
KIND = "simulated-ribbons"


@dataclass(frozen=True)
class SimulatedRibbons:
    """A simulated printer's ribbons (module docstring).

    Attributes
    ----------
    transmittance : dict ink -> (3,) float
        One pass through a full dot, linear RGB, in (0, 1].
    white_reflectance : (3,) float
    spread_dots, spread_gain, trap, scatter_dots : float
    source : str
        The file it was read from.
    """

    transmittance: dict[str, tuple[float, float, float]]
    white_reflectance: tuple[float, float, float] = (WHITE_REFLECTANCE,) * 3
    spread_dots: float = 0.0
    spread_gain: float = 1.0
    trap: float = 0.0
    scatter_dots: float = 0.0
    source: str = ""

    def halo_rows(self) -> int:
        """Rows a strip needs on each side for its blurs (4 sigma of each)."""
        return int(math.ceil(4.0 * (self.spread_dots + self.scatter_dots))) + 1


def _rgb(value, name: str, where: str, upper: float = 1.0) -> tuple[float, float, float]:
    if not (isinstance(value, list) and len(value) == 3
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            and all(0.0 < float(v) <= upper for v in value)):
        raise ValueError(f"{where}: {name} must be three numbers in (0, {upper:g}], got {value!r}")
    return tuple(float(v) for v in value)  # type: ignore[return-value]


def _number(table: dict, key: str, lo: float, hi: float, default: float, where: str) -> float:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= float(value) <= hi:
        raise ValueError(f"{where}: {key} must be a number in [{lo:g}, {hi:g}], got {value!r}")
    return float(value)


def read_simulated_ribbons(path: str | Path) -> SimulatedRibbons:
    """Read and check a simulated printer's ribbons file (module docstring).

    Raises
    ------
    ValueError
        One line naming the file and the problem (unreadable, not TOML, a missing or bad value,
        an unknown key).
    """
    where = str(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{where}: cannot read the simulated inks: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{where}: not a TOML file: {exc}") from None
    if data.get("kind") != KIND:
        raise ValueError(f"{where}: kind must be {KIND!r}, got {data.get('kind')!r}")
    known = {"kind", "white_reflectance", "spread_dots", "spread_gain", "trap", "scatter_dots", "transmittance"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    table = data.get("transmittance")
    if not isinstance(table, dict) or not table:
        raise ValueError(f"{where}: [transmittance] must give each ribbon's (R, G, B) transmittance")
    trans = {str(ink): _rgb(v, f"transmittance.{ink}", where) for ink, v in table.items()}
    white = _rgb(data.get("white_reflectance", [WHITE_REFLECTANCE] * 3), "white_reflectance", where)
    return SimulatedRibbons(
        trans, white,
        spread_dots=_number(data, "spread_dots", 0.0, 10.0, 0.0, where),
        spread_gain=_number(data, "spread_gain", 1.0, 4.0, 1.0, where),
        trap=_number(data, "trap", 0.0, 1.0, 0.0, where),
        scatter_dots=_number(data, "scatter_dots", 0.0, 50.0, 0.0, where),
        source=where)


def _blur(x: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return x
    from scipy.ndimage import gaussian_filter

    return gaussian_filter(x, sigma, mode="nearest", truncate=4.0)


def _strip_light(planes: list[tuple[str, np.ndarray]], ribbons: SimulatedRibbons,
                 back: np.ndarray) -> np.ndarray:
    """Linear reflectance (rows, cols, 3) of one strip of dot planes (print order)."""
    rows, cols = planes[0][1].shape
    if not any(plane.any() for _, plane in planes):  # clear film: the background, exactly
        return np.broadcast_to(back.astype(np.float32), (rows, cols, 3)).copy()
    white = np.zeros((rows, cols), bool)
    through = np.ones((rows, cols, 3), np.float32)
    covered = np.zeros((rows, cols), np.float32)
    for ink, plane in planes:
        if ink in WHITE_INKS:
            white |= plane
            continue
        if ink not in ribbons.transmittance:
            raise ValueError(f"the simulated inks ({ribbons.source}) give no transmittance for ink {ink!r}")
        if not plane.any():
            continue
        q = np.minimum(_blur(plane.astype(np.float32), ribbons.spread_dots) * np.float32(ribbons.spread_gain), 1.0)
        if ribbons.trap:
            q = q * (1.0 - np.float32(ribbons.trap) * covered)
        covered = np.maximum(covered, q)
        t = np.asarray(ribbons.transmittance[ink], np.float32)
        through *= 1.0 - q[..., None] * (1.0 - t)
    w = np.where(white[..., None], np.asarray(ribbons.white_reflectance, np.float32), back.astype(np.float32))
    lit = w * through
    if ribbons.scatter_dots > 0:
        lit = np.stack([_blur(lit[..., c], ribbons.scatter_dots) for c in range(3)], axis=-1)
    return through * lit


def render_reflected_physical(decoded, ribbons: SimulatedRibbons, dpi_out: int | None = None, *,
                              box: tuple[int, int, int, int] | None = None,
                              background: float | Sequence[float] = WHITE_REFLECTANCE) -> np.ndarray:
    """The print seen from the viewer's side, as these ribbons put it on the film.

    Parameters
    ----------
    decoded : drivers.alps.decoder.DecodedJob
    ribbons : SimulatedRibbons
    dpi_out : int, optional
        Square output pixels at this resolution (as :func:`drivers.alps.film.render_reflected`).
    box : (row0, col0, rows, cols), optional
        Part of the page, dots.
    background : float or (3,)
        Linear reflectance behind clear film.

    Returns
    -------
    (H, W, 3) float32 sRGB in [0, 1].
    """
    from fab.colour import linear_to_srgb

    r0, c0, rows, cols = box or (0, 0, decoded.page_length_dots, decoded.page_width_dots)
    fy, fx = _factors(decoded, dpi_out)
    rows, cols = (rows // fy) * fy, (cols // fx) * fx
    back = np.broadcast_to(np.asarray(background, np.float64), (3,))
    halo = ribbons.halo_rows()
    out = np.empty((rows // fy, cols // fx, 3), np.float32)
    step = max(1, _STRIP_ROWS // fy) * fy
    page_rows = decoded.page_length_dots
    for top in range(0, rows, step):
        n = min(step, rows - top)
        a, b = max(0, r0 + top - halo), min(page_rows, r0 + top + n + halo)
        planes = [(p.ink, p.rows(a, b)[:, c0:c0 + cols]) for p in decoded.passes]
        light = _strip_light(planes, ribbons, back)[r0 + top - a:r0 + top - a + n]
        if light.shape[0] < n:  # the box runs past the page: clear film there
            light = np.concatenate([light, np.broadcast_to(back.astype(np.float32), (n - light.shape[0], cols, 3))])
        out[top // fy:(top + n) // fy] = light.reshape(n // fy, fy, cols // fx, fx, 3).mean(axis=(1, 3))
    return np.asarray(linear_to_srgb(out), np.float32)
