"""``multilayer print-layer``: print one layer image, or one layer of a stack, on a printer.

The driver on its own, before whole print jobs: plan the layer as one sheet (white underbase and
colour passes, halftoned, placed on the paper with registration marks), encode it, send it to
the device URI and wait until the printer reports it done. ``--save-job`` keeps the encoded bytes;
``sim://alps-md5500?out=DIR`` prints on the simulated printer and writes what it printed.

Exit codes: 0 printed (or written); 1 the printer or its connection failed (the message says what
to do); 2 bad input (stack, image, profile, arguments, a device address or ``--save-job`` path
that cannot be used), reported in one line before anything is planned or written; 130
interrupted.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "print-layer", help="print one layer (of a stack, or a PNG) on a printer",
        description="Print one layer image on a printer: a layer of a stack folder (--layer), or "
                    "an RGBA PNG covering the whole tile. Devices: usb://VID:PID, serial:URL, "
                    "file://PATH (write the job), sim://alps-md5500[?out=DIR] (simulated).")
    p.add_argument("source", help="stack folder, or an RGBA PNG (alpha = ink)")
    p.add_argument("--layer", type=int, default=0, help="layer index in the stack (default 0, the front)")
    p.add_argument("--printer", default="alps-md5500", help="printer profile id or .toml path")
    p.add_argument("--tile", help="tile profile (default: the stack's; required for a PNG)")
    p.add_argument("--device", help="device URI (default: the printer profile's default_uri)")
    p.add_argument("--save-job", dest="save_job", help="also write the encoded job bytes to this file")
    p.add_argument("--timeout", type=float, default=10.0, help="deadline per transfer, seconds (default 10)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)
    return p


def _one_line(exc: BaseException) -> str:
    """The error's text on one line (a device error's advice follows after a semicolon)."""
    return "; ".join(part.strip() for part in str(exc).splitlines() if part.strip())


def _load_layer(args, load_tile):
    """(rgba, pitch_mm, tile, label) from a stack folder or a PNG."""
    from PIL import Image

    from drivers.jobs.tile_driver import check_stack_fits_tile, printer_for_stack
    from fab.exchange.stack_folder import read_stack
    from commands.common import stack_tile
    from profiles import load_printer

    source = Path(args.source)
    if not source.exists():
        raise ValueError(f"{source}: not found (give a stack folder or an RGBA PNG)")
    if source.is_dir():
        stack = read_stack(source)
        printer_for_stack(load_printer(args.printer), stack)   # refuses volume stacks
        if not 0 <= args.layer < stack.n_layers:
            raise ValueError(f"{source}: --layer {args.layer} out of range (the stack has {stack.n_layers} layers)")
        tile = stack_tile(stack, source, args.tile)
        check_stack_fits_tile(stack, tile, str(source))
        return stack.images[args.layer], stack.pixel_pitch_mm, tile, f"{source} layer {args.layer}"
    if not args.tile:
        raise ValueError(f"{source}: an image needs --tile (which tile it covers)")
    tile = load_tile(args.tile)
    try:
        with Image.open(source) as im:
            rgba = np.asarray(im.convert("RGBA"))
    except (OSError, ValueError) as exc:
        raise ValueError(f"{source}: cannot read the image ({exc})") from None
    return rgba, tile.width_mm / rgba.shape[1], tile, str(source)


def _save_job(path: str, data: bytes) -> None:
    """Write the job bytes atomically; ValueError (one line) when the path cannot take them."""
    from fab.exchange.atomic import atomic_write_bytes

    try:
        atomic_write_bytes(path, data)
    except OSError as exc:
        raise ValueError(f"--save-job {path}: cannot write it ({exc.strerror or exc})") from None


def run(args: argparse.Namespace) -> int:
    from drivers.alps.plan import plan_layer
    from drivers.alps.send import print_deadline_s, send_job
    from drivers.jobs.operator import progress_bar
    from drivers.raster.inks_file import describe_inks, measured_inks
    from drivers.transports import check_device
    from drivers.transports.errors import TransportError
    from drivers.transports.file import check_file_target
    from fab.exchange.stack_folder import StackFormatError
    from profiles import ProfileError, load_printer, load_tile

    def say(text: str) -> None:
        if not args.quiet:
            print(text, file=sys.stderr)

    try:
        printer = load_printer(args.printer)
        if printer.driver != "alps-rgl":
            raise ValueError(f"printer {printer.id} is a {printer.driver} printer: print-layer "
                             f"drives the ALPS thermal printers; print flatbed tiles with "
                             f"'multilayer print STACK --printer {printer.id}' (add --dry-run "
                             f"to try it on the simulated RIP)")
        rgba, pitch, tile, label = _load_layer(args, load_tile)
        device = args.device or printer.default_uri
        check_device(device)                           # bad addresses before planning
        if args.save_job:
            check_file_target(args.save_job, f"--save-job {args.save_job}")
        ink_model = measured_inks(printer)
        plan = plan_layer(rgba, pitch, printer, tile, args.layer, ink_model=ink_model)
        data = plan.encode()
        if args.save_job:
            _save_job(args.save_job, data)
    except (ProfileError, StackFormatError, ValueError) as exc:
        print(f"multilayer print-layer: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    inks = [p.ink for p in plan.job.passes]
    coverage = ", ".join(f"{ink} {100 * c:.1f}%" for ink, c in plan.coverage.items())
    say(f"{label} on {tile.id}: {len(inks)} passes ({' -> '.join(inks)}), {len(data) / 1e6:.2f} MB, "
        f"coverage {coverage}; about {printer.estimate_seconds(tile.id):.0f} s on {printer.id}")
    say(describe_inks(printer))
    if args.save_job:
        say(f"job bytes written to {args.save_job}")
    started = time.monotonic()

    def progress(sent: int, total: int) -> None:
        if not args.quiet:
            bar = progress_bar(sent / max(total, 1))
            sys.stderr.write(f"\r   sending {bar} {sent / 1e6:6.2f} / {total / 1e6:.2f} MB")
            if sent >= total:
                sys.stderr.write("\n")
            sys.stderr.flush()

    def on_status(status) -> None:
        if not args.quiet:
            sys.stderr.write(f"\r  printing: {status.describe():<50} {time.monotonic() - started:6.1f} s")
            sys.stderr.flush()

    try:
        outcome = send_job(device, data, printer, inks=inks, tile_id=tile.id, timeout_s=args.timeout,
                           print_timeout_s=print_deadline_s(printer, tile.id), progress=progress,
                           on_status=on_status)
    except ValueError as exc:  # bad input found on opening (InvalidDevice is a ValueError too)
        print(f"multilayer print-layer: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except TransportError as exc:
        print(f"\nmultilayer print-layer: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        sys.stderr.write("\n")
    what = "printed" if outcome.printed else "written"
    print(f"{what}: {label} -> {outcome.device}: {outcome.bytes_sent} bytes in {outcome.chunks} "
          f"chunk(s), {outcome.seconds:.1f} s")
    return 0
