"""Send one encoded ALPS job to a printer URI and wait for it to print.

Thin glue between the pure encoder and a transport: open the device named by the URI, speak the
link the printer profile names (the MD-5500's USB packet link, or raw RGL for an MD-5000 behind
a USB-parallel cable), check the ribbons the job needs are loaded, send, and wait for the printer
to report the sheet done. ``file://`` just writes the job bytes. Every step has a deadline;
errors are :class:`drivers.transports.errors.TransportError` subclasses carrying advice for the
operator.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from drivers.alps.link import AlpsLink, ProfileRef, RawLink
from drivers.alps.status import PrinterStatus
from drivers.transports import open_transport

__all__ = ["SendOutcome", "send_job", "print_deadline_s", "profile_ref"]


@dataclass
class SendOutcome:
    """What happened to one job.

    Attributes
    ----------
    device : str
        The transport's name.
    bytes_sent, chunks : int
    seconds : float
        Wall time from open to done.
    printed : bool
        True when the printer reported the sheet done; False for a file (nothing to ask).
    status : PrinterStatus or None
        Last status read.
    """

    device: str
    bytes_sent: int
    chunks: int
    seconds: float
    printed: bool
    status: PrinterStatus | None = None


def profile_ref(printer) -> ProfileRef | None:
    """Which profile file the printer came from (for advice naming the key to set)."""
    path = getattr(printer, "path", "")
    if not path:
        return None
    from profiles.printer_loader import printer_search_path

    shipped = Path(path).resolve().parent == Path(printer_search_path()[-1]).resolve()
    return ProfileRef(str(printer.id), str(path), shipped)


def print_deadline_s(printer, tile_id: str) -> float:
    """How long to wait for a sheet: three times the profile's estimate plus a minute."""
    return 3.0 * float(printer.estimate_seconds(tile_id)) + 60.0


def send_job(uri: str, data: bytes, printer, *, inks: Sequence[str] = (), tile_id: str = "",
             timeout_s: float = 10.0, print_timeout_s: float | None = None, poll_s: float = 0.5,
             progress: Callable[[int, int], None] | None = None,
             on_status: Callable[[PrinterStatus], None] | None = None, **transport_options) -> SendOutcome:
    """Send ``data`` (one encoded sheet) to the device at ``uri`` and wait until it is printed.

    Parameters
    ----------
    uri : str
        ``usb://VID:PID``, ``serial:...``, ``file://PATH`` or ``sim://alps-md5500...``.
    data : bytes
        One job from :func:`drivers.alps.encoder.encode_job`.
    printer : PrinterProfile
        Supplies the link kind (``packet`` or ``raw``) and the time estimate.
    inks : sequence of str
        Ribbons the job uses; checked against the printer's status before sending.
    tile_id : str
        For the time estimate behind the default ``print_timeout_s``.
    timeout_s : float
        Deadline of every single transfer.
    print_timeout_s : float, optional
        Deadline for the sheet to finish printing after the last byte.
    poll_s : float
        Interval between status polls while the sheet prints.
    transport_options
        Passed to :func:`drivers.transports.open_transport` (e.g. ``simulator=``).
    """
    start = time.monotonic()
    transport = open_transport(uri, timeout_s=timeout_s, **transport_options)
    try:
        if uri.startswith("file://"):
            transport.write(data, timeout_s)
            if progress:
                progress(len(data), len(data))
            return SendOutcome(transport.name, len(data), 1, time.monotonic() - start, False)
        link_cls = RawLink if getattr(printer, "link", "packet") == "raw" else AlpsLink
        link = link_cls(transport, timeout_s=timeout_s, profile=profile_ref(printer))
        link.open()
        status = link.check_cassettes(list(inks)) if inks else None
        chunks = link.send_job(data, progress)
        deadline = print_deadline_s(printer, tile_id) if print_timeout_s is None else print_timeout_s
        status = link.wait_until_done(timeout_s=deadline, poll_s=poll_s, on_status=on_status)
        return SendOutcome(transport.name, len(data), chunks, time.monotonic() - start, True, status)
    finally:
        transport.close()
