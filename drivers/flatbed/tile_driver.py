"""Flatbed printers as the print runner sees them: one tile = one job, through a RIP hot folder or
straight over ESC/P2 (the :class:`drivers.jobs.tile_driver.TileDriver` interface).

**Hot folder** (:class:`HotFolderTileDriver`, ``hotfolder://PATH`` or ``sim://rip[?query]``): the
layer becomes a TIFF with the white spot channel (:func:`drivers.flatbed.plan.print_file`) and,
per the profile, a job ticket. Each send has a fresh job id, ``ml-t<tile>-<first 8 hex of the
TIFF's sha256>-<UTC time>-<4 random hex>``, which names the files and the ticket's job: a tile
sent again (after a rejection) never collides with its earlier files in the success or error
folders. The id, the hot folder and the file names (:meth:`HotFolderTileDriver.begin_send`) are
journalled with the tile's ``sending`` save, before the drop. The files are dropped atomically
(:func:`drivers.hotfolder.drop.drop_job`: data first, ticket last), the journal records the tile
``sent``, and the driver waits for the RIP's verdict (:func:`drivers.hotfolder.watch.
wait_for_outcome`, deadline ``hotfolder.completion_timeout_s``): the hot folder's outcome is the
tile's. A rejection is a HOLD (``rip-rejected``: read the RIP's report, fix the queue or the
file, resume); no verdict by the deadline is a HOLD (``rip-no-answer``), and files the RIP never
picked up are withdrawn from the hot folder (ticket first), so a RIP that wakes up later cannot
print a tile the resumed job sends again. Ctrl-C while dropping or waiting withdraws them the
same way. :meth:`HotFolderTileDriver.settle_send` reads the journalled job back from the
folders (:func:`drivers.hotfolder.settle.settle_job`), so that the runner settles a tile left
``sent`` or ``held`` by itself: printed (success folder or report), rejected (error folder),
withdrawn (nothing of it can print) or, when the folders cannot tell, the operator's call.

``sim://rip`` runs :class:`drivers.hotfolder.simulator.SimulatedRip` in a thread on a hot folder
under ``out`` (query key; a temporary folder without it), configured from the same profiles
(:func:`drivers.flatbed.rip_checks.make_validator`); the other query keys are the simulator's
(``fault``, ``after``, ``settle_s``, ``poll_s``, ``process_s``). The query is checked when the
driver is made; the RIP and its folders start with the first send. With ``keep_files=False`` (dry
runs) each tile's files are removed from the simulated RIP's success and error folders once its
verdict is in (the report keeps the verdict).

**ESC/P2** (:class:`Escp2TileDriver`, ``usb://``, ``serial:``, ``file://``, ``sim://escp2``):
the layer is planned, halftoned to variable-size dots (:func:`drivers.flatbed.plan.escp2_planes`)
and encoded (:mod:`drivers.escp2.encoder`) band by band of dot rows
(:func:`drivers.flatbed.plan.escp2_job_in_bands`: no ink's whole plane is ever in memory, and the
bytes are those of the whole tile's planes), and written in chunks. ``file://PATH`` writes
each tile to its own file, ``<stem>-t<NN><suffix>`` beside PATH (:meth:`Escp2TileDriver.
tile_path`), so no tile overwrites another. The white channel's
colour byte is unverified on every known machine; until the profile says
``white_code_verified = true`` the driver refuses real devices unless ``allow_unverified=True``
(``multilayer print --allow-unverified-white``): a wrong byte prints white where some other ink
goes. ESC/P2 has no status in this subset: a tile is done when the printer took every byte.

Public objects: :class:`HotFolderTileDriver`, :class:`Escp2TileDriver`,
:func:`make_flatbed_driver`, :func:`new_job_id`, :func:`pass_label`.
"""

from __future__ import annotations

import contextlib

import secrets
import tempfile
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from drivers.jobs.tile_driver import (PreparedTile, SendVerdict, TileOutcome, TileStatus,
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

    def _check_index(self, index: int) -> None:
        if not 0 <= index < self.n_tiles:
            raise ValueError(f"no tile {index}: the stack has {self.n_tiles} layers")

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
        stack, and ``hotfolder://PATH`` (an existing folder) or ``sim://rip[?query]``.
    deadline_s, poll_s : float, optional
        Override the profile's completion deadline and poll interval.
    keep_files : bool
        False (dry runs): on the simulated RIP, remove each tile's files from its success and
        error folders once the verdict is in and its report is written.

    Raises
    ------
    ValueError
        A bad URI, a hot folder that is missing or not a folder, or a bad simulator query.
    """

    connection = "hotfolder"

    def __init__(self, printer: Any, tile: Any, stack: Any, device_uri: str, *,
                 deadline_s: float | None = None, poll_s: float | None = None,
                 timeout_s: float | None = None, keep_files: bool = True, **_ignored: Any):
        from drivers.hotfolder.watch import HotFolderLayout

        super().__init__(printer, tile, stack, device_uri)
        hf = printer.hotfolder
        self.ticket_kind = hf["ticket"]
        self.deadline_s = float(deadline_s if deadline_s is not None
                                else hf["completion_timeout_s"])
        self.poll_s = float(poll_s if poll_s is not None else hf["poll_s"])
        self.keep_files = bool(keep_files)
        self.simulator = None
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._dirs = {"success": hf["success_dir"], "error": hf["error_dir"],
                      "reports": hf["report_dir"]}
        if self.device.startswith("hotfolder://"):
            self.layout = HotFolderLayout.from_uri_path(self.device, **self._dirs)
            folder = self.layout.input_dir
            if not folder.is_dir():
                what = "is a file, not a folder" if folder.exists() else "does not exist"
                raise ValueError(f"{self.device}: the hot folder {folder} {what}: mount the "
                                 f"RIP's share (or create the folder) and check the path")
            self.needs_hands = True
        elif self.device.startswith("sim://rip"):
            self.layout = self._sim_layout()
            self.needs_hands = False
        else:
            raise ValueError(f"{self.device}: a hot-folder printer needs hotfolder://PATH or "
                             f"sim://rip")

    # ------------------------------------------------------------------ the simulated RIP
    def _sim_layout(self):
        """Parse (and check) the ``sim://rip`` query; the RIP itself starts with the first send,
        in ``out`` or, without it, in a temporary folder made then. None until then without
        ``out``."""
        from drivers.hotfolder.simulator import SimulatedRip
        from drivers.hotfolder.watch import HotFolderLayout

        query = {k: v[-1] for k, v in parse_qs(urlsplit(self.device).query,
                                                keep_blank_values=True).items()}
        self._sim_out = query.pop("out", "")
        query.setdefault("ticket", self.ticket_kind)
        query.setdefault("settle_s", "0.05")
        query.setdefault("poll_s", "0.02")
        self._sim_query = query
        root = Path(self._sim_out) if self._sim_out else Path(tempfile.gettempdir())
        SimulatedRip.from_query(HotFolderLayout.from_uri_path(root / "hotfolder", **self._dirs),
                                {**query, "out": str(root / "printed")})   # checks the query
        self.poll_s = min(self.poll_s, 0.02)
        return (HotFolderLayout.from_uri_path(root / "hotfolder", **self._dirs)
                if self._sim_out else None)

    def _live_layout(self):
        """The layout sends go to; starts the simulated RIP on first use."""
        if self.simulator is not None or not self.device.startswith("sim://rip"):
            return self.layout
        from drivers.hotfolder.simulator import SimulatedRip
        from drivers.hotfolder.watch import HotFolderLayout

        from .rip_checks import make_validator

        if self._sim_out:
            root = Path(self._sim_out)
        else:
            self._tmp = tempfile.TemporaryDirectory(prefix="multilayer-rip-")
            root = Path(self._tmp.name)
        (root / "hotfolder").mkdir(parents=True, exist_ok=True)
        self.layout = HotFolderLayout.from_uri_path(root / "hotfolder", **self._dirs)
        self.simulator = SimulatedRip.from_query(
            self.layout, {**self._sim_query, "out": str(root / "printed")},
            validator=make_validator(self.printer, self.tile))
        self.simulator.start()
        return self.layout

    def close(self) -> None:
        """Stop the simulated RIP (if any)."""
        if self.simulator is not None:
            self.simulator.stop()

    # ------------------------------------------------------------------ one tile
    def prepare(self, index: int) -> PreparedTile:
        """Plan layer ``index`` and encode its TIFF."""
        from .plan import print_file_in_bands, tile_dots

        self._check_index(index)
        # planned and encoded in bands of dot rows: a large tile's sheet is never whole in memory
        data, cov = print_file_in_bands(self.stack.images[index], self.stack.pixel_pitch_mm, self.printer,
                                        self.tile, index)
        shape = tile_dots(self.tile, int(self.printer.dpi))
        spot = ("" if self.printer.white_mode == "none"
                else f" + '{self.printer.white_channel_name}'")
        text = (f"layer {index} on {self.tile.id}: one job ({pass_label(self.printer)}), "
                f"{shape[1]} x {shape[0]} px at {self.printer.dpi} dpi, "
                f"{self.printer.bits_per_sample}-bit {self.printer.colour_model.upper()}{spot}, "
                f"{len(data) / 1e6:.2f} MB, coverage {100 * cov:.1f}%")
        return PreparedTile(index, data, self.inks(index), text, self.estimate_seconds(index))

    def _ticket(self, prepared: PreparedTile, job_id: str, name: str, input_dir: Path):
        from drivers.hotfolder.tickets import make_ticket

        return make_ticket(self.ticket_kind, job_id=job_id,
                           name=f"layer {prepared.index} ({self.tile.id})", file_name=name,
                           file_url=(input_dir.resolve() / name).as_uri(),
                           width_mm=self.tile.width_mm, height_mm=self.tile.height_mm, copies=1,
                           user=self.printer.hotfolder["user"])

    def begin_send(self, prepared: PreparedTile) -> dict:
        """The name of the coming send, for the journal: ``{"job_id", "device", "hot_folder",
        "files" (drop order: the TIFF, then the ticket), "watch" (what the RIP moves)}``."""
        layout = self._live_layout()
        job_id = new_job_id(prepared.index, prepared.sha256)
        name = f"{job_id}.tif"
        ticket = self._ticket(prepared, job_id, name, layout.input_dir)
        return {"job_id": job_id, "device": self.device, "hot_folder": str(layout.input_dir),
                "files": [name] + ([ticket[0]] if ticket else []), "watch": [name]}

    def _layout_of(self, device_job: dict):
        from drivers.hotfolder.watch import HotFolderLayout

        return HotFolderLayout.from_uri_path(device_job["hot_folder"], **self._dirs)

    def send(self, prepared: PreparedTile, progress: Progress | None = None,
             on_status: Callable[[TileStatus], None] | None = None, *,
             device_job: dict | None = None) -> TileOutcome:
        """Drop the tile's files, then wait for the RIP's verdict (see the module docstring).

        ``device_job``: the send's name from :meth:`begin_send` (made here when not given).
        Ctrl-C while dropping or waiting withdraws what the RIP has not taken, then goes on.
        """
        from drivers.hotfolder.drop import drop_job
        from drivers.hotfolder.settle import withdraw
        from drivers.hotfolder.watch import wait_for_outcome

        started = time.monotonic()
        job = device_job or self.begin_send(prepared)
        layout, job_id, names = self._layout_of(job), job["job_id"], list(job["files"])
        ticket = self._ticket(prepared, job_id, names[0], layout.input_dir)
        total = len(prepared.data) + (len(ticket[1]) if ticket else 0)

        def status(text: str) -> None:
            if on_status is not None:
                on_status(TileStatus(0, 1, False, text))

        try:
            drop_job(layout, [(names[0], prepared.data)], ticket, device=self.device)
            if progress is not None:
                progress(total, total)
            outcome = wait_for_outcome(layout, job_id, job["watch"], deadline_s=self.deadline_s,
                                       poll_s=self.poll_s, device=self.device, on_status=status)
        except KeyboardInterrupt:
            withdraw(layout, names)                      # the runner settles the tile from here
            raise
        except TransportTimeout as exc:
            raise self._withdrawn(exc, layout, names) from exc
        except PrinterFault as exc:
            self._discard(layout, job)
            fault = PrinterFault(self.device, f"the RIP rejected tile {prepared.index} (job "
                                 f"{job_id}): {exc.message}",
                                 advice=exc.advice or "read the RIP's report, fix the queue or "
                                 "the file")
            fault.condition = RIP_REJECTED
            raise fault from exc
        self._discard(layout, job)
        if on_status is not None:
            on_status(TileStatus(0, 1, True, outcome.text))
        return TileOutcome(self.device, outcome.state == "printed", total,
                           time.monotonic() - started)

    def _discard(self, layout, job: dict) -> None:
        """Dry runs (``keep_files`` False, simulated RIP): drop the finished job's files. The
        simulated RIP writes its report before it moves the files out of its working folder, so
        a job it is finishing right now is first given up to 5 s to be recorded as finished."""
        if self.keep_files or not self.device.startswith("sim://rip"):
            return
        from drivers.hotfolder.settle import discard_finished

        if self.simulator is not None:
            end = time.monotonic() + 5.0
            while (job["job_id"] not in {j.job_id for j in list(self.simulator.finished)}
                   and time.monotonic() < end):
                time.sleep(0.005)
        discard_finished(layout, job["job_id"], job["files"])

    def settle_send(self, device_job: dict) -> SendVerdict:
        """What the hot folder shows of an earlier send (:func:`drivers.hotfolder.settle.
        settle_job`; files the RIP has not taken are withdrawn first)."""
        from drivers.hotfolder.settle import settle_job

        layout = self._layout_of(device_job)
        found = settle_job(layout, device_job["job_id"], device_job["files"],
                           device_job.get("watch"))
        if found.state in ("printed", "rejected"):
            self._discard(layout, device_job)
        return SendVerdict(found.state if found.final else "unknown", found.text)

    def forget_send(self, device_job: dict) -> None:
        """Remove the tombstones of a send the job's journal no longer refers to (it was sent
        again under a new job id, or the job is finished): they exist so that a later look can
        tell "withdrawn" from "taken by the RIP", and nothing looks at that send again."""
        from drivers.hotfolder.settle import tombstone_path

        layout = self._layout_of(device_job)
        for name in device_job.get("files", []):
            with contextlib.suppress(FileNotFoundError):
                tombstone_path(layout, str(name)).unlink()

    def _withdrawn(self, exc: TransportTimeout, layout, names: list[str]) -> TransportTimeout:
        """Take the job's files back out of the input folder after a timeout (ticket first, so
        the RIP cannot start the job half-withdrawn): a held tile must not print later, unseen,
        beside the copy the resumed job sends. Returns the error to raise, saying what was done
        and, when every file was taken back, that nothing of the tile is left to print."""
        from drivers.hotfolder.settle import withdraw

        gone, raced = withdraw(layout, names)
        if not gone and not raced:
            return exc
        text, advice = exc.message, exc.advice
        if gone:
            text += (f"; multilayer withdrew {', '.join(gone)} from the hot folder, so "
                     f"the RIP will not print this copy later")
        if raced:
            text += f"; could not withdraw {', '.join(raced)}: the RIP may have it"
            advice = ("look at the RIP's queue to see whether it prints this tile before "
                      "resuming, so that it is neither printed twice nor lost")
        elif len(gone) == len(names):                    # the RIP never took any of it
            advice = (f"check that the RIP is running and that this hot folder is active (not "
                      f"paused) and polls {layout.input_dir}; nothing of this tile is left in "
                      f"the hot folder, so nothing prints until the job is resumed, which "
                      f"sends it again")
        return TransportTimeout(exc.device, text, advice=advice)

    def printed_layer(self, prepared: PreparedTile, shape: tuple[int, int]):
        """The TIFF the RIP printed, back on the stack's grid."""
        from .rip_checks import printed_layer_from_tiff

        return printed_layer_from_tiff(prepared.data, self.printer, shape)

    def setup_notes(self) -> list[str]:
        from drivers.jobs.operator import format_duration

        p = self.printer
        notes = super().setup_notes()
        if self.layout is None:
            where = "the simulated RIP's hot folder (made when printing starts)"
        elif self.device.startswith("sim://rip"):
            where = f"the simulated RIP's hot folder {self.layout.input_dir}"
        else:
            where = f"hot folder {self.layout.input_dir}"
        if p.white_mode == "none":
            notes.append(f"{where}; the files carry no white channel")
        else:
            notes.append(f"{where}; the RIP's queue must map the spot "
                         f"channel '{p.white_channel_name}' to white ink"
                         + (" (its value polarity is unverified: check the first tile)"
                            if not p.white_inverted else ""))
        ticket = {"durst": "Durst HotfolderJob XML", "printfactory": "PrintFactory Job XML",
                  "json": "JSON", "none": "no"}[self.ticket_kind]
        notes.append(f"{ticket} ticket; each tile waits for the RIP's verdict (up to "
                     f"{format_duration(self.deadline_s)})")
        if not self.keep_files and self.device.startswith("sim://rip"):
            notes.append("dry run: each tile's TIFF is removed once the RIP's verdict is in (its "
                         "report stays; --keep-dry-run-files keeps them)")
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
        self.colour_inks = tuple(e["inks"])
        self.timeout_s = float(timeout_s)
        self.simulated = self.device.startswith("sim://")
        real = not (self.simulated or self.device.startswith("file://"))
        uses_white = printer.white_mode != "none"     # no white plane is sent otherwise
        if real and uses_white and not e["white_code_verified"] and not allow_unverified:
            from drivers.escp2.white import unverified_white_message

            raise ValueError(unverified_white_message(printer.id, self.white_code, printer.path))
        self.needs_hands = real
        self.simulator = None
        self._options: dict[str, Any] = {}
        if self.device.startswith("file://"):
            self._file = self._file_base()
        else:
            from drivers.transports import check_device

            self._file = None
            check_device(self._sim_uri() if self.simulated else self.device)   # opens nothing
        if self.simulated:
            from drivers.transports import open_transport

            uri = self._sim_uri()
            transport = open_transport(uri, timeout_s=self.timeout_s)
            self.simulator = transport.simulator
            transport.close()
            self._options["simulator"] = self.simulator

    def _file_base(self) -> Path:
        """``file://PATH``: PATH, checked (ValueError for a folder or a missing folder)."""
        text = self.device[len("file://"):]
        path = Path(text)
        if not text or text.endswith("/") or path.is_dir():
            raise ValueError(f"{self.device}: give a file name, not a folder: each tile is "
                             f"written to its own file, NAME-tNN.SUFFIX beside it")
        if not path.parent.is_dir():
            raise ValueError(f"{self.device}: the folder {path.parent} does not exist")
        return path

    def tile_path(self, index: int) -> Path:
        """``file://PATH``: tile ``index``'s own file, ``<stem>-t<NN><suffix>`` beside PATH (so
        no tile overwrites another's)."""
        if self._file is None:
            raise ValueError(f"{self.device}: not a file:// device")
        return self._file.with_name(f"{self._file.stem}-t{index:02d}{self._file.suffix}")

    def _uri_for(self, index: int) -> str:
        if self.simulated:
            return self._sim_uri()
        if self._file is not None:
            return f"file://{self.tile_path(index)}"
        return self.device

    def _sim_uri(self) -> str:
        if "white_code" in self.device:
            return self.device
        return self.device + ("&" if "?" in self.device else "?") + f"white_code={self.white_code}"

    def prepare(self, index: int) -> PreparedTile:
        """Plan, halftone and encode layer ``index``, band by band (no whole plane in memory:
        :func:`drivers.flatbed.plan.escp2_job_in_bands`); the text gives each ink's share of the
        tile's dots that print."""
        from .plan import escp2_job_in_bands, tile_dots

        self._check_index(index)
        data, dots = escp2_job_in_bands(self.stack.images[index], self.stack.pixel_pitch_mm,
                                        self.printer, self.tile, index)
        rows, cols = tile_dots(self.tile, int(self.printer.dpi))
        shares = ", ".join(f"{ink} {100 * (n / (rows * cols)):.1f}%" for ink, n in dots.items())
        text = (f"layer {index} on {self.tile.id}: ESC/P2 {cols} x {rows} dots at "
                f"{int(self.printer.dpi)} dpi, {self.bits}-bit dots, {len(data) / 1e6:.2f} MB, "
                f"dots {shares}")
        return PreparedTile(index, data, self.inks(index), text, self.estimate_seconds(index))

    def send(self, prepared: PreparedTile, progress: Progress | None = None,
             on_status: Callable[[TileStatus], None] | None = None) -> TileOutcome:
        """Write the job in chunks, each within the deadline; done when every byte is taken."""
        from drivers.transports import open_transport

        started = time.monotonic()
        uri = self._uri_for(prepared.index)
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
        shown = self.device if self.simulated else uri
        if on_status is not None:
            on_status(TileStatus(0, 1, True, f"{total} bytes taken by {shown}"))
        return TileOutcome(shown, self._file is None, total, time.monotonic() - started)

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
        if self._file is not None:
            last = self.n_tiles - 1
            notes.append(f"one file per tile: {self.tile_path(0).name}"
                         + (f" ... {self.tile_path(last).name}" if last else "")
                         + f" in {self._file.parent}")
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
