"""``inks.toml``: a printer's measured inks, written by ``calibrate inks fit``, stored with the
printer by ``calibrate inks apply``, read by the separation and the pictures.

File format (schema 1; reflectances linear RGB)::

    schema = 1
    kind = "ink-calibration"
    printer = "alps-md5500"
    chart = "fab-ink-chart-v1"
    created = "2026-12-24T10:00:00Z"
    scan = "scan.png"
    inks = ["cyan", "magenta", "yellow"]

    [model]                     # fab.ink_model.InkModel
    yule_nielsen_n = 1.9
    primaries = [[r, g, b], ...]        # 2**n overprints, bit k = ink k
    gain_knots = [0.0, 0.083, ..., 1.0]
    gain = [[...], [...], [...]]        # effective coverage per ink at the knots
    correction_degree = 2               # optional: the smooth measured correction
    correction = [[r, g, b], ...]       # (degree + 1)**n Bernstein coefficients

    [fit]                       # held-out patches, CIEDE2000
    dE00_mean = 0.4  dE00_median = 0.2  dE00_p95 = 1.3  dE00_max = 1.6
    train_dE00_mean = 0.3  n_train = 239  n_holdout = 42

:func:`apply_inks` stores it as ``<user_profile_dir()>/inks/<printer>.toml`` (a folder of its own:
the printers' folder is read as printer profiles); :func:`printer_inks` reads it back, or None
when the printer's inks are not calibrated.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from fab.ink_model import InkModel

__all__ = ["InkCalibration", "write_inks_toml", "read_inks_toml", "apply_inks", "printer_inks",
           "stored_inks_path", "inks_toml_text", "ink_model_for", "measured_inks", "describe_inks", "SCHEMA", "KIND"]

SCHEMA = 1
KIND = "ink-calibration"


@dataclass(frozen=True)
class InkCalibration:
    """A validated ``inks.toml``."""

    model: InkModel
    printer: str
    created: str
    fit: dict
    path: Path
    chart: str = ""
    scan: str = ""


def _fmt(v: float) -> str:
    return repr(round(float(v), 8))


def inks_toml_text(model: InkModel, printer: str, fit: dict, *, chart: str = "", scan: str = "",
                   created: str | None = None) -> str:
    """The text of an ``inks.toml`` (module docstring)."""
    created = created or datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    lines = [f"schema = {SCHEMA}", f'kind = "{KIND}"', f'printer = "{printer}"', f'chart = "{chart}"',
             f'created = "{created}"', f'scan = "{Path(scan).name if scan else ""}"',
             "inks = [" + ", ".join(f'"{i}"' for i in model.inks) + "]", "", "[model]",
             f"yule_nielsen_n = {_fmt(model.yule_nielsen_n)}",
             "primaries = [" + ", ".join("[" + ", ".join(_fmt(v) for v in row) + "]" for row in model.primaries) + "]",
             "gain_knots = [" + ", ".join(_fmt(v) for v in model.gain_knots) + "]",
             "gain = [" + ", ".join("[" + ", ".join(_fmt(v) for v in row) + "]" for row in model.gain) + "]"]
    if model.correction is not None:
        lines += [f"correction_degree = {model.correction_degree}",
                  "correction = [" + ", ".join("[" + ", ".join(_fmt(v) for v in row) + "]"
                                               for row in model.correction) + "]"]
    lines += ["", "[fit]"]
    for key, value in fit.items():
        lines.append(f"{key} = {int(value) if isinstance(value, (int, np.integer)) else _fmt(value)}")
    return "\n".join(lines) + "\n"


def write_inks_toml(path: str | os.PathLike, model: InkModel, printer: str, fit: dict, **meta) -> None:
    """Write ``inks.toml`` atomically (temporary file, then rename)."""
    from fab.exchange.atomic import atomic_write_text

    atomic_write_text(path, inks_toml_text(model, printer, fit, **meta))


def _numbers(value, where: str, key: str, shape=None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {key} must be numbers") from None
    if arr.dtype == object or (shape is not None and arr.shape != shape) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: {key} must be finite numbers" + (f" of shape {shape}" if shape else ""))
    return arr


def read_inks_toml(path: str | os.PathLike) -> InkCalibration:
    """Read and validate an ``inks.toml``.

    Raises
    ------
    ValueError
        One line naming the file and the problem (unreadable, not TOML, another kind of file, a
        missing or bad value, a model that is not physical).
    """
    path = Path(path)
    where = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{where}: cannot read the ink calibration: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{where}: not a TOML file: {str(exc).splitlines()[0]}") from None
    if data.get("kind") != KIND:
        raise ValueError(f"{where}: not an ink calibration (kind {data.get('kind')!r}; "
                         "'multilayer calibrate inks fit' writes one)")
    if data.get("schema") != SCHEMA:
        raise ValueError(f"{where}: schema {data.get('schema')!r}, this version reads schema {SCHEMA}")
    printer = data.get("printer")
    inks = data.get("inks")
    model = data.get("model")
    if not isinstance(printer, str) or not printer:
        raise ValueError(f"{where}: printer must be a printer profile id")
    if not (isinstance(inks, list) and inks and all(isinstance(i, str) for i in inks)):
        raise ValueError(f"{where}: inks must be a list of ink names")
    if not isinstance(model, dict):
        raise ValueError(f"{where}: no [model] table")
    n = len(inks)
    try:
        knots = _numbers(model.get("gain_knots"), where, "model.gain_knots")
        degree = model.get("correction_degree", 2)
        if not isinstance(degree, int) or isinstance(degree, bool) or not 1 <= degree <= 4:
            raise ValueError(f"{where}: model.correction_degree must be a whole number from 1 to 4")
        correction = model.get("correction")
        ink_model = InkModel(
            tuple(inks), _numbers(model.get("primaries"), where, "model.primaries", (2 ** n, 3)),
            float(_numbers(model.get("yule_nielsen_n"), where, "model.yule_nielsen_n", ())),
            knots, _numbers(model.get("gain"), where, "model.gain", (n, knots.size)),
            source=f"measured: {where}",
            correction=None if correction is None else _numbers(correction, where, "model.correction",
                                                                 ((degree + 1) ** n, 3)),
            correction_degree=degree)
    except ValueError as exc:
        text = str(exc)
        raise ValueError(text if text.startswith(where) else f"{where}: {text}") from None
    fit = data.get("fit", {})
    if not isinstance(fit, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                            and math.isfinite(v) for v in fit.values()):
        raise ValueError(f"{where}: [fit] must hold numbers")
    return InkCalibration(ink_model, printer, str(data.get("created", "")), dict(fit), path,
                          str(data.get("chart", "")), str(data.get("scan", "")))


def stored_inks_path(printer_id: str) -> Path:
    """Where the printer's applied ink calibration lives (it need not exist)."""
    from profiles import user_profile_dir

    return user_profile_dir() / "inks" / f"{printer_id}.toml"


def apply_inks(path: str | os.PathLike, printer_id: str, *, allow_other_printer: bool = False
               ) -> tuple[InkCalibration, Path, bool]:
    """Store an ink calibration with printer ``printer_id``.

    Returns
    -------
    (calibration, stored path, replaced) : replaced is True when an earlier calibration was
    there (it is kept as ``<printer>.toml.bak``).

    Raises
    ------
    ValueError
        The file is invalid or was measured on another printer; nothing is written.
    """
    from fab.exchange.atomic import atomic_write_bytes, atomic_write_text

    cal = read_inks_toml(path)
    if cal.printer != printer_id and not allow_other_printer:
        raise ValueError(f"{cal.path}: these inks were measured on printer {cal.printer!r}, not "
                         f"{printer_id!r}; nothing applied")
    target = stored_inks_path(printer_id)
    target.parent.mkdir(parents=True, exist_ok=True)
    replaced = target.is_file()
    if replaced:
        atomic_write_bytes(target.with_name(target.name + ".bak"), target.read_bytes())
    atomic_write_text(target, Path(path).read_text(encoding="utf-8"))
    return read_inks_toml(target), target, replaced


def printer_inks(printer_id: str) -> InkCalibration | None:
    """The printer's applied ink calibration, or None when its inks are not calibrated.

    Raises
    ------
    ValueError
        The stored file is damaged (one line naming it).
    """
    target = stored_inks_path(printer_id)
    if not target.is_file():
        return None
    return read_inks_toml(target)


def ink_model_for(printer):
    """(InkModel, calibration or None) the printer prints with: its applied measured inks, or
    the nominal ribbons. ValueError when the stored calibration is damaged."""
    from drivers.raster.inks import nominal_inks

    cal = printer_inks(printer.id)
    inks = tuple(printer.colour_inks)
    if cal is not None:
        if cal.model.inks != inks:
            raise ValueError(f"{cal.path}: measured for inks {', '.join(cal.model.inks)}, the printer uses "
                             f"{', '.join(inks)}: measure again (multilayer calibrate inks)")
        return cal.model, cal
    return nominal_inks(inks), None


def measured_inks(printer):
    """The printer's measured :class:`~fab.ink_model.InkModel`, or None (nominal inks:
    the separation and pictures keep their own nominal model). ValueError: a damaged or
    mismatched stored calibration."""
    _, cal = ink_model_for(printer)
    return None if cal is None else cal.model


def describe_inks(printer) -> str:
    """One line: whether the printer's inks are calibrated (printed by print and print-layer)."""
    try:
        _, cal = ink_model_for(printer)
    except ValueError as exc:
        return f"warning: inks: {exc}"
    if cal is None:
        return (f"inks: {printer.id} is not calibrated: the separation assumes nominal ribbons; run "
                "'multilayer calibrate inks' for measured ones")
    when = cal.created[:10] if cal.created else "unknown date"
    return (f"inks: {printer.id} calibrated ({cal.path}, {when}, held-out CIEDE2000 mean "
            f"{cal.fit.get('dE00_mean', float('nan')):.2f})")
