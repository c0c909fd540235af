"""Typed loading of tile (media) profiles from TOML files.

A tile profile describes one kind of printable tile: its size, refractive index, the film laid
between tiles (if any), its cost and the airlight model of DESIGN section 4.6. The file format,
every key and its unit, and how user overrides work are described in ``docs/profiles.md``.

Profiles are looked up by id along :func:`tile_search_path`: the user folder first (see
:func:`user_profile_dir`), then the folder shipped inside the package, found through
:func:`importlib.resources.files` so that it works from a plain (non-editable) install.

This module only reads and checks data; it does no numerical work.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ._toml import (HEADER, NONNEG as _NONNEG, POS as _POS, SCHEMA_VERSION, STR as _STR,
                    ProfileError, Spec, index, is_num as _is_num, load_merged, locate,
                    search_path, user_profile_dir)

__all__ = ["Airlight", "TileProfile", "ProfileError", "SCHEMA_VERSION", "load_tile",
           "list_tiles", "tile_search_path", "user_profile_dir"]

RGB = tuple[float, float, float]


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
            ``airlight`` sub-dict, ``sha256`` of the profile file's bytes as read, and
            ``inherited``: a list of ``{"file", "sha256"}`` for each inherited file.
        """
        names = ("id", "name", "width_mm", "height_mm", "thickness_mm", "margin_mm",
                 "refractive_index", "film_thickness_mm", "cost_per_tile", "currency",
                 "layer_spacing_mm", "critical_angle_deg", "printable_width_mm",
                 "printable_height_mm")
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


# table -> key -> (description, check); "" is the top level. Every key listed is required.
_SPEC: Spec = {
    "": HEADER,
    "geometry": {"width_mm": _POS, "height_mm": _POS, "thickness_mm": _POS, "margin_mm": _NONNEG},
    "optics": {"refractive_index": ("a number in (1, 3)", lambda v: _is_num(v) and 1 < v < 3)},
    "film": {"thickness_mm": _NONNEG},
    "cost": {"per_tile": _NONNEG,
             "currency": ("a 3-letter ISO 4217 code such as 'USD'",
                          lambda v: isinstance(v, str) and bool(re.fullmatch(r"[A-Z]{3}", v)))},
    "airlight": {"calibrated": ("true or false", lambda v: isinstance(v, bool)),
                 "A": ("a list of 3 numbers in [0, 1]", _rgb(lambda x: 0 <= x <= 1)),
                 "sigma_per_mm": ("a list of 3 numbers >= 0", _rgb(lambda x: x >= 0)),
                 "beta_per_mm": ("a list of 3 numbers >= 0", _rgb(lambda x: x >= 0)),
                 "source": _STR},
}


def _check_margin(data: dict[str, Any], origin: dict[str, Path], path: Path) -> None:
    g = data["geometry"]
    half = min(g["width_mm"], g["height_mm"]) / 2
    if g["margin_mm"] >= half:
        raise ProfileError(f"{origin.get('geometry.margin_mm', path)}: 'geometry.margin_mm' must "
                           f"be less than half the smaller side ({half:g} mm), "
                           f"got {g['margin_mm']!r}")


def _rgb3(v: list[float]) -> RGB:
    return (float(v[0]), float(v[1]), float(v[2]))


def _load_path(path: Path) -> TileProfile:
    path = path.resolve()
    data, origin, sources = load_merged(path, _SPEC, tile_search_path())
    _check_margin(data, origin, path)
    g, a = data["geometry"], data["airlight"]
    return TileProfile(
        id=data["id"], name=data["name"],
        width_mm=float(g["width_mm"]), height_mm=float(g["height_mm"]),
        thickness_mm=float(g["thickness_mm"]), margin_mm=float(g["margin_mm"]),
        refractive_index=float(data["optics"]["refractive_index"]),
        film_thickness_mm=float(data["film"]["thickness_mm"]),
        cost_per_tile=float(data["cost"]["per_tile"]), currency=data["cost"]["currency"],
        airlight=Airlight(A=_rgb3(a["A"]), sigma_per_mm=_rgb3(a["sigma_per_mm"]),
                          beta_per_mm=_rgb3(a["beta_per_mm"]), calibrated=a["calibrated"],
                          source=a["source"]),
        path=str(path), sha256=sources[0][1], inherited=tuple(sources[1:]))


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
