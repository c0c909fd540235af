"""Flatbed printers as the print runner sees them: one tile = one job, through a RIP hot folder or
straight over ESC/P2 (the :class:`drivers.jobs.tile_driver.TileDriver` interface).

**Hot folder** (:class:`HotFolderTileDriver`, ``hotfolder://PATH`` or ``sim://rip[?query]``): the
layer becomes a TIFF with the white spot channel (:func:`drivers.flatbed.plan.print_file`) and,
per the profile, a job ticket. Each send has a fresh job id, ``ml-t<tile>-<first 8 hex of the
TIFF's sha256>-<UTC time>-<4 random hex>``, which names the files and the ticket's job: a tile
sent again (after a rejection) never collides with its earlier files in the success or error
folders. The files are dropped atomically (:func:`drivers.hotfolder.drop.drop_job`: data first,
ticket last), the journal records the tile ``sent``, and the driver waits for the RIP's verdict
(:func:`drivers.hotfolder.watch.wait_for_outcome`, deadline ``hotfolder.completion_timeout_s``):
the hot folder's outcome is the tile's. A rejection is a HOLD (``rip-rejected``: read the RIP's
report, fix the queue or the file, resume); no verdict by the deadline is a HOLD
(``rip-no-answer``), and files the RIP never picked up are withdrawn from the hot folder (ticket
first), so a RIP that wakes up later cannot print a tile the resumed job sends again. ``sim://rip`` runs :class:`drivers.hotfolder.simulator.SimulatedRip` in a
thread on a hot folder under ``out`` (query key; a temporary folder without it), configured from
the same profiles (:func:`drivers.flatbed.rip_checks.make_validator`); the other query keys are
the simulator's (``fault``, ``after``, ``settle_s``, ``poll_s``, ``process_s``).

**ESC/P2** (:class:`Escp2TileDriver`, ``usb://``, ``serial:``, ``file://``, ``sim://escp2``):
the layer is halftoned to variable-size dots (:func:`drivers.flatbed.plan.escp2_planes`),
encoded (:func:`drivers.escp2.encoder.encode_job`) and written in chunks. The white channel's
colour byte is unverified on every known machine; until the profile says
``white_code_verified = true`` the driver refuses real devices unless ``allow_unverified=True``
(``multilayer print --allow-unverified-white``): a wrong byte prints white where some other ink
goes. ESC/P2 has no status in this subset: a tile is done when the printer took every byte.

Public objects: :class:`HotFolderTileDriver`, :class:`Escp2TileDriver`,
:func:`make_flatbed_driver`, :func:`new_job_id`, :func:`pass_label`.
"""

from __future__ import annotations

import secrets
import tempfile
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from drivers.jobs.tile_driver import (PreparedTile, TileOutcome, TileStatus,
                                      check_stack_fits_tile)
from drivers.transports.errors import PrinterFault, TransportTimeout

__all__ = ["HotFolderTileDriver", "Escp2TileDriver", "make_flatbed_driver", "new_job_id",
           "pass_label", "RIP_REJECTED"]

Progress = Callable[[int, int], None]
RIP_REJECTED = "rip-rejected"
_CHUNK = 1 << 16


def pass_label(printer: Any) -> str:
    """The one pass of a flatbed tile, as the journal names it (white and colour in one job)."""
    return {"under": "white+colour", "only": "white", "flood": "flood-white+colour",
            "none": "colour"}[printer.white_mode]


def new_job_id(index: int, sha256: str, now: datetime | None = None) -> str:
    """A fresh, file-name-safe job id for one send of tile ``index``."""
    now = now or datetime.now(timezone.utc)
    return f"ml-t{index:02d}-{sha256[:8]}-{now:%Y%m%dT%H%M%SZ}-{secrets.token_hex(2)}"


class _FlatbedBase:
    """What both flatbed drivers share: the plan, the operator's words, the estimates."""

    connection = ""

    def __init__(self, printer: Any, tile: Any, stack: Any, device_uri: str):
        if self.connection not in printer.connections:
            raise ValueError(f"printer {printer.id} is not reachable over {self.connection} "
                             f"(its profile lists {', '.join(printer.connections)})")
        check_stack_fits_tile(stack, tile, "the stack")
        if printer.tiles and tile.id not in printer.tiles:
            self.tile_warning = (f"tile {tile.id} is not among the tiles printer {printer.id} "
                                 f"is set up for ({', '.join(printer.tiles)})")
        else:
            self.tile_warning = ""
        self.printer, self.tile, self.stack = printer, tile, stack
        self.device = str(device_uri)
        self.n_tiles = int(stack.n_layers)

    def inks(self, index: int) -> list[str]:
        return [pass_label(self.printer)]

    def estimate_seconds(self, index: int) -> float:
        return float(self.printer.estimate_seconds(self.tile.id))

    def _plan(self, index: int):
        from .plan import plan_flatbed_layer

        if not 0 <= index < self.n_tiles:
            raise ValueError(f"no tile {index}: the stack has {self.n_tiles} layers")
        return plan_flatbed_layer(self.stack.images[index], self.stack.pixel_pitch_mm,
                                  self.printer, self.tile, index)

    def _face(self) -> str:
        return "BACK face up (the print is mirrored and read through the tile)" \
            if self.printer.mirror else "front face up"

    def operator_instructions(self, index: int, n: int) -> str:
        return (f"Tile {index} ({index + 1} of {n}, layer {index}): put a clean {self.tile.name} "
                f"on the bed, {self._face()}, against the corner stops (the stack's pixel row 0, "
                f"column 0 at the bed's origin corner).")

    def after_print_instructions(self, index: int, n: int) -> str:
        return (f"Tile {index} printed: let the ink cure, take the tile off and mark its edge "
                f"'layer {index}'; stack it {'behind' if index else 'at the front of'} the "
                f"others in order.")

    def setup_notes(self) -> list[str]:
        p = self.printer
        white = {"under": f"white under the colour (choke {p.white_choke_mm:g} mm)",
                 "only": "white only (no colour)", "flood": "white flooded over the whole tile",
                 "none": "no white"}[p.white_mode]
        notes = [f"ink goes straight onto each tile, {self._face()}; {white}",
                 f"tile 0 is the front of the stack (nearest the viewer), tile "
                 f"{self.n_tiles - 1} the back"]
        if p.mirror and p.white_mode != "none":
            notes.append("mirrored: the printer must lay the colour first and the white over it")
        if self.tile_warning:
            notes.append("warning: " + self.tile_warning)
        return notes


class HotFolderTileDriver(_FlatbedBase):
    """Tiles through a RIP hot folder (see the module docstring).

    Parameters
    ----------
    printer, tile, stack, device_uri
        A :class:`~profiles.FlatbedProfile` with a ``[hotfolder]`` table, the tile profile, the
        stack, and ``hotfolder://PATH`` or ``sim://rip[?query]``.
    deadline_s, poll_s : float, optional
        Override the profile's completion deadline and poll interval.
    """

    connection = "hotfolder"

    def __init__(self, printer: Any, tile: Any, stack: Any, device_uri: str, *,
                 deadline_s: float | None = None, poll_s: float | None = None,
                 timeout_s: float | None = None, **_ignored: Any):
        from drivers.hotfolder.watch import HotFolderLayout

        super().__init__(printer, tile, stack, device_uri)
        hf = printer.hotfolder
        self.ticket_kind = hf["ticket"]
        self.deadline_s = float(deadline_s if deadline_s is not None
                                else hf["completion_timeout_s"])
        self.poll_s = float(poll_s if poll_s is not None else hf["poll_s"])
        self.simulator = None
        dirs = {"success": hf["success_dir"], "error": hf["error_dir"],
                "reports": hf["report_dir"]}
        if self.device.startswith("hotfolder://"):
            self.layout = HotFolderLayout.from_uri_path(self.device, **dirs)
            self.needs_hands = True
        elif self.device.startswith("sim://rip"):
            self.layout = self._start_simulator(dirs)
            self.needs_hands = False
        else:
            raise ValueError(f"{self.device}: a hot-folder printer needs hotfolder://PATH or "
                             f"sim://rip")

    def _start_simulator(self, dirs: dict[str, str]):
        from drivers.hotfolder.simulator import SimulatedRip
        from drivers.hotfolder.watch import HotFolderLayout

        from .rip_checks import make_validator

        parts = urlsplit(self.device)
        query = {k: v[-1] for k, v in parse_qs(parts.query, keep_blank_values=True).items()}
        out = query.pop("out", "")
        if out:
            root = Path(out)
        else:
            self._tmp = tempfile.TemporaryDirectory(prefix="multilayer-rip-")
            root = Path(self._tmp.name)
        (root / "hotfolder").mkdir(parents=True, exist_ok=True)
        layout = HotFolderLayout.from_uri_path(root / "hotfolder", **dirs)
        query.setdefault("ticket", self.ticket_kind)
        query.setdefault("settle_s", "0.05")
        query.setdefault("poll_s", "0.02")
        query["out"] = str(root / "printed")
        self.poll_s = min(self.poll_s, 0.02)
        self.simulator = SimulatedRip.from_query(layout, query,
                                                 validator=make_validator(self.printer, self.tile))
        self.simulator.start()
        return layout

    def close(self) -> None:
        """Stop the simulated RIP (if any)."""
        if self.simulator is not None:
            self.simulator.stop()

    def prepare(self, index: int) -> PreparedTile:
        """Plan layer ``index`` and encode its TIFF."""
        from .plan import print_file

        plan = self._plan(index)
        data = print_file(plan, self.printer, self.tile)
        cov = float(plan.coverage.mean())
        spot = ("" if self.printer.white_mode == "none"
                else f" + '{self.printer.white_channel_name}'")
        text = (f"layer {index} on {self.tile.id}: one job ({pass_label(self.printer)}), "
                f"{plan.shape[1]} x {plan.shape[0]} px at {self.printer.dpi} dpi, "
                f"{self.printer.bits_per_sample}-bit {self.printer.colour_model.upper()}{spot}, "
                f"{len(data) / 1e6:.2f} MB, coverage {100 * cov:.1f}%")
        return PreparedTile(index, data, self.inks(index), text, self.estimate_seconds(index))

    def send(self, prepared: PreparedTile, progress: Progress | None = None,
             on_status: Callable[[TileStatus], None] | None = None) -> TileOutcome:
        """Drop the tile's files, then wait for the RIP's verdict (see the module docstring)."""
        from drivers.hotfolder.drop import drop_job
        from drivers.hotfolder.tickets import make_ticket
        from drivers.hotfolder.watch import wait_for_outcome

        started = time.monotonic()
        job_id = new_job_id(prepared.index, prepared.sha256)
        name = f"{job_id}.tif"
        url = (self.layout.input_dir.resolve() / name).as_uri()
        ticket = make_ticket(self.ticket_kind, job_id=job_id,
                             name=f"layer {prepared.index} ({self.tile.id})", file_name=name,
                             file_url=url, width_mm=self.tile.width_mm,
                             height_mm=self.tile.height_mm, copies=1,
                             user=self.printer.hotfolder["user"])
        drop_job(self.layout, [(name, prepared.data)], ticket, device=self.device)
        total = len(prepared.data) + (len(ticket[1]) if ticket else 0)
        if progress is not None:
            progress(total, total)

        def status(text: str) -> None:
            if on_status is not None:
                on_status(TileStatus(0, 1, False, text))

        names = [name] + ([ticket[0]] if ticket else [])
        try:
            outcome = wait_for_outcome(self.layout, job_id, [name], deadline_s=self.deadline_s,
                                       poll_s=self.poll_s, device=self.device, on_status=status)
        except TransportTimeout as exc:
            raise self._withdrawn(exc, names) from exc
        except PrinterFault as exc:
            fault = PrinterFault(self.device, f"the RIP rejected tile {prepared.index} (job "
                                 f"{job_id}): {exc.message}",
                                 advice=exc.advice or "read the RIP's report, fix the queue or "
                                 "the file")
            fault.condition = RIP_REJECTED
            raise fault from exc
        if on_status is not None:
            on_status(TileStatus(0, 1, True, outcome.text))
        return TileOutcome(self.device, outcome.state == "printed", total,
                           time.monotonic() - started)

    def _withdrawn(self, exc: TransportTimeout, names: list[str]) -> TransportTimeout:
        """Take the job's files back out of the input folder after a timeout (ticket first, so
        the RIP cannot start the job half-withdrawn): a held tile must not print later, unseen,
        beside the copy the resumed job sends. Returns the error to raise, saying what was done."""
        import os

        staging = self.layout.staging_dir
        gone, raced = [], []
        for name in reversed(names):                     # the ticket was dropped last
            src = self.layout.input_dir / name
            if not src.exists():
                continue
            try:
                staging.mkdir(exist_ok=True)
                dst = staging / f"{name}.withdrawn"
                os.rename(src, dst)
                dst.unlink()
                gone.append(name)
            except FileNotFoundError:
                raced.append(name)                       # the RIP took it just now
            except OSError as err:
                raced.append(f"{name} ({err.strerror or err})")
        if not gone and not raced:
            return exc
        text = exc.message
        if gone:
            text += (f"; multilayer withdrew {', '.join(reversed(gone))} from the hot folder, so "
                     f"the RIP will not print this copy later")
        advice = exc.advice
        if raced:
            text += f"; could not withdraw {', '.join(raced)}: the RIP may have it"
            advice = ("look at the RIP's queue to see whether it prints this tile before "
                      "resuming, so that it is neither printed twice nor lost")
        return TransportTimeout(exc.device, text, advice=advice)

    def printed_layer(self, prepared: PreparedTile, shape: tuple[int, int]):
        """The TIFF the RIP printed, back on the stack's grid."""
        from .rip_checks import printed_layer_from_tiff

        return printed_layer_from_tiff(prepared.data, self.printer, shape)

    def setup_notes(self) -> list[str]:
        p = self.printer
        notes = super().setup_notes()
        where = ("the simulated RIP's hot folder" if self.simulator is not None
                 else "hot folder")
        if p.white_mode == "none":
            notes.append(f"{where} {self.layout.input_dir}; the files carry no white channel")
        else:
            notes.append(f"{where} {self.layout.input_dir}; the RIP's queue must map the spot "
                         f"channel '{p.white_channel_name}' to white ink"
                         + (" (its value polarity is unverified: check the first tile)"
                            if not p.white_inverted else ""))
        ticket = {"durst": "Durst HotfolderJob XML", "printfactory": "PrintFactory Job XML",
                  "json": "JSON", "none": "no"}[self.ticket_kind]
        notes.append(f"{ticket} ticket; each tile waits for the RIP's verdict (up to "
                     f"{self.deadline_s / 60:.0f} min)")
        return notes


class Escp2TileDriver(_FlatbedBase):
    """Tiles over ESC/P2 (see the module docstring).

    Parameters
    ----------
    printer, tile, stack, device_uri
        A :class:`~profiles.FlatbedProfile` with an ``[escp2]`` table, the tile profile, the
        stack, and ``usb://``, ``serial:``, ``file://`` or ``sim://escp2[?query]``.
    timeout_s : float
        Deadline of every write.
    allow_unverified : bool
        Send to a real device although the white channel byte is unverified.
    """

    connection = "escp2"

    def __init__(self, printer: Any, tile: Any, stack: Any, device_uri: str, *,
                 timeout_s: float = 10.0, allow_unverified: bool = False, **_ignored: Any):
        super().__init__(printer, tile, stack, device_uri)
        e = printer.escp2
        self.white_code, self.bits = int(e["white_channel_code"]), int(e["dot_bits"])
        self.band_lines, self.colour_inks = int(e["band_lines"]), tuple(e["inks"])
        self.timeout_s = float(timeout_s)
        self.simulated = self.device.startswith("sim://")
        real = not (self.simulated or self.device.startswith("file://"))
        uses_white = printer.white_mode != "none"     # no white plane is sent otherwise
        if real and uses_white and not e["white_code_verified"] and not allow_unverified:
            raise ValueError(
                f"printer {printer.id}: the ESC/P2 white channel byte "
                f"0x{self.white_code:02X} is unverified ('escp2.white_code_verified = false' in "
                f"{printer.path}); a wrong byte prints white where another ink belongs. Capture "
                f"the vendor RIP's output to a file and decode it to confirm the byte, or print "
                f"to file:// or sim://escp2, or pass --allow-unverified-white to send anyway")
        self.needs_hands = real
        self.simulator = None
        self._options: dict[str, Any] = {}
        if self.simulated:
            from drivers.transports import open_transport

            uri = self._sim_uri()
            transport = open_transport(uri, timeout_s=self.timeout_s)
            self.simulator = transport.simulator
            transport.close()
            self._options["simulator"] = self.simulator

    def _sim_uri(self) -> str:
        if "white_code" in self.device:
            return self.device
        return self.device + ("&" if "?" in self.device else "?") + f"white_code={self.white_code}"

    def prepare(self, index: int) -> PreparedTile:
        """Plan, halftone and encode layer ``index``."""
        import numpy as np

        from drivers.escp2.encoder import Escp2Job, encode_job

        from .plan import escp2_planes

        plan = self._plan(index)
        planes = escp2_planes(plan, self.colour_inks, self.bits)
        rows, cols = plan.shape
        if not planes:
            planes = {self.colour_inks[0]: np.zeros((rows, cols), np.uint8)}
        job = Escp2Job(dpi_x=plan.dpi, dpi_y=plan.dpi, planes=planes, bits=self.bits,
                       white_code=self.white_code if "white" in planes else None,
                       band_lines=self.band_lines, white_first=not plan.mirror,
                       page_width_dots=cols, page_length_dots=rows)
        data = encode_job(job)
        dots = ", ".join(f"{ink} {100 * float((p > 0).mean()):.1f}%" for ink, p in planes.items())
        text = (f"layer {index} on {self.tile.id}: ESC/P2 {cols} x {rows} dots at {plan.dpi} dpi, "
                f"{self.bits}-bit dots, {len(data) / 1e6:.2f} MB, dots {dots}")
        return PreparedTile(index, data, self.inks(index), text, self.estimate_seconds(index))

    def send(self, prepared: PreparedTile, progress: Progress | None = None,
             on_status: Callable[[TileStatus], None] | None = None) -> TileOutcome:
        """Write the job in chunks, each within the deadline; done when every byte is taken."""
        from drivers.transports import open_transport

        started = time.monotonic()
        uri = self._sim_uri() if self.simulated else self.device
        before = len(getattr(self.simulator, "rejected", ()))
        data, total = prepared.data, len(prepared.data)
        with open_transport(uri, timeout_s=self.timeout_s, **self._options) as t:
            for start in range(0, total, _CHUNK):
                t.write(data[start:start + _CHUNK], self.timeout_s)
                if progress is not None:
                    progress(min(start + _CHUNK, total), total)
        if self.simulator is not None and len(self.simulator.rejected) > before:
            err = self.simulator.rejected[-1]
            fault = PrinterFault(self.device, f"the simulated printer rejected tile "
                                 f"{prepared.index}: {getattr(err, 'error', err)}",
                                 advice="the job bytes are bad: report it with the job folder")
            fault.condition = "job-rejected"
            raise fault
        if on_status is not None:
            on_status(TileStatus(0, 1, True, f"{total} bytes taken by {self.device}"))
        return TileOutcome(self.device, not self.device.startswith("file://"), total,
                           time.monotonic() - started)

    def decoded(self, prepared: PreparedTile):
        """What the printer decoded: the simulator's record of these bytes, or a fresh decode."""
        for record in getattr(self.simulator, "printed", ()):
            if getattr(record, "data", None) == prepared.data and record.decoded is not None:
                return record.decoded
        from drivers.escp2.decoder import decode_job

        return decode_job(prepared.data, white_code=self.white_code)

    def printed_layer(self, prepared: PreparedTile, shape: tuple[int, int]):
        """The decoded dots, rendered, back on the stack's grid (un-mirrored)."""
        from drivers.escp2.render import render_printed
        from drivers.jobs.dryrun import resample_printed

        rgba = render_printed(self.decoded(prepared))
        rows, cols = (int(round(self.tile.height_mm / 25.4 * self.printer.dpi)),
                      int(round(self.tile.width_mm / 25.4 * self.printer.dpi)))
        rgba = rgba[:rows, :cols]
        if self.printer.mirror:
            rgba = rgba[:, ::-1]
        return resample_printed(rgba[..., :3], rgba[..., 3], shape)

    def setup_notes(self) -> list[str]:
        notes = super().setup_notes()
        e = self.printer.escp2
        white = self.printer.white_mode != "none"
        if white and not e["white_code_verified"]:
            notes.append(f"warning: the ESC/P2 white channel byte 0x{self.white_code:02X} is "
                         f"UNVERIFIED (profile {self.printer.id})")
        notes.append(f"ESC/P2 to {self.device}: {self.bits}-bit dots, inks "
                     f"{', '.join(self.colour_inks)}" + (" + white" if white else ""))
        return notes


def make_flatbed_driver(printer: Any, tile: Any, stack: Any, device_uri: str, **options):
    """The flatbed TileDriver a URI asks for: hot folder (``hotfolder://``, ``sim://rip``) or
    ESC/P2 (``usb://``, ``serial:``, ``file://``, ``sim://escp2``)."""
    uri = str(device_uri)
    if uri.startswith(("hotfolder://", "sim://rip")):
        return HotFolderTileDriver(printer, tile, stack, uri, **options)
    if uri.startswith(("usb://", "serial:", "serial+", "file://", "sim://escp2")):
        return Escp2TileDriver(printer, tile, stack, uri, **options)
    raise ValueError(f"{uri}: printer {printer.id} is reached through hotfolder://PATH, "
                     f"sim://rip" + (", or over ESC/P2 with usb://VID:PID, serial:..., file://PATH "
                                     "or sim://escp2" if "escp2" in printer.connections else ""))
