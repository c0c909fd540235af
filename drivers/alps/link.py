"""Talking to the ALPS printers over a :class:`~drivers.transports.base.Transport`.

:class:`AlpsLink` is the MD-5500's USB packet link (``shared/specs/alps-rgl.md`` §1.5) as a
strict half-duplex state machine:

- ``open()``: drain whatever is pending, then hello ``05 FF`` -> ACK ``06``;
- ``send_job(data)``: chunks of at most :data:`MAX_CHUNK` bytes, each ``02 01`` +
  len16(payload - 1) + payload, each answered by ACK (NAK ``15``: resend, a bounded number of
  times; ``04``: unsupported);
- ``status()``: ``05 01`` -> exactly 38 bytes -> :func:`~drivers.alps.status.parse_status`.

A read is issued only when a reply is due (reading the MD-5500's IN endpoint otherwise wedges
it until a replug); asking for one otherwise raises :class:`LinkStateError`, a programming
error. Every read and write has a deadline. Any failed exchange leaves the link "out of sync":
it refuses further requests until :meth:`AlpsLink.open` drains and greets again. It never
reads more to resynchronise.

:class:`RawLink` is the MD-5000 on a USB-parallel cable: raw RGL, never a read after data
writes; the ``05 01`` status query works between jobs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from drivers.transports.base import Transport
from drivers.transports.errors import PrinterFault, ProtocolError, TransportError, TransportTimeout

from .opcodes import LINK, MAX_CHUNK, STATUS_LENGTH, StatusState
from .status import PrinterStatus, parse_status

__all__ = ["AlpsLink", "RawLink", "LinkStateError", "POWER_CYCLE_ADVICE", "data_packet",
           "link_advice", "ProfileRef"]

POWER_CYCLE_ADVICE = ("the printer stopped answering (after a misfeed the MD-5500 stops ACKing "
                      "until power-cycled): switch it off and on, then resume (an ALPS sheet "
                      "cannot continue mid-sheet: the sheet is printed again from the start)")

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class ProfileRef:
    """The printer profile a link serves, for advice: its id, its file, whether it is shipped."""

    id: str
    path: str
    shipped: bool = False


def link_advice(link: str, profile: ProfileRef | None = None) -> str:
    """What to set when the printer speaks the other link: the profile key, not a class name.

    ``link`` is the value the printer needs (``"raw"`` or ``"packet"``). A shipped profile is
    not edited: the advice is a profile of one's own that inherits it.
    """
    who = {"raw": "an MD-5000 behind a USB-parallel cable takes raw RGL",
           "packet": "an MD-5500 on direct USB takes only the packet link (it answers raw RGL "
                     "with 04, unsupported)"}[link]
    if profile is None:
        where = "the [device] table of the printer profile"
    elif profile.shipped:
        where = (f"a printer profile of your own (a .toml file with inherits = \"{profile.id}\" "
                 f"and that [device] table), passed with --printer FILE.toml")
    else:
        where = f"the [device] table of {profile.path}"
    return f'{who}: set link = "{link}" in {where}'


class LinkStateError(RuntimeError):
    """The link was asked for something its state forbids (a programming error)."""


def data_packet(payload: bytes) -> bytes:
    """``02 01`` + len16 little-endian of (len(payload) - 1) + payload."""
    if not 1 <= len(payload) <= MAX_CHUNK:
        raise ValueError(f"a data packet carries 1..{MAX_CHUNK} bytes, not {len(payload)}")
    return LINK["data"] + (len(payload) - 1).to_bytes(2, "little") + bytes(payload)


class _HalfDuplex:
    """Request/reply bookkeeping shared by both links."""

    def __init__(self, transport: Transport, *, timeout_s: float = 10.0,
                 profile: ProfileRef | None = None):
        self.transport = transport
        self.timeout_s = float(timeout_s)
        self.profile = profile                 # names the printer profile in advice
        self._reply_due: int | None = None     # bytes the pending reply must have
        self._out_of_sync: str | None = None   # why the link must be reopened

    @property
    def name(self) -> str:
        return self.transport.name

    @property
    def reply_due(self) -> int | None:
        """Length of the reply the printer owes (None: nothing is due, reading is forbidden)."""
        return self._reply_due

    def _check_usable(self) -> None:
        if self._out_of_sync is not None:
            raise LinkStateError(f"{self.name}: link out of sync ({self._out_of_sync}); call "
                                 f"open() again (after switching the printer off and on if it "
                                 f"stopped answering)")
        if self._reply_due is not None:
            raise LinkStateError(f"{self.name}: a {self._reply_due}-byte reply is still due; "
                                 f"read it before the next request")

    def _lose_sync(self, why: str) -> None:
        self._out_of_sync = why
        self._reply_due = None

    def _request(self, packet: bytes, reply_len: int | None,
                 timeout_s: float | None = None) -> None:
        """Write one request; afterwards a ``reply_len``-byte reply is due (None: no reply)."""
        self._check_usable()
        try:
            self.transport.write(packet, self.timeout_s if timeout_s is None else timeout_s)
        except TransportError as exc:
            self._lose_sync(f"write failed: {exc.message}")
            raise
        self._reply_due = reply_len

    def _read_reply(self, timeout_s: float | None = None) -> bytes:
        """Read the reply that is due, exactly; refuses when none is."""
        if self._reply_due is None:
            raise LinkStateError(f"{self.name}: no reply is due, so no read may be issued "
                                 f"(reading the MD-5500 when it owes nothing wedges it)")
        n = self._reply_due
        try:
            data = self.transport.read(n, self.timeout_s if timeout_s is None else timeout_s)
        except TransportError as exc:
            self._lose_sync(f"reply lost: {exc.message}")
            raise
        self._reply_due = None
        if self.transport.buffered:
            self._lose_sync("the reply was longer than expected")
            raise ProtocolError(self.name, f"reply longer than the {n} byte(s) expected "
                                f"({self.transport.buffered} more byte(s) arrived)", data=data)
        return data

    def _status_exchange(self) -> PrinterStatus:
        if not self.transport.readable:
            raise LinkStateError(f"{self.name}: this transport cannot read a status")
        self._request(LINK["status"], STATUS_LENGTH)
        try:
            data = self._read_reply()
            return parse_status(data, device=self.name)
        except ProtocolError as exc:
            self._lose_sync("garbled status reply")
            raise self._garbled(exc) from None

    def _garbled(self, exc: ProtocolError) -> ProtocolError:
        """The error for a garbled reply (a link may know a likelier cause)."""
        return exc

    def status(self) -> PrinterStatus:
        """Query and parse the 38-byte status."""
        return self._status_exchange()

    def check_cassettes(self, inks: Sequence[str]) -> PrinterStatus:
        """Raise :class:`PrinterFault` naming the ribbons of ``inks`` the printer lacks."""
        status = self.status()
        missing = status.missing(inks)
        if missing:
            names = ", ".join(missing)
            raise PrinterFault(self.name, f"ribbon missing or empty: {names} (the job needs "
                               f"{', '.join(dict.fromkeys(inks))}; loaded: "
                               f"{', '.join(status.installed) or 'nothing'})", status=status,
                               advice=f"load a {names} cassette, then send the job")
        return status

    def wait_until_done(self, timeout_s: float = 600.0, poll_s: float = 2.0,
                        on_status: Callable[[PrinterStatus], None] | None = None) -> PrinterStatus:
        """Poll status until DONE (or IDLE after PRINTING was seen).

        Raises
        ------
        PrinterFault
            A fault state (ribbon out, job rejected: simulator-only codes for now).
        TransportTimeout
            Not done within ``timeout_s``.
        """
        deadline = time.monotonic() + float(timeout_s)
        seen_printing = False
        while True:
            st = self.status()
            if on_status is not None:
                on_status(st)
            if st.state == StatusState.DONE:
                return st
            if st.state == StatusState.PRINTING:
                seen_printing = True
            elif st.state == StatusState.IDLE:
                if seen_printing:
                    return st
            elif st.state == StatusState.SIM_RIBBON_OUT:
                ink = st.head or "unknown"
                raise PrinterFault(self.name, f"ribbon out: the {ink} ribbon ran out or its "
                                   f"cassette is missing", status=st,
                                   advice=f"replace the {ink} cassette, then print the sheet "
                                          f"again (it restarts from the beginning)")
            elif st.state == StatusState.SIM_REJECTED:
                raise PrinterFault(self.name, "the printer rejected the job (it did not decode)",
                                   status=st, advice="the job bytes are malformed: re-encode "
                                                     "the job and send it again")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TransportTimeout(self.name, f"printing did not finish within "
                                       f"{timeout_s:.3g} s (last status: {st.describe()})",
                                       advice="look at the printer: a paper jam or misfeed "
                                              "stops it; clear it and print the sheet again")
            time.sleep(min(float(poll_s), remaining))

    def close(self) -> None:
        """Close the transport."""
        self.transport.close()

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


class AlpsLink(_HalfDuplex):
    """The MD-5500 USB packet link.

    Parameters
    ----------
    transport : Transport
        A readable transport (usb://, serial:, sim://).
    timeout_s : float
        Deadline of every read and write.
    max_retries : int
        Resends of one chunk after a NAK before giving up.
    chunk_size : int
        Payload bytes per data packet (at most :data:`MAX_CHUNK`).
    drain_at_open : bool
        Discard stale input before the hello (the spec's fix for half-read replies).
    """

    def __init__(self, transport: Transport, *, timeout_s: float = 10.0, max_retries: int = 3,
                 chunk_size: int = MAX_CHUNK, drain_at_open: bool = True,
                 profile: ProfileRef | None = None):
        if not transport.readable:
            raise ValueError(f"{transport.name} cannot carry replies; the MD-5500 packet link "
                             f"needs them (a file:// device takes the job bytes as they are)")
        if not 1 <= chunk_size <= MAX_CHUNK:
            raise ValueError(f"chunk_size must be 1..{MAX_CHUNK}")
        super().__init__(transport, timeout_s=timeout_s, profile=profile)
        self.max_retries = int(max_retries)
        self.chunk_size = int(chunk_size)
        self.drain_at_open = drain_at_open
        self._out_of_sync = "not opened"
        self.drained = b""          # what the last open() discarded (for logs)

    def open(self) -> "AlpsLink":
        """Drain stale input, then hello -> ACK."""
        self._reply_due = None
        self._out_of_sync = None
        self.drained = self.transport.drain() if self.drain_at_open else b""
        self._request(LINK["hello"], 1)
        try:
            reply = self._read_reply()
        except TransportTimeout as exc:
            raise TransportTimeout(
                self.name, f"no answer to hello: {exc.message}",
                advice="check that the printer is on and is an MD-5500 on direct USB; "
                       + link_advice("raw", self.profile)
                       + "; if another program left it wedged, switch it off and on") from exc
        if reply[0] != LINK["ack"]:
            self._lose_sync("bad hello reply")
            raise ProtocolError(self.name, "hello was not acknowledged", data=reply)
        return self

    def send_job(self, data: bytes, progress: Progress | None = None) -> int:
        """Send one job (RGL bytes) as acknowledged chunks; return the number of chunks.

        ``progress(sent_bytes, total_bytes)`` is called after every acknowledged chunk.
        """
        data = bytes(data)
        total = len(data)
        chunks = [data[i:i + self.chunk_size] for i in range(0, total, self.chunk_size)]
        sent = 0
        for index, chunk in enumerate(chunks):
            self._send_chunk(chunk, index, len(chunks), sent, total)
            sent += len(chunk)
            if progress is not None:
                progress(sent, total)
        return len(chunks)

    def _send_chunk(self, chunk: bytes, index: int, count: int, sent: int, total: int) -> None:
        packet = data_packet(chunk)
        where = f"chunk {index + 1}/{count} ({sent} of {total} bytes acknowledged before it)"
        for attempt in range(self.max_retries + 1):
            try:
                self._request(packet, 1)
                reply = self._read_reply()
            except TransportTimeout as exc:
                raise TransportTimeout(self.name, f"no ACK for {where}: {exc.message}",
                                       advice=POWER_CYCLE_ADVICE, errno=exc.errno) from exc
            code = reply[0]
            if code == LINK["ack"]:
                return
            if code == LINK["nak"]:
                continue
            self._lose_sync(f"unexpected reply to {where}")
            if code == LINK["unsupported"]:
                raise ProtocolError(self.name, f"the printer answered 'unsupported' (04) to "
                                    f"{where}", data=reply,
                                    advice="this printer does not speak the MD-5500 packet "
                                           "link here; " + link_advice("raw", self.profile))
            raise ProtocolError(self.name, f"unexpected reply to {where} "
                                f"(expected ACK {LINK['ack']:02x} or NAK {LINK['nak']:02x})",
                                data=reply)
        self._lose_sync(f"{where} refused")
        raise ProtocolError(self.name, f"{where} refused (NAK) {self.max_retries + 1} times",
                            advice="the printer keeps rejecting the data: switch it off and on "
                                   "and send the job again; if it persists, check the cable")


class RawLink(_HalfDuplex):
    """The MD-5000 through a USB-parallel cable: raw RGL, no framing, no reads after data.

    ``status()`` (``05 01``) may be used between jobs, never during ``send_job``.
    """

    def __init__(self, transport: Transport, *, timeout_s: float = 10.0,
                 chunk_size: int = MAX_CHUNK, drain_at_open: bool = True,
                 profile: ProfileRef | None = None):
        super().__init__(transport, timeout_s=timeout_s, profile=profile)
        self.chunk_size = int(chunk_size)
        self.drain_at_open = drain_at_open and transport.readable
        self.drained = b""

    def open(self) -> "RawLink":
        self._reply_due = None
        self._out_of_sync = None
        self.drained = self.transport.drain() if self.drain_at_open else b""
        return self

    def _garbled(self, exc: ProtocolError) -> ProtocolError:
        """A reply led by 04 (unsupported) is an MD-5500 refusing the raw RGL it was sent."""
        if exc.data[:1] == bytes((LINK["unsupported"],)):
            return ProtocolError(self.name, f"{exc.message.split(' [received:')[0]}; the printer "
                                 f"answered the raw job with 04 (unsupported)", data=exc.data,
                                 advice=link_advice("packet", self.profile))
        return exc

    def send_job(self, data: bytes, progress: Progress | None = None) -> int:
        """Write the raw job in blocks (no replies are read); return the number of writes."""
        data = bytes(data)
        total = len(data)
        writes = 0
        for start in range(0, total, self.chunk_size):
            block = data[start:start + self.chunk_size]
            self._request(block, None)
            writes += 1
            if progress is not None:
                progress(start + len(block), total)
        return writes
