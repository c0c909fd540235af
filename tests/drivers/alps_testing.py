"""Shared helpers of the ALPS driver tests: a hand-built tiny job and a printer-profile stand-in."""

from __future__ import annotations

from dataclasses import dataclass

from drivers.alps.opcodes import SELECT_CODE, command_bytes


def tiny_job(inks=("white", "black"), width=16, rows=3) -> bytes:
    """A minimal valid RGL job built straight from the opcode table (not by the encoder)."""
    out = (command_bytes("enter_rgl") + command_bytes("resolution", 3) + b"\x00"
           + command_bytes("media", 8, 1) + command_bytes("paper", 0, 0)
           + command_bytes("page_length", rows) + command_bytes("page_width", width)
           + command_bytes("curl_correction", 0, 0) + command_bytes("transfer_mode", 4)
           + command_bytes("start_raster", 0))
    for i, ink in enumerate(inks):
        if i:
            out += command_bytes("backfeed", 0, 0)
        out += command_bytes("select_pass", SELECT_CODE[ink], 0x80 if i == len(inks) - 1 else 0)
        out += command_bytes("compression", 0, 0)
        for r in range(rows):
            out += command_bytes("last_row" if r == rows - 1 else "row", payload=b"\xff\x0f")
    return (out + command_bytes("end_raster") + command_bytes("eject")
            + command_bytes("leave_rgl") + command_bytes("reset"))


@dataclass(frozen=True)
class FakePrinter:
    """A printer profile stand-in (duck-typed like profiles' PrinterProfile)."""

    id: str = "test-alps"
    dpi: int = 600
    colour_inks: tuple[str, ...] = ("cyan", "magenta", "yellow")
    white_passes: int = 2
    choke_dots: int = 2
    halftone: str = "blue-noise"
    media: str = "ohp"
    paper: str = "a4"
    mirror: bool = False
    registration_marks: bool = True
    based_white_code: int | None = None
