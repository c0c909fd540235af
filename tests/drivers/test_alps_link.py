"""The MD-5500 packet link (and the MD-5000 raw link) against the simulator and scripted replies.

Link behaviour needs no decoder: these simulators run with ``decode=False`` (a job is complete
when its bytes end with the RGL trailer) except the ribbon-out test, which needs the pass inks.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from drivers.alps.link import POWER_CYCLE_ADVICE, AlpsLink, LinkStateError, RawLink, data_packet
from drivers.alps.opcodes import LINK, MAX_CHUNK, STATUS_LENGTH, StatusState
from drivers.alps.simulator import TRAILER, SimulatedAlps
from drivers.alps.status import encode_status
from drivers.transports.base import Transport
from drivers.transports.errors import (Disconnected, PrinterFault, ProtocolError,
                                       TransportTimeout)
from drivers.transports.sim import SimTransport
from alps_testing import tiny_job

MARGIN_S = 0.5
ACK, NAK = bytes((LINK["ack"],)), bytes((LINK["nak"],))


def blob(n: int, seed: int = 0) -> bytes:
    """``n`` job-like bytes ending with the trailer (and containing it nowhere else)."""
    body = bytearray(os.urandom(n))
    while TRAILER in body:
        body = bytearray(bytes(body).replace(TRAILER, b""))
    return bytes(body) + TRAILER


def make(timeout_s=1.0, **sim_kw):
    sim_kw.setdefault("decode", False)
    sim = SimulatedAlps(**sim_kw)
    return AlpsLink(SimTransport(sim), timeout_s=timeout_s), sim


class Scripted(Transport):
    """A transport that answers each read from a script and counts reads."""

    def __init__(self, *replies: bytes):
        super().__init__("scripted://printer")
        self.replies = list(replies)
        self.writes: list[bytes] = []
        self.reads = 0

    def _write(self, data, timeout_s):
        self.writes.append(data)
        return len(data)

    def _read_some(self, max_n, timeout_s):
        self.reads += 1
        if not self.replies:
            time.sleep(timeout_s)
            return b""
        return self.replies.pop(0)

    def _drain(self):
        return b""

    def _close(self):
        pass


# ============================================================================ framing
def test_data_packet_framing():
    assert data_packet(b"\xAA") == b"\x02\x01\x00\x00\xAA"
    p = data_packet(bytes(MAX_CHUNK))
    assert p[:4] == b"\x02\x01" + (MAX_CHUNK - 1).to_bytes(2, "little") and len(p) == 4 + MAX_CHUNK
    for bad in (b"", bytes(MAX_CHUNK + 1)):
        with pytest.raises(ValueError):
            data_packet(bad)


def test_hello_after_drain():
    link, sim = make()
    sim.host_write(LINK["status"])               # a stale reply nobody read
    link.open()
    assert len(link.drained) == STATUS_LENGTH
    assert sim.transfers[-1] == LINK["hello"] and not sim.wedged


def test_requests_need_open():
    link, _ = make()
    with pytest.raises(LinkStateError, match="open"):
        link.status()


def test_chunking_reassembles_exact_bytes_with_progress():
    link, sim = make()
    job = blob(2 * MAX_CHUNK + 5000)
    seen = []
    link.open()
    assert link.send_job(job, progress=lambda sent, total: seen.append((sent, total))) == 3
    data = [t for t in sim.transfers if t[:2] == LINK["data"]]
    assert len(data) == 3
    for t in data:
        n = int.from_bytes(t[2:4], "little") + 1
        assert n <= MAX_CHUNK and len(t) == 4 + n
    assert sim.chunk_sizes == [MAX_CHUNK, MAX_CHUNK, len(job) - 2 * MAX_CHUNK]
    assert sim.received == [job]
    assert seen[-1] == (len(job), len(job)) and len(seen) == 3


def test_status_cycle_idle_printing_done_idle():
    link, sim = make(polls_per_pass=3)
    link.open()
    assert link.status().state == StatusState.IDLE
    link.send_job(blob(100))
    states = []
    final = link.wait_until_done(timeout_s=5.0, poll_s=0.0,
                                 on_status=lambda s: states.append(s.state))
    assert states == [StatusState.PRINTING] * 3 + [StatusState.DONE]
    assert final.state == StatusState.DONE
    assert link.status().state == StatusState.IDLE
    assert link.status().installed == ("white", "cyan", "magenta", "yellow", "black")


def test_wait_until_done_deadline():
    link, _ = make()
    link.open()                                  # nothing sent: stays idle
    start = time.monotonic()
    with pytest.raises(TransportTimeout, match="did not finish"):
        link.wait_until_done(timeout_s=0.2, poll_s=0.05)
    assert time.monotonic() - start < 0.2 + MARGIN_S


# ============================================================================ faults
def test_nak_once_is_retried():
    link, sim = make(fault="nak", after=1)
    job = blob(3 * MAX_CHUNK)
    link.open()
    link.send_job(job)
    data = [t for t in sim.transfers if t[:2] == LINK["data"]]
    assert len(data) == 5 and data[1] == data[2]          # chunk 2 went twice
    assert sim.received == [job]


def test_always_nak_ends_in_protocol_error():
    link, sim = make(fault="nak_always")
    link.max_retries = 2
    link.open()
    with pytest.raises(ProtocolError, match="refused"):
        link.send_job(blob(10))
    assert len([t for t in sim.transfers if t[:2] == LINK["data"]]) == 3
    with pytest.raises(LinkStateError):
        link.send_job(blob(10))                   # out of sync until reopened


def test_no_answer_after_misfeed_times_out_with_power_cycle_advice():
    link, sim = make(timeout_s=0.2, fault="no_answer_after_misfeed", after=1)
    job = blob(3 * MAX_CHUNK)
    link.open()
    start = time.monotonic()
    with pytest.raises(TransportTimeout) as info:
        link.send_job(job)
    assert time.monotonic() - start < 0.2 + MARGIN_S
    assert info.value.advice == POWER_CYCLE_ADVICE
    assert "switch it off and on, then resume" in str(info.value)
    assert "chunk 2/4" in info.value.message
    with pytest.raises(TransportTimeout):
        link.open()                               # still silent: hello gets nothing
    sim.power_cycle()
    link.open()
    link.send_job(job)
    assert sim.received == [job] and not sim.wedged


def test_ribbon_out_preflight_names_the_ribbon():
    link, _ = make(fault="ribbon_out", ink="white")
    link.open()
    assert link.status().cassettes[0] is None     # shows empty (FF)
    with pytest.raises(PrinterFault, match="white") as info:
        link.check_cassettes(["white", "black"])
    assert "load a white cassette" in info.value.advice
    assert link.check_cassettes(["black"]).state == StatusState.IDLE


def test_ribbon_out_while_printing_names_the_ribbon():
    pytest.importorskip("drivers.alps.decoder")
    link, sim = make(fault="ribbon_out", ink="black", decode=True, render=False)
    link.open()
    link.send_job(tiny_job(("white", "black")))
    heads = []
    with pytest.raises(PrinterFault, match="ribbon out: the black ribbon") as info:
        link.wait_until_done(timeout_s=5.0, poll_s=0.0, on_status=lambda s: heads.append(s.head))
    assert heads == ["white", "black"]
    assert info.value.status.state == StatusState.SIM_RIBBON_OUT
    assert sim.failed and not sim.printed


def test_cable_pulled_mid_chunk():
    link, sim = make(fault="cable_pulled", after=1)
    link.open()
    with pytest.raises(Disconnected) as info:
        link.send_job(blob(3 * MAX_CHUNK))
    assert info.value.errno == 19
    assert len(sim.pending_job_bytes) == MAX_CHUNK     # only chunk 1 arrived whole
    with pytest.raises(Disconnected):
        link.open()                                    # still unplugged (drain fails)
    sim.reconnect()
    link.open()


def test_slow_ack_within_deadline_succeeds():
    link, sim = make(timeout_s=1.0, fault="slow_ack", delay_s=0.05)
    job = blob(MAX_CHUNK + 10)
    link.open()
    link.send_job(job)
    assert sim.received == [job]


def test_slow_ack_beyond_deadline_times_out():
    link, sim = make(timeout_s=1.0, fault="slow_ack", delay_s=0.3, after=1)
    link.open()
    link.timeout_s = 0.1
    start = time.monotonic()
    with pytest.raises(TransportTimeout) as info:
        link.send_job(blob(2 * MAX_CHUNK))
    assert time.monotonic() - start < 0.1 + MARGIN_S
    assert info.value.advice == POWER_CYCLE_ADVICE
    time.sleep(0.3)
    link.timeout_s = 1.0
    link.open()                                   # the late ACK is drained, then hello
    assert link.drained == ACK


def test_link_never_reads_when_no_reply_is_due():
    link, sim = make()
    link.open()
    assert link.reply_due is None
    with pytest.raises(LinkStateError, match="no reply is due"):
        link._read_reply()
    assert sim.stray_reads == 0 and not sim.wedged


def test_unsupported_reply_is_a_protocol_error():
    t = Scripted(ACK, b"\x04")
    link = AlpsLink(t, timeout_s=0.5).open()
    with pytest.raises(ProtocolError, match="unsupported") as info:
        link.send_job(b"\x1b\x65")
    assert 'set link = "raw" in the [device] table' in info.value.advice
    assert "RawLink" not in str(info.value)


def test_garbage_reply_is_not_resynchronised():
    t = Scripted(ACK, b"\x41")
    link = AlpsLink(t, timeout_s=0.5).open()
    with pytest.raises(ProtocolError, match="unexpected reply") as info:
        link.send_job(b"\x1b\x65")
    assert info.value.data == b"\x41"
    assert t.reads == 2                           # hello + the one reply: no extra reads


def test_overlong_reply_is_rejected():
    t = Scripted(ACK + ACK)                       # two bytes arrive where one was due
    with pytest.raises(ProtocolError, match="longer"):
        AlpsLink(t, timeout_s=0.5).open()


def test_garbled_status_is_a_protocol_error_with_hex_dump():
    bad = b"\x02\x80\x22\x00" + bytes(34)
    t = Scripted(ACK, bad)
    link = AlpsLink(t, timeout_s=0.5).open()
    with pytest.raises(ProtocolError) as info:
        link.status()
    assert "02 80 22 00" in str(info.value)


def test_scripted_status_parses():
    t = Scripted(ACK, encode_status(StatusState.PRINTING, ["white", "cyan"], "cyan"))
    link = AlpsLink(t, timeout_s=0.5).open()
    st = link.status()
    assert st.state == StatusState.PRINTING and st.head == "cyan"
    assert t.writes == [LINK["hello"], LINK["status"]]


def test_raw_model_ignores_hello():
    link, _ = make(timeout_s=0.1, model="alps-md5000")
    with pytest.raises(TransportTimeout, match="hello") as info:
        link.open()
    assert 'set link = "raw"' in info.value.advice and "RawLink" not in str(info.value)


# ============================================================================ raw link (MD-5000)
def test_raw_link_writes_raw_never_reads_after_data():
    sim = SimulatedAlps("alps-md5000", decode=False)
    link = RawLink(SimTransport(sim), timeout_s=1.0).open()
    assert link.status().state == StatusState.IDLE
    job = blob(2 * MAX_CHUNK + 1)
    assert link.send_job(job) == 3
    assert link.reply_due is None
    with pytest.raises(LinkStateError):
        link._read_reply()
    assert link.wait_until_done(timeout_s=5.0, poll_s=0.0).state == StatusState.DONE
    assert sim.received == [job] and sim.stray_reads == 0
    assert all(t[:2] != LINK["data"] for t in sim.transfers[1:-1])   # no framing


# ============================================================================ link mismatch advice
def test_raw_rgl_to_an_md5500_says_to_set_link_packet():
    """The MD-5500 answers raw RGL with 04 (unsupported); the status read after the raw job
    then starts with those 04s: the advice names the profile key and value to set."""
    from drivers.alps.link import ProfileRef

    sim = SimulatedAlps("alps-md5500", decode=False)
    ref = ProfileRef("my-alps", "/home/me/printers/my-alps.toml")
    link = RawLink(SimTransport(sim), timeout_s=0.5, profile=ref).open()
    link.send_job(b"\x1b\x25\x80\x41" + bytes(10) + TRAILER)
    with pytest.raises(ProtocolError, match="04 .unsupported.") as info:
        link.status()
    assert info.value.advice == ('an MD-5500 on direct USB takes only the packet link (it answers '
                                 'raw RGL with 04, unsupported): set link = "packet" in the '
                                 '[device] table of /home/me/printers/my-alps.toml')


@pytest.mark.parametrize("shipped", [False, True])
def test_print_layer_names_the_profile_key_for_a_link_mismatch(tmp_path, capsys, shipped):
    """Through the command: a shipped profile is not to be edited, so the advice is a profile of
    one's own inheriting it; a user profile is named by its path."""
    from PIL import Image

    from commands import main

    png = tmp_path / "layer.png"
    rgba = np.zeros((16, 16, 4), np.uint8)
    rgba[4:12, 4:12] = (90, 90, 200, 255)
    Image.fromarray(rgba).save(png)
    if shipped:
        args, device = ["--printer", "alps-md5500"], "sim://alps-md5000"
    else:
        profile = tmp_path / "mine.toml"
        profile.write_text('schema = 1\ninherits = "alps-md5500"\nid = "mine"\nname = "m"\n'
                           '[device]\nlink = "raw"\n')
        args, device = ["--printer", str(profile)], "sim://alps-md5500"
    code = main(["print-layer", str(png), "--tile", "borosilicate-4in", *args, "--device",
                 device, "--timeout", "0.3", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "RawLink" not in err and "Traceback" not in err
    if shipped:
        assert 'set link = "raw" in a printer profile of your own' in err
        assert 'inherits = "alps-md5500"' in err
    else:
        assert f'set link = "packet" in the [device] table of {tmp_path / "mine.toml"}' in err
