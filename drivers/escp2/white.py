"""The ESC/P2 white channel byte: why it is unverified, and what the placeholder is elsewhere.

No public source documents a white channel for ESC/P2 (Gutenprint's ink definitions hold only
K/C/M/Y, light variants, red, blue and dark yellow; UV and DTG vendors keep their RIPs' codes
to themselves), so a profile's ``escp2.white_channel_code`` is a guess until someone decodes
what the vendor RIP sends. The guess the profiles carry, 0x40, is not a free byte either: it is
black on subchannel 4, the Epson R1800's K in Gutenprint's streams
(:data:`~drivers.escp2.opcodes.ALTERNATE_COLOR_CODES`), so on an engine that maps it the same
way the white underbase would print black. Callers that refuse a real device while the byte is
unverified say so with :func:`unverified_white_message`.

Public objects: :func:`white_code_hazard`, :func:`unverified_white_message`.
"""

from __future__ import annotations

import os

from .opcodes import ALTERNATE_COLOR_CODES, COLOR_CODES

__all__ = ["white_code_hazard", "unverified_white_message"]


def white_code_hazard(code: int) -> str | None:
    """What real drivers already send ``code`` for, as a clause; None when no known driver
    uses it for an ink.

    Parameters
    ----------
    code : int
        A candidate white channel byte (0..255).

    Returns
    -------
    str or None
        E.g. ``"real drivers send 0x40 for black (black on subchannel 4, the Epson R1800's K
        in Gutenprint's streams): on such an engine white data prints black"``.
    """
    code = int(code)
    known = {v: k for k, v in COLOR_CODES.items()}
    if code in known:
        ink, where = known[code], "the ESC/P2 colour table"
    elif code in ALTERNATE_COLOR_CODES:
        ink, where = ALTERNATE_COLOR_CODES[code]
    else:
        return None
    return (f"real drivers send 0x{code:02X} for {ink} ({where}): on such an engine white data "
            f"prints {ink}")


def unverified_white_message(printer_id: str, code: int,
                             profile_path: str | os.PathLike | None = None) -> str:
    """The one-line refusal to send ESC/P2 with an unverified white byte to a real device.

    Parameters
    ----------
    printer_id : str
        The printer profile's id.
    code : int
        Its ``escp2.white_channel_code``.
    profile_path : path, optional
        The profile file (named so the user knows where ``white_code_verified`` lives).

    Returns
    -------
    str
        No newline: the reason (nobody has verified the byte; what the byte is on known
        engines) and the ways forward (decode the vendor RIP's output, print to ``file://`` or
        ``sim://escp2``, or ``--allow-unverified-white``).
    """
    where = f" in {profile_path}" if profile_path is not None else ""
    hazard = white_code_hazard(code)
    return (f"printer {printer_id}: not sending ESC/P2 to a real device: the white channel byte "
            f"0x{int(code):02X} is unverified ('escp2.white_code_verified = false'{where}). No "
            f"public source documents the white channel of Epson-engine UV printers (Gutenprint "
            f"defines none), and a wrong byte prints the white underbase in another ink"
            + (f"; {hazard}" if hazard else "")
            + ". Capture the vendor RIP's output to a file and decode it to confirm the byte, "
              "or print to file:// or sim://escp2, or pass --allow-unverified-white to send "
              "anyway")
