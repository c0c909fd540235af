"""Helpers the ``preview`` commands share: view names, PNG bytes, the source file, JSON values, and
the medium a surface stack is seen through (its tile's airlight in the room's surround)."""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["view_name", "png_bytes", "u8", "find_source", "nan_to_none", "Medium", "stack_medium"]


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


#: How the assembly of a tile record reads in labels.
_FILMS = {"loose": "loose film", "bonded": "bonded film", None: "no film"}


@dataclass(frozen=True)
class Medium:
    """What a surface stack's look is seen through, as the preview and its 3D page assume it.

    Attributes
    ----------
    model : fab.absorption.AirlightModel or None
        The tile record's airlight scaled to the surround (None: none recorded, clear glass).
    surround : float
        Brightness of what the glass mirrors relative to the light on the stack.
    surround_from : {"--surround", "stack", "default"}
        Where the surround came from: the option, the stack's ``steps.surround`` (what it was
        computed for), or 1.
    assembly, film_mounting : str or None
        From the tile record (None when the stack predates them).
    """

    model: object
    surround: float
    surround_from: str
    assembly: str | None
    film_mounting: str | None

    @property
    def assembly_label(self) -> str:
        """``air-gap, loose film``, ``laminated``, or ``assembly not recorded``."""
        if self.assembly is None:
            return "assembly not recorded"
        if self.assembly == "laminated":
            return "laminated"
        return f"{self.assembly}, {_FILMS.get(self.film_mounting, str(self.film_mounting))}"

    def label(self) -> str:
        """One line: the assembly and the surround the look assumes."""
        origin = {"--surround": "given", "stack": "as computed", "default": "default"}[self.surround_from]
        if self.model is None:
            return f"{self.assembly_label}; no airlight recorded: seen through clear glass"
        return f"{self.assembly_label}; surround {self.surround:g} ({origin})"


def recorded_surround(stack) -> float | None:
    """The surround a stack was computed for (``steps.surround``), None when not recorded."""
    value = (stack.steps or {}).get("surround") if isinstance(stack.steps, dict) else None
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) \
            and value >= 0:
        return float(value)
    return None


def stack_medium(stack, surround: float | None = None) -> Medium:
    """The medium of a surface stack's look: its tile record's airlight
    (:func:`fab.appearance.stack_look.tile_airlight`) in the surround given, else the one the
    stack was computed for, else 1; its oblique law from the record's assembly
    (:func:`profiles.loader.oblique_law_of_record`)."""
    from fab.appearance.stack_look import tile_airlight

    if surround is not None:
        value, origin = float(surround), "--surround"
    elif recorded_surround(stack) is not None:
        value, origin = recorded_surround(stack), "stack"
    else:
        value, origin = 1.0, "default"
    from fab.absorption import ObliqueLaw
    from profiles.loader import oblique_law_of_record

    model = tile_airlight(stack.tile)
    if model is not None:
        model = model.with_surround(value).with_oblique(ObliqueLaw.of(oblique_law_of_record(stack.tile)))
    tile = stack.tile if isinstance(stack.tile, dict) else {}
    assembly = tile.get("assembly") if isinstance(tile.get("assembly"), str) else None
    film = tile.get("film_mounting") if isinstance(tile.get("film_mounting"), str) else None
    return Medium(model, value, origin, assembly, film)
