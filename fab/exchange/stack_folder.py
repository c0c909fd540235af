"""Stack folders: ``stack.json`` plus one RGBA PNG per layer (DESIGN section 3).

Writing is atomic: the folder is built under a temporary name and renamed into place, so an
interrupted ``compute`` never leaves a half-written stack. Reading validates the manifest and
names the file and the field at fault.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from fab.exchange.atomic import atomic_directory
from fab.stack import KINDS, STACK_FORMAT, STACK_VERSION, Stack

__all__ = ["write_stack", "read_stack", "StackFormatError", "layer_file_name"]


class StackFormatError(ValueError):
    """A stack folder that cannot be read; the message names the file and the problem."""


#: zlib level of the layer PNGs: level 3 writes a 2835^2 layer in about half the time of the
#: default 6 for files about 18 % larger.
PNG_LEVEL = 3


def layer_file_name(index: int) -> str:
    return f"layer_{index:02d}.png"


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def manifest(stack: Stack) -> dict[str, Any]:
    """The ``stack.json`` content of a stack (without writing anything)."""
    return _jsonable(
        {
            "format": STACK_FORMAT,
            "version": STACK_VERSION,
            "kind": stack.kind,
            "width_px": stack.width_px,
            "height_px": stack.height_px,
            "pixel_pitch_mm": float(stack.pixel_pitch_mm),
            "layers": [
                {"index": k, "z_mm": float(z), "image": layer_file_name(k)}
                for k, z in enumerate(stack.z_mm)
            ],
            "theta_max_deg": float(stack.theta_max_deg),
            "tile": stack.tile,
            "model_to_stack": np.asarray(stack.model_to_stack, dtype=float).reshape(4, 4),
            "source": stack.source,
            "steps": stack.steps,
            **stack.extra,
        }
    )


def write_stack(stack: Stack, folder: str | os.PathLike, overwrite: bool = True) -> Path:
    """Write ``stack`` to ``folder`` atomically and return the folder's path.

    An existing stack folder (one with a ``stack.json``) or an empty folder is replaced; any other
    existing path is refused with FileExistsError, so a mistyped ``--out`` never deletes a user's
    files.
    """
    folder = Path(folder)
    if folder.exists() and (not folder.is_dir() or (any(folder.iterdir()) and not (folder / "stack.json").is_file())):
        raise FileExistsError(f"{folder}: exists and is not a stack folder; refusing to replace it "
                              "(choose another --out)")
    if stack.n_layers != len(stack.z_mm):
        raise ValueError("stack has %d images but %d depths" % (stack.n_layers, len(stack.z_mm)))
    with atomic_directory(folder, overwrite=overwrite) as tmp:
        for k, image in enumerate(stack.images):
            if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 4:
                raise ValueError(f"layer {k}: expected (H, W, 4) uint8, got {image.shape} {image.dtype}")
            Image.fromarray(image, mode="RGBA").save(tmp / layer_file_name(k),
                                                     compress_level=PNG_LEVEL)
        text = json.dumps(manifest(stack), indent=2)
        (tmp / "stack.json").write_text(text + "\n", encoding="utf-8")
    return folder


_REQUIRED = ("format", "version", "kind", "width_px", "height_px", "pixel_pitch_mm", "layers",
             "theta_max_deg", "tile", "model_to_stack", "source", "steps")


def read_stack(folder: str | os.PathLike) -> Stack:
    """Read a stack folder written by :func:`write_stack` (or any tool following DESIGN 3)."""
    folder = Path(folder)
    path = folder / "stack.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StackFormatError(f"{path}: not found (is {folder} a stack folder?)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise StackFormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise StackFormatError(f"{path}: expected a JSON object")
    for key in _REQUIRED:
        if key not in data:
            raise StackFormatError(f"{path}: missing field '{key}'")
    if data["format"] != STACK_FORMAT:
        raise StackFormatError(f"{path}: format is {data['format']!r}, expected {STACK_FORMAT!r}")
    if data["version"] != STACK_VERSION:
        raise StackFormatError(f"{path}: version {data['version']} is not supported (this program reads {STACK_VERSION})")
    if data["kind"] not in KINDS:
        raise StackFormatError(f"{path}: kind {data['kind']!r} is not one of {', '.join(KINDS)}")
    images, z = [], []
    for entry in sorted(data["layers"], key=lambda e: e["index"]):
        image_path = folder / entry["image"]
        try:
            with Image.open(image_path) as im:
                rgba = np.asarray(im.convert("RGBA"))
        except (OSError, ValueError) as exc:
            raise StackFormatError(f"{image_path}: cannot read layer {entry['index']} ({exc})") from None
        if rgba.shape[:2] != (data["height_px"], data["width_px"]):
            raise StackFormatError(
                f"{image_path}: {rgba.shape[1]}x{rgba.shape[0]} px, manifest says "
                f"{data['width_px']}x{data['height_px']}")
        images.append(rgba)
        z.append(float(entry["z_mm"]))
    if not images:
        raise StackFormatError(f"{path}: no layers")
    known = set(_REQUIRED)
    return Stack(
        kind=data["kind"],
        images=images,
        z_mm=np.asarray(z),
        pixel_pitch_mm=float(data["pixel_pitch_mm"]),
        theta_max_deg=float(data["theta_max_deg"]),
        tile=data["tile"],
        model_to_stack=np.asarray(data["model_to_stack"], dtype=float).reshape(4, 4),
        source=data["source"],
        steps=data["steps"],
        extra={k: v for k, v in data.items() if k not in known},
    )
