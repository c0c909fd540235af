"""What the simulated printers share: ledgers, atomic PNGs, fault names, ``sim://`` query options.

A simulator's ledger line is the "it printed" fact: each line is flushed and fsynced before the
simulator acknowledges the job, so it survives the host process being killed at any point after
it. A torn last line (a crash mid-append) is skipped when the ledger is read.

A ``sim://`` URI's query values are strings; :func:`query_options` converts them with one
converter per key (:func:`whole_number`, :func:`seconds`, :func:`switch`, :func:`one_of`), so a
bad value is refused with a message naming the parameter and what it takes (``after='x': a
whole number >= 0``), and an unknown key lists the keys there are.

Public objects: :func:`append_jsonl`, :func:`read_jsonl`, :func:`write_png_atomic`,
:func:`parse_faults`, :func:`query_options`, :func:`whole_number`, :func:`seconds`,
:func:`switch`, :func:`one_of`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["append_jsonl", "read_jsonl", "write_png_atomic", "parse_faults", "query_options",
           "whole_number", "seconds", "switch", "one_of"]

Converter = Callable[[str], Any]


def append_jsonl(path: str | os.PathLike, record: dict[str, Any]) -> None:
    """Append ``record`` as one sorted-key JSON line to ``path``, flushed and fsynced."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    line = json.dumps(record, sort_keys=True, ensure_ascii=False)
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(line + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def read_jsonl(path: str | os.PathLike) -> list[dict]:
    """The records of a JSON-lines file (empty if it does not exist); torn lines are skipped."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        return []
    out = []
    for line in text.splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def write_png_atomic(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write an (H, W), (H, W, 1|3|4) image (uint8, or float in [0, 1]) as a PNG, atomically."""
    import io

    from PIL import Image

    from fab.exchange.atomic import atomic_write_bytes

    a = np.asarray(image)
    if a.dtype != np.uint8:
        a = np.round(np.clip(a.astype(np.float64), 0.0, 1.0) * 255.0).astype(np.uint8)
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (1, 3, 4)):
        raise ValueError(f"an image must be (H, W), (H, W, 3) or (H, W, 4), not {a.shape}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())


def parse_faults(faults: str | Iterable[str] | None, known: Iterable[str],
                 what: str = "fault") -> set[str]:
    """Fault names from a comma-separated string or a list; ValueError for an unknown one."""
    if isinstance(faults, str):
        faults = faults.split(",")
    names = {f.strip() for f in faults or () if f and f.strip()}
    unknown = names - set(known)
    if unknown:
        raise ValueError(f"unknown {what}(s) {sorted(unknown)}: use {', '.join(known)}")
    return names


def query_options(query: Mapping[str, str], converters: Mapping[str, Converter],
                  what: str = "simulator") -> dict[str, Any]:
    """Convert ``sim://`` query values, one converter per known key.

    Raises
    ------
    ValueError
        ``"unknown simulator option(s) [...]: use ..."`` for a key without a converter, or
        ``"KEY='VALUE': <what the key takes>"`` for a value its converter refuses.
    """
    unknown = sorted(set(query) - set(converters))
    if unknown:
        raise ValueError(f"unknown {what} option(s) {unknown}: use {', '.join(converters)}")
    out: dict[str, Any] = {}
    for key, value in query.items():
        try:
            out[key] = converters[key](value)
        except ValueError as exc:
            raise ValueError(f"{key}={value!r}: {exc}") from None
    return out


def whole_number(least: int = 0) -> Converter:
    """A converter of whole numbers >= ``least`` (``"3"``; not ``"x"``, ``"1.5"``, ``"-1"``)."""
    def convert(text: str) -> int:
        try:
            value = int(text.strip())
        except ValueError:
            value = None
        if value is None or value < least:
            raise ValueError(f"a whole number >= {least}")
        return value
    return convert


def seconds(text: str) -> float:
    """A finite, non-negative number of seconds (``"0.05"``; not ``"abc"``, ``"-1"``, ``"inf"``)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise ValueError("a number of seconds >= 0")
    return value


def switch(text: str) -> bool:
    """``1 true yes on`` or ``0 false no off`` (any case)."""
    word = text.strip().lower()
    if word in ("1", "true", "yes", "on"):
        return True
    if word in ("0", "false", "no", "off"):
        return False
    raise ValueError("1 or 0 (true/false, yes/no, on/off)")


def one_of(names: Iterable[str], what: str = "value") -> Converter:
    """A converter that accepts only the given names."""
    names = list(names)

    def convert(text: str) -> str:
        if text not in names:
            raise ValueError(f"unknown {what}: use one of {', '.join(names)}")
        return text
    return convert
