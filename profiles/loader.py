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

import difflib
import hashlib
import importlib.resources
import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

__all__ = ["Airlight", "TileProfile", "ProfileError", "SCHEMA_VERSION", "load_tile",
           "list_tiles", "tile_search_path", "user_profile_dir"]

SCHEMA_VERSION = 1
_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")

RGB = tuple[float, float, float]


class ProfileError(ValueError):
    """A profile is missing or invalid; the message starts with the file path, then the key."""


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

def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _rgb(test: Callable[[float], bool]) -> Callable[[Any], bool]:
    return lambda v: isinstance(v, list) and len(v) == 3 and all(_is_num(x) and test(x) for x in v)


_STR = ("a non-empty string", lambda v: isinstance(v, str) and v.strip() != "")
_POS = ("a number > 0", lambda v: _is_num(v) and v > 0)
_NONNEG = ("a number >= 0", lambda v: _is_num(v) and v >= 0)

# table -> key -> (description, check); "" is the top level. Every key listed is required.
_SPEC: dict[str, dict[str, tuple[str, Callable[[Any], bool]]]] = {
    "": {"schema": (f"the integer {SCHEMA_VERSION} (no other version exists yet)",
                    lambda v: type(v) is int and v == SCHEMA_VERSION),
         "id": ("a string of letters, digits, '.', '_' or '-'",
                lambda v: isinstance(v, str) and bool(_ID_RE.match(v))),
         "name": _STR},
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
_TOP_KEYS = set(_SPEC[""]) | {"inherits"} | (set(_SPEC) - {""})


def _hint(key: str, choices: set[str]) -> str:
    close = difflib.get_close_matches(key, sorted(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_keys(data: dict[str, Any], path: Path) -> None:
    """Reject unknown keys and non-table sections in one raw (unmerged) file."""
    for key, value in data.items():
        if key not in _TOP_KEYS:
            raise ProfileError(f"{path}: unknown key {key!r}{_hint(key, _TOP_KEYS)}")
        if key in _SPEC and key != "":
            if not isinstance(value, dict):
                raise ProfileError(f"{path}: {key!r} must be a table, got {value!r}")
            for sub in value:
                if sub not in _SPEC[key]:
                    raise ProfileError(f"{path}: unknown key '{key}.{sub}'"
                                       f"{_hint(sub, set(_SPEC[key]))}")
    if "inherits" in data and not (isinstance(data["inherits"], str) and data["inherits"]):
        raise ProfileError(f"{path}: 'inherits' must be a profile id, got {data['inherits']!r}")


# --- reading and inheritance --------------------------------------------------------------------

def _read(path: Path) -> tuple[dict[str, Any], str]:
    """Parse one TOML file; return its data and the sha256 of its bytes."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ProfileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ProfileError(f"{path}: not valid TOML (not UTF-8: {exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\s*\(at line (\d+), column (\d+)\)$", msg)
        where = f"line {m[1]}: {msg[:m.start()]}, column {m[2]}" if m else msg
        raise ProfileError(f"{path}: not valid TOML ({where})") from None
    return data, hashlib.sha256(raw).hexdigest()


def _find_parent(parent_id: str, child: Path) -> Path:
    """Find the file an ``inherits`` id names: the child's folder first, then the search path.

    A file inheriting its own id (a user override building on the shipped file) is resolved
    only in the folders after its own on the search path.
    """
    search = [d.resolve() for d in tile_search_path()]
    if parent_id == child.stem:
        here = child.parent.resolve()
        dirs = search[search.index(here) + 1:] if here in search else search
    else:
        dirs = [child.parent.resolve()] + search
    for d in dirs:
        candidate = d / f"{parent_id}.toml"
        if candidate.is_file() and candidate.resolve() != child:
            return candidate.resolve()
    raise ProfileError(f"{child}: 'inherits' names unknown profile {parent_id!r} "
                       f"(searched {', '.join(map(str, dirs))})")


def _resolve(path: Path, chain: tuple[Path, ...] = ()
             ) -> tuple[dict[str, Any], dict[str, Path], list[tuple[str, str]]]:
    """Read ``path`` and everything it inherits, merged table by table, key by key.

    Returns the merged data, the file each dotted key came from, and (path, sha256) per file,
    the file itself first.
    """
    if path in chain:
        cycle = " -> ".join(p.name for p in (*chain, path))
        raise ProfileError(f"{chain[0]}: 'inherits' forms a cycle ({cycle})")
    data, digest = _read(path)
    _check_keys(data, path)
    merged: dict[str, Any] = {}
    origin: dict[str, Path] = {}
    sources = [(str(path), digest)]
    if "inherits" in data:
        parent, parent_origin, parent_sources = _resolve(
            _find_parent(data["inherits"], path), (*chain, path))
        merged = {k: v for k, v in parent.items() if k not in ("id", "inherits")}
        origin = {k: v for k, v in parent_origin.items() if k != "id"}
        sources += parent_sources
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
        for sub in value if isinstance(value, dict) else ():
            origin[f"{key}.{sub}"] = path
        origin[key] = path
    return merged, origin, sources


def _validate(data: dict[str, Any], origin: dict[str, Path], path: Path) -> None:
    """Check presence, types and ranges of every key of a merged profile."""
    for table, keys in _SPEC.items():
        section = data if table == "" else data.get(table, {})
        for key, (desc, check) in keys.items():
            dotted = f"{table}.{key}" if table else key
            if key not in section:
                raise ProfileError(f"{path}: missing key {dotted!r}")
            if not check(section[key]):
                raise ProfileError(f"{origin.get(dotted, path)}: {dotted!r} must be {desc}, "
                                   f"got {section[key]!r}")
    if data["id"] != path.stem:
        raise ProfileError(f"{path}: 'id' must equal the file name stem {path.stem!r}, "
                           f"got {data['id']!r}")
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
    if path.name.startswith("_"):
        raise ProfileError(f"{path}: abstract profile (name starts with '_'): it can only be "
                           "inherited, not loaded")
    data, origin, sources = _resolve(path)
    _validate(data, origin, path)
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

def user_profile_dir() -> Path:
    """Return the user's profile folder (it need not exist).

    ``$MULTILAYER_PROFILE_DIR`` if set, else ``$XDG_CONFIG_HOME/multilayer/profiles`` (when
    that is an absolute path), else ``~/.config/multilayer/profiles``. Tiles live in
    ``<dir>/tiles/*.toml`` and override shipped profiles with the same id.
    """
    env = os.environ.get("MULTILAYER_PROFILE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CONFIG_HOME")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".config"
    return base / "multilayer" / "profiles"


def _shipped_dir() -> Path:
    res = importlib.resources.files("profiles") / "tiles"
    return res if isinstance(res, Path) else Path(str(res))


def tile_search_path() -> list[Path]:
    """Return the tile folders, highest priority first: the user's, then the shipped one."""
    return [user_profile_dir() / "tiles", _shipped_dir()]


def _index() -> dict[str, Path]:
    """Map each concrete tile id to its file; earlier folders win."""
    found: dict[str, Path] = {}
    for d in reversed(tile_search_path()):
        if d.is_dir():
            found.update({p.stem: p for p in d.glob("*.toml") if not p.name.startswith("_")})
    return dict(sorted(found.items()))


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
    text = os.fspath(name_or_path)
    if text.endswith(".toml") or os.sep in text or "/" in text:
        return _load_path(Path(text).expanduser())
    index = _index()
    if text not in index:
        dirs = ", ".join(map(str, tile_search_path()))
        raise ProfileError(f"{text}: unknown tile id{_hint(text, set(index))}; known ids: "
                           f"{', '.join(index) or '(none)'} (searched {dirs})")
    return _load_path(index[text])


def list_tiles() -> list[TileProfile]:
    """Load every concrete tile profile on the search path, sorted by id.

    User files override shipped files with the same id. Abstract files (``_*.toml``) are
    skipped. An invalid file raises :class:`ProfileError` rather than being silently dropped.
    """
    return [_load_path(p) for p in _index().values()]
