"""Argument types shared by several sub-commands."""

from __future__ import annotations

import argparse
import math

__all__ = ["colour_arg", "surround_arg", "jobs_arg", "SURROUND_MAX", "SURROUND_HELP"]

#: Brightest surround ``--surround`` takes, relative to the light falling on the stack.
SURROUND_MAX = 10.0
#: What ``--surround`` means, for the commands' help.
SURROUND_HELP = ("brightness of what the glass mirrors (the room in front of the stack) relative to "
                 "the light falling on the stack, 0 to 10 (1: a uniformly lit white room); the "
                 "tile's airlight, the veil of its faces, is scaled by it")

#: Colour names :func:`colour_arg` takes besides numbers.
NAMED_COLOURS = {"black": "0,0,0", "white": "255,255,255", "grey": "128,128,128", "gray": "128,128,128"}


def colour_arg(text: str) -> tuple[float, float, float]:
    """``"200,120,40"``, ``"#c87828"`` (sRGB) or a name of :data:`NAMED_COLOURS` -> linear RGB in
    [0, 1]; argparse type."""
    from fab.colour import srgb_to_linear

    t = NAMED_COLOURS.get(text.strip().lower(), text.strip())
    try:
        if t.startswith("#") and len(t) == 7:
            values = [int(t[i:i + 2], 16) for i in (1, 3, 5)]
        else:
            values = [int(v) for v in t.split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(0 <= v <= 255 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: expected R,G,B with values 0-255, #rrggbb, or "
                                         f"one of {', '.join(NAMED_COLOURS)}")
    return tuple(float(v) for v in srgb_to_linear([v / 255 for v in values]))


def surround_arg(text: str) -> float:
    """``"1"``, ``"0.3"``: the surround's brightness, a finite number in [0, :data:`SURROUND_MAX`];
    argparse type."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and 0.0 <= value <= SURROUND_MAX):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a number between 0 and {SURROUND_MAX:g} (the brightness of what the "
            "glass mirrors relative to the light on the stack; 1 is a uniformly lit white room)")
    return value


#: Most workers ``--jobs`` takes (each holds a band of every layer in memory).
JOBS_MAX = 256


def jobs_arg(text: str) -> int:
    """``"4"``: how many workers, a whole number from 1 to :data:`JOBS_MAX`; argparse type."""
    t = text.strip()
    value = int(t) if t.isascii() and t.isdigit() else 0
    if not 1 <= value <= JOBS_MAX:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive whole number of workers, "
                                         f"at most {JOBS_MAX}")
    return value
