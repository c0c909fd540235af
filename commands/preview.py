"""``multilayer preview DIR``: render a stack folder from several directions and judge it.

Surface stacks are shown as they will look through their glass, lit by the room, beside the
printed colours and, when the source mesh is at hand, the mesh itself, with cracks, ghosts and
colour error scored (:mod:`commands.preview_surface`). Volume stacks (``kind = "volume"``) are
rendered backlit beside a direct volume rendering of their source
(:mod:`commands.preview_volume`). Views are straight on and oblique inside the viewing cone; the
PNGs per view, ``contact_sheet.png`` and ``scores.json`` go into ``DIR/preview/`` (or
``--out``), every file atomically, and a table of the figures is printed.

Exit codes: 0 done; 1 the preview could not be written; 2 the stack folder cannot be read or the
arguments are wrong.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from commands.preview_common import find_source, nan_to_none, png_bytes, u8, view_name  # noqa: F401  (re-exported)

__all__ = ["add_parser", "run", "parse_views", "default_views", "view_name", "find_source",
           "png_bytes", "u8", "nan_to_none"]

DEFAULT_THETAS = (30.0, 40.0)
DEFAULT_PHIS = (0.0, 90.0, 180.0, 270.0)


def parse_views(text: str) -> list[tuple[float, float]]:
    """``"30,0;40,90"`` -> ``[(30.0, 0.0), (40.0, 90.0)]`` (degrees); argparse type."""
    views = []
    for item in text.replace(" ", "").split(";"):
        if not item:
            continue
        try:
            theta, phi = (float(v) for v in item.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"bad view {item!r}: expected THETA,PHI in degrees, views separated by ';'") from None
        if not 0.0 <= theta < 90.0 or not (math.isfinite(phi)):
            raise argparse.ArgumentTypeError(f"bad view {item!r}: theta must be in [0, 90) degrees")
        views.append((theta, phi % 360.0))
    if not views:
        raise argparse.ArgumentTypeError("no views given")
    return views


def default_views(theta_max_deg: float) -> list[tuple[float, float]]:
    """Straight on, then 30 and 40 degrees (clamped to the cone) at phi 0, 90, 180, 270."""
    views = [(0.0, 0.0)]
    for theta in DEFAULT_THETAS:
        theta = min(theta, float(theta_max_deg))
        if theta <= 0.0:
            continue
        for phi in DEFAULT_PHIS:
            if (theta, phi) not in views:
                views.append((theta, phi))
    return views


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 16:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number of pixels, at least 16")
    return value


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``preview`` on an ``argparse`` sub-parser collection and return its parser."""
    from commands.arguments import SURROUND_HELP, surround_arg
    from commands.preview_surface import parse_background, parse_light

    parser = subparsers.add_parser(
        "preview", help="render a stack from several directions and score it against its mesh",
        description=__doc__.split("\n\n")[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", metavar="DIR", help="stack folder (stack.json + layer PNGs)")
    parser.add_argument("--mesh", "--source", metavar="PATH", dest="mesh",
                        help="source mesh or volume to compare with (default: the manifest's "
                             "source.file, looked up relative to the current folder, then to DIR)")
    parser.add_argument("--views", metavar='"T,P;T,P"', type=parse_views,
                        help="view directions inside the medium, degrees (default: 0,0 and 30 "
                             "and 40 clamped to theta_max, at phi 0, 90, 180, 270)")
    parser.add_argument("--out", metavar="PNGDIR", help="output folder (default: DIR/preview)")
    parser.add_argument("--thumb", metavar="PX", type=int, default=256,
                        help="larger side of a contact-sheet thumbnail (default: 256)")
    parser.add_argument("--preview-px", metavar="PX", type=_positive_int, dest="preview_px",
                        help="larger side of the rendered views; larger stacks are area-averaged "
                             "onto it (default: 512 for surface stacks, 384 for volumes)")
    parser.add_argument("--background", metavar="COLOUR", type=parse_background,
                        help="surface stacks: what is behind the stack, lit by the room: black, "
                             "white, grey, R,G,B (0-255) or #rrggbb (default: black)")
    parser.add_argument("--light", metavar="L|R,G,B", type=parse_light,
                        help="surface stacks: room light relative to the light the colours and the "
                             "tile calibration assume, linear (default: 1)")
    parser.add_argument("--surround", metavar="S", type=surround_arg,
                        help=f"surface stacks: {SURROUND_HELP} (default: the surround the stack "
                             "was computed for, else 1)")
    parser.add_argument("--printer", metavar="ID",
                        help="surface stacks: show the layers as this thermal printer prints them, "
                             "through its measured inks (multilayer calibrate inks) or its nominal "
                             "ribbons (default: the layers' colours as they are)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument("--html", action=argparse.BooleanOptionalAction, default=True,
                        help="also write stack.html, the interactive 3D preview to open in a "
                             "browser (default: on; --no-html skips it)")
    parser.set_defaults(func=run)
    return parser


def _volume_page(stack, out: Path) -> int:
    """Write the 3D preview of a volume stack; the exit code."""
    from commands.preview_html import write_stack_page

    try:
        page = write_stack_page(stack, out)
    except OSError as exc:
        print(f"multilayer preview: cannot write {out / 'stack.html'}: {exc}", file=sys.stderr)
        return 1
    print(f"wrote the 3D preview {page} ({page.stat().st_size / 1e6:.1f} MB): open it in a browser")
    return 0


def run(args: argparse.Namespace) -> int:
    """Run ``multilayer preview``; returns the exit code."""
    from fab.exchange.stack_folder import read_stack

    folder = Path(args.folder)
    try:
        # the layers of a large surface stack are decoded one at a time onto the preview's grid
        # (a large tile's stack need not fit in memory); others are read at once
        stack = read_stack(folder, lazy="auto")
        if stack.kind == "volume":
            stack.images = list(stack.images)
    except Exception as exc:  # StackFormatError, or a manifest malformed beyond what it checks
        print(f"multilayer preview: cannot read stack folder {folder}: {exc}", file=sys.stderr)
        return 2
    views = args.views or default_views(stack.theta_max_deg)
    for theta, phi in views:
        if theta > stack.theta_max_deg:
            print(f"note: view theta {theta:g} is outside the viewing cone "
                  f"(theta_max {stack.theta_max_deg:g} deg)", file=sys.stderr)
    if stack.kind == "volume":
        from commands.preview_volume import run_volume

        if getattr(args, "surround", None) is not None:
            print("note: --surround is for surface stacks: a volume stack is seen backlit",
                  file=sys.stderr)
        code = run_volume(args, stack, folder, views)
        if code == 0 and getattr(args, "html", True):
            code = _volume_page(stack, Path(args.out) if getattr(args, "out", None) else folder / "preview")
        return code

    from commands.preview_surface import run_surface

    return run_surface(args, stack, folder, views)
