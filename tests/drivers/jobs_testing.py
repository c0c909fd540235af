"""Shared helpers of the print-job tests: tiny profiles, a tiny 5-tile stack, ledger counts.

The tiny printer inherits the shipped ALPS MD-5500 profile but prints on postcard-sized sheets
(a fifth of A4's dots, so a tile plans in ~0.1 s) with a 0.1 s per pass estimate, and halftones by
error diffusion (fast on a small tile, and it spares every subprocess of the crash test building
the blue-noise mask, ~0.3 s); the tiny tile inherits borosilicate-4in at 20 x 20 mm. Both are
written into a folder and used by path.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from pathlib import Path

TINY_PRINTER = """schema = 1
inherits = "alps-md5500"
id = "tiny-printer"
name = "ALPS MD-5500 on postcard sheets (tests)"
[raster]
halftone = "error-diffusion"
[media]
paper = "postcard"
[timing]
seconds_per_pass = 0.1
tile_seconds = {}
"""

TINY_TILE = """schema = 1
inherits = "borosilicate-4in"
id = "tiny-tile"
name = "20 mm borosilicate tile (tests)"
[geometry]
width_mm = 20.0
height_mm = 20.0
"""


def write_tiny_profiles(folder: Path) -> tuple[Path, Path]:
    """(printer .toml, tile .toml) written into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    printer, tile = folder / "tiny-printer.toml", folder / "tiny-tile.toml"
    printer.write_text(TINY_PRINTER)
    tile.write_text(TINY_TILE)
    return printer, tile


def tile_job_sha256(stack_dir: Path, printer_path: Path, tile_path: Path) -> list[str]:
    """sha256 of each tile's job bytes, planned independently of the runner."""
    from drivers.alps.plan import plan_layer
    from fab.exchange.stack_folder import read_stack
    from profiles import load_printer, load_tile

    stack = read_stack(stack_dir)
    printer, tile = load_printer(printer_path), load_tile(tile_path)
    return [hashlib.sha256(plan_layer(im, stack.pixel_pitch_mm, printer, tile, k).encode()).hexdigest()
            for k, im in enumerate(stack.images)]


def ledger_counts(out: Path) -> Counter:
    """How many times the simulated printer printed each job (by sha256), from its ledger."""
    from drivers.alps.simulator import read_ledger

    return Counter(line["sha256"] for line in read_ledger(out) if line["outcome"] == "printed")
