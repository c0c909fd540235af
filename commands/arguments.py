"""Argument types shared by several sub-commands."""

from __future__ import annotations

import argparse

__all__ = ["colour_arg"]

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
