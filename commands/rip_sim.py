"""``multilayer rip-sim FOLDER --printer ID``: a simulated RIP watching a real hot folder.

The RIP is set up from the printer profile (its ``[hotfolder]`` folders, ticket kind) and checks
files as :mod:`drivers.flatbed.rip_checks` describes, for the profile's tile (or ``--tile``). Run
it in one terminal and ``multilayer print STACK --printer ID --device hotfolder://FOLDER`` in
another to rehearse a job end to end, faults included (``--fault reject|crash|silent|slow``).
Exit codes: 0 stopped with Ctrl-C, 1 the simulated RIP crashed (``--fault crash``), 2 bad input.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "rip-sim", help="run a simulated RIP on a hot folder (flatbed printers)",
        description="Watch a hot folder as the printer's RIP would: take settled files, check "
                    "them against the printer and tile profiles, move them to success or error "
                    "with a report, and write a preview of each printed tile.")
    p.add_argument("folder", help="the hot folder (created if missing)")
    p.add_argument("--printer", required=True, help="flatbed printer profile id or .toml path")
    p.add_argument("--tile", help="tile profile (default: the printer's first tile)")
    p.add_argument("--settle-s", dest="settle_s", type=float, default=2.0,
                   help="seconds a file must stay unchanged before it is taken (default 2)")
    p.add_argument("--poll-s", dest="poll_s", type=float, default=0.5)
    p.add_argument("--fault", default="", help="reject, crash, silent or slow (comma-separated)")
    p.add_argument("--after", type=int, default=0, help="jobs handled normally before the fault")
    p.add_argument("--out", help="folder for previews and the ledger (default FOLDER/printed)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from drivers.flatbed.rip_checks import make_validator
    from drivers.hotfolder.simulator import SimulatedRip
    from drivers.hotfolder.watch import HotFolderLayout
    from profiles import ProfileError, load_printer, load_tile

    try:
        printer = load_printer(args.printer)
        if getattr(printer, "hotfolder", None) is None:
            raise ValueError(f"printer {printer.id} has no hot folder ([hotfolder] table)")
        tile_id = args.tile or (printer.tiles[0] if printer.tiles else "")
        if not tile_id:
            raise ValueError(f"printer {printer.id} names no tile: give --tile")
        tile = load_tile(tile_id)
        hf = printer.hotfolder
        layout = HotFolderLayout.from_uri_path(args.folder, hf["success_dir"], hf["error_dir"],
                                               hf["report_dir"])
        layout.input_dir.mkdir(parents=True, exist_ok=True)
        rip = SimulatedRip(layout, validator=make_validator(printer, tile), ticket=hf["ticket"],
                           settle_s=args.settle_s, poll_s=args.poll_s, faults=args.fault,
                           after=args.after, out=args.out or Path(args.folder) / "printed")
    except (ProfileError, ValueError, OSError) as exc:
        print(f"multilayer rip-sim: error: {exc}", file=sys.stderr)
        return 2
    print(f"simulated RIP for {printer.id} ({tile.id}) polling {layout.input_dir}; "
          f"{hf['ticket']} tickets; Ctrl-C to stop", flush=True)
    return rip.serve_reporting(lambda text: print(text, flush=True))
