"""The ``multilayer`` command: one sub-command per task, each in its own module."""

from __future__ import annotations

import argparse
import sys

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    from fab.cli import calibrate, compute, preview, print_layer, print_stack, rip_sim

    parser = argparse.ArgumentParser(
        prog="multilayer",
        description="Turn 3D models into multilayer models (stacks of printed layer images on "
                    "glass or acrylic tiles) and preview them.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    compute.add_parser(sub)
    calibrate.add_parser(sub)
    preview.add_parser(sub)
    print_layer.add_parser(sub)
    print_stack.add_parser(sub)
    print_stack.add_jobs_parser(sub)
    rip_sim.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("multilayer: interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
