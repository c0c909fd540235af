"""The multilayer stack in memory: layer images plus the manifest of DESIGN section 3.

Stack coordinates are millimetres: x along image columns, y along image rows (down), z from the
viewer into the stack. The origin is the outer corner of pixel (0, 0) of the front layer, so the
centre of pixel (r, c) of layer k is ``((c + 0.5) * pitch, (r + 0.5) * pitch, z_k)``. Layer 0 is
the front layer. Reading and writing the folder lives in :mod:`fab.exchange.stack_folder`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Stack", "STACK_FORMAT", "STACK_VERSION", "KINDS"]

STACK_FORMAT = "multilayer-stack"
STACK_VERSION = 1
#: What a stack holds: opaque surface layers, or backlit volume layers (transmittance images,
#: :mod:`fab.volume.encoding`).
KINDS = ("surface", "volume")


@dataclass
class Stack:
    """L layer images and what produced them.

    Parameters
    ----------
    kind : {"surface", "volume"}
    images : list of (H, W, 4) uint8
        Front to back. Surfaces: RGB is sRGB-encoded colour, alpha is ink coverage (0 or 255).
        Volumes: the image composited over white is the layer's sRGB-encoded transmittance
        (:mod:`fab.volume.encoding`).
    z_mm : (L,) float
        Depth of each layer's ink plane; ``z_mm[0] == 0`` for the front layer.
    pixel_pitch_mm : float
        Pixel size on the tile, mm.
    theta_max_deg : float
        Viewing-cone half angle inside the medium, degrees.
    tile : dict
        The tile profile used: at least ``id`` and the values that shaped the stack.
    model_to_stack : (4, 4) float
        Source model coordinates -> stack millimetres (row-major).
    source : dict
        ``{"file": ..., "sha256": ...}`` of the input.
    steps : dict
        Which pipeline steps ran and with what parameters.
    extra : dict
        Anything else worth keeping in the manifest (timings, statistics).
    size_px : (height, width) or None
        The layers' size, needed when ``images`` is empty (a stack whose layers were written to
        its folder band by band, :func:`fab.exchange.stack_folder.streamed_stack`) or decoded
        only when used (:class:`fab.exchange.stack_folder.LayerImages`).
    """

    kind: str
    images: list[np.ndarray]
    z_mm: np.ndarray
    pixel_pitch_mm: float
    theta_max_deg: float
    tile: dict[str, Any] = field(default_factory=dict)
    model_to_stack: np.ndarray = field(default_factory=lambda: np.eye(4))
    source: dict[str, Any] = field(default_factory=dict)
    steps: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    size_px: tuple[int, int] | None = None

    @property
    def height_px(self) -> int:
        return int(self.size_px[0]) if self.size_px is not None else int(self.images[0].shape[0])

    @property
    def width_px(self) -> int:
        return int(self.size_px[1]) if self.size_px is not None else int(self.images[0].shape[1])

    @property
    def n_layers(self) -> int:
        return len(self.images) if len(self.images) else len(self.z_mm)

    @property
    def spacing_mm(self) -> float:
        """Distance between consecutive layer planes (0 for a single layer)."""
        z = np.asarray(self.z_mm, dtype=float)
        return float(np.mean(np.diff(z))) if z.size > 1 else 0.0

    def rgba_float(self) -> np.ndarray:
        """(L, H, W, 4) float32 in [0, 1]."""
        return np.stack(self.images).astype(np.float32) / 255.0
