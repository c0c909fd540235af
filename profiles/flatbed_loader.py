"""Typed loading of flatbed printer profiles (``driver = "flatbed"``): UV and Direct Jet printers
that put ink directly on the tile, through a RIP hot folder or over ESC/P2.

:func:`profiles.load_printer` dispatches here by the file's ``driver`` key; lookup, inheritance,
user overrides and error messages are those of every profile (:mod:`profiles._toml`). The format
is in ``docs/profiles.md`` ("Flatbed printers"). Every length is in mm, every time in seconds.

``[escp2]`` is optional (a printer reached only through its RIP has none); its
``white_channel_code`` is the ``ESC i`` colour byte of the white ink, which no public source
documents: a profile must say ``white_code_verified = false`` until someone has confirmed it on
the machine, and the ESC/P2 driver then warns before every job.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ._toml import (BOOL, HEADER, ID_RE, NONNEG, POS, SCHEMA_VERSION, STR, Check, ProfileError,
                    Spec, is_num, load_merged)

__all__ = ["FlatbedProfile", "load_flatbed", "WHITE_MODES", "TICKETS", "CONNECTIONS"]

WHITE_MODES = ("under", "only", "flood", "none")
TICKETS = ("durst", "printfactory", "json", "none")
CONNECTIONS = ("hotfolder", "escp2")
COLOUR_MODELS = ("rgb", "cmyk")
COMPRESSIONS = ("none", "deflate")
ESCP2_INKS = ("cyan", "magenta", "yellow", "black")


def _one_of(choices: tuple[Any, ...]) -> Check:
    types = {type(c) for c in choices}
    return (f"one of {', '.join(map(repr, choices))}", lambda v: type(v) in types and v in choices)


def _int(lo: int, hi: int) -> Check:
    return (f"an integer from {lo} to {hi}", lambda v: type(v) is int and lo <= v <= hi)


def _subset(choices: tuple[str, ...]) -> Check:
    return (f"a non-empty list of distinct names from {', '.join(map(repr, choices))}",
            lambda v: isinstance(v, list) and v and len(set(v)) == len(v)
            and all(isinstance(x, str) and x in choices for x in v))


_RGB8: Check = ("a list of three integers 0-255",
                lambda v: isinstance(v, list) and len(v) == 3
                and all(type(x) is int and 0 <= x <= 255 for x in v))
_IDS: Check = ("a list of tile ids", lambda v: isinstance(v, list)
               and all(isinstance(x, str) and ID_RE.match(x) for x in v))
_TILE_SECONDS: Check = ("a table of tile id = seconds > 0",
                        lambda v: isinstance(v, dict) and all(
                            ID_RE.match(k) and is_num(s) and s > 0 for k, s in v.items()))
_DIR: Check = ("a folder path (relative to the hot folder) or \"\" for none",
               lambda v: isinstance(v, str))
_FRACTION: Check = ("a number from 0 to 1", lambda v: is_num(v) and 0 <= v <= 1)

SPEC: Spec = {
    "": {**HEADER, "driver": ("the string \"flatbed\"", lambda v: v == "flatbed")},
    "device": {"default_uri": STR, "connections": _subset(CONNECTIONS)},
    "raster": {"dpi": _one_of((300, 360, 600, 720, 1200, 1440)),
               "colour_model": _one_of(COLOUR_MODELS), "bits_per_sample": _one_of((8, 16)),
               "compression": _one_of(COMPRESSIONS)},
    "white": {"mode": _one_of(WHITE_MODES), "channel_name": STR, "display_rgb": _RGB8,
              "choke_mm": NONNEG, "density": _FRACTION, "inverted": BOOL},
    "media": {"mirror": BOOL, "tiles": _IDS},
    "hotfolder": {"ticket": _one_of(TICKETS), "success_dir": _DIR, "error_dir": _DIR,
                  "report_dir": _DIR, "completion_timeout_s": POS, "poll_s": POS, "user": STR},
    "escp2": {"white_channel_code": _int(0, 255), "white_code_verified": BOOL,
              "dot_bits": _one_of((1, 2)), "band_lines": _int(1, 65535),
              "inks": _subset(ESCP2_INKS)},
    "timing": {"seconds_per_tile": POS, "tile_seconds": _TILE_SECONDS},
    "limits": {"max_media_thickness_mm": POS},
}
ESCP2_KEYS = frozenset(f"escp2.{k}" for k in SPEC["escp2"])
HOTFOLDER_KEYS = frozenset(f"hotfolder.{k}" for k in SPEC["hotfolder"])


@dataclass(frozen=True)
class FlatbedProfile:
    """One flatbed printer profile (lengths mm, times s, resolution dots per inch)."""

    id: str
    name: str
    driver: str
    default_uri: str
    connections: tuple[str, ...]
    dpi: int
    colour_model: str
    bits_per_sample: int
    compression: str
    white_mode: str
    white_channel_name: str
    white_display_rgb: tuple[int, int, int]
    white_choke_mm: float
    white_density: float
    white_inverted: bool
    mirror: bool
    tiles: tuple[str, ...]
    hotfolder: dict[str, Any] | None = field(hash=False)
    escp2: dict[str, Any] | None = field(hash=False)
    seconds_per_tile: float = 0.0
    tile_seconds: dict[str, float] = field(default_factory=dict, hash=False)
    max_media_thickness_mm: float = 0.0
    path: str = ""
    sha256: str = ""
    inherited: tuple[tuple[str, str], ...] = ()

    def estimate_seconds(self, tile_id: str) -> float:
        """Seconds to print one tile: ``timing.tile_seconds[tile_id]``, else ``seconds_per_tile``."""
        return self.tile_seconds.get(tile_id, self.seconds_per_tile)

    def choke_dots(self) -> int:
        """The white choke in printer dots."""
        return int(round(self.white_choke_mm * self.dpi / 25.4))

    def to_manifest(self) -> dict[str, Any]:
        """A plain JSON-able dict of every field but ``path`` (file hashes by name)."""
        out: dict[str, Any] = {"schema": SCHEMA_VERSION}
        for name in self.__dataclass_fields__:
            if name in ("path", "inherited"):
                continue
            v = getattr(self, name)
            out[name] = (list(v) if isinstance(v, tuple) else dict(v) if isinstance(v, dict)
                         else v)
        out["inherited"] = [{"file": Path(p).name, "sha256": h} for p, h in self.inherited]
        return out


def _cross_check(data: dict[str, Any], origin: dict[str, Path], path: Path) -> None:
    def fail(dotted: str, msg: str) -> ProfileError:
        return ProfileError(f"{origin.get(dotted, path)}: {dotted!r} {msg}")

    conns = data["device"]["connections"]
    for conn, table in (("hotfolder", "hotfolder"), ("escp2", "escp2")):
        if conn in conns:
            missing = [k for k in SPEC[table] if k not in data.get(table, {})]
            if missing:
                raise fail(f"{table}.{missing[0]}", f"is missing: 'device.connections' lists "
                                                    f"{conn!r}, which needs every key of [{table}]")
        elif table in data:
            raise fail(table, f"is given but 'device.connections' does not list {conn!r}")
    uri = data["device"]["default_uri"]
    scheme = "hotfolder" if uri.startswith("hotfolder://") else "escp2"
    if scheme not in conns:
        raise fail("device.default_uri", f"is {uri!r} but 'device.connections' does not list "
                                         f"{scheme!r}")
    if "escp2" in conns and 1440 % data["raster"]["dpi"]:
        raise fail("raster.dpi", f"is {data['raster']['dpi']} but ESC/P2 positions in units of "
                                 f"1/1440 in: with 'escp2' in 'device.connections' it must divide "
                                 f"1440 (360, 720, 1440)")
    if data["white"]["mode"] == "only" and data["media"]["mirror"]:
        raise fail("media.mirror", "= true makes no sense with white.mode = \"only\" (a "
                                   "white-only tile has no colour to read through the glass)")


def load_flatbed(path: Path) -> FlatbedProfile:
    """Load and check one flatbed printer file (its ``driver`` must be ``"flatbed"``)."""
    from .printer_loader import printer_search_path

    data, origin, sources = load_merged(path, SPEC, printer_search_path(),
                                        ESCP2_KEYS | HOTFOLDER_KEYS)
    _cross_check(data, origin, path)
    d, ra, wh, m, t = (data[k] for k in ("device", "raster", "white", "media", "timing"))
    return FlatbedProfile(
        id=data["id"], name=data["name"], driver=data["driver"], default_uri=d["default_uri"],
        connections=tuple(d["connections"]), dpi=ra["dpi"], colour_model=ra["colour_model"],
        bits_per_sample=ra["bits_per_sample"], compression=ra["compression"],
        white_mode=wh["mode"], white_channel_name=wh["channel_name"],
        white_display_rgb=tuple(wh["display_rgb"]), white_choke_mm=float(wh["choke_mm"]),
        white_density=float(wh["density"]), white_inverted=wh["inverted"], mirror=m["mirror"],
        tiles=tuple(m["tiles"]),
        hotfolder=dict(data["hotfolder"]) if "hotfolder" in data else None,
        escp2=dict(data["escp2"]) if "escp2" in data else None,
        seconds_per_tile=float(t["seconds_per_tile"]),
        tile_seconds={k: float(v) for k, v in t["tile_seconds"].items()},
        max_media_thickness_mm=float(data["limits"]["max_media_thickness_mm"]),
        path=str(path), sha256=sources[0][1], inherited=tuple(sources[1:]))
