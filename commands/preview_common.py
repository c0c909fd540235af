"""Helpers the ``preview`` commands share: view names, PNG bytes, the source file, JSON values."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

__all__ = ["view_name", "png_bytes", "u8", "find_source", "nan_to_none"]


def view_name(theta_deg: float, phi_deg: float) -> str:
    """File stem of a view: ``view_t30_p090`` (``view_t42.2_p090`` for fractional angles)."""
    def part(value: float, width: int) -> str:
        return f"{int(round(value)):0{width}d}" if float(value).is_integer() else f"{value:g}"
    return f"view_t{part(theta_deg, 2)}_p{part(phi_deg, 3)}"


def png_bytes(image: np.ndarray) -> bytes:
    """A uint8 image encoded as PNG."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    return buf.getvalue()


def u8(image: np.ndarray) -> np.ndarray:
    """[0, 1] floats to uint8 with rounding."""
    return np.clip(np.rint(np.asarray(image, dtype=np.float32) * 255.0), 0, 255).astype(np.uint8)


def find_source(stack, folder: Path, explicit: str | None) -> tuple[Path | None, str | None]:
    """(path, note): the source file (or DICOM folder) to use, or None and why not."""
    if explicit:
        path = Path(explicit)
        return (path, None) if path.exists() else (None, f"--source {path}: not found")
    name = (stack.source or {}).get("file") if isinstance(stack.source, dict) else None
    if not name:
        return None, "the manifest names no source file"
    candidates = [Path(name)] if Path(name).is_absolute() else [Path.cwd() / name, folder / name]
    for path in candidates:
        if path.exists():
            return path, None
    return None, "source %s not found (looked in %s)" % (
        name, ", ".join(str(p.parent) for p in candidates))


def nan_to_none(value):
    """NaN and infinities as None (JSON has no NaN)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
