"""The ``multilayer`` command: one sub-command per task, each in its own module."""

from __future__ import annotations

import argparse
import sys

__all__ = ["main", "build_parser", "join_dash_values", "Parser"]

#: Options whose value may begin with '-' (``--view -x``), which argparse would otherwise read as
#: an option of its own.
DASH_VALUE_OPTIONS = ("--view",)


def join_dash_values(argv: list[str]) -> list[str]:
    """``["--view", "-x"]`` -> ``["--view=-x"]`` for the options in :data:`DASH_VALUE_OPTIONS`,
    so that a view written as the README writes it is taken as the option's value."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        item = argv[i]
        if item in DASH_VALUE_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and not argv[i + 1].startswith("--"):
            out.append(f"{item}={argv[i + 1]}")
            i += 2
            continue
        out.append(item)
        i += 1
    return out


class Parser(argparse.ArgumentParser):
    """argparse, with a refusal in one line on stderr as every other refusal of the command: the
    error names the option, and ``--help`` (not a usage block) shows the rest. Sub-command
    parsers are of this class too (argparse makes them of their parent's class)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())} "
                     f"(see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    from commands import calibrate, compute, preview, print_layer, print_stack, rip_sim

    parser = Parser(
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
    args = parser.parse_args(join_dash_values(list(sys.argv[1:] if argv is None else argv)))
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
