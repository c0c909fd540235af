"""What the simulated printers share: append-only JSON-lines ledgers, atomic PNGs, fault names.

A simulator's ledger line is the "it printed" fact: each line is flushed and fsynced before the
simulator acknowledges the job, so it survives the host process being killed at any point after
it. A torn last line (a crash mid-append) is skipped when the ledger is read.

Public objects: :func:`append_jsonl`, :func:`read_jsonl`, :func:`write_png_atomic`,
:func:`parse_faults`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = ["append_jsonl", "read_jsonl", "write_png_atomic", "parse_faults"]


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
