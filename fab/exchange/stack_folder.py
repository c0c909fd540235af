"""Stack folders: ``stack.json`` plus one RGBA PNG per layer (DESIGN section 3).

Writing is atomic: the folder is built under a temporary name and renamed into place, so an
interrupted ``compute`` never leaves a half-written stack. Reading validates every field of the
manifest (:mod:`fab.exchange.stack_manifest`) and every layer's PNG header before decoding it,
and names the file and the field at fault in one line.
"""

from __future__ import annotations

import json
import os
import struct
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
from PIL import Image

from fab.exchange.atomic import atomic_directory
from fab.exchange.library_output import describe, held_library_output
from fab.exchange.png_rows import PngRowWriter
from fab.exchange.stack_manifest import (REQUIRED_FIELDS, LayerEntry, ManifestError,
                                         check_manifest)
from fab.stack import STACK_FORMAT, STACK_VERSION, Stack

__all__ = ["write_stack", "streamed_stack", "StreamedLayers", "read_stack", "LayerImages", "StackFormatError", "layer_file_name", "png_size"]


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


def _check_replaceable(folder: Path) -> None:
    """FileExistsError unless ``folder`` is absent, empty or a stack folder."""
    if folder.exists() and (not folder.is_dir() or (any(folder.iterdir()) and not (folder / "stack.json").is_file())):
        raise FileExistsError(f"{folder}: exists and is not a stack folder; refusing to replace it "
                              "(choose another --out)")


def write_stack(stack: Stack, folder: str | os.PathLike, overwrite: bool = True) -> Path:
    """Write ``stack`` to ``folder`` atomically and return the folder's path.

    An existing stack folder (one with a ``stack.json``) or an empty folder is replaced; any other
    existing path is refused with FileExistsError, so a mistyped ``--out`` never deletes a user's
    files.
    """
    folder = Path(folder)
    _check_replaceable(folder)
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


class StreamedLayers:
    """The layer PNGs of a stack being written band by band (:func:`streamed_stack`).

    ``write(k, rows)`` appends (n, W, 4) uint8 rows to layer k, top to bottom; ``finish(stack)``
    gives the manifest (a :class:`Stack` whose ``images`` may be empty).
    """

    def __init__(self, folder: Path, n_layers: int, height: int, width: int):
        self._writers = [PngRowWriter(folder / layer_file_name(k), width, height, PNG_LEVEL)
                         for k in range(n_layers)]
        self.stack: Stack | None = None

    def write(self, k: int, rows: np.ndarray) -> None:
        self._writers[k].write(rows)

    def finish(self, stack: Stack) -> None:
        """The stack's manifest; every layer must be complete."""
        if stack.n_layers != len(self._writers):
            raise ValueError(f"stack has {stack.n_layers} layers, {len(self._writers)} were written")
        for w in self._writers:
            w.close()
        self.stack = stack

    def abandon(self) -> None:
        for w in self._writers:
            w.abandon()


@contextmanager
def streamed_stack(folder: str | os.PathLike, n_layers: int, height: int, width: int,
                   overwrite: bool = True) -> Iterator[StreamedLayers]:
    """Write a stack folder whose layers arrive band by band: atomically, as :func:`write_stack`.

    The block writes every layer's rows through the yielded :class:`StreamedLayers` and ends
    with its ``finish(stack)``; then ``stack.json`` is written and the folder moved into place.
    On an exception, or without ``finish``, nothing is left behind and an existing ``folder``
    is untouched.
    """
    folder = Path(folder)
    _check_replaceable(folder)
    with atomic_directory(folder, overwrite=overwrite) as tmp:
        layers = StreamedLayers(tmp, n_layers, height, width)
        try:
            yield layers
        except BaseException:
            layers.abandon()
            raise
        if layers.stack is None:
            layers.abandon()
            raise ValueError(f"{folder}: the stack's layers were not finished")
        text = json.dumps(manifest(layers.stack), indent=2)
        (tmp / "stack.json").write_text(text + "\n", encoding="utf-8")


#: Largest ``stack.json`` read: a manifest is a few kB; more means the file is not one.
MAX_MANIFEST_BYTES = 64 << 20
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG file's IHDR chunk, without decoding anything.

    Raises
    ------
    StackFormatError
        The file is missing, unreadable, or does not start like a PNG file.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(24)
    except FileNotFoundError:
        raise StackFormatError(f"{path}: not found") from None
    except OSError as exc:
        raise StackFormatError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if len(head) < 24 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise StackFormatError(f"{path}: not a PNG file (layer images are RGBA PNGs)")
    width, height = struct.unpack(">II", head[16:24])
    return width, height


def _checked_layer_path(folder: Path, entry: LayerEntry, width: int, height: int) -> Path:
    """The layer's image path, once its PNG header says the manifest's size."""
    image_path = folder / entry.image
    size = png_size(image_path)
    if size != (width, height):
        raise StackFormatError(f"{image_path}: {size[0]}x{size[1]} px, manifest says "
                               f"{width}x{height}")
    return image_path


def _read_layer(folder: Path, entry: LayerEntry, width: int, height: int) -> np.ndarray:
    """(height, width, 4) uint8 of one layer; its size is checked from the PNG header first,
    so a header claiming a huge image is refused before anything is decoded."""
    image_path = _checked_layer_path(folder, entry, width, height)
    try:
        with held_library_output(("PIL",)), Image.open(image_path) as im:
            rgba = np.asarray(im if im.mode == "RGBA" else im.convert("RGBA"))  # no copy when RGBA
    except Exception as exc:  # PIL: OSError, SyntaxError, zlib/struct errors, bomb errors
        raise StackFormatError(f"{image_path}: cannot decode layer {entry.index} "
                               f"({describe(exc)})") from None
    if rgba.shape != (height, width, 4) or rgba.dtype != np.uint8:
        raise StackFormatError(f"{image_path}: decodes to {rgba.shape} {rgba.dtype}, expected "
                               f"{width}x{height} RGBA")
    return rgba


def _read_manifest(path: Path, folder: Path) -> Any:
    try:
        if path.stat().st_size > MAX_MANIFEST_BYTES:
            raise StackFormatError(f"{path}: {path.stat().st_size} bytes, too large for a "
                                   f"manifest (at most {MAX_MANIFEST_BYTES})")
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StackFormatError(f"{path}: not found (is {folder} a stack folder?)") from None
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise StackFormatError(f"{path}: not valid JSON ({describe(exc)})") from None
    except OSError as exc:
        raise StackFormatError(f"{path}: cannot be read ({exc.strerror or exc})") from None


class LayerImages(Sequence):
    """A stack's layer images decoded one at a time, when they are asked for.

    Every layer's PNG header has been checked against the manifest already; ``images[k]``
    decodes layer k (StackFormatError when its data is damaged) and keeps nothing, so a stack
    larger than memory can be read a layer at a time.
    """

    def __init__(self, folder: Path, entries: list, width: int, height: int):
        self._folder, self._entries = folder, entries
        self.width, self.height = int(width), int(height)

    def __len__(self) -> int:
        return len(self._entries)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        return _read_layer(self._folder, self._entries[k], self.width, self.height)

    def bands(self, k: int, band_rows: int = 256):
        """Layer k as bands of rows, top to bottom: (r0, (n, width, 4) uint8), never the whole
        image in memory when the PNG is one the row reader takes (every layer this project
        writes); another PNG is decoded whole and handed out in bands.

        Raises
        ------
        StackFormatError
            The layer's data is damaged (one line naming the file).
        """
        from fab.exchange.png_rows import PngDamaged, PngRowsUnsupported, iter_png_rows

        entry = self._entries[k]
        path = _checked_layer_path(self._folder, entry, self.width, self.height)
        done = 0
        try:
            for r0, rows in iter_png_rows(path, band_rows):
                if rows.shape[1] != self.width:
                    raise PngDamaged(f"rows of {rows.shape[1]} px, expected {self.width}")
                yield r0, rows
                done = r0 + rows.shape[0]
            return
        except PngRowsUnsupported:
            pass
        except PngDamaged as exc:
            raise StackFormatError(f"{path}: cannot decode layer {entry.index} ({exc})") from None
        except OSError as exc:
            raise StackFormatError(f"{path}: cannot read layer {entry.index} ({exc.strerror or exc})") from None
        whole = _read_layer(self._folder, entry, self.width, self.height)
        for r0 in range(done, self.height, band_rows):
            yield r0, whole[r0:r0 + band_rows]


#: Largest stack (bytes of RGBA layers) ``read_stack(..., lazy="auto")`` reads whole.
EAGER_BYTES = 256 << 20


def read_stack(folder: str | os.PathLike, lazy: bool | str = False) -> Stack:
    """Read a stack folder written by :func:`write_stack` (or any tool following DESIGN 3).

    Every field is checked (:func:`fab.exchange.stack_manifest.check_manifest`) and every layer
    image's size is read from its PNG header and compared with the manifest before it is decoded.
    With ``lazy`` the images are a :class:`LayerImages`, decoded one at a time when used;
    ``lazy="auto"`` does that only for stacks of more than :data:`EAGER_BYTES`.

    Raises
    ------
    StackFormatError
        One line naming the file (``stack.json`` or the layer image) and the field or the
        problem.
    """
    folder = Path(folder)
    path = folder / "stack.json"
    data = _read_manifest(path, folder)
    try:
        entries = check_manifest(data)
    except ManifestError as exc:
        raise StackFormatError(f"{path}: {exc}") from None
    width, height = data["width_px"], data["height_px"]
    if lazy == "auto":
        lazy = len(entries) * width * height * 4 > EAGER_BYTES
    if lazy:
        for entry in entries:
            _checked_layer_path(folder, entry, width, height)
        images = LayerImages(folder, entries, width, height)
    else:
        images = [_read_layer(folder, entry, width, height) for entry in entries]
    return Stack(
        kind=data["kind"],
        images=images,
        z_mm=np.array([entry.z_mm for entry in entries]),
        pixel_pitch_mm=float(data["pixel_pitch_mm"]),
        theta_max_deg=float(data["theta_max_deg"]),
        tile=data["tile"],
        model_to_stack=np.asarray(data["model_to_stack"], dtype=float).reshape(4, 4),
        source=data["source"],
        steps=data["steps"],
        extra={k: v for k, v in data.items() if k not in REQUIRED_FIELDS},
        size_px=(int(height), int(width)),
    )
