"""Transfer functions: volume values to ink absorbance per channel (DESIGN section 6).

A transfer function is a *window* (level ``L``, width ``W`` in the volume's units, e.g. HU) that
maps a value ``v`` to ``t = clip((v - (L - W/2)) / W, 0, 1)``, then a piecewise-linear *ramp*
from ``t`` to relative absorbances ``r = (r_R, r_G, r_B)`` in [0, 1], then a *density*: the ink's
decadic optical density per millimetre of source path, ``mu(v) = density * r(v)`` (OD/mm). The
ratios between the channels of ``r`` set the hue: a print that absorbs blue most transmits
yellowish light (``T = 10 ** -OD`` per channel under a white backlight).

The window may be automatic (resolved from the data by :meth:`TransferFunction.resolve_window`)
and the density may be automatic (``None``, resolved later by the volume pipeline). Presets and
user files are TOML; the format is described in ``docs/transfer_functions.md``.

Public objects: :class:`TransferError`, :class:`Window`, :class:`TransferFunction`,
:func:`load_transfer`, :func:`list_presets`, :data:`PRESET_NAMES`.
"""

from __future__ import annotations

import difflib
import importlib.resources
import math
import os
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TransferError", "Window", "TransferFunction", "load_transfer", "list_presets",
           "PRESET_NAMES", "UNITS", "DEFAULT_PERCENTILES", "SCHEMA_VERSION"]

#: The shipped presets, in ``profiles/transfer/<name>.toml``.
PRESET_NAMES: tuple[str, ...] = ("grey", "ct-bone", "ct-soft-tissue", "mri-brain")
#: Units a window may be given in: Hounsfield units, or the volume's own (unitless) values.
UNITS: tuple[str, ...] = ("HU", "value")
#: Percentiles of the non-background voxels spanned by an automatic window.
DEFAULT_PERCENTILES: tuple[float, float] = (1.0, 99.5)
SCHEMA_VERSION = 1

_MAX_SAMPLE = 2_000_000   # automatic windows: percentiles of at most this many voxels
_SAMPLE_SEED = 20111212   # fixed seed: the same volume always gives the same window
_LUT_MIN_VOXELS = 1 << 16  # 8/16-bit integer volumes larger than this go through a table


class TransferError(ValueError):
    """A transfer function is invalid or missing; the message names the file (or preset), then
    the key at fault."""


# --- checks shared by files, descriptions and the constructors ----------------------------------

def _fail(where: str, key: str, problem: str) -> None:
    raise TransferError(f"{where}: {key}: {problem}")


def _is_num(v: Any) -> bool:
    return (isinstance(v, (int, float, np.integer, np.floating))
            and not isinstance(v, (bool, np.bool_)) and math.isfinite(v))


def _number(v: Any, where: str, key: str) -> float:
    if not _is_num(v):
        _fail(where, key, f"must be a finite number, got {v!r}")
    return float(v)


def _positive(v: Any, where: str, key: str) -> float:
    x = _number(v, where, key)
    if x <= 0:
        _fail(where, key, f"must be > 0, got {v!r}")
    return x


def _percentiles(v: Any, where: str, key: str) -> tuple[float, float]:
    if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(_is_num(x) for x in v)):
        _fail(where, key, f"must be two finite numbers [low, high], got {v!r}")
    lo, hi = float(v[0]), float(v[1])
    if not 0.0 <= lo < hi <= 100.0:
        _fail(where, key, f"must satisfy 0 <= low < high <= 100, got {list(v)!r}")
    return lo, hi


def _ramp(v: Any, where: str, key: str) -> np.ndarray:
    rows = v.tolist() if isinstance(v, np.ndarray) else v
    if not isinstance(rows, (list, tuple)) or len(rows) < 2:
        _fail(where, key, f"must be a list of at least 2 points [t, R, G, B], got {v!r}")
    for i, p in enumerate(rows):
        if not (isinstance(p, (list, tuple)) and len(p) == 4 and all(_is_num(x) for x in p)):
            _fail(where, f"{key}[{i}]", f"must be 4 finite numbers [t, R, G, B], got {p!r}")
        if not 0.0 <= p[0] <= 1.0:
            _fail(where, f"{key}[{i}]", f"t must be in [0, 1], got {p[0]!r}")
        if i and p[0] <= rows[i - 1][0]:
            _fail(where, f"{key}[{i}]", f"t must increase ({p[0]!r} after {rows[i - 1][0]!r})")
        for name, a in zip("RGB", p[1:]):
            if a < 0:
                _fail(where, f"{key}[{i}]", f"absorbance {name} must be >= 0, got {a!r}")
    arr = np.array(rows, dtype=np.float64)
    top = float(arr[:, 1:].max())
    if not 0.0 < top <= 1.0:
        _fail(where, key, f"the largest absorbance must be in (0, 1] (absorbances are relative; "
                          f"the strength is density_od_per_mm), got {top!r}")
    arr.setflags(write=False)
    return arr


def _check_keys(table: dict[str, Any], allowed: tuple[str, ...], where: str, prefix: str) -> None:
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise TransferError(f"{where}: unknown key {prefix}{key}{hint}; "
                                f"allowed: {', '.join(allowed)}")


def _header(data: dict[str, Any], where: str) -> tuple[str, str, str]:
    """Check the top-level ``name``, ``units`` and (optional) ``description``."""
    for key in ("name", "units"):
        if key not in data:
            _fail(where, key, "missing")
    if not isinstance(data["name"], str) or not data["name"].strip():
        _fail(where, "name", f"must be a non-empty string, got {data['name']!r}")
    if data["units"] not in UNITS:
        _fail(where, "units", f"must be one of {', '.join(map(repr, UNITS))}, "
                              f"got {data['units']!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        _fail(where, "description", f"must be a string, got {description!r}")
    return data["name"], data["units"], description


def _window(table: Any, where: str, prefix: str) -> tuple[Window | None, tuple[float, float]]:
    """Parse a window table/dict: (Window, default percentiles) or (None, percentiles)."""
    label = prefix.strip(". ") or "window"
    if not isinstance(table, dict):
        _fail(where, label, f"must be a table with level and width, or auto = true; got {table!r}")
    _check_keys(table, ("level", "width", "auto", "percentiles"), where, prefix)
    auto = table.get("auto", False)
    if not isinstance(auto, bool):
        _fail(where, f"{prefix}auto", f"must be true or false, got {auto!r}")
    if auto:
        for key in ("level", "width"):
            if key in table:
                _fail(where, f"{prefix}{key}", "cannot be given with auto = true (an automatic "
                                               "window is computed from the data)")
        return None, _percentiles(table.get("percentiles", list(DEFAULT_PERCENTILES)), where,
                                  f"{prefix}percentiles")
    if "percentiles" in table:
        _fail(where, f"{prefix}percentiles", "only applies to an automatic window (auto = true)")
    for key in ("level", "width"):
        if key not in table:
            _fail(where, f"{prefix}{key}", "missing (give level and width, or auto = true)")
    return (Window(_number(table["level"], where, f"{prefix}level"),
                   _positive(table["width"], where, f"{prefix}width")), DEFAULT_PERCENTILES)


# --- the model -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Window:
    """Linear window: ``t = clip((v - (level - width / 2)) / width, 0, 1)``.

    ``level`` and ``width`` are in the volume's units (HU for CT); ``width > 0``.
    """

    level: float
    width: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "level", _number(self.level, "window", "level"))
        object.__setattr__(self, "width", _positive(self.width, "window", "width"))

    def apply(self, values: np.ndarray) -> np.ndarray:
        """Window values into [0, 1].

        Parameters
        ----------
        values : (...) array_like
            Volume values in the window's units (any real dtype).

        Returns
        -------
        (...) float32
            ``t`` in [0, 1]; values below the window give 0, above it 1, NaN gives 0.
        """
        return _window_t(values, self, np.float32)


def _window_t(values: Any, window: Window, out_dtype: type) -> np.ndarray:
    v = np.asarray(values)
    wide = (v.dtype.kind == "f" and v.dtype.itemsize > 4) or (v.dtype.kind in "iu"
                                                                and v.dtype.itemsize > 2)
    work = np.float64 if (wide or out_dtype is np.float64) else np.float32
    t = v.astype(work)   # a copy, also for 0-d input
    t -= work(window.level - window.width / 2.0)
    t /= work(window.width)
    np.clip(t, 0.0, 1.0, out=t)
    if v.dtype.kind == "f":
        t[np.isnan(t)] = 0.0
    return t.astype(out_dtype, copy=False)


@dataclass(frozen=True)
class TransferFunction:
    """Volume value -> ink absorbance per channel [R, G, B].

    Attributes
    ----------
    name, source : str
        Short name, and where it came from (``"preset ct-bone"`` or the TOML file's path).
    units : str
        Units the window is in: ``"HU"`` or ``"value"``.
    ramp : (P, 4) float64
        Control points ``t, a_R, a_G, a_B``, ``P >= 2``, ``t`` strictly increasing in [0, 1],
        relative absorbances ``a >= 0`` with the largest in (0, 1]; piecewise linear in ``t``,
        constant beyond the first and last points. Read-only.
    window : Window or None
        ``None``: automatic, see :meth:`resolve_window`.
    percentiles : (low, high)
        Percentiles (in [0, 100]) spanned by an automatic window.
    density_od_per_mm : float or None
        Decadic optical density per mm of source path at relative absorbance 1; ``None`` is
        automatic (resolved by the volume pipeline).
    description : str
    """

    name: str
    source: str
    units: str
    ramp: np.ndarray
    window: Window | None
    percentiles: tuple[float, float] = DEFAULT_PERCENTILES
    density_od_per_mm: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        where = self.source if isinstance(self.source, str) and self.source else "transfer function"
        for key in ("name", "source", "description"):
            if not isinstance(getattr(self, key), str) or (key == "name" and not self.name.strip()):
                _fail(where, key, f"must be a {'non-empty ' if key == 'name' else ''}string, "
                                  f"got {getattr(self, key)!r}")
        if self.units not in UNITS:
            _fail(where, "units", f"must be one of {', '.join(UNITS)}, got {self.units!r}")
        if self.window is not None and not isinstance(self.window, Window):
            _fail(where, "window", f"must be a Window or None, got {self.window!r}")
        set_ = object.__setattr__
        set_(self, "ramp", _ramp(self.ramp, where, "ramp"))
        set_(self, "percentiles", _percentiles(self.percentiles, where, "percentiles"))
        if self.density_od_per_mm is not None:
            set_(self, "density_od_per_mm",
                 _positive(self.density_od_per_mm, where, "density_od_per_mm"))

    def _key(self) -> tuple:
        return (self.name, self.source, self.units, self.ramp.shape, self.ramp.tobytes(),
                self.window, self.percentiles, self.density_od_per_mm, self.description)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TransferFunction):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    # --- copies ---

    def resolve_window(self, values: np.ndarray) -> TransferFunction:
        """Fill an automatic window from the data.

        The window spans ``percentiles`` of the finite voxel values strictly greater than the
        volume's minimum (the background). If the two percentiles coincide the width is 1. A
        constant volume (no value above the minimum) has nothing that absorbs and is refused. Exact up to 2 M such voxels; above that, from a
        fixed-seed random sample of 2 M of them (the same volume always gives the same window).

        Parameters
        ----------
        values : (...) array_like
            The volume (any shape, real dtype), in ``units``.

        Returns
        -------
        TransferFunction
            A copy with ``window`` set (unchanged copy if it was already set).

        Raises
        ------
        TransferError
            No finite values, or every value the same ("nothing in the volume absorbs").
        """
        if self.window is not None:
            return replace(self)
        flat = np.asarray(values).ravel()
        if flat.dtype.kind == "f" and not np.isfinite(flat).all():
            flat = flat[np.isfinite(flat)]
        if flat.size == 0:
            _fail(self.source, "window", "cannot be resolved automatically: no finite values")
        fg = flat[flat > flat.min()]
        if fg.size == 0:
            _fail(self.source, "window", f"nothing in the volume absorbs: every voxel has the "
                                         f"value {float(flat[0]):g}, so an automatic window has "
                                         "nothing to span (give --window LEVEL,WIDTH to print "
                                         "a uniform block)")
        if fg.size > _MAX_SAMPLE:
            fg = fg[np.random.default_rng(_SAMPLE_SEED).integers(0, fg.size, _MAX_SAMPLE)]
        lo, hi = (float(x) for x in np.percentile(fg, self.percentiles))
        if hi > lo:
            return self.with_window((lo + hi) / 2.0, hi - lo)
        return self.with_window(lo, 1.0)

    def with_window(self, level: float, width: float) -> TransferFunction:
        """A copy with a fixed window (``level``, ``width`` in ``units``; ``width > 0``)."""
        return replace(self, window=Window(_number(level, self.source, "window level"),
                                           _positive(width, self.source, "window width")))

    def with_density(self, density_od_per_mm: float) -> TransferFunction:
        """A copy with the ink density fixed (OD per mm of source path, finite and > 0)."""
        return replace(self, density_od_per_mm=_positive(density_od_per_mm, self.source,
                                                         "density_od_per_mm"))

    # --- evaluation ---

    def relative_absorbance(self, values: np.ndarray) -> np.ndarray:
        """Relative absorbance per channel, ``r(v)`` = ramp(window(v)).

        Parameters
        ----------
        values : (...) array_like
            Volume values in ``units``.

        Returns
        -------
        (..., 3) float32
            ``r_R, r_G, r_B`` in [0, 1].

        Raises
        ------
        TransferError
            If the window is automatic and not yet resolved.
        """
        if self.window is None:
            _fail(self.source, "window", "automatic window not resolved (call resolve_window "
                                         "with the volume first)")
        v = np.asarray(values)
        if v.dtype.kind in "iu" and v.dtype.itemsize <= 2 and v.size > _LUT_MIN_VOXELS:
            # 8/16-bit data: evaluate every value in the data's range once, then look up
            lo, hi = int(v.min()), int(v.max())
            table = self._relative(np.arange(lo, hi + 1).astype(v.dtype))
            return table[np.subtract(v, lo, dtype=np.int32)]
        return self._relative(v)

    def _relative(self, v: np.ndarray) -> np.ndarray:
        t = _window_t(v, self.window, np.float64)
        out = np.empty(t.shape + (3,), np.float32)
        for c in range(3):
            out[..., c] = np.interp(t, self.ramp[:, 0], self.ramp[:, c + 1])
        return out

    def absorbance(self, values: np.ndarray) -> np.ndarray:
        """Ink absorbance ``mu(v) = density_od_per_mm * r(v)``.

        Parameters
        ----------
        values : (...) array_like
            Volume values in ``units``.

        Returns
        -------
        (..., 3) float32
            Decadic optical density per mm of source path, per channel [R, G, B].

        Raises
        ------
        TransferError
            If the density or the window is not resolved.
        """
        if self.density_od_per_mm is None:
            _fail(self.source, "density_od_per_mm", "automatic density not resolved (call "
                                                    "with_density first)")
        out = self.relative_absorbance(values)
        out *= np.float32(self.density_od_per_mm)
        return out

    # --- manifests ---

    def describe(self) -> dict[str, Any]:
        """A JSON-able manifest entry; :meth:`from_description` inverts it exactly.

        Returns
        -------
        dict
            ``name``, ``source``, ``units``, ``window`` (``{"level", "width"}`` or
            ``{"auto": true, "percentiles": [low, high]}``), ``ramp`` (list of ``[t, R, G, B]``),
            ``density_od_per_mm`` (float or None), ``description``, and ``percentiles`` (those an
            automatic window spans, kept after the window is resolved).
        """
        window = ({"auto": True, "percentiles": list(self.percentiles)} if self.window is None
                  else {"level": self.window.level, "width": self.window.width})
        return {"name": self.name, "source": self.source, "units": self.units, "window": window,
                "ramp": self.ramp.tolist(), "density_od_per_mm": self.density_od_per_mm,
                "description": self.description, "percentiles": list(self.percentiles)}

    @classmethod
    def from_description(cls, d: dict[str, Any]) -> TransferFunction:
        """Rebuild a transfer function from :meth:`describe` output.

        ``name``, ``units``, ``window`` and ``ramp`` are required; ``source`` (default
        ``"description"``), ``density_od_per_mm``, ``description`` and ``percentiles`` optional.

        Raises
        ------
        TransferError
            Naming the key at fault.
        """
        where = "transfer description"
        if not isinstance(d, dict):
            raise TransferError(f"{where}: must be a dict, got {type(d).__name__}")
        _check_keys(d, ("name", "source", "units", "window", "ramp", "density_od_per_mm",
                        "description", "percentiles"), where, "")
        for key in ("name", "units", "window", "ramp"):
            if key not in d:
                _fail(where, key, "missing")
        window, pct = _window(d["window"], where, "window.")
        if "percentiles" in d:
            top = _percentiles(d["percentiles"], where, "percentiles")
            if window is None and "percentiles" in d["window"] and top != pct:
                _fail(where, "percentiles", f"{list(top)} disagrees with window.percentiles "
                                            f"{list(pct)}")
            pct = top
        name, units, description = _header(d, where)
        density = d.get("density_od_per_mm")
        if density is not None:
            density = _positive(density, where, "density_od_per_mm")
        source = d.get("source", "description")
        if not isinstance(source, str):
            _fail(where, "source", f"must be a string, got {source!r}")
        return cls(name=name, source=source, units=units, ramp=_ramp(d["ramp"], where, "ramp"),
                   window=window, percentiles=pct, density_od_per_mm=density,
                   description=description)


# --- files and presets ---------------------------------------------------------------------------

_TOP_KEYS = ("schema", "name", "description", "units", "window", "ink")
_INK_KEYS = ("density_od_per_mm", "ramp")


def _from_toml(raw: bytes, where: str, source: str) -> TransferFunction:
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise TransferError(f"{where}: not valid TOML (not UTF-8: {exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise TransferError(f"{where}: not valid TOML ({exc})") from None
    _check_keys(data, _TOP_KEYS, where, "")
    for table in ("window", "ink"):
        if table in data and not isinstance(data[table], dict):
            _fail(where, f"[{table}]", f"must be a table, got {data[table]!r}")
    _check_keys(data.get("ink", {}), _INK_KEYS, where, "[ink] ")
    if "schema" not in data:
        _fail(where, "schema", f"missing (write schema = {SCHEMA_VERSION})")
    if type(data["schema"]) is not int or data["schema"] != SCHEMA_VERSION:
        _fail(where, "schema", f"must be the integer {SCHEMA_VERSION}, got {data['schema']!r}")
    name, units, description = _header(data, where)
    if "window" not in data:
        _fail(where, "[window]", "missing (give level and width, or auto = true)")
    window, pct = _window(data["window"], where, "[window] ")
    ink = data.get("ink")
    if ink is None or "ramp" not in ink:
        _fail(where, "[ink] ramp", "missing (a list of points [t, R, G, B])")
    ramp = _ramp(ink["ramp"], where, "[ink] ramp")
    density = ink.get("density_od_per_mm")
    if density is not None:
        density = _positive(density, where, "[ink] density_od_per_mm")
    return TransferFunction(name=name, source=source, units=units, ramp=ramp,
                            window=window, percentiles=pct, density_od_per_mm=density,
                            description=description)


def _preset_file(name: str):
    return importlib.resources.files("profiles") / "transfer" / f"{name}.toml"


def list_presets() -> list[str]:
    """The names of the shipped presets (:data:`PRESET_NAMES`), for help texts and menus."""
    return list(PRESET_NAMES)


def load_transfer(spec: str | os.PathLike[str]) -> TransferFunction:
    """Load a preset by name, or a user TOML file by path.

    Parameters
    ----------
    spec : str or path-like
        A preset name (see :data:`PRESET_NAMES`) or the path to a ``.toml`` file.

    Returns
    -------
    TransferFunction
        ``source`` is ``"preset <name>"`` or the file's absolute path.

    Raises
    ------
    TransferError
        If ``spec`` is neither a preset nor an existing file (the message lists the presets), or
        the file is invalid (the message names the file and the key).
    """
    text = os.fspath(spec)
    if isinstance(spec, str) and text in PRESET_NAMES:
        where = f"preset {text}"
        try:
            raw = _preset_file(text).read_bytes()
        except OSError as exc:
            raise TransferError(f"{where}: cannot read the shipped file ({exc})") from None
        return _from_toml(raw, where, where)
    path = Path(text).expanduser()
    presets = ", ".join(PRESET_NAMES)
    if path.is_file():
        path = path.resolve()
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise TransferError(f"{path}: cannot read ({exc.strerror or exc})") from None
        return _from_toml(raw, str(path), str(path))
    if text.endswith(".toml") or "/" in text or os.sep in text or not isinstance(spec, str):
        raise TransferError(f"{path}: no such transfer function file (presets: {presets})")
    close = difflib.get_close_matches(text, PRESET_NAMES, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise TransferError(f"{text}: unknown transfer function preset{hint}; presets: {presets} "
                        f"(or give the path of a .toml file)")
