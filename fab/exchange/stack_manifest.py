"""``stack.json`` checked field by field (DESIGN section 3): the one validator of stack folders.

Every command that reads a stack folder (``preview``, ``print``, ``print-layer``, the dry run)
reads it through :func:`fab.exchange.stack_folder.read_stack`, which parses the JSON and hands
it to :func:`check_manifest`. Whatever passes is safe to use as it is: numbers are finite and in
range, the layers are indexed 0 .. L-1 once each with depths increasing, the matrix is 4 x 4, the
records that other parts read (``tile``, ``source``) have the types those parts expect.

Public objects
--------------
check_manifest
    The parsed JSON -> the layer entries in index order (raises ManifestError).
ManifestError
    One field's problem, naming the field (``layers[3].z_mm``, ``tile.id``).
LayerEntry, MAX_LAYERS, MAX_LAYER_PIXELS, REQUIRED_FIELDS
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import PurePosixPath, PureWindowsPath
from typing import Any

from PIL import Image

from fab.stack import KINDS, STACK_FORMAT, STACK_VERSION

__all__ = ["check_manifest", "ManifestError", "LayerEntry", "MAX_LAYERS", "MAX_LAYER_PIXELS",
           "REQUIRED_FIELDS"]

REQUIRED_FIELDS = ("format", "version", "kind", "width_px", "height_px", "pixel_pitch_mm",
                   "layers", "theta_max_deg", "tile", "model_to_stack", "source", "steps")
#: More tiles than any stack is made of: a manifest claiming more is damaged.
MAX_LAYERS = 1000
#: Pixels of one layer: PIL's own decompression-bomb limit (about 89 M, 9459 x 9459): a 4 in tile
#: at 2400 dpi, a 6 in tile at 1575 dpi. Larger layers are refused before anything is decoded.
MAX_LAYER_PIXELS = int(Image.MAX_IMAGE_PIXELS or 89_478_485)
#: Pixel pitch bounds, mm (0.1 um to 10 cm): outside them the manifest is damaged.
PITCH_RANGE_MM = (1e-4, 100.0)
#: Largest |z_mm| of a layer, mm.
MAX_DEPTH_MM = 1e4
#: Largest magnitude of a ``model_to_stack`` entry: beyond it, the stack's arithmetic overflows.
MAX_MATRIX_ENTRY = 1e12
#: Numbers a tile record may carry, with their bounds (inclusive; the profile loader's where it
#: has them).
_TILE_NUMBERS = {"width_mm": (0.0, 1e4), "height_mm": (0.0, 1e4), "thickness_mm": (0.0, 1e4),
                 "margin_mm": (0.0, 1e4), "film_thickness_mm": (0.0, 1e4),
                 "cost_per_tile": (0.0, 1e9), "layer_spacing_mm": (0.0, 1e4),
                 "printable_width_mm": (0.0, 1e4), "printable_height_mm": (0.0, 1e4),
                 "refractive_index": (1.0, 3.0)}
#: The airlight triples and their bounds: A in [0, 1], the coefficients per mm.
_AIRLIGHT = {"A": (0.0, 1.0), "sigma_per_mm": (0.0, 1e3), "beta_per_mm": (0.0, 1e3)}
#: How a tile record's stack is assembled (the tile loader's values), and its film held.
_ASSEMBLIES = ("air-gap", "laminated")
_FILM_MOUNTINGS = ("loose", "bonded")
#: The surround a surface stack was computed for (``steps.surround``): what ``--surround`` takes.
SURROUND_RANGE = (0.0, 10.0)


class ManifestError(ValueError):
    """A field of ``stack.json`` that is missing, of the wrong type or out of range; the message
    names the field (the caller adds the file)."""


@dataclass(frozen=True)
class LayerEntry:
    """One checked entry of ``layers``: index k, depth (mm), image file relative to the folder."""

    index: int
    z_mm: float
    image: str


def _kind_of(value: Any) -> str:
    names = {dict: "an object", list: "a list", str: "a string", bool: "true/false",
             type(None): "null", int: "a number", float: "a number"}
    return names.get(type(value), type(value).__name__)


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _fail(field: str, expected: str, value: Any) -> ManifestError:
    return ManifestError(f"field '{field}' must be {expected}; it is {_kind_of(value)} "
                         f"({_shown(value)})")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number(value: Any, field: str, lo: float | None = None, hi: float | None = None, *,
            open_lo: bool = False, open_hi: bool = False, what: str = "a number") -> float:
    """``value`` as a finite float within the bounds (open or closed), else ManifestError."""
    try:
        x = float(value) if _is_number(value) else math.nan
    except OverflowError:      # a JSON integer too long for a float
        x = math.nan
    if not math.isfinite(x):
        raise _fail(field, f"a finite {what}", value)
    low_ok = lo is None or (x > lo if open_lo else x >= lo)
    high_ok = hi is None or (x < hi if open_hi else x <= hi)
    if not (low_ok and high_ok):
        span = (f"{'(' if open_lo else '['}{'-inf' if lo is None else f'{lo:g}'}, "
                f"{'inf' if hi is None else f'{hi:g}'}{')' if open_hi else ']'}")
        raise ManifestError(f"field '{field}' is {x:g}, outside {span}")
    return x


def _integer(value: Any, field: str, lo: int, hi: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise _fail(field, "a whole number", value)
    if not lo <= value <= hi:
        raise ManifestError(f"field '{field}' is {value}, outside [{lo}, {hi}]")
    return value


def _text(value: Any, field: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _fail(field, "a non-empty string", value)
    return value


def _object(value: Any, field: str) -> dict:
    if not isinstance(value, dict):
        raise _fail(field, "an object", value)
    return value


def _numbers(value: Any, field: str, count: int, lo: float | None = None,
             hi: float | None = None) -> list[float]:
    if not isinstance(value, list) or len(value) != count:
        raise _fail(field, f"a list of {count} numbers", value)
    return [_number(v, f"{field}[{i}]", lo, hi) for i, v in enumerate(value)]


def _image_name(value: Any, field: str) -> str:
    """A file inside the stack folder: relative, no '..', no drive (either path flavour)."""
    name = _text(value, field)
    for flavour in (PurePosixPath, PureWindowsPath):
        path = flavour(name)
        if path.is_absolute() or path.drive or ".." in path.parts:
            raise ManifestError(f"field '{field}' is {name!r}: a layer image must be a file "
                                "inside the stack folder")
    return name


def _matrix(value: Any, field: str) -> None:
    rows = value if isinstance(value, list) and len(value) == 4 else None
    if rows is not None and all(isinstance(r, list) and len(r) == 4 for r in rows):
        for i, row in enumerate(rows):
            _numbers(row, f"{field}[{i}]", 4, -MAX_MATRIX_ENTRY, MAX_MATRIX_ENTRY)
        return
    if isinstance(value, list) and len(value) == 16:      # row-major, flattened
        _numbers(value, field, 16, -MAX_MATRIX_ENTRY, MAX_MATRIX_ENTRY)
        return
    raise _fail(field, "a 4 x 4 matrix (four rows of four numbers)", value)


def _check_tile(tile: Any) -> None:
    tile = _object(tile, "tile")
    _text(tile.get("id"), "tile.id")
    for key, (lo, hi) in _TILE_NUMBERS.items():
        if key in tile:
            _number(tile[key], f"tile.{key}", lo, hi)
    if "critical_angle_deg" in tile:
        _number(tile["critical_angle_deg"], "tile.critical_angle_deg", 0.0, 90.0,
                open_lo=True, open_hi=True, what="angle in degrees")
    if "airlight" in tile:
        air = _object(tile["airlight"], "tile.airlight")
        for key, (lo, hi) in _AIRLIGHT.items():
            if key in air:
                _numbers(air[key], f"tile.airlight.{key}", 3, lo, hi)
        if "calibrated" in air and not isinstance(air["calibrated"], bool):
            raise _fail("tile.airlight.calibrated", "true or false", air["calibrated"])
    if "assembly" in tile and tile["assembly"] not in _ASSEMBLIES:
        raise _fail("tile.assembly", " or ".join(map(repr, _ASSEMBLIES)), tile["assembly"])
    if "film_mounting" in tile and tile["film_mounting"] is not None \
            and tile["film_mounting"] not in _FILM_MOUNTINGS:
        raise _fail("tile.film_mounting", " or ".join(map(repr, _FILM_MOUNTINGS)) + " or null",
                    tile["film_mounting"])


def _check_steps(steps: Any) -> None:
    steps = _object(steps, "steps")
    if "surround" in steps:
        _number(steps["surround"], "steps.surround", *SURROUND_RANGE)


def _check_source(source: Any) -> None:
    source = _object(source, "source")
    for key in ("file", "sha256"):
        if key in source and not isinstance(source[key], str):
            raise _fail(f"source.{key}", "a string", source[key])
    if "shape" in source:
        shape = source["shape"]
        if not isinstance(shape, list) or not shape:
            raise _fail("source.shape", "a list of whole numbers", shape)
        for i, n in enumerate(shape):
            _integer(n, f"source.shape[{i}]", 1, 1 << 31)


def _check_layers(layers: Any) -> list[LayerEntry]:
    if not isinstance(layers, list):
        raise _fail("layers", "a list of {index, z_mm, image} objects", layers)
    if not layers:
        raise ManifestError("field 'layers' is empty: a stack has at least one layer")
    if len(layers) > MAX_LAYERS:
        raise ManifestError(f"field 'layers' lists {len(layers)} layers, more than {MAX_LAYERS}")
    entries, seen = [], {}
    for k, entry in enumerate(layers):
        field = f"layers[{k}]"
        entry = _object(entry, field)
        for key in ("index", "z_mm", "image"):
            if key not in entry:
                raise ManifestError(f"field '{field}' has no '{key}'")
        index = _integer(entry["index"], f"{field}.index", 0, len(layers) - 1)
        if index in seen:
            raise ManifestError(f"field '{field}.index' is {index}, which layers[{seen[index]}] "
                                "has already: every layer index appears once")
        seen[index] = k
        z = _number(entry["z_mm"], f"{field}.z_mm", -MAX_DEPTH_MM, MAX_DEPTH_MM,
                    what="depth in mm")
        entries.append(LayerEntry(index, z, _image_name(entry["image"], f"{field}.image")))
    entries.sort(key=lambda e: e.index)        # indices are 0 .. L-1, each once
    for before, after in zip(entries, entries[1:]):
        if not after.z_mm > before.z_mm:
            raise ManifestError(f"field 'layers[{seen[after.index]}].z_mm' of layer {after.index} "
                                f"is {after.z_mm:g} mm, not behind layer {before.index} at "
                                f"{before.z_mm:g} mm: depths must increase from the front layer")
    return entries


def check_manifest(data: Any) -> list[LayerEntry]:
    """Check a parsed ``stack.json``.

    Parameters
    ----------
    data : any
        What ``json.loads`` made of the file.

    Returns
    -------
    list of LayerEntry
        The layers in index order, 0 .. L-1, depths strictly increasing.

    Raises
    ------
    ManifestError
        The first field at fault: a missing field, a wrong type, a number that is not finite or
        out of range (``width_px x height_px`` above :data:`MAX_LAYER_PIXELS`, ``theta_max_deg``
        outside (0, 90), a non-positive pixel pitch), a layer without ``index``, ``z_mm`` or
        ``image``, a repeated or missing index, depths that do not increase, an image outside
        the folder, a ``tile`` without a string ``id`` or with bad numbers, a ``source`` or
        ``steps`` that is not an object, a ``model_to_stack`` that is not 4 x 4.
    """
    if not isinstance(data, dict):
        raise ManifestError(f"expected a JSON object, got {_kind_of(data)}")
    for key in REQUIRED_FIELDS:
        if key not in data:
            raise ManifestError(f"missing field '{key}'")
    if data["format"] != STACK_FORMAT:
        raise ManifestError(f"format is {_shown(data['format'])}, expected {STACK_FORMAT!r}")
    if not _is_number(data["version"]) or data["version"] != STACK_VERSION:
        raise ManifestError(f"version {_shown(data['version'])} is not supported (this program "
                            f"reads {STACK_VERSION})")
    if not isinstance(data["kind"], str) or data["kind"] not in KINDS:
        raise ManifestError(f"kind {_shown(data['kind'])} is not one of {', '.join(KINDS)}")
    width = _integer(data["width_px"], "width_px", 1, MAX_LAYER_PIXELS)
    height = _integer(data["height_px"], "height_px", 1, MAX_LAYER_PIXELS)
    if width * height > MAX_LAYER_PIXELS:
        raise ManifestError(f"fields 'width_px' x 'height_px' are {width} x {height} px, more "
                            f"than {MAX_LAYER_PIXELS} pixels per layer")
    _number(data["pixel_pitch_mm"], "pixel_pitch_mm", *PITCH_RANGE_MM, what="length in mm")
    _number(data["theta_max_deg"], "theta_max_deg", 0.0, 90.0, open_lo=True, open_hi=True,
            what="angle in degrees")
    _check_tile(data["tile"])
    _matrix(data["model_to_stack"], "model_to_stack")
    _check_source(data["source"])
    _check_steps(data["steps"])
    return _check_layers(data["layers"])
