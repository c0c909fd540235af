"""calibration.toml: write, read (validated) and apply a fitted airlight model to a tile profile.

File format (schema 1; per-channel arrays are [r, g, b], linear RGB, d in mm)::

    schema = 1
    kind = "airlight-calibration"
    printer = "alps-md5500"
    tile = "borosilicate-4in"
    chart = "<chart layout version>"
    created = "2026-12-13T10:00:00Z"
    depths_mm = [0.0, 3.302, ...]
    layers = [0, 1, ...]                 # tiles over the chart in each scan (optional)
    scans = ["scan_0.png", ...]

    [model]                              # K' = K exp(-sigma d) + A (1 - exp(-beta d))
    A = [r, g, b]
    sigma_per_mm = [r, g, b]
    beta_per_mm = [r, g, b]

    [fit]                                # one standard deviation, residuals, held-out CIEDE2000
    A_std = [...]
    sigma_std_per_mm = [...]
    beta_std_per_mm = [...]
    rms_residual = [...]
    n_train = 72
    n_holdout = 18
    dE00_mean = ...  dE00_median = ...  dE00_p95 = ...  dE00_max = ...
    inconsistent = ["..."]              # only when written with --accept-inconsistent

:func:`apply_calibration` stores the model in the user's tile profile folder as
``<user_profile_dir()>/tiles/<tile>.toml``: a file that inherits the shipped profile of the same
id and overrides only ``[airlight]``. An existing user file for that id is edited in place (its
other keys kept, comments lost; the previous file is kept as ``<tile>.toml.bak``).
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Sequence

from .fit import BOUNDS, CalibrationError

__all__ = ["Calibration", "write_calibration", "read_calibration", "apply_calibration",
           "SCHEMA_VERSION"]

SCHEMA_VERSION = 1
KIND = "airlight-calibration"
RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Calibration:
    """A validated calibration.toml."""

    path: str
    printer: str
    tile: str
    chart: str
    created: str
    depths_mm: tuple[float, ...]
    scans: tuple[str, ...]
    A: RGB
    sigma_per_mm: RGB
    beta_per_mm: RGB
    fit: dict[str, Any]

    def model(self):
        import numpy as np

        from fab.absorption import AirlightModel

        return AirlightModel(np.array(self.A), np.array(self.sigma_per_mm), np.array(self.beta_per_mm))


# --- minimal TOML writer (tomllib only reads) ----------------------------------------------------

def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write non-finite number {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    if hasattr(v, "tolist"):
        return _value(v.tolist())
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _key(k: str) -> str:
    import re

    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def dumps_toml(data: dict[str, Any], header: str = "") -> str:
    """Top-level scalars first, then one ``[table]`` per dict value (one level of tables)."""
    lines = [header.rstrip()] if header else []
    lines += [f"{_key(k)} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{_key(k)}]"]
            lines += [f"{_key(s)} = {_value(x)}" for s, x in v.items()]
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)  # never write what we could not read back
    return text


# --- calibration.toml ----------------------------------------------------------------------------

def _floats(a) -> list[float]:
    return [float(x) for x in a]


def write_calibration(path: str | os.PathLike, fit, *, printer_id: str, tile_id: str,
                      chart_version: str, depths: Sequence[float], scans: Sequence[str],
                      layers: Sequence[int] | None = None, problems: Sequence[str] = ()) -> Path:
    """Write ``fit`` (:class:`calibration.fit.AirlightFit`) to ``path`` atomically; return it.

    ``problems``: inconsistencies the user accepted (``calibrate fit --accept-inconsistent``),
    kept as ``fit.inconsistent``.
    """
    from fab.exchange.atomic import atomic_write_text

    data: dict[str, Any] = {
        "schema": SCHEMA_VERSION, "kind": KIND, "printer": str(printer_id), "tile": str(tile_id),
        "chart": str(chart_version),
        "created": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "depths_mm": _floats(depths)}
    if layers is not None:
        data["layers"] = [int(n) for n in layers]
    data["scans"] = [str(s) for s in scans]
    data["model"] = {"A": _floats(fit.A), "sigma_per_mm": _floats(fit.sigma_per_mm),
                     "beta_per_mm": _floats(fit.beta_per_mm)}
    data["fit"] = {"A_std": _floats(fit.A_std), "sigma_std_per_mm": _floats(fit.sigma_std),
                   "beta_std_per_mm": _floats(fit.beta_std),
                   "rms_residual": _floats(fit.rms_residual), "max_residual": _floats(fit.max_residual),
                   "n_train": int(fit.n_train), "n_holdout": int(fit.n_holdout),
                   **{f"dE00_{k}": float(v) for k, v in fit.dE00.items()}}
    if problems:
        data["fit"]["inconsistent"] = [str(t) for t in problems]
    header = ("# Airlight calibration: K' = K exp(-sigma d) + A (1 - exp(-beta d)), per channel "
              "[r, g, b], linear RGB, d in mm.\n# Written by 'multilayer calibrate fit'; apply with "
              "'multilayer calibrate apply'.")
    path = Path(path)
    atomic_write_text(path, dumps_toml(data, header))
    return path


def _rgb(data: dict, table: str, key: str, path: Path, lo: float, hi: float) -> RGB:
    v = data.get(table, {}).get(key)
    ok = (isinstance(v, list) and len(v) == 3 and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and lo <= x <= hi
        for x in v))
    if not ok:
        raise CalibrationError(f"{path}: '{table}.{key}' must be a list of 3 numbers in "
                               f"[{lo:g}, {hi:g}], got {v!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


def read_calibration(path: str | os.PathLike) -> Calibration:
    """Read and validate a calibration.toml; :class:`CalibrationError` names the file and key."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise CalibrationError(f"{path}: not a calibration file (not UTF-8 text)") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{path}: not valid TOML ({exc})") from None
    if data.get("schema") != SCHEMA_VERSION or type(data.get("schema")) is not int:
        raise CalibrationError(f"{path}: 'schema' must be the integer {SCHEMA_VERSION}, "
                               f"got {data.get('schema')!r}")
    if data.get("kind", KIND) != KIND:
        raise CalibrationError(f"{path}: 'kind' must be {KIND!r}, got {data.get('kind')!r}")
    for key in ("printer", "tile", "chart"):
        if not isinstance(data.get(key), str) or not data[key].strip():
            raise CalibrationError(f"{path}: {key!r} must be a non-empty string, got {data.get(key)!r}")
    if not isinstance(data.get("model"), dict):
        raise CalibrationError(f"{path}: missing table [model]")
    depths = data.get("depths_mm", [])
    if not (isinstance(depths, list) and all(isinstance(d, (int, float)) and not isinstance(d, bool)
                                             and d >= 0 for d in depths)):
        raise CalibrationError(f"{path}: 'depths_mm' must be a list of numbers >= 0, got {depths!r}")
    unknown = set(data["model"]) - set(BOUNDS)
    if unknown:
        raise CalibrationError(f"{path}: unknown key(s) in [model]: {', '.join(sorted(unknown))}")
    model = {k: _rgb(data, "model", k, path, *BOUNDS[k]) for k in BOUNDS}
    fit = data.get("fit", {})
    if not isinstance(fit, dict):
        raise CalibrationError(f"{path}: 'fit' must be a table")
    return Calibration(path=str(path.resolve()), printer=data["printer"], tile=data["tile"],
                       chart=data["chart"], created=str(data.get("created", "")),
                       depths_mm=tuple(float(d) for d in depths),
                       scans=tuple(str(s) for s in data.get("scans", [])),
                       A=model["A"], sigma_per_mm=model["sigma_per_mm"],
                       beta_per_mm=model["beta_per_mm"], fit=dict(fit))


def _same(a: Sequence[float], b: Sequence[float]) -> bool:
    return all(math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-12) for x, y in zip(a, b))


def apply_calibration(calibration_path: str | os.PathLike, tile_id: str, *,
                      allow_other_tile: bool = False):
    """Store a calibration with tile ``tile_id`` in the user profile folder.

    Returns
    -------
    (old Airlight, new Airlight, written path)

    Raises
    ------
    CalibrationError
        The calibration file is invalid or belongs to another tile (nothing written), or the
        written profile did not load back with the new values (the previous state is restored).
    """
    from fab.exchange.atomic import atomic_write_bytes
    from profiles import ProfileError, load_tile, user_profile_dir
    from profiles._toml import ID_RE

    cal = read_calibration(calibration_path)
    if not ID_RE.match(tile_id or "") or tile_id.endswith(".toml"):
        raise CalibrationError(f"--tile must be a tile profile id, got {tile_id!r}")
    if cal.tile != tile_id and not allow_other_tile:
        raise CalibrationError(f"{cal.path}: this calibration was measured on tile {cal.tile!r}, "
                               f"not {tile_id!r}; nothing applied")
    try:
        old = load_tile(tile_id)
    except ProfileError as exc:
        raise CalibrationError(f"cannot apply to tile {tile_id!r}: {exc}") from None

    target = user_profile_dir() / "tiles" / f"{tile_id}.toml"
    previous = target.read_bytes() if target.is_file() else None
    date = cal.created[:10] if cal.created else datetime.now(timezone.utc).strftime("%Y-%m-%d")
    airlight = {"calibrated": True, "A": list(cal.A), "sigma_per_mm": list(cal.sigma_per_mm),
                "beta_per_mm": list(cal.beta_per_mm),
                "source": f"calibration {cal.path} ({date})"}
    if previous is not None:  # keep the user's own overrides; replace only [airlight]
        try:
            data = tomllib.loads(previous.decode("utf-8"))
        except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise CalibrationError(f"{target}: existing user profile is not valid TOML ({exc}); "
                                   "fix or remove it first; nothing applied") from None
        data["airlight"] = airlight
        # keep top-level keys before tables in the written file
        data = {k: v for k, v in data.items() if not isinstance(v, dict)} | \
               {k: v for k, v in data.items() if isinstance(v, dict)}
    else:
        data = {"schema": 1, "id": tile_id, "inherits": tile_id, "airlight": airlight}
    header = (f"# User override of tile {tile_id!r}: airlight measured by 'multilayer calibrate'\n"
              f"# from {cal.path} (printer {cal.printer}, chart {cal.chart}).")
    text = dumps_toml(data, header)
    target.parent.mkdir(parents=True, exist_ok=True)
    if previous is not None:
        atomic_write_bytes(target.with_name(target.name + ".bak"), previous)
    atomic_write_bytes(target, text.encode("utf-8"))

    def restore() -> None:
        if previous is None:
            target.unlink(missing_ok=True)
        else:
            atomic_write_bytes(target, previous)

    try:
        new = load_tile(tile_id)
    except ProfileError as exc:
        restore()
        raise CalibrationError(f"{target}: the written profile does not load ({exc}); "
                               "the previous state was restored") from None
    a = new.airlight
    if not (a.calibrated and _same(a.A, cal.A) and _same(a.sigma_per_mm, cal.sigma_per_mm)
            and _same(a.beta_per_mm, cal.beta_per_mm) and Path(new.path) == target.resolve()):
        restore()
        raise CalibrationError(f"{target}: written, but load_tile({tile_id!r}) does not show the "
                               f"calibrated values (loaded {new.path}); the previous state was restored")
    return old.airlight, a, target
