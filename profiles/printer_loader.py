"""Typed loading of printer profiles from TOML files (``profiles/printers/*.toml``).

A printer profile says which encoder drives the printer, how to reach it over USB, how layers are
rasterised, which media, paper and ribbons it uses, and how long a tile takes. The format is in
``docs/profiles.md``; lookup, inheritance, user overrides and errors work as for tiles
(:mod:`profiles.loader`), with the user folder ``<user_profile_dir()>/printers`` first.

Ink, media and paper names are checked against :mod:`drivers.alps.opcodes`, imported only while
validating so that importing :mod:`profiles` does not import the drivers.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ._toml import (BOOL, HEADER, ID_RE, POS, SCHEMA_VERSION, STR, Check, ProfileError, Spec,
                    find_parent, hint, index, is_num, load_merged, locate, read, search_path)

__all__ = ["PrinterProfile", "load_printer", "list_printers", "printer_search_path"]

LINKS = ("packet", "raw")
HALFTONES = ("error-diffusion", "blue-noise")
DPIS = (300, 600, 1200)


def _int(lo: int, hi: int | None = None, fmt: str = "d") -> Check:
    top = f" and <= {hi:{fmt}}" if hi is not None else ""
    return (f"an integer >= {lo:{fmt}}{top}",
            lambda v: type(v) is int and v >= lo and (hi is None or v <= hi))


def _one_of(choices: tuple[Any, ...]) -> Check:
    types = {type(c) for c in choices}
    return (f"one of {', '.join(map(repr, choices))}", lambda v: type(v) in types and v in choices)


_NAMES: Check = ("a list of distinct non-empty strings",
                 lambda v: isinstance(v, list) and len(set(map(str, v))) == len(v)
                 and all(isinstance(x, str) and x for x in v))
_TILE_SECONDS: Check = ("a table of tile id = seconds > 0",
                        lambda v: isinstance(v, dict) and all(
                            ID_RE.match(k) and is_num(s) and s > 0 for k, s in v.items()))
_U16 = _int(0, 0xFFFF, "#06x")

_SPEC: Spec = {
    "": {**HEADER, "driver": STR},
    "device": {"usb_vendor_id": _U16, "usb_product_id": _U16, "usb_model": STR,
               "link": _one_of(LINKS), "default_uri": STR},
    "raster": {"dpi": _one_of(DPIS), "halftone": _one_of(HALFTONES)},
    "media": {"type": STR, "paper": STR, "mirror": BOOL, "registration_marks": BOOL},
    "ribbons": {"installed": _NAMES, "colour": _NAMES, "white_passes": _int(0),
                "choke_dots": _int(0), "based_white_code": _int(0, 0xFF, "#04x")},
    "timing": {"seconds_per_pass": POS, "tile_seconds": _TILE_SECONDS},
    "limits": {"max_media_thickness_mm": POS},
}
_OPTIONAL = frozenset({"ribbons.based_white_code"})


@dataclass(frozen=True)
class PrinterProfile:
    """One printer profile. Times in seconds, lengths in mm; ink names are opcode-table names."""

    id: str
    name: str
    driver: str
    usb_vendor_id: int
    usb_product_id: int
    usb_model: str
    link: str
    default_uri: str
    dpi: int
    halftone: str
    media: str
    paper: str
    mirror: bool
    registration_marks: bool
    ribbons_installed: tuple[str, ...]
    colour_inks: tuple[str, ...]
    white_passes: int
    choke_dots: int
    based_white_code: int | None
    seconds_per_pass: float
    tile_seconds: dict[str, float] = field(hash=False)
    max_media_thickness_mm: float
    path: str
    sha256: str = ""
    inherited: tuple[tuple[str, str], ...] = ()  # (path, sha256) of each inherited file

    def passes_per_tile(self) -> int:
        """Ribbon passes per tile: the white underbase passes plus one per colour ink."""
        return self.white_passes + len(self.colour_inks)

    def estimate_seconds(self, tile_id: str) -> float:
        """Seconds to print one tile: ``timing.tile_seconds[tile_id]`` if given, else
        ``passes_per_tile() * seconds_per_pass``."""
        return self.tile_seconds.get(tile_id, self.passes_per_tile() * self.seconds_per_pass)

    def to_manifest(self) -> dict[str, Any]:
        """A plain JSON-able dict: every field but ``path``, ``passes_per_tile``, file hashes."""
        skip = ("path", "inherited")
        out: dict[str, Any] = {"schema": SCHEMA_VERSION}
        for name in self.__dataclass_fields__:
            if name not in skip:
                v = getattr(self, name)
                out[name] = (list(v) if isinstance(v, tuple) else
                             dict(v) if isinstance(v, dict) else v)
        out["passes_per_tile"] = self.passes_per_tile()
        out["inherited"] = [{"file": Path(p).name, "sha256": h} for p, h in self.inherited]
        return out


def _check_names(data: dict[str, Any], origin: dict[str, Path], path: Path) -> None:
    """Cross-checks: opcode-table names, ribbons, resolution, mirror. Imports the opcodes here."""
    from drivers.alps import opcodes

    def fail(dotted: str, msg: str) -> ProfileError:
        return ProfileError(f"{origin.get(dotted, path)}: {dotted!r} {msg}")

    def known(dotted: str, value: str, table: dict[str, Any], what: str) -> None:
        if value not in table:
            raise fail(dotted, f"names unknown {what} {value!r}{hint(value, set(table))}; "
                               f"known: {', '.join(table)}")

    m, r, dpi = data["media"], data["ribbons"], data["raster"]["dpi"]
    known("media.type", m["type"], opcodes.MEDIA, "media type")
    known("media.paper", m["paper"], opcodes.PAPER, "paper")
    for ink in r["installed"]:
        known("ribbons.installed", ink, opcodes.SELECT_CODE, "ink")
    for ink in r["colour"]:
        if ink == "white":
            raise fail("ribbons.colour", "must not list 'white': white is the underbase, "
                                         "set by 'ribbons.white_passes'")
        if ink not in r["installed"]:
            raise fail("ribbons.colour", f"lists {ink!r}, which is not in 'ribbons.installed' "
                                         f"({', '.join(r['installed'])})")
    if r["white_passes"] > 0 and "white" not in r["installed"]:
        raise fail("ribbons.white_passes", f"is {r['white_passes']} but 'white' is not in "
                                           "'ribbons.installed'")
    passes = r["white_passes"] + len(r["colour"])
    if not 0 < passes <= 7:
        raise fail("ribbons.white_passes", f"and 'ribbons.colour' make {passes} passes per sheet "
                                           f"({r['white_passes']} white + {len(r['colour'])} "
                                           "colour); a sheet takes 1 to 7 (at most 7 cassettes, "
                                           "as ppmtomd refuses more printing colours)")
    if dpi == 1200 and r["white_passes"] > 0:
        raise fail("raster.dpi", "cannot be 1200 when white is printed (white_passes > 0): the "
                                 "printer takes its scan pitch from the cassette barcode, so "
                                 "white prints at 600 dpi and a 1200 dpi job comes out twice as "
                                 "wide and shifted. Use 600 (600 x 600).")
    if m["mirror"] and r["white_passes"] > 0 and "based_white_code" not in r:
        raise fail("media.mirror", "= true needs 'ribbons.based_white_code': a reverse-viewed "
                                   "(face-down) film is printed colour first, then white over it, "
                                   "and special white (select 0x0B) cannot be printed over full "
                                   "colour on OHP film. That needs Based White (MDC-OPWH), whose "
                                   "select code is unknown. Set mirror = false, or white_passes = "
                                   "0, or give the code once verified.")


def _driver_of(path: Path, seen: tuple[Path, ...] = ()) -> str | None:
    """The ``driver`` key of a printer file or of the first file it inherits that has one."""
    data, _ = read(path)
    driver = data.get("driver")
    if isinstance(driver, str) or "inherits" not in data or path in seen:
        return driver if isinstance(driver, str) else None
    parent = data["inherits"]
    if not isinstance(parent, str) or not parent:
        return None                        # load_merged reports the bad 'inherits'
    return _driver_of(find_parent(parent, path, printer_search_path()), (*seen, path))


#: ``driver`` key -> the schema's loader; any other value is an ALPS (RGL) profile.
DRIVER_SCHEMAS = {"flatbed": "profiles.flatbed_loader:load_flatbed"}


def _load_path(path: Path):
    path = path.resolve()
    driver = _driver_of(path)
    if driver in DRIVER_SCHEMAS:
        import importlib

        module, _, func = DRIVER_SCHEMAS[driver].partition(":")
        return getattr(importlib.import_module(module), func)(path)
    data, origin, sources = load_merged(path, _SPEC, printer_search_path(), _OPTIONAL)
    _check_names(data, origin, path)
    d, ra, m, r, t = (data[k] for k in ("device", "raster", "media", "ribbons", "timing"))
    return PrinterProfile(
        id=data["id"], name=data["name"], driver=data["driver"],
        usb_vendor_id=d["usb_vendor_id"], usb_product_id=d["usb_product_id"],
        usb_model=d["usb_model"], link=d["link"], default_uri=d["default_uri"],
        dpi=ra["dpi"], halftone=ra["halftone"], media=m["type"], paper=m["paper"],
        mirror=m["mirror"], registration_marks=m["registration_marks"],
        ribbons_installed=tuple(r["installed"]), colour_inks=tuple(r["colour"]),
        white_passes=r["white_passes"], choke_dots=r["choke_dots"],
        based_white_code=r.get("based_white_code"),
        seconds_per_pass=float(t["seconds_per_pass"]),
        tile_seconds={k: float(v) for k, v in t["tile_seconds"].items()},
        max_media_thickness_mm=float(data["limits"]["max_media_thickness_mm"]),
        path=str(path), sha256=sources[0][1], inherited=tuple(sources[1:]))


def printer_search_path() -> list[Path]:
    """Return the printer folders, highest priority first: the user's, then the shipped one."""
    return search_path("printers")


def load_printer(name_or_path: str | os.PathLike[str]):
    """Load a printer profile by id (looked up on :func:`printer_search_path`) or by file path.

    Returns a :class:`PrinterProfile` (ALPS thermal transfer, ``driver = "alps-rgl"``) or a
    :class:`profiles.flatbed_loader.FlatbedProfile` (``driver = "flatbed"``).

    Raises
    ------
    ProfileError
        If the id is unknown (the message lists the known ids) or the file is invalid.
    """
    return _load_path(locate(name_or_path, "printer", printer_search_path()))


def list_printers() -> list:
    """Load every concrete printer profile on the search path, sorted by id (user files win)."""
    return [_load_path(p) for p in index(printer_search_path()).values()]
