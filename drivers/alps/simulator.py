"""A simulated ALPS MD-5500 (packet link) or MD-5000 (raw RGL): the device side, fed host bytes.

Each host write is one transfer (one USB bulk OUT transfer). In the packet model it must hold
whole packets: hello ``05 FF`` -> ACK; status ``05 01`` -> 38-byte status; data ``02 01`` +
len16(payload - 1) + payload -> ACK, or NAK when the length field exceeds :data:`MAX_CHUNK` or
disagrees with the transfer; anything else -> ``04`` (unsupported) and the rest of the transfer
is dropped. The raw model (``alps-md5000``) never answers data, only a ``05 01`` between jobs.

Job bytes are collected; when they end with the RGL trailer (leave RGL + reset) the job is
decoded with :func:`drivers.alps.decoder.decode_job`. A job that does not decode is kept in
:attr:`SimulatedAlps.rejected` and status shows ``SIM_REJECTED``; a decoded job is appended to
:attr:`SimulatedAlps.printed` and, only when asked (``out`` given, or ``render=1``), pictured
(:func:`drivers.alps.film.render_reflected`, :func:`~drivers.alps.film.render_film`) with
square pixels at a preview resolution, :data:`PREVIEW_DPI` (150) unless ``render_dpi`` says
otherwise (``render_dpi=full``: the finest square grid, 600 dpi for 600 and 1200 x 600 jobs:
two 370 MB float images per A4 sheet), and written as PNGs to ``out``. Status then runs IDLE -> PRINTING
(``polls_per_pass`` polls per pass, the head record following the pass) -> DONE (once) -> IDLE.
``SIM_*`` states are simulator-only codes (:class:`~drivers.alps.opcodes.StatusState`).
With ``inks=FILE`` (:mod:`drivers.alps.film_physics`) the printer has ribbons of its own, unlike
the driver's nominal ones, and the reflected picture shows how they put the dots on the film:
what the ink calibration (``multilayer calibrate inks``) measures.

Faults (``fault=`` one name or several; ``after=N`` = data chunks handled normally first):

================================  =============================================================
``nak``                           NAK chunk N+1 once (the resend is ACKed)
``nak_always``                    NAK every chunk after the first N
``no_answer_after_misfeed``       chunk N+1 and everything after get no answer until
                                  :meth:`~SimulatedAlps.power_cycle`
``ribbon_out``                    the ``ink`` cassette reads empty (FF); a job using it stops at
                                  that pass with ``SIM_RIBBON_OUT`` (head = that ink)
``cable_pulled``                  half of chunk N+1 arrives, then the device is gone: that write
                                  and every later read/write fail until power_cycle/reconnect
``slow_ack``                      every ACK (hello, chunks after the first N) comes ``delay_s``
                                  late
================================  =============================================================

**Ledger.** With ``out``, every job the printer starts printing appends one JSON line to
``out/printed.jsonl`` (:data:`LEDGER_NAME`): ``{"sha256", "utc", "index", "bytes", "inks",
"outcome"}`` (outcome ``printed``, or ``ribbon_out`` for a print that stops at an empty ribbon).
The line is flushed and fsynced *before* the ACK of the job's last chunk is queued: a real
printer prints once it has the data, so the ledger line is the "it printed" fact, and it
survives the host process being killed at any point after it (:func:`read_ledger`).

A host read while nothing is owed sets :attr:`~SimulatedAlps.wedged` (the real interface wedges
until replugged): the simulator then stays silent until :meth:`~SimulatedAlps.power_cycle`.
Non-blocking drains (:meth:`~SimulatedAlps.host_drain`) are tolerated, as the spec prescribes a
drain at open.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from drivers.sim_support import (append_jsonl, one_of, parse_faults, query_options, read_jsonl,
                                 seconds, switch, whole_number, write_png_atomic)

from .opcodes import CASSETTE_BARCODE, LINK, MAX_CHUNK, StatusState, command_bytes
from .status import encode_status

__all__ = ["SimulatedAlps", "PrintRecord", "RejectedJob", "FAULTS", "MODELS", "TRAILER",
           "DEFAULT_CASSETTES", "LEDGER_NAME", "PREVIEW_DPI", "read_ledger"]

FAULTS = ("nak", "nak_always", "no_answer_after_misfeed", "ribbon_out", "cable_pulled",
          "slow_ack")
#: Simulated model -> link ("packet": MD-5500 USB packet link; "raw": MD-5000 parallel).
MODELS = {"alps-md5500": "packet", "alps-md5000": "raw"}
#: The bytes every job ends with: leave RGL, reset.
TRAILER = command_bytes("leave_rgl") + command_bytes("reset")
DEFAULT_CASSETTES = ("white", "cyan", "magenta", "yellow", "black")
_ONE_SHOT = {"nak", "no_answer_after_misfeed", "cable_pulled"}
#: The append-only record of started prints in the ``out`` folder.
LEDGER_NAME = "printed.jsonl"
#: Resolution of the simulator's pictures unless ``render_dpi`` says otherwise: square pixels,
#: a divisor of every job's pitch (300, 600, 1200 x 600); an A4 sheet is 1200 x 1593 px.
PREVIEW_DPI = 150


def read_ledger(out: str | os.PathLike) -> list[dict]:
    """The lines of ``out/printed.jsonl`` (empty if there is none); a torn last line is ignored."""
    return read_jsonl(Path(out) / LEDGER_NAME)


#: Printed records that keep their decoded planes (the rest keep their bytes).
KEEP_DECODED = 2


@dataclass
class PrintRecord:
    """One complete job: its bytes, the decoded job, the pictures and the PNGs written.

    Appended to ``printed`` (pictured when asked) or ``failed`` when the simulated printing
    starts. ``reflected`` and ``film`` are (H, W, 3) uint8 sRGB, as written to the PNGs.
    ``decoded`` (the sheet's planes at the printer's dots, kept packed 8 dots a byte: about
    19 MB for a 5-pass A4 sheet) is kept for the :data:`KEEP_DECODED` most recent printed
    records only, then set to None: the ``data`` decode again
    (:func:`drivers.alps.decoder.decode_job`).
    """

    index: int
    data: bytes
    decoded: object
    inks: list[str | None]
    reflected: np.ndarray | None = None
    film: np.ndarray | None = None
    paths: dict[str, Path] = field(default_factory=dict)
    outcome: str = "printed"          # or "ribbon_out"
    render_error: str | None = None   # why the renders are missing (e.g. an ink with no model)


@dataclass
class RejectedJob:
    data: bytes
    message: str


def _folder(text: str) -> str:
    if not text.strip():
        raise ValueError("a folder for the pictures and the ledger")
    return text


def _cassettes(text: str) -> list[str | None]:
    """Comma-separated cassette names, slot by slot (``-``, ``none`` or nothing: an empty slot)."""
    slots = [c.strip() for c in text.split(",")]
    unknown = [c for c in slots if c not in ("", "-", "none") and c not in CASSETTE_BARCODE]
    if unknown:
        raise ValueError(f"unknown cassette(s) {unknown}: use {', '.join(CASSETTE_BARCODE)}")
    return [c if c not in ("", "-", "none") else None for c in slots]


def _render_dpi(text: str) -> int | None:
    """``full`` (None) or square pixels at a whole number of dpi dividing 600."""
    if text.strip().lower() == "full":
        return None
    try:
        dpi = int(text)
    except ValueError:
        dpi = 0
    if not (0 < dpi <= 600 and 600 % dpi == 0):
        raise ValueError("a resolution dividing 600 (e.g. 75, 150, 300, 600), or full")
    return dpi


def _ribbons(text: str):
    """A simulated-ribbons file (:mod:`drivers.alps.film_physics`): this printer's own inks."""
    from .film_physics import read_simulated_ribbons

    return read_simulated_ribbons(text)


def _picture_dpi(decoded, render_dpi: int | None) -> int:
    """``render_dpi``, or the job's finest square grid when None or when the page would be
    smaller than one picture pixel at ``render_dpi`` (a test sheet of a few dots)."""
    from .film import square_dpi

    finest = square_dpi(decoded)
    if render_dpi is None or render_dpi > finest or finest % render_dpi:
        return finest if render_dpi is None else render_dpi      # the renderer says why not
    if (decoded.page_length_dots * render_dpi // decoded.row_dpi == 0
            or decoded.page_width_dots * render_dpi // decoded.col_dpi == 0):
        return finest
    return render_dpi


class SimulatedAlps:
    """The printer side of the link. See the module docstring for behaviour and faults.

    Parameters
    ----------
    model : str
        A key of :data:`MODELS`.
    cassettes : iterable of str
        Installed cassettes, slot by slot (default white, C, M, Y, K).
    fault : str or iterable of str or None
        Names from :data:`FAULTS` (a comma-separated string is accepted).
    after : int
        Data chunks handled normally before a chunk fault strikes.
    delay_s : float
        ACK delay of ``slow_ack``.
    ink : str
        The exhausted ribbon of ``ribbon_out`` (default: the first cassette).
    out : path or None
        Folder for ``job-NNN-reflected.png`` / ``job-NNN-film.png`` (and the ledger).
    polls_per_pass : int
        Status polls reported PRINTING per pass.
    decode : bool
        Decode completed jobs (needs :mod:`drivers.alps.decoder`).
    render : bool or None
        Picture decoded jobs; None (the default): only when ``out`` is given.
    render_dpi : int or None
        Resolution of the pictures, square pixels (must divide the job's rows and dots per
        inch); None: the finest square grid of each job (600 dpi on an A4 sheet: two ~370 MB
        float images while rendering).
    inks : drivers.alps.film_physics.SimulatedRibbons or None
        This printer's own ribbons (query ``inks=FILE``): the reflected picture shows how they
        put the dots on the film (dot gain, out-of-band absorption, trapping, scattering); None:
        the driver's nominal ribbons. The light-table picture stays nominal.
    """

    def __init__(self, model: str = "alps-md5500", *, cassettes: Iterable[str] = DEFAULT_CASSETTES,
                 fault: str | Iterable[str] | None = None, after: int = 0, delay_s: float = 0.0,
                 ink: str | None = None, out: str | os.PathLike | None = None,
                 polls_per_pass: int = 1, decode: bool = True, render: bool | None = None,
                 render_dpi: int | None = PREVIEW_DPI, inks=None):
        if model not in MODELS:
            raise ValueError(f"unknown simulated model {model!r}: use one of {', '.join(MODELS)}")
        self.model, self.link = model, MODELS[model]
        self.cassettes: list[str | None] = list(cassettes)
        for c in self.cassettes:
            if c is not None and c not in CASSETTE_BARCODE:
                raise ValueError(f"unknown cassette {c!r}: use one of "
                                 f"{', '.join(CASSETTE_BARCODE)}")
        self.faults: set[str] = parse_faults(fault, FAULTS)
        self.after, self.delay_s = int(after), float(delay_s)
        if ink is not None and ink not in CASSETTE_BARCODE:
            raise ValueError(f"unknown ink {ink!r}: use one of {', '.join(CASSETTE_BARCODE)}")
        self.ribbon_out_ink = ink or (self.cassettes[0] if self.cassettes else None)
        self.out = Path(out) if out else None
        self.polls_per_pass = max(1, int(polls_per_pass))
        self.decode = decode
        self.render = self.out is not None if render is None else bool(render)
        self.render_dpi = render_dpi
        self.inks = inks        # SimulatedRibbons: this printer's own ribbons (None: the nominal)
        # results
        self.printed: list[PrintRecord] = []
        self.failed: list[PrintRecord] = []
        self.rejected: list[RejectedJob] = []
        self.received: list[bytes] = []         # every complete job (printed, failed, rejected)
        self.transfers: list[bytes] = []        # every host write, as received
        self.chunk_sizes: list[int] = []        # payload sizes of accepted data packets
        self.stray_reads = 0
        self.power_cycles = 0
        self._armed = set(self.faults)          # faults still to strike
        self._reset()

    @classmethod
    def from_query(cls, model: str, query: Mapping[str, str]) -> "SimulatedAlps":
        """Build from ``sim://`` / ``alpssim://`` query keys (strings).

        Every value is checked: a bad one raises ValueError naming the parameter (``after='x':
        a whole number >= 0``), an unknown key lists the keys there are.
        """
        kw = query_options(query, {
            "fault": lambda text: sorted(parse_faults(text, FAULTS)),
            "after": whole_number(0),
            "delay_s": seconds,
            "ink": one_of(CASSETTE_BARCODE, "ink"),
            "out": _folder,
            "cassettes": _cassettes,
            "polls_per_pass": whole_number(1),
            "decode": switch,
            "render": switch,
            "render_dpi": _render_dpi,
            "inks": _ribbons,
        })
        return cls(model or "alps-md5500", **kw)

    # ------------------------------------------------------------------ operator actions
    def power_cycle(self) -> None:
        """Switch off and on: forget partial input and replies, un-wedge, disarm one-shot faults."""
        self.power_cycles += 1
        self._armed -= _ONE_SHOT
        self._reset()

    def _reset(self) -> None:
        self.wedged = self.silent = False
        self.connected = True
        self._out: deque[list] = deque()        # [ready_at, bytearray]
        self._swallowed = 0                     # requests owed but never to be answered
        self._job = bytearray()
        self._queue: deque[PrintRecord] = deque()
        self._current: PrintRecord | None = None
        self._phase, self._polls, self._fail_at = "idle", 0, None
        self._chunks = 0
        self.head: str | None = None

    def reconnect(self) -> None:
        """Plug the cable back in (same as a power cycle here: the device re-enumerates)."""
        self.power_cycle()

    def load_cassette(self, ink: str, slot: int | None = None) -> None:
        """Put a fresh ``ink`` cassette in ``slot`` (default: the slot it was in, or a free one)."""
        if ink == self.ribbon_out_ink:
            self.faults.discard("ribbon_out")
            self._armed.discard("ribbon_out")
        if ink not in self.cassettes:
            if slot is None:
                slot = self.cassettes.index(None) if None in self.cassettes else len(self.cassettes)
            while len(self.cassettes) <= slot:
                self.cassettes.append(None)
            self.cassettes[slot] = ink
        if self._phase == "ribbon_out":
            self._phase = "idle"

    # ------------------------------------------------------------------ what status shows
    def available(self) -> list[str | None]:
        """Cassettes as status shows them (an exhausted ribbon reads as empty)."""
        out = "ribbon_out" in self._armed
        return [None if (out and c == self.ribbon_out_ink) else c for c in self.cassettes]

    def _status(self) -> bytes:
        state = StatusState.IDLE
        if self._phase == "printing":
            job = self._current
            k = self._polls // self.polls_per_pass
            self._polls += 1
            if self._fail_at is not None and k >= self._fail_at:
                self._phase, self.head = "ribbon_out", job.inks[self._fail_at]
                state = StatusState.SIM_RIBBON_OUT
            elif k < len(job.inks):
                state, self.head = StatusState.PRINTING, job.inks[k]
            else:
                state = StatusState.DONE
                self._start_next()
        elif self._phase == "ribbon_out":
            state = StatusState.SIM_RIBBON_OUT
        elif self._phase == "rejected":
            state = StatusState.SIM_REJECTED
        head = self.head if self.head in CASSETTE_BARCODE else None
        return encode_status(state, self.available(), head)

    def _start_next(self) -> None:
        self._current = self._queue.popleft() if self._queue else None
        self._polls = 0
        self._phase = "printing" if self._current is not None else "idle"
        if self._current is not None:
            have = set(c for c in self.available() if c)
            self._fail_at = next((i for i, ink in enumerate(self._current.inks)
                                  if ink is not None and ink not in have), None)
            if self._fail_at is not None:
                self._current.outcome = "ribbon_out"
            self._write_ledger(self._current)
            if self._fail_at is not None:
                self.failed.append(self._current)
            else:
                self._finish_record(self._current)

    def _write_ledger(self, record: PrintRecord) -> None:
        """Append the record's line to ``out/printed.jsonl``, flushed and fsynced."""
        if self.out is None:
            return
        append_jsonl(self.out / LEDGER_NAME, {
            "sha256": hashlib.sha256(record.data).hexdigest(),
            "utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ"),
            "index": record.index, "bytes": len(record.data), "inks": record.inks,
            "outcome": record.outcome})

    # ------------------------------------------------------------------ host side
    def _reply(self, data: bytes, delay_s: float = 0.0) -> None:
        if self.wedged or self.silent:
            self._swallowed += 1
            return
        self._out.append([time.monotonic() + delay_s, bytearray(data)])

    def owes_reply(self) -> bool:
        """A reply is queued, delayed, or owed but swallowed (misfeed/wedge)."""
        return bool(self._out) or self._swallowed > 0

    def ready_bytes(self) -> int:
        now = time.monotonic()
        return sum(len(b) for t, b in self._out if t <= now)

    def _take(self, max_n: int) -> bytes:
        now = time.monotonic()
        got = bytearray()
        while self._out and self._out[0][0] <= now and len(got) < max_n:
            buf = self._out[0][1]
            n = min(max_n - len(got), len(buf))
            got += buf[:n]
            del buf[:n]
            if not buf:
                self._out.popleft()
        return bytes(got)

    def host_read(self, max_n: int, timeout_s: float) -> bytes:
        """Up to ``max_n`` reply bytes within ``timeout_s`` (b"" on timeout).

        Raises ConnectionError once the cable is pulled. A read while nothing is owed wedges.
        """
        deadline = time.monotonic() + max(0.0, float(timeout_s))
        if not self.connected:
            raise ConnectionError("device disconnected")
        if not self.owes_reply():
            self.stray_reads += 1
            self.wedged = True
        while True:
            data = self._take(max_n)
            if data:
                return data
            now = time.monotonic()
            if now >= deadline:
                return b""
            wake = self._out[0][0] if self._out else deadline
            time.sleep(max(0.0, min(wake, deadline) - now))

    def host_drain(self) -> bytes:
        """Whatever reply bytes are ready, without waiting (never wedges)."""
        if not self.connected:
            raise ConnectionError("device disconnected")
        return self._take(1 << 30)

    def host_write(self, data: bytes) -> int:
        """One host transfer; returns the bytes accepted (ConnectionError if unplugged)."""
        if not self.connected:
            raise ConnectionError("device disconnected")
        data = bytes(data)
        self.transfers.append(data)
        if self.link == "raw":
            return self._receive_raw(data)
        if self.wedged or self.silent:
            self._swallowed += 1
            return len(data)
        pos = 0
        while pos < len(data):
            head = data[pos:pos + 2]
            if head == LINK["hello"]:
                if self._phase == "rejected":
                    self._phase = "idle"
                self._reply(bytes((LINK["ack"],)), self.delay_s if "slow_ack" in self._armed else 0)
                pos += 2
            elif head == LINK["status"]:
                self._reply(self._status())
                pos += 2
            elif head == LINK["data"]:
                if len(data) - pos < 4:
                    self._reply(bytes((LINK["nak"],)))     # truncated header
                    break
                n = int.from_bytes(data[pos + 2:pos + 4], "little") + 1
                if n > MAX_CHUNK or len(data) - pos - 4 < n:
                    self._reply(bytes((LINK["nak"],)))     # bad length field
                    break
                if "cable_pulled" in self._armed and self._chunks == self.after:
                    self.connected = False
                    return pos + 4 + n // 2
                self._data_packet(data[pos + 4:pos + 4 + n])
                pos += 4 + n
            else:
                self._reply(bytes((LINK["unsupported"],)))
                break
        return len(data)

    def _data_packet(self, payload: bytes) -> None:
        self._chunks += 1
        late = self._chunks > self.after
        if late and "no_answer_after_misfeed" in self._armed:
            self.silent = True
            self._swallowed += 1
            return
        if late and ("nak_always" in self._armed or "nak" in self._armed):
            self._armed.discard("nak")
            self._reply(bytes((LINK["nak"],)))
            return
        self.chunk_sizes.append(len(payload))
        delay = self.delay_s if late and "slow_ack" in self._armed else 0.0
        self._add_job_bytes(payload)          # may complete a job: its ledger line comes first
        self._reply(bytes((LINK["ack"],)), delay)

    def _receive_raw(self, data: bytes) -> int:
        if "cable_pulled" in self._armed and self._chunks == self.after:
            self.connected = False
            return len(data) // 2
        if data == LINK["status"] and not self._job:
            self._reply(self._status())
            return len(data)
        if self.silent or self.wedged:
            return len(data)
        self._chunks += 1
        if self._chunks > self.after and "no_answer_after_misfeed" in self._armed:
            self.silent = True
            return len(data)
        self.chunk_sizes.append(len(data))
        self._add_job_bytes(data)
        return len(data)

    # ------------------------------------------------------------------ jobs
    def _add_job_bytes(self, payload: bytes) -> None:
        start = max(0, len(self._job) - len(TRAILER) + 1)
        self._job += payload
        while True:
            at = self._job.find(TRAILER, start)
            if at < 0:
                return
            end = at + len(TRAILER)
            if self._complete(bytes(self._job[:end]), final=end == len(self._job)):
                del self._job[:end]
                start = 0
            else:
                start = at + 1

    def _complete(self, data: bytes, final: bool) -> bool:
        """Try ``data`` as a whole job; True if it was consumed (printed, queued or rejected)."""
        if not self.decode:
            record = PrintRecord(len(self.received), data, None, [None])   # one unknown pass
        else:
            try:
                from .decoder import decode_job
            except ImportError as exc:
                raise RuntimeError("the simulator decodes jobs with drivers.alps.decoder, which "
                                   "is not importable; construct it with decode=False") from exc
            try:
                decoded = decode_job(data)
            except ValueError as exc:
                if not final:
                    return False                      # the trailer bytes were raster data
                self.received.append(data)
                self.rejected.append(RejectedJob(data, str(exc)))
                self._phase = "rejected"
                return True
            record = PrintRecord(len(self.received), data, decoded, [p.ink for p in decoded.passes])
        self.received.append(data)
        self._queue.append(record)
        if self._phase in ("idle", "rejected"):
            self._start_next()
        return True

    def _finish_record(self, record: PrintRecord) -> None:
        if record.decoded is not None and self.render:
            from fab.colour import to_uint8

            from .film import render_film, render_reflected

            dpi = _picture_dpi(record.decoded, self.render_dpi)
            try:
                if self.inks is not None:
                    from .film_physics import render_reflected_physical

                    record.reflected = to_uint8(render_reflected_physical(record.decoded, self.inks, dpi))
                else:
                    record.reflected = to_uint8(render_reflected(record.decoded, dpi))
                record.film = to_uint8(render_film(record.decoded, dpi))
            except ValueError as exc:           # e.g. an ink without an optical model
                record.reflected = record.film = None
                record.render_error = str(exc)
            if self.out is not None and record.render_error is None:
                self.out.mkdir(parents=True, exist_ok=True)
                for kind, image in (("reflected", record.reflected), ("film", record.film)):
                    path = self.out / f"job-{record.index:03d}-{kind}.png"
                    write_png_atomic(path, image)
                    record.paths[kind] = path
        self.printed.append(record)
        for older in self.printed[:-KEEP_DECODED]:  # bounded memory over a long job
            older.decoded = None

    @property
    def pending_job_bytes(self) -> bytes:
        """Bytes received since the last complete job."""
        return bytes(self._job)
