"""Typed loading of tile (media) profiles from TOML files.

A tile profile describes one kind of printable tile: its size, refractive index, the film laid
between tiles (if any), how the stack is assembled (separate tiles with air gaps, or laminated),
its cost and the airlight model of DESIGN sections 4.6 and 4.8. The file format, every key and
its unit, and how user overrides work are described in ``docs/profiles.md``.

Profiles are looked up by id along :func:`tile_search_path`: the user folder first (see
:func:`user_profile_dir`), then the folder shipped inside the package, found through
:func:`importlib.resources.files` so that it works from a plain (non-editable) install.

This module reads and checks data. The one number it works out is the nominal airlight of an
uncalibrated tile whose file leaves it out: :func:`profiles.nominal_medium.nominal_airlight` of
the tile's assembly (Fresnel at every face in front of each layer), once per assembly.
"""

from __future__ import annotations

import functools
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ._toml import (HEADER, NONNEG as _NONNEG, POS as _POS, SCHEMA_VERSION, STR as _STR, Choice,
                    ProfileError, Sources, Spec, index, is_num as _is_num, load_merged, locate,
                    search_path, user_profile_dir)
from .nominal_medium import ASSEMBLIES, FILM_MOUNTINGS

__all__ = ["Airlight", "TileProfile", "ProfileError", "SCHEMA_VERSION", "load_tile",
           "list_tiles", "tile_search_path", "user_profile_dir", "ASSEMBLIES", "FILM_MOUNTINGS",
           "DEFAULT_ASSEMBLY", "FILM_INDEX", "oblique_law_of_record"]

RGB = tuple[float, float, float]

#: ``assembly`` when a profile does not say: separate tiles with air between them, as the
#: paper's stacks are built.
DEFAULT_ASSEMBLY = "air-gap"
#: Refractive index of the film (acetate) the nominal airlight assumes.
FILM_INDEX = 1.48


@dataclass(frozen=True)
class Airlight:
    """Airlight model ``K' = K exp(-sigma d) + A (1 - exp(-beta d))``, per channel [r, g, b].

    Linear RGB; ``d`` is the depth of medium in mm. Data only: the maths lives in ``fab``.
    """

    A: RGB
    sigma_per_mm: RGB
    beta_per_mm: RGB
    calibrated: bool
    source: str
    #: How the terms change with the view angle: the record of a :class:`fab.absorption.ObliqueLaw`
    #: (:func:`profiles.nominal_medium.oblique_law`, the Fresnel faces of the tile's assembly);
    #: None: a scattering medium's ``d / cos(theta)``.
    oblique: Any = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class TileProfile:
    """One tile (media) profile. Lengths in mm; ``cost_per_tile`` in ``currency``."""

    id: str
    name: str
    width_mm: float
    height_mm: float
    thickness_mm: float
    margin_mm: float
    refractive_index: float
    film_thickness_mm: float
    cost_per_tile: float
    currency: str
    airlight: Airlight
    path: str
    sha256: str = ""
    inherited: tuple[tuple[str, str], ...] = ()  # (path, sha256) of each inherited file
    assembly: str = DEFAULT_ASSEMBLY             # "air-gap" or "laminated"
    film_mounting: str | None = None             # "loose" or "bonded"; None without a film

    @property
    def layer_spacing_mm(self) -> float:
        """Distance between the ink planes of consecutive tiles: tile plus film, mm."""
        return self.thickness_mm + self.film_thickness_mm

    @property
    def critical_angle_deg(self) -> float:
        """Critical angle of the medium, ``asin(1 / n)``, degrees."""
        return math.degrees(math.asin(1.0 / self.refractive_index))

    @property
    def printable_width_mm(self) -> float:
        """Width minus the margin on both sides, mm."""
        return self.width_mm - 2.0 * self.margin_mm

    @property
    def printable_height_mm(self) -> float:
        """Height minus the margin on both sides, mm."""
        return self.height_mm - 2.0 * self.margin_mm

    def to_manifest(self) -> dict[str, Any]:
        """Return a plain JSON-able dict of the values that shape a stack, plus file hashes.

        Returns
        -------
        dict
            ``schema``, ``id``, ``name``, every number (including the derived ones), the
            ``assembly`` and ``film_mounting``, the ``airlight`` sub-dict, ``sha256`` of the
            profile file's bytes as read, and ``inherited``: a list of ``{"file", "sha256"}``
            for each inherited file.
        """
        names = ("id", "name", "width_mm", "height_mm", "thickness_mm", "margin_mm",
                 "refractive_index", "film_thickness_mm", "cost_per_tile", "currency",
                 "layer_spacing_mm", "critical_angle_deg", "printable_width_mm",
                 "printable_height_mm", "assembly", "film_mounting")
        a = self.airlight
        return {"schema": SCHEMA_VERSION, **{k: getattr(self, k) for k in names},
                "airlight": {"A": list(a.A), "sigma_per_mm": list(a.sigma_per_mm),
                             "beta_per_mm": list(a.beta_per_mm), "calibrated": a.calibrated,
                             "source": a.source},
                "sha256": self.sha256,
                "inherited": [{"file": Path(p).name, "sha256": h} for p, h in self.inherited]}


# --- schema -------------------------------------------------------------------------------------

def _rgb(test: Callable[[float], bool]) -> Callable[[Any], bool]:
    return lambda v: isinstance(v, list) and len(v) == 3 and all(_is_num(x) and test(x) for x in v)


# table -> key -> (description, check); "" is the top level. Every key listed is required but
# those in _OPTIONAL.
_SPEC: Spec = {
    "": {**HEADER, "assembly": Choice(ASSEMBLIES)},
    "geometry": {"width_mm": _POS, "height_mm": _POS, "thickness_mm": _POS, "margin_mm": _NONNEG},
    "optics": {"refractive_index": ("a number in (1, 3)", lambda v: _is_num(v) and 1 < v < 3)},
    "film": {"thickness_mm": _NONNEG, "mounting": Choice(FILM_MOUNTINGS)},
    "cost": {"per_tile": _NONNEG,
             "currency": ("a 3-letter ISO 4217 code such as 'USD'",
                          lambda v: isinstance(v, str) and bool(re.fullmatch(r"[A-Z]{3}", v)))},
    "airlight": {"calibrated": ("true or false", lambda v: isinstance(v, bool)),
                 "A": ("a list of 3 numbers in [0, 1]", _rgb(lambda x: 0 <= x <= 1)),
                 "sigma_per_mm": ("a list of 3 numbers >= 0", _rgb(lambda x: x >= 0)),
                 "beta_per_mm": ("a list of 3 numbers >= 0", _rgb(lambda x: x >= 0)),
                 "source": _STR},
}
#: The airlight's numbers: an uncalibrated tile may leave all three out (they are then derived).
_NUMBERS = ("A", "sigma_per_mm", "beta_per_mm")
_OPTIONAL = frozenset({"assembly", "film.mounting", "airlight.source",
                       *(f"airlight.{k}" for k in _NUMBERS)})


def _check_margin(data: dict[str, Any], origin: dict[str, Path], path: Path) -> None:
    g = data["geometry"]
    half = min(g["width_mm"], g["height_mm"]) / 2
    if g["margin_mm"] >= half:
        raise ProfileError(f"{origin.get('geometry.margin_mm', path)}: 'geometry.margin_mm' must "
                           f"be less than half the smaller side ({half:g} mm), "
                           f"got {g['margin_mm']!r}")


def _nearest(origin: dict[str, Path], sources: Sources, path: Path, *keys: str) -> Path:
    """Of the files that set ``keys``, the one nearest the loaded file along its inheritance
    chain (the file itself first): the one to blame for a conflict between them."""
    order = {Path(p): n for n, (p, _) in enumerate(sources)}
    files = [origin[k] for k in keys if k in origin]
    return min(files, key=lambda f: order.get(f, len(order))) if files else path


def _check_assembly(data: dict[str, Any], origin: dict[str, Path], sources: Sources,
                    path: Path) -> tuple[str, str | None]:
    """(assembly, film mounting or None) of a merged profile; the defaults filled in."""
    assembly = data.get("assembly", DEFAULT_ASSEMBLY)
    film = data["film"]
    if film["thickness_mm"] == 0:
        if "mounting" in film:
            raise ProfileError(f"{_nearest(origin, sources, path, 'film.mounting', 'film.thickness_mm')}: "
                               f"'film.mounting' is given ({film['mounting']!r}) but "
                               "'film.thickness_mm' is 0 (no film): leave 'film.mounting' out")
        return assembly, None
    mounting = film.get("mounting", "loose")
    if assembly == "laminated" and mounting == "loose":
        given = "" if "mounting" in film else " (the default when there is a film)"
        raise ProfileError(f"{_nearest(origin, sources, path, 'assembly', 'film.mounting')}: "
                           f"'film.mounting' is 'loose'{given}, but 'assembly' is 'laminated': a "
                           "laminated stack bonds its films; set [film] mounting = \"bonded\"")
    return assembly, mounting


@functools.lru_cache(maxsize=32)
def _nominal(assembly: str, n_tile: float, spacing_mm: float, film: str | None, half_width_mm: float):
    from .nominal_medium import Assembly, nominal_airlight

    return nominal_airlight(Assembly(assembly, n_tile, spacing_mm, film, FILM_INDEX, half_width_mm))


@functools.lru_cache(maxsize=32)
def _oblique(assembly: str, n_tile: float, spacing_mm: float, film: str | None, half_width_mm: float):
    from .nominal_medium import Assembly, oblique_law

    return oblique_law(Assembly(assembly, n_tile, spacing_mm, film, FILM_INDEX, half_width_mm))


def oblique_law_of_record(tile: Any):
    """The oblique law (the record of a :class:`fab.absorption.ObliqueLaw`) of a stack's tile record
    (:meth:`TileProfile.to_manifest`): from its assembly, film mounting, index, spacing and size.
    None when the record does not say how its stack is assembled (stacks made before it did)."""
    if not isinstance(tile, dict) or tile.get("assembly") not in ASSEMBLIES:
        return None
    film = tile.get("film_mounting")
    numbers = [tile.get(k) for k in ("refractive_index", "layer_spacing_mm", "width_mm", "height_mm")]
    if (film is not None and film not in FILM_MOUNTINGS) \
            or not all(_is_num(v) and math.isfinite(v) and v > 0 for v in numbers):
        return None
    n, spacing, width, height = (float(v) for v in numbers)
    try:
        return _oblique(tile["assembly"], n, spacing, film, 0.5 * min(width, height))
    except ValueError:
        return None


def _airlight(data: dict[str, Any], path: Path, assembly: str, film: str | None) -> "Airlight":
    """The airlight of a merged profile: as given, or derived for its assembly when an
    uncalibrated profile leaves the numbers out."""
    a = data["airlight"]
    given = [k for k in _NUMBERS if k in a]
    if a["calibrated"]:
        for key in (*_NUMBERS, "source"):
            if key not in a:
                raise ProfileError(f"{path}: missing key 'airlight.{key}' (a calibrated tile "
                                   "gives its measured A, sigma_per_mm, beta_per_mm and their source)")
    elif given:
        for key in _NUMBERS:
            if key not in a:
                raise ProfileError(f"{path}: missing key 'airlight.{key}' (an uncalibrated tile gives "
                                   "A, sigma_per_mm and beta_per_mm together, or none of them to have "
                                   "them derived from its assembly)")
        if "source" not in a:
            raise ProfileError(f"{path}: missing key 'airlight.source' (say where the airlight "
                               "numbers given by hand come from)")
    elif "source" in a:
        raise ProfileError(f"{path}: 'airlight.source' is given without A, sigma_per_mm and "
                           "beta_per_mm: derived numbers name their own source; leave it out or "
                           "give the numbers too")
    g = data["geometry"]
    spacing = float(g["thickness_mm"]) + float(data["film"]["thickness_mm"])
    half_width = 0.5 * min(float(g["width_mm"]), float(g["height_mm"]))
    n_tile = float(data["optics"]["refractive_index"])
    oblique = _oblique(assembly, n_tile, spacing, film, half_width)
    if given or a["calibrated"]:
        return Airlight(A=_rgb3(a["A"]), sigma_per_mm=_rgb3(a["sigma_per_mm"]),
                        beta_per_mm=_rgb3(a["beta_per_mm"]), calibrated=a["calibrated"],
                        source=a["source"], oblique=oblique)
    nominal = _nominal(assembly, n_tile, spacing, film, half_width)
    grey = lambda v: (float(v),) * 3  # noqa: E731
    return Airlight(A=grey(nominal.A), sigma_per_mm=grey(nominal.sigma_per_mm),
                    beta_per_mm=grey(nominal.beta_per_mm), calibrated=False, source=nominal.source,
                    oblique=oblique)


def _rgb3(v: list[float]) -> RGB:
    return (float(v[0]), float(v[1]), float(v[2]))


def _load_path(path: Path) -> TileProfile:
    path = path.resolve()
    data, origin, sources = load_merged(path, _SPEC, tile_search_path(), _OPTIONAL)
    _check_margin(data, origin, path)
    assembly, mounting = _check_assembly(data, origin, sources, path)
    g = data["geometry"]
    return TileProfile(
        id=data["id"], name=data["name"],
        width_mm=float(g["width_mm"]), height_mm=float(g["height_mm"]),
        thickness_mm=float(g["thickness_mm"]), margin_mm=float(g["margin_mm"]),
        refractive_index=float(data["optics"]["refractive_index"]),
        film_thickness_mm=float(data["film"]["thickness_mm"]),
        cost_per_tile=float(data["cost"]["per_tile"]), currency=data["cost"]["currency"],
        airlight=_airlight(data, path, assembly, mounting),
        path=str(path), sha256=sources[0][1], inherited=tuple(sources[1:]),
        assembly=assembly, film_mounting=mounting)


# --- public lookup ------------------------------------------------------------------------------

def tile_search_path() -> list[Path]:
    """Return the tile folders, highest priority first: the user's, then the shipped one."""
    return search_path("tiles")


def load_tile(name_or_path: str | os.PathLike[str]) -> TileProfile:
    """Load a tile profile by id (looked up on :func:`tile_search_path`) or by file path.

    Parameters
    ----------
    name_or_path : str or path-like
        An id such as ``"acrylic-100mm"``, or a path to a ``.toml`` file.

    Returns
    -------
    TileProfile

    Raises
    ------
    ProfileError
        If the id is unknown (the message lists the known ids) or the file is invalid.
    """
    return _load_path(locate(name_or_path, "tile", tile_search_path()))


def list_tiles() -> list[TileProfile]:
    """Load every concrete tile profile on the search path, sorted by id.

    User files override shipped files with the same id. Abstract files (``_*.toml``) are
    skipped. An invalid file raises :class:`ProfileError` rather than being silently dropped.
    """
    return [_load_path(p) for p in index(tile_search_path()).values()]
