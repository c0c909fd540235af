"""Helpers the ``compute`` commands share: progress on stderr, source hashes, writing the folder."""

from __future__ import annotations

import hashlib
import shutil
import sys
import time
from pathlib import Path

__all__ = ["Progress", "file_sha256", "write_stack_folder"]


class Progress:
    """Progress bar and messages on stderr (``stage [####----] layer k/L  t s``)."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.start = time.perf_counter()

    def __call__(self, stage: str, done: int, total: int) -> None:
        if self.quiet:
            return
        width = 24
        filled = int(round(width * done / total))
        bar = "#" * filled + "-" * (width - filled)
        end = "\n" if done == total else ""
        unit = "step" if stage.startswith("optimis") else "band" if stage == "print pixels" else "layer"
        sys.stderr.write(f"\r{stage:>10} [{bar}] {unit} {done}/{total}  {time.perf_counter() - self.start:6.1f} s{end}")
        sys.stderr.flush()

    def say(self, text: str) -> None:
        if not self.quiet:
            sys.stderr.write(text + "\n")

    @staticmethod
    def warn(text: str) -> None:
        """Warnings are shown even with --quiet."""
        sys.stderr.write(f"warning: {text}\n")


def file_sha256(path: Path) -> str:
    """SHA-256 of a file, or of a folder's files (sorted by name; each name and content)."""
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for file in files:
        if path.is_dir():
            h.update(str(file.relative_to(path)).encode() + b"\0")
        with open(file, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def write_stack_folder(stack, out: str) -> int:
    """Write the stack folder; 0, or the exit code after saying why it could not be written
    (2: ``out`` exists and is not a stack folder; 1: the write failed)."""
    from fab.exchange.stack_folder import write_stack

    try:
        write_stack(stack, out)
    except OSError as exc:
        return stack_write_failed(exc, out)
    return 0


def stack_write_failed(exc: OSError, out: str) -> int:
    """Say why the stack folder ``out`` could not be written; the exit code (2: it exists and
    is not a stack folder; 1: the write failed)."""
    if isinstance(exc, FileExistsError):
        print(f"multilayer compute: error: {exc}", file=sys.stderr)
        return 2
    print(f"multilayer compute: error: cannot write {out}: {exc}", file=sys.stderr)
    return 1


def stack_tile(stack, folder, given: str | None = None):
    """The tile a stack prints on: ``given`` (``--tile``), else the one its ``stack.json`` names.

    Raises
    ------
    profiles.ProfileError
        When the tile cannot be loaded; for the stack's own tile, the message names its
        ``stack.json``.
    """
    from profiles import ProfileError, load_tile

    if given:
        return load_tile(given)
    tile_id = stack.tile.get("id", "") if isinstance(stack.tile, dict) else ""
    try:
        return load_tile(tile_id)
    except ProfileError as exc:
        raise ProfileError(f"{Path(folder) / 'stack.json'}: its tile {tile_id!r}: {exc}") from None


#: Bytes a stack folder may take per layer pixel: an RGBA PNG that does not compress (4 bytes),
#: with a little room for its chunks and the manifest.
STACK_BYTES_PER_PIXEL = 4.05


def _size(n: float) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n:.0f} B"


def check_disk_space(out, n_layers: int, height_px: int, width_px: int) -> None:
    """Refuse a stack its output disk cannot hold, before any work is done.

    The stack folder is written beside ``out`` and renamed into place, so it needs its whole
    size free on that disk: at most :data:`STACK_BYTES_PER_PIXEL` per pixel of every layer (PNG
    compresses most layers far below that; a layer of noise does not).

    Raises
    ------
    ValueError
        ``OUT: the stack needs up to N of disk (L layers of W x H px) but only M is free there``.
    """
    need = STACK_BYTES_PER_PIXEL * float(n_layers) * float(height_px) * float(width_px) + 64e3
    where = Path(out).resolve()
    while not where.exists() and where != where.parent:
        where = where.parent
    try:
        free = shutil.disk_usage(where).free
    except OSError:
        return  # the write will say what is wrong with the place
    if free < need:
        raise ValueError(f"{out}: the stack needs up to {_size(need)} of disk ({n_layers} layers of "
                         f"{width_px} x {height_px} px) but only {_size(free)} is free there")
