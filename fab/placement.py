"""Placing a model in the stack: principal view direction, uniform scale to fit the tile.

The stack frame (DESIGN 3): x along image columns, y along image rows (down), z from the viewer
into the stack, millimetres, origin at the outer corner of pixel (0, 0) of the front layer.

A view specification names the side of the model the viewer stands on:

* ``"+z"``, ``"-x"``, ... : the viewer looks at the model from that axis (``+z``: from the
  model's +z side, towards -z). The model's up (+y, or +z when looking along y) is up on the
  tiles; volumes use ``up="z"`` (+z, or +y when looking along z).
* ``"RX,RY,RZ"`` : rotations in degrees about the model's x, then y, then z axes, applied to the
  model before viewing it from +z (``"0,0,0"`` is the same as ``"+z"``).
* ``"+x:RX,RY,RZ"`` : an axis view followed by those rotations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Placement", "parse_view", "place_model", "place_on_tile", "tile_pixels",
           "ViewSpecError"]


class ViewSpecError(ValueError):
    """A --view value that cannot be understood."""


_AXES = {"x": 0, "y": 1, "z": 2}


def _rotation_xyz(degrees: tuple[float, float, float]) -> np.ndarray:
    rx, ry, rz = (math.radians(a) for a in degrees)
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    mx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    my = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    mz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return mz @ my @ mx  # x first, then y, then z (about fixed model axes)


#: Which model axis is up on the tile: meshes are y-up (z when looking along y); medical
#: volumes in RAS are z-up, superior (y, anterior, when looking along z).
UP_AXES = {"y": (1, 2), "z": (2, 1)}


def _axis_frame(axis_spec: str, up_axis: str = "y") -> np.ndarray:
    """Rotation taking model coordinates to the stack frame for a viewer on ``axis_spec``."""
    sign = -1.0 if axis_spec[0] == "-" else 1.0
    axis = _AXES[axis_spec[-1]]
    toward_viewer = np.zeros(3)
    toward_viewer[axis] = sign
    usual, along_it = UP_AXES[up_axis]
    up = np.zeros(3)
    up[along_it if axis == usual else usual] = 1.0
    ez = -toward_viewer                       # into the stack
    ey = -(up - up.dot(toward_viewer) * toward_viewer)  # image rows run down
    ey /= np.linalg.norm(ey)
    ex = np.cross(ey, ez)                      # right-handed: x = y cross z
    return np.stack([ex, ey, ez])              # rows: stack axes in model coordinates


def parse_view(spec: str, up: str = "y") -> np.ndarray:
    """Rotation (3, 3) from model coordinates to the (unscaled) stack frame.

    ``up`` is the model axis shown up on the tile for axis views: ``"y"`` (meshes; ``z`` when
    the viewer looks along y) or ``"z"`` (volumes in RAS: superior; anterior when the viewer
    looks along z).

    Raises
    ------
    ViewSpecError
        With the accepted forms, if ``spec`` is not one of them.
    """
    text = spec.strip().lower().replace(" ", "")
    axis_part, rot_part = "+z", ""
    if ":" in text:
        axis_part, rot_part = text.split(":", 1)
    elif text and text[0] in "+-" and text[1:] in _AXES:
        axis_part = text
    elif text in _AXES:
        axis_part = "+" + text
    else:
        rot_part = text
    if not (len(axis_part) == 2 and axis_part[0] in "+-" and axis_part[1] in _AXES):
        raise ViewSpecError(f"--view {spec!r}: expected an axis like +z or -x, 'RX,RY,RZ' degrees, or '+x:RX,RY,RZ'")
    rotation = np.eye(3)
    if rot_part:
        try:
            angles = tuple(float(a) for a in rot_part.split(","))
        except ValueError:
            raise ViewSpecError(f"--view {spec!r}: rotations must be three numbers in degrees, e.g. 30,0,-15") from None
        if len(angles) != 3 or not all(math.isfinite(a) for a in angles):
            raise ViewSpecError(f"--view {spec!r}: rotations must be three numbers in degrees, e.g. 30,0,-15")
        rotation = _rotation_xyz(angles)
    return _axis_frame(axis_part, up) @ rotation


@dataclass(frozen=True)
class Placement:
    """Where the model sits in the stack.

    Attributes
    ----------
    model_to_stack : (4, 4) float64
        Model coordinates -> stack millimetres.
    width_px, height_px : int
        Layer image size.
    pixel_pitch_mm : float
    z_mm : (L,) float64
        Layer planes, ``k * spacing``.
    spacing_mm : float
    scale : float
        Millimetres per model unit.
    """

    model_to_stack: np.ndarray
    width_px: int
    height_px: int
    pixel_pitch_mm: float
    z_mm: np.ndarray
    spacing_mm: float
    scale: float

    @property
    def spacing_px(self) -> float:
        return self.spacing_mm / self.pixel_pitch_mm


def tile_pixels(width_mm: float, height_mm: float, resolution_px: int | None = None,
                dpi: float | None = None) -> tuple[float, int, int]:
    """(pixel pitch in mm, width_px, height_px) of a tile's layer images.

    ``resolution_px`` pixels along the tile's long side (default 1024), or ``dpi`` pixels per
    inch; ValueError when both are given or either is out of range.
    """
    if resolution_px is not None and dpi is not None:
        raise ValueError("give either resolution_px or dpi, not both")
    if dpi is not None:
        if not dpi > 0:
            raise ValueError(f"dpi must be > 0, got {dpi}")
        pitch = 25.4 / float(dpi)
    else:
        resolution_px = 1024 if resolution_px is None else int(resolution_px)
        if resolution_px < 8:
            raise ValueError(f"resolution must be at least 8 px, got {resolution_px}")
        pitch = max(width_mm, height_mm) / resolution_px
    return pitch, max(1, int(round(width_mm / pitch))), max(1, int(round(height_mm / pitch)))


def place_model(vertices: np.ndarray, rotation: np.ndarray, *, width_mm: float, height_mm: float,
                margin_mm: float, spacing_mm: float, layers: int, resolution_px: int | None = None,
                dpi: float | None = None, depth_margin: float = 0.05) -> Placement:
    """Scale and centre a model uniformly so it fits the printable area and the stack depth.

    Layer k is responsible for the slab ``z_k +- spacing / 2``, so the stack depth is
    ``layers * spacing``; the model is fitted inside it less ``depth_margin`` of a spacing at
    each end, and inside the tile less ``margin_mm`` on every side.

    Parameters
    ----------
    vertices : (V, 3) float
        Model coordinates.
    rotation : (3, 3) float
        From :func:`parse_view`.
    width_mm, height_mm, margin_mm, spacing_mm : float
        Tile size, unprinted border and layer spacing.
    layers : int
        Number of layers L (>= 1).
    resolution_px : int, optional
        Pixels along the tile's long side (default 1024 when ``dpi`` is not given).
    dpi : float, optional
        Pixels per inch instead of ``resolution_px``.
    """
    if layers < 1:
        raise ValueError(f"layers must be >= 1, got {layers}")
    pitch, width_px, height_px = tile_pixels(width_mm, height_mm, resolution_px, dpi)
    rotated = np.asarray(vertices, np.float64) @ rotation.T
    lo, hi = rotated.min(0), rotated.max(0)
    extent = np.maximum(hi - lo, 1e-12)
    depth = spacing_mm * (layers - 2 * depth_margin)
    scale = min((width_mm - 2 * margin_mm) / extent[0], (height_mm - 2 * margin_mm) / extent[1],
                depth / extent[2])
    centre = (lo + hi) / 2
    target = np.array([width_px * pitch / 2, height_px * pitch / 2, spacing_mm * (layers - 1) / 2])
    matrix = np.eye(4)
    matrix[:3, :3] = scale * rotation
    matrix[:3, 3] = target - scale * centre  # centre is already in the rotated frame
    z = np.arange(layers, dtype=np.float64) * spacing_mm
    return Placement(matrix, width_px, height_px, pitch, z, float(spacing_mm), float(scale))


def place_on_tile(vertices: np.ndarray, rotation: np.ndarray, tile, layers: int,
                  resolution_px: int | None = None, dpi: float | None = None) -> Placement:
    """:func:`place_model` with the size, margin and layer spacing of a tile profile.

    ``tile`` is anything with ``width_mm``, ``height_mm``, ``margin_mm`` and ``layer_spacing_mm``
    (a :class:`profiles.TileProfile`).
    """
    return place_model(vertices, rotation, width_mm=tile.width_mm, height_mm=tile.height_mm,
                       margin_mm=tile.margin_mm, spacing_mm=tile.layer_spacing_mm, layers=layers,
                       resolution_px=resolution_px, dpi=dpi)
