"""The printer as the print runner sees it: prepare tile k, send it, tell the operator what to do.

:class:`TileDriver` is the small, driver-agnostic interface of :mod:`drivers.jobs.runner`
(the flatbed hot-folder and ESC/P2 drivers of :mod:`drivers.flatbed.tile_driver` are behind it
too). :class:`AlpsTileDriver` implements it for
the ALPS thermal transfer printers: each tile is one layer of the stack planned as one film sheet
(:func:`drivers.alps.plan.plan_layer`) and sent with :func:`drivers.alps.send.send_job`. For a
``sim://`` URI one :class:`~drivers.alps.simulator.SimulatedAlps` is kept across tiles, so a dry
run can read back what it printed (:meth:`AlpsTileDriver.decoded`); a simulated or file device
needs no hands (:attr:`TileDriver.needs_hands` is False).

Status while printing reaches the runner as :class:`TileStatus`: the index of the pass on the
head, found from the head cassette of the MD-5500 status (a run of passes of the same ink, e.g.
two white passes, shows as the first of them until the head changes ink).

**Devices that keep records** (a RIP's hot folder) may also offer ``begin_send(prepared) ->
dict`` (the device's name for the coming send, e.g. a job id and file names, which the runner
journals *before* sending) and ``settle_send(device_job) -> SendVerdict`` (what the device's own
records say became of that send), so that a tile left ``sent`` or ``held`` is settled from the
device rather than by the operator's guess. The ALPS printer keeps no such records.

Public objects: :class:`TileDriver`, :class:`PreparedTile`, :class:`TileStatus`,
:class:`TileOutcome`, :class:`SendVerdict`, :class:`AlpsTileDriver`, :func:`check_stack_fits_tile`,
:func:`pass_for_head`, :func:`printer_for_stack`; choosing the driver for a printer is
:mod:`drivers.jobs.registry`.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

__all__ = ["TileDriver", "PreparedTile", "TileStatus", "TileOutcome", "SendVerdict",
           "AlpsTileDriver",
           "check_stack_fits_tile", "pass_for_head",
           "printer_for_stack"]

Progress = Callable[[int, int], None]


def check_stack_fits_tile(stack: Any, tile: Any, source: str) -> None:
    """ValueError unless the stack's layers are as wide as ``tile`` (within a pixel or 1 %)."""
    width = stack.width_px * stack.pixel_pitch_mm
    if abs(width - tile.width_mm) > max(stack.pixel_pitch_mm, 0.01 * tile.width_mm):
        raise ValueError(f"{source}: the stack is {width:.1f} mm wide but tile {tile.id} is "
                         f"{tile.width_mm:.1f} mm: compute it for this tile")


@dataclass
class PreparedTile:
    """One tile ready to send.

    Attributes
    ----------
    index : int
        Tile (= layer) index, 0 = front.
    data : bytes
        The job bytes; ``sha256`` is their hex digest.
    inks : list of str
        The passes in print order (the journal's pass list).
    description : str
        One line for the operator (passes, size, coverage).
    estimated_s : float
        The printer profile's estimate for this tile, seconds.
    tile_box_dots : tuple or None
        Where the tile lies on the sheet (ALPS plans), for the dry-run pictures.
    """

    index: int
    data: bytes
    inks: list[str]
    description: str
    estimated_s: float
    tile_box_dots: tuple[int, int, int, int] | None = None
    sha256: str = field(init=False)

    def __post_init__(self) -> None:
        self.sha256 = hashlib.sha256(self.data).hexdigest()


@dataclass(frozen=True)
class TileStatus:
    """What the printer reports while a tile prints.

    ``pass_index``: the pass on the head (None: not printing yet); ``done``: the sheet is
    finished; ``text``: the printer's own words.
    """

    pass_index: int | None
    n_passes: int
    done: bool
    text: str


@dataclass
class TileOutcome:
    """What :meth:`TileDriver.send` achieved: ``printed`` False means only written (file://)."""

    device: str
    printed: bool
    bytes_sent: int
    seconds: float


@dataclass(frozen=True)
class SendVerdict:
    """What a device's own records say about one earlier send of a tile.

    ``verdict``: ``"printed"``, ``"rejected"``, ``"withdrawn"`` (its files were taken back
    before the printer had them: nothing can print) or ``"unknown"``; ``text``: one line for
    the operator, naming the evidence.
    """

    verdict: str
    text: str


class TileDriver(Protocol):
    """What the runner needs from a printer driver.

    Attributes: ``device`` (URI, for messages), ``needs_hands`` (the operator loads each tile),
    ``n_tiles``. ``send`` calls ``progress(sent, total)`` after each acknowledged block (the
    runner journals the tile ``sent`` when ``sent == total``) and ``on_status(TileStatus)`` while
    the sheet prints; it raises the transport errors of :mod:`drivers.transports.errors`.
    """

    device: str
    needs_hands: bool
    n_tiles: int

    def inks(self, index: int) -> list[str]: ...

    def prepare(self, index: int) -> PreparedTile: ...

    def send(self, prepared: PreparedTile, progress: Progress | None = None,
             on_status: Callable[[TileStatus], None] | None = None) -> TileOutcome: ...

    def operator_instructions(self, index: int, n: int) -> str: ...

    def after_print_instructions(self, index: int, n: int) -> str: ...

    def setup_notes(self) -> list[str]: ...

    def estimate_seconds(self, index: int) -> float: ...

    def printed_layer(self, prepared: PreparedTile, shape: tuple[int, int]) -> Any:
        """What the printer made of this tile, as an (H, W, 4) float32 layer on the stack's
        grid (for the dry-run pictures; :func:`drivers.jobs.dryrun.resample_printed`)."""
        ...


_MEDIA_TEXT = {"ohp": "OHP film", "ohp-fine": "OHP film", "special-ohp": "OHP film"}
#: URI prefixes an ALPS printer is reached by (lower case).
ALPS_URI_PREFIXES = ("usb://", "serial:", "serial+", "file://", "sim://alps")


def check_alps_uri(printer: Any, uri: str) -> None:
    """ValueError unless ``uri`` is a device an ALPS thermal printer can be reached by, and a
    well-formed one (:func:`drivers.transports.check_device`: nothing is opened)."""
    if str(uri).lower().startswith(ALPS_URI_PREFIXES):
        from drivers.transports import check_device

        check_device(str(uri))
        return
    why = ("hotfolder:// is a RIP's hot folder, for flatbed printers"
           if str(uri).lower().startswith("hotfolder:") else
           "sim://rip and sim://escp2 simulate flatbed printers"
           if str(uri).lower().startswith("sim://") else "")
    raise ValueError(f"{uri}: printer {printer.id} (ALPS thermal transfer) is reached over "
                     f"usb://VID:PID, serial:<pyserial url>, file://PATH or sim://alps-md5500"
                     + (f"; {why}" if why else ""))


def pass_for_head(inks: Sequence[str], head: str | None, current: int | None) -> int | None:
    """The pass a head cassette means: the first pass from ``current`` on printing ``head``."""
    start = 0 if current is None else current
    for k in range(start, len(inks)):
        if inks[k] == head:
            return k
    return current


class AlpsTileDriver:
    """ALPS MD-5500 / MD-5000 tiles: one film sheet per layer of ``stack``.

    Parameters
    ----------
    printer, tile : profiles
        A :class:`~profiles.PrinterProfile` and :class:`~profiles.TileProfile`.
    stack : fab.stack.Stack
        The stack (:func:`fab.exchange.stack_folder.read_stack`); tile k prints layer k.
    device_uri : str
        ``usb://``, ``serial:``, ``file://`` or ``sim://`` (see :mod:`drivers.transports`).
    timeout_s : float
        Deadline of every transfer.
    poll_s : float, optional
        Status poll interval while printing (default 0.5 s; 0.005 s on a simulator).
    print_timeout_s : float, optional
        Deadline for one sheet to print (default :func:`drivers.alps.send.print_deadline_s`).
    transport_options
        Passed on to :func:`~drivers.alps.send.send_job` (``simulator=`` to share a simulator).
    """

    def __init__(self, printer: Any, tile: Any, stack: Any, device_uri: str, *,
                 timeout_s: float = 10.0, poll_s: float | None = None,
                 print_timeout_s: float | None = None, **transport_options):
        check_stack_fits_tile(stack, tile, "the stack")
        check_alps_uri(printer, device_uri)
        self.printer, self.tile, self.stack = printer, tile, stack
        self.device = str(device_uri)
        self.n_tiles = int(stack.n_layers)
        self.timeout_s, self.print_timeout_s = float(timeout_s), print_timeout_s
        self.transport_options = dict(transport_options)
        self.simulated = self.device.startswith("sim://")
        self.simulator = self.transport_options.get("simulator")
        if self.simulated and self.simulator is None:
            from drivers.transports import open_transport

            transport = open_transport(self.device, timeout_s=self.timeout_s)  # parses the query
            self.simulator = transport.simulator
            transport.close()
            self.transport_options["simulator"] = self.simulator
        self.poll_s = float(poll_s if poll_s is not None else (0.005 if self.simulated else 0.5))
        self.needs_hands = not (self.simulated or self.device.startswith("file://"))
        from drivers.alps.plan import pass_inks
        from drivers.raster.inks_file import measured_inks

        self._inks = pass_inks(printer)
        self.ink_model = measured_inks(printer)   # None: the nominal ribbons

    # ------------------------------------------------------------------ planning
    def inks(self, index: int) -> list[str]:
        """The passes of tile ``index`` in print order (the same for every tile)."""
        return list(self._inks)

    def estimate_seconds(self, index: int) -> float:
        return float(self.printer.estimate_seconds(self.tile.id))

    def prepare(self, index: int) -> PreparedTile:
        """Plan and encode layer ``index`` (ValueError for a layer or profile it cannot print)."""
        from drivers.alps.plan import plan_layer

        if not 0 <= index < self.n_tiles:
            raise ValueError(f"no tile {index}: the stack has {self.n_tiles} layers")
        plan = plan_layer(self.stack.images[index], self.stack.pixel_pitch_mm, self.printer,
                          self.tile, index, ink_model=self.ink_model)
        data = plan.encode()
        inks = [p.ink for p in plan.job.passes]
        coverage = ", ".join(f"{ink} {100 * c:.1f}%" for ink, c in plan.coverage.items())
        text = (f"layer {index} on {self.tile.id}: {len(inks)} passes ({' -> '.join(inks)}), "
                f"{len(data) / 1e6:.2f} MB, coverage {coverage}")
        return PreparedTile(index, data, inks, text, self.estimate_seconds(index),
                            tuple(int(v) for v in plan.tile_box_dots))

    # ------------------------------------------------------------------ printing
    def send(self, prepared: PreparedTile, progress: Progress | None = None,
             on_status: Callable[[TileStatus], None] | None = None) -> TileOutcome:
        """Send the sheet and wait until the printer reports it done (see :func:`send_job`)."""
        from drivers.alps.opcodes import StatusState
        from drivers.alps.send import print_deadline_s, send_job

        inks, current = prepared.inks, [None]

        def status(st) -> None:
            done = st.state == StatusState.DONE
            if st.state == StatusState.PRINTING:
                current[0] = pass_for_head(inks, st.head, current[0])
            if on_status is not None:
                on_status(TileStatus(current[0], len(inks), done, st.describe()))

        deadline = (self.print_timeout_s if self.print_timeout_s is not None
                    else print_deadline_s(self.printer, self.tile.id))
        started = time.monotonic()
        out = send_job(self.device, prepared.data, self.printer, inks=inks, tile_id=self.tile.id,
                       timeout_s=self.timeout_s, print_timeout_s=deadline, poll_s=self.poll_s,
                       progress=progress, on_status=status, **self.transport_options)
        return TileOutcome(out.device, out.printed, out.bytes_sent, time.monotonic() - started)

    def decoded(self, prepared: PreparedTile):
        """What the printer decoded for this tile: the simulator's record of these bytes, or
        (a tile printed by an earlier process of a resumed job) the bytes decoded afresh."""
        for record in getattr(self.simulator, "printed", ()):
            if record.decoded is not None and record.data == prepared.data:
                return record.decoded
        from drivers.alps.decoder import decode_job

        return decode_job(prepared.data)

    def printed_layer(self, prepared: PreparedTile, shape: tuple[int, int]):
        """The decoded sheet's tile box on the stack's grid (:func:`printed_layer_rgba`)."""
        from drivers.jobs.dryrun import printed_layer_rgba

        return printed_layer_rgba(self.decoded(prepared), prepared.tile_box_dots, shape,
                                  ink_model=self.ink_model)

    # ------------------------------------------------------------------ the operator
    def _film(self) -> str:
        media = _MEDIA_TEXT.get(self.printer.media, f"{self.printer.media} media")
        size = self.printer.paper.upper() + (", 0.005 in" if media == "OHP film" else "")
        return f"one sheet of {media} ({size})"

    def _lay(self, index: int) -> str:
        if self.printer.mirror:
            return (f"lay the film on tile {index} ink side DOWN (it is seen through the film), "
                    f"the marked corner (the L mark) at the top right")
        return (f"lay the film on tile {index} ink side up, marked corner (the L mark) at the "
                f"top left")

    def operator_instructions(self, index: int, n: int) -> str:
        """What to do for tile ``index`` of ``n``: load the film, and where it goes afterwards."""
        return (f"Tile {index} ({index + 1} of {n}, layer {index}): load {self._film()} into the "
                f"printer, rough side up, and close the cover. After printing: "
                f"{self._lay(index)}.")

    def after_print_instructions(self, index: int, n: int) -> str:
        return (f"Tile {index} printed: {self._lay(index)} (the film's margin reads "
                f"'layer {index}  {self.tile.id}').")

    def setup_notes(self) -> list[str]:
        """Which face is up and which corner is marked, for the summary before printing."""
        face = ("ink side DOWN: the films are printed mirrored and seen through the film"
                if self.printer.mirror else
                "ink side up, towards the viewer (front-viewed film, not mirrored)")
        corner = "top right" if self.printer.mirror else "top left"
        order = f"tile 0 is the front of the stack (nearest the viewer), tile {self.n_tiles - 1} the back"
        if self.printer.white_passes:
            order += ("; the colour is printed first, the white over it" if self.printer.mirror
                      else "; the white underbase is printed first, the colour over it")
        from drivers.raster.inks_file import describe_inks

        return [f"each film lies on its tile {face}",
                f"marked corner: the L mark at the film's {corner} (the stack's pixel row 0, "
                f"column 0); registration crosses at the four corners", order, describe_inks(self.printer)]


def printer_for_stack(printer: Any, stack: Any) -> Any:
    """The printer profile as a stack of this kind needs it.

    Volume stacks (``kind = "volume"``) are colour filters lit from behind: they need
    semi-transparent continuous-tone ink and no white, which would block the light. A flatbed
    prints them with its white channel off; a thermal-transfer printer (binary dots on a white
    underbase) cannot, and is refused with a ValueError saying so.
    """
    if getattr(stack, "kind", "surface") != "volume":
        return printer
    key = getattr(printer, "driver", "alps-rgl")
    if key != "flatbed":
        raise ValueError(
            f"printer {printer.id}: a volume stack is printed with semi-transparent ink and lit "
            f"from behind, which needs a flatbed UV / Direct Jet printer (driver 'flatbed', e.g. "
            f"dcs-directjet-1309); {key} prints binary dots on a white underbase")
    if getattr(printer, "white_mode", "none") == "none":
        return printer
    return replace(printer, white_mode="none")
