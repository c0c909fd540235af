"""RIP hot folders (``hotfolder://PATH``): atomic drops, job tickets, completion, a simulated RIP.

A RIP (Caldera, ONYX, PrintFactory, Durst, Fiery...) polls a folder and prints what appears in
it (``shared/specs/hotfolder.md``). The modules, one topic each:

* :mod:`~drivers.hotfolder.watch`: :class:`HotFolderLayout` (input, success, error, report and
  working folders), the per-job report format, and :func:`wait_for_outcome` (poll until the job
  is printed, rejected -> ``PrinterFault``, removed, or the deadline -> ``TransportTimeout``);
* :mod:`~drivers.hotfolder.drop`: :func:`drop_job` (stage, fsync, rename; data first, ticket
  last; refuses a reused job id) and the naive :func:`drop_non_atomic` for tests;
* :mod:`~drivers.hotfolder.tickets`: :func:`make_ticket` / :func:`read_ticket` for Durst XML,
  PrintFactory XML (1/18-inch units) and our JSON ticket;
* :mod:`~drivers.hotfolder.simulator`: :class:`SimulatedRip` (settle time, tickets, faults,
  validator, previews, reports, ledger).

A driver drops a job, then waits::

    layout = HotFolderLayout.from_uri_path("/mnt/rip/in")
    ticket = make_ticket("durst", job_id=jid, name=..., file_name=f"{jid}.tif",
                         file_url=f"smb://rip/in/{jid}.tif", width_mm=w, height_mm=h)
    drop_job(layout, [(f"{jid}.tif", tiff_bytes)], ticket)
    outcome = wait_for_outcome(layout, jid, [f"{jid}.tif", ticket[0]], deadline_s=600)
"""

from .drop import JobAlreadyDropped, check_file_name, drop_job, drop_non_atomic
from .tickets import (TICKETS, TicketError, TicketInfo, check_job_id, job_guid, make_ticket,
                      read_ticket, ticket_kind_for)
from .watch import (HotFolderLayout, HotFolderOutcome, hotfolder_device, read_report,
                    report_path, wait_for_outcome, write_report)

__all__ = [
    "HotFolderLayout", "HotFolderOutcome", "wait_for_outcome", "report_path", "read_report",
    "write_report", "hotfolder_device",
    "drop_job", "drop_non_atomic", "JobAlreadyDropped", "check_file_name",
    "TICKETS", "TicketInfo", "TicketError", "make_ticket", "read_ticket", "ticket_kind_for",
    "job_guid", "check_job_id",
    "SimulatedRip", "Inspection", "PickRecord", "JobRecord", "Validator", "FAULTS",
    "read_ledger",
]

_SIMULATOR = {"SimulatedRip", "Inspection", "PickRecord", "JobRecord", "Validator", "FAULTS",
              "read_ledger"}


def __getattr__(name: str):
    # The simulator (numpy, pillow) is imported on first use, so that a driver that only drops
    # and waits does not load it, and ``python -m drivers.hotfolder.simulator`` runs cleanly.
    if name in _SIMULATOR:
        from . import simulator

        return getattr(simulator, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
