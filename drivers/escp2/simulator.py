"""A simulated Epson-engine ESC/P2 flatbed: the device side, fed host bytes.

The host interface is the one :class:`drivers.transports.sim.SimTransport` drives
(``host_write``, ``host_read``, ``host_drain``, ``connected``, ``power_cycle``). Printers of this
subset never answer: a read waits its whole timeout and returns ``b""`` (so a transport read
raises :class:`~drivers.transports.errors.TransportTimeout` at its deadline, without spinning),
a drain returns ``b""``.

**Job framing.** Host bytes are collected and walked token by token with
:func:`drivers.escp2.decoder.next_token` (``ESC i`` payloads consumed whole, so an end sequence
inside raster data is data). A job starts with the pre-init or ``ESC @`` and ends at the ``ESC @``
after its ``FF``, or, when it opened remote mode, at the exit of the remote block after that
``ESC @`` (spec "End: 0C, ESC @, remote LD, exit"). A remote block outside any job (cleaning,
nozzle check...) is executed: logged in :attr:`SimulatedEscp2.remote_log`, not a job. Bytes that
do not tokenize make a rejected job that runs to the next ``0C 1B 40`` (plus a complete remote
block right behind it, whatever it holds). Remote commands and ``ESC ( c`` setup commands the
decoder does not know are skipped by their length (real drivers send ``IR EX PP MI PH IK`` and
``ESC(m``) and named in the ledger line's ``skipped``.

A complete job is decoded (:func:`~drivers.escp2.decoder.decode_job` with the simulator's
``white_code``, unverified like every white code); one that does not decode goes to
:attr:`~SimulatedEscp2.rejected` with the error. A decoded job appends one JSON line to
``out/printed.jsonl`` (flushed and fsynced, the "it printed" fact, same format as the ALPS
ledger plus ``model``, ``dpi``, ``skipped`` and ``notes``: the decoder's
:attr:`~drivers.escp2.decoder.DecodedEscp2.skipped_names` and ``notes``), is rendered
(:func:`~drivers.escp2.render.render_printed`, cropped to the inked bounding box) and appended
to :attr:`~SimulatedEscp2.printed`; the render goes to ``out/job-NNN-printed.png`` (temp file,
fsync, rename).

Faults (``fault=`` one name or several, comma-separated):

================  ===========================================================================
``cable_pulled``  host write ``after + 1`` delivers half its bytes, then raises ConnectionError;
                  the device stays gone (``connected`` False) until :meth:`power_cycle`
``stall``         from host write ``after + 1`` on nothing is accepted (``host_write`` returns
                  0: the transport raises ShortWrite) until :meth:`power_cycle`
``reject``        job ``after + 1`` (counting complete jobs) is rejected as if undecodable
================  ===========================================================================

``after`` counts host writes for ``cable_pulled`` and ``stall``, complete jobs for ``reject``.
A power cycle forgets partial input and disarms all three faults.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from drivers.alps.simulator import LEDGER_NAME, read_ledger
from drivers.sim_support import (append_jsonl, parse_faults, query_options, switch,
                                  whole_number, write_png_atomic)

from .decoder import DecodedEscp2, Escp2DecodeError, colour_names, decode_job, next_token
from .opcodes import command_bytes
from .render import render_printed

__all__ = ["SimulatedEscp2", "Escp2PrintRecord", "Escp2RejectedJob", "FAULTS", "LEDGER_NAME",
           "read_ledger", "END_SEQUENCE", "is_escp2_model"]

FAULTS = ("cable_pulled", "stall", "reject")
#: ``FF ESC @``: the bytes after which a job without remote mode ends.
END_SEQUENCE = command_bytes("ff") + command_bytes("reset")
_REMOTE_ENTER = command_bytes("remote_enter")


def is_escp2_model(model: str) -> bool:
    """``escp2`` or ``escp2-*`` (the ``sim://`` models this simulator serves)."""
    m = str(model).lower()
    return m == "escp2" or m.startswith("escp2-")


@dataclass
class Escp2PrintRecord:
    """One printed job: bytes, decode, render and PNG path.

    ``image`` is (rows, cols, 4) float32 over ``box`` = (top, left, rows, cols) page dots, the
    inked bounding box (None for a job without dots or with ``render=False``).
    """

    index: int
    data: bytes
    sha256: str
    decoded: DecodedEscp2
    image: np.ndarray | None = None
    box: tuple[int, int, int, int] | None = None
    paths: dict[str, Path] = field(default_factory=dict)


@dataclass
class Escp2RejectedJob:
    """A job the printer refused (does not decode, or the ``reject`` fault)."""

    index: int
    data: bytes
    sha256: str
    message: str

    @property
    def error(self) -> str:
        """Same as ``message`` (the decode error or the fault's text)."""
        return self.message


def _inked_box(decoded: DecodedEscp2) -> tuple[int, int, int, int] | None:
    planes = list(decoded.planes.values())
    if not planes:
        return None
    any_dot = np.logical_or.reduce([p > 0 for p in planes])
    rows, cols = np.flatnonzero(any_dot.any(axis=1)), np.flatnonzero(any_dot.any(axis=0))
    if rows.size == 0:
        return None
    return int(rows[0]), int(cols[0]), int(rows[-1] - rows[0] + 1), int(cols[-1] - cols[0] + 1)


def _remote_block_end(buf: bytearray, start: int) -> int | None:
    """End of the complete remote block at ``start`` (``start`` when none is there, or when what
    is there does not parse); None while the bytes so far may be the start of one."""
    head = bytes(buf[start:start + len(_REMOTE_ENTER)])
    if not head or not _REMOTE_ENTER.startswith(head):
        return start
    if len(head) < len(_REMOTE_ENTER):
        return None
    i = start + len(_REMOTE_ENTER)
    while True:
        try:
            t = next_token(buf, i, remote=True)
        except Escp2DecodeError as exc:
            return None if exc.truncated else start
        i += t.length
        if t.name == "remote_exit":
            return i


class _Framer:
    """Where the next job (or standalone remote block) ends in a growing buffer."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.pos, self.remote, self.phase = 0, False, "start"
        self.opened_remote = False
        self.error: Escp2DecodeError | None = None
        self.search = 0

    def advance(self, buf: bytearray) -> tuple[str, int, str] | None:
        """``(kind, end, message)`` once a unit is complete (kind ``job``, ``remote``, ``bad``);
        None while more bytes are needed."""
        if self.error is not None:
            return self._resync(buf)
        while self.pos < len(buf):
            try:
                t = next_token(buf, self.pos, remote=self.remote)
            except Escp2DecodeError as exc:
                if exc.truncated:
                    return None
                self.error, self.search = exc, exc.offset
                return self._resync(buf)
            self.pos += t.length
            if t.name == "remote_enter":
                self.remote = True
                if self.phase == "start":
                    self.phase = "standalone"
                elif self.phase == "job":
                    self.opened_remote = True
            elif t.name == "remote_exit":
                self.remote = False
                if self.phase == "standalone":
                    return "remote", self.pos, ""
                if self.phase == "closing":
                    return "job", self.pos, ""
            elif self.remote:
                continue
            elif self.phase == "start":
                if t.name not in ("pre_init", "reset"):
                    self.error, self.search = Escp2DecodeError(
                        t.offset, f"a job starts with the pre-init or ESC @, not {t.name}",
                        bytes(buf)), t.offset
                    return self._resync(buf)
                self.phase = "job"
            elif self.phase == "job" and t.name == "ff":
                self.phase = "ff"
            elif self.phase == "ff" and t.name == "reset":
                if not self.opened_remote:
                    return "job", self.pos, ""
                self.phase = "closing"
            elif self.phase == "closing":
                return "job", t.offset, ""     # the closing remote block is missing
        return None

    def _resync(self, buf: bytearray) -> tuple[str, int, str] | None:
        at = buf.find(END_SEQUENCE, self.search)
        if at < 0:
            self.search = max(self.search, len(buf) - len(END_SEQUENCE) + 1)
            return None
        end = at + len(END_SEQUENCE)
        trailer = _remote_block_end(buf, end)
        if trailer is None:
            return None                        # a remote block may be arriving
        return "bad", trailer, str(self.error)


class SimulatedEscp2:
    """The printer side. See the module docstring for framing, ledger and faults.

    Parameters
    ----------
    model : str
        ``escp2`` or ``escp2-<anything>``.
    white_code : int or None
        Colour byte the simulated printer reads as white (unverified; from the profile).
    fault : str or iterable of str or None
        Names from :data:`FAULTS` (a comma-separated string is accepted).
    after : int
        Host writes (``cable_pulled``, ``stall``) or complete jobs (``reject``) handled normally
        before the fault strikes.
    out : path or None
        Folder for ``job-NNN-printed.png`` and ``printed.jsonl``.
    render : bool
        Render printed jobs (and write the PNGs).
    """

    def __init__(self, model: str = "escp2", *, white_code: int | None = None,
                 fault: str | Iterable[str] | None = None, after: int = 0,
                 out: str | os.PathLike | None = None, render: bool = True):
        if not is_escp2_model(model):
            raise ValueError(f"unknown simulated model {model!r}: use escp2 or escp2-<name>")
        colour_names(white_code)        # ValueError: not a byte, or a table colour's byte
        self.model = str(model)
        self.white_code = None if white_code is None else int(white_code)
        self.faults: set[str] = parse_faults(fault, FAULTS)
        self.after = int(after)
        self.out = Path(out) if out else None
        self.render = bool(render)
        self.printed: list[Escp2PrintRecord] = []
        self.rejected: list[Escp2RejectedJob] = []
        self.received: list[bytes] = []        # every complete job, printed or rejected
        self.transfers: list[bytes] = []       # every host write, as received
        self.remote_log: list[list[tuple[str, bytes]]] = []   # standalone remote blocks
        self.power_cycles = 0
        self._armed = set(self.faults)
        self._writes = 0
        self._jobs = 0
        self._reset()

    @classmethod
    def from_query(cls, model: str, query: Mapping[str, str]) -> "SimulatedEscp2":
        """Build from ``sim://`` query keys: ``fault``, ``after``, ``white_code`` (``0x40`` or
        ``64``), ``out``, ``render`` (0/1)."""
        def byte(text: str) -> int:
            try:
                value = int(text.strip(), 0)
            except ValueError:
                value = -1
            if not 0 <= value <= 255:
                raise ValueError("a byte like 0x40 or 64")
            return value

        kw = query_options(query, {"fault": str, "after": whole_number(0), "white_code": byte,
                                   "out": str, "render": switch})
        return cls(model or "escp2", **kw)

    # ------------------------------------------------------------------ operator actions
    def _reset(self) -> None:
        self.connected = True
        self.stalled = False
        self._buf = bytearray()
        self._framer = _Framer()

    def power_cycle(self) -> None:
        """Switch off and on: forget partial input, reconnect, disarm the faults."""
        self.power_cycles += 1
        self._armed.clear()
        self._reset()

    def reconnect(self) -> None:
        """Plug the cable back in (a power cycle here: the device re-enumerates)."""
        self.power_cycle()

    @property
    def pending_job_bytes(self) -> bytes:
        """Bytes received since the last complete job."""
        return bytes(self._buf)

    # ------------------------------------------------------------------ host side
    def host_write(self, data: bytes) -> int:
        """One host transfer; returns the bytes accepted.

        Raises
        ------
        ConnectionError
            The cable is pulled (``cable_pulled``: after half of this write arrived).
        """
        if not self.connected:
            raise ConnectionError("device disconnected")
        data = bytes(data)
        self._writes += 1
        late = self._writes > self.after
        if late and "stall" in self._armed:
            self.stalled = True
        if self.stalled:
            return 0
        if late and "cable_pulled" in self._armed:
            self._armed.discard("cable_pulled")
            half = data[:len(data) // 2]
            self.transfers.append(half)
            self._add(half)
            self.connected = False
            raise ConnectionError(f"device disconnected after {len(half)} of {len(data)} bytes")
        self.transfers.append(data)
        self._add(data)
        return len(data)

    def host_read(self, max_n: int, timeout_s: float) -> bytes:
        """Nothing is ever owed: wait ``timeout_s`` and return b"" (ConnectionError if gone)."""
        if not self.connected:
            raise ConnectionError("device disconnected")
        time.sleep(max(0.0, float(timeout_s)))
        if not self.connected:
            raise ConnectionError("device disconnected")
        return b""

    def host_drain(self) -> bytes:
        """b"" (the printer never answers); ConnectionError if gone."""
        if not self.connected:
            raise ConnectionError("device disconnected")
        return b""

    # ------------------------------------------------------------------ jobs
    def _add(self, data: bytes) -> None:
        self._buf += data
        while True:
            unit = self._framer.advance(self._buf)
            if unit is None:
                return
            kind, end, message = unit
            chunk = bytes(self._buf[:end])
            del self._buf[:end]
            self._framer.reset()
            if kind == "remote":
                self._remote_only(chunk)
            else:
                self._complete(chunk, message if kind == "bad" else None)

    def _remote_only(self, chunk: bytes) -> None:
        block, i, remote = [], 0, False
        while i < len(chunk):
            t = next_token(chunk, i, remote=remote)
            remote = t.name == "remote_enter" or (remote and t.name != "remote_exit")
            if t.remote and t.name != "remote_exit":
                block.append((t.name, t.payload))
            i += t.length
        self.remote_log.append(block)

    def _complete(self, data: bytes, error: str | None) -> None:
        index = self._jobs
        self._jobs += 1
        self.received.append(data)
        digest = hashlib.sha256(data).hexdigest()
        decoded = None
        if error is None:
            try:
                decoded = decode_job(data, white_code=self.white_code)
            except Escp2DecodeError as exc:
                error = str(exc)
        if error is None and "reject" in self._armed and index >= self.after:
            self._armed.discard("reject")
            error = "simulated fault 'reject': the printer refused the job"
        if error is not None:
            self.rejected.append(Escp2RejectedJob(index, data, digest, error))
            return
        record = Escp2PrintRecord(index, data, digest, decoded)
        self._write_ledger(record)
        if self.render:
            record.box = _inked_box(decoded)
            if record.box is not None:
                record.image = render_printed(decoded, record.box)
                if self.out is not None:
                    path = self.out / f"job-{index:03d}-printed.png"
                    write_png_atomic(path, record.image)
                    record.paths["printed"] = path
        self.printed.append(record)

    def _write_ledger(self, record: Escp2PrintRecord) -> None:
        """Append the record's line to ``out/printed.jsonl``, flushed and fsynced."""
        if self.out is None:
            return
        d = record.decoded
        append_jsonl(self.out / LEDGER_NAME, {
            "sha256": record.sha256,
            "utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ"),
            "index": record.index, "bytes": len(record.data),
            "inks": list(dict.fromkeys(b.ink for b in d.bands)), "outcome": "printed",
            "model": self.model, "dpi": [d.dpi_x, d.dpi_y], "skipped": d.skipped_names,
            "notes": d.notes})
