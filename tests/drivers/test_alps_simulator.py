"""The simulated MD-5500: packet validation, status bytes, job completion, decode, render, PNGs."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.alps.encoder import encode_job
from drivers.alps.job import AlpsJob, Pass
from drivers.alps.link import AlpsLink, data_packet
from drivers.alps.opcodes import (HEAD_RECORD, LINK, MAX_CHUNK, STATUS_HEADER, STATUS_LENGTH,
                                  StatusState, command_bytes)
from drivers.alps.simulator import TRAILER, SimulatedAlps
from drivers.alps.status import encode_status, parse_status
from drivers.transports import open_transport
from drivers.transports.errors import PrinterFault, ProtocolError
from drivers.transports.sim import SimTransport
from alps_testing import tiny_job

ACK, NAK, UNSUPPORTED = (bytes((LINK[k],)) for k in ("ack", "nak", "unsupported"))


def answer(sim: SimulatedAlps, data: bytes) -> bytes:
    sim.host_write(data)
    return sim.host_drain()


# ============================================================================ status bytes
def test_status_roundtrip():
    raw = encode_status(StatusState.PRINTING, ["white", "cyan", None, "black"], "cyan")
    assert len(raw) == STATUS_LENGTH and raw.startswith(STATUS_HEADER)
    assert raw[5 + 3 * HEAD_RECORD] == 3                     # cyan's barcode on the head
    st = parse_status(raw)
    assert st.state == StatusState.PRINTING and st.head == "cyan"
    assert st.cassettes[:4] == ("white", "cyan", None, "black") and st.installed[-1] == "black"
    assert st.missing(["white", "yellow"]) == ["yellow"]


@pytest.mark.parametrize("raw, match", [
    (encode_status(0)[:-1], "37 bytes"),
    (b"\x02\x80\x21\x01" + encode_status(0)[4:], "does not start"),
    (encode_status(0x42), "unknown printer state 0x42"),
])
def test_bad_status_is_a_protocol_error_with_hex_dump(raw, match):
    with pytest.raises(ProtocolError, match=match) as info:
        parse_status(raw, device="sim")
    assert raw[:8].hex(" ") in str(info.value)


def test_unknown_barcode_is_named_unless_strict():
    raw = bytearray(encode_status(StatusState.IDLE, ["white"]))
    raw[5 + 3] = 0x05                                          # a foil cassette, not in the table
    assert parse_status(bytes(raw)).cassettes[1] == "barcode-0x05"
    with pytest.raises(ProtocolError, match="barcode 0x05"):
        parse_status(bytes(raw), strict=True)


# ============================================================================ packet validation
def test_link_replies():
    sim = SimulatedAlps(decode=False)
    assert answer(sim, LINK["hello"]) == ACK
    assert parse_status(answer(sim, LINK["status"])).state == StatusState.IDLE
    assert answer(sim, data_packet(b"\x00" * 10)) == ACK
    assert answer(sim, b"\x1b\x25\x80\x41") == UNSUPPORTED       # raw RGL is rejected
    assert answer(sim, b"\x05\x02") == UNSUPPORTED
    assert answer(sim, LINK["hello"] + LINK["status"])[:1] == ACK  # two requests, two replies


@pytest.mark.parametrize("packet", [
    LINK["data"] + (MAX_CHUNK).to_bytes(2, "little") + bytes(MAX_CHUNK + 1),   # too long
    LINK["data"] + (9).to_bytes(2, "little") + bytes(5),                       # payload short
    LINK["data"] + b"\x00",                                                    # header cut
])
def test_malformed_packets_are_nakked(packet):
    sim = SimulatedAlps(decode=False)
    assert answer(sim, packet) == NAK
    assert sim.chunk_sizes == [] and sim.pending_job_bytes == b""


def test_trailer_split_across_chunks_completes_the_job():
    sim = SimulatedAlps(decode=False)
    link = AlpsLink(SimTransport(sim), timeout_s=1.0, chunk_size=7).open()
    job = b"\x11" * 40 + TRAILER
    link.send_job(job)
    assert sim.received == [job] and sim.pending_job_bytes == b""


def test_power_cycle_forgets_partial_job_and_unwedges():
    sim = SimulatedAlps(decode=False)
    sim.host_write(data_packet(b"\x01" * 20))
    sim.host_drain()
    assert sim.host_read(1, 0.01) == b"" and sim.wedged         # read with nothing owed
    assert answer(sim, LINK["hello"]) == b""                     # wedged: silent
    sim.power_cycle()
    assert not sim.wedged and sim.pending_job_bytes == b"" and sim.power_cycles == 1
    assert answer(sim, LINK["hello"]) == ACK


# ============================================================================ decode and render
def test_decoded_job_status_follows_the_passes():
    pytest.importorskip("drivers.alps.decoder")
    sim = SimulatedAlps(render=False)
    link = AlpsLink(SimTransport(sim), timeout_s=1.0).open()
    link.send_job(tiny_job(("white", "cyan", "black")))
    seen = []
    link.wait_until_done(timeout_s=5.0, poll_s=0.0,
                         on_status=lambda s: seen.append((s.state, s.head)))
    assert seen == [(StatusState.PRINTING, "white"), (StatusState.PRINTING, "cyan"),
                    (StatusState.PRINTING, "black"), (StatusState.DONE, "black")]
    (record,) = sim.printed
    assert record.inks == ["white", "cyan", "black"]
    assert record.data == tiny_job(("white", "cyan", "black"))
    assert record.decoded.dpi == 600
    plane = record.decoded.passes[0].plane
    assert plane.dtype == bool and plane.shape == (3, 16) and plane[:, :8].all()


def test_bad_grammar_job_is_rejected():
    pytest.importorskip("drivers.alps.decoder")
    bad = command_bytes("enter_rgl") + command_bytes("end_raster") + TRAILER
    t = open_transport("sim://alps-md5500?render=0")
    link = AlpsLink(t, timeout_s=1.0).open()
    link.send_job(bad)
    sim = t.simulator
    assert sim.rejected and sim.rejected[0].data == bad and sim.rejected[0].message
    assert not sim.printed
    with pytest.raises(PrinterFault, match="rejected"):
        link.wait_until_done(timeout_s=1.0, poll_s=0.0)
    link.open()                                                    # a new session clears it
    assert link.status().state == StatusState.IDLE


def test_two_jobs_back_to_back_in_one_chunk():
    pytest.importorskip("drivers.alps.decoder")
    sim = SimulatedAlps(render=False)
    link = AlpsLink(SimTransport(sim), timeout_s=1.0).open()
    a, b = tiny_job(("white",)), tiny_job(("black",))
    link.send_job(a + b)
    assert sim.received == [a, b]
    link.wait_until_done(timeout_s=5.0, poll_s=0.0)
    assert [r.inks for r in sim.printed] == [["white"], ["black"]]


def test_render_and_pngs_written_atomically(tmp_path):
    pytest.importorskip("drivers.alps.decoder")
    pytest.importorskip("drivers.alps.film")
    from PIL import Image

    out = tmp_path / "prints"
    t = open_transport(f"sim://alps-md5500?out={out}")
    with AlpsLink(t, timeout_s=5.0) as link:
        link.send_job(tiny_job())
        link.wait_until_done(timeout_s=5.0, poll_s=0.0)
    (record,) = t.simulator.printed
    for kind, image in (("reflected", record.reflected), ("film", record.film)):
        assert image.ndim == 3 and image.shape[2] == 3 and np.isfinite(image).all()
        png = np.asarray(Image.open(record.paths[kind]))
        assert png.shape[:2] == image.shape[:2]
    assert sorted(p.name for p in out.iterdir()) == ["job-000-film.png", "job-000-reflected.png",
                                                     "printed.jsonl"]


def test_render_dpi_and_a_failing_render(monkeypatch):
    pytest.importorskip("drivers.alps.decoder")
    film = pytest.importorskip("drivers.alps.film")
    sim = SimulatedAlps(render=True, render_dpi=300)
    link = AlpsLink(SimTransport(sim), timeout_s=5.0).open()
    link.send_job(tiny_job(("white", "black"), width=16, rows=4))
    link.wait_until_done(timeout_s=5.0, poll_s=0.0)
    assert sim.printed[0].reflected.shape == (2, 8, 3) and sim.printed[0].film.shape == (2, 8, 3)

    def no_model(decoded, *args, **kw):
        raise ValueError("no optical model for ink 'metallic-gold'")
    monkeypatch.setattr(film, "render_film", no_model)
    link.send_job(tiny_job(("black",)))                  # printed, not rendered, says why
    link.wait_until_done(timeout_s=5.0, poll_s=0.0)
    assert sim.printed[1].film is None and "optical model" in sim.printed[1].render_error


def test_the_ledger_records_each_print_before_the_last_ack(tmp_path):
    """``out/printed.jsonl`` gets one fsynced line per started print, before the final ACK."""
    import hashlib

    from drivers.alps.simulator import LEDGER_NAME, read_ledger

    pytest.importorskip("drivers.alps.decoder")
    out = tmp_path / "prints"
    t = open_transport(f"sim://alps-md5500?out={out}&render=0")
    job = tiny_job()
    sim = t.simulator
    seen = []
    real_reply = sim._reply

    def reply(data, delay_s=0.0):       # when the final ACK is queued, the line is on disk
        seen.append(len(read_ledger(out)))
        real_reply(data, delay_s)

    sim._reply = reply
    with AlpsLink(t, timeout_s=5.0) as link:
        link.send_job(job)
        assert seen[-1] == 1
        link.wait_until_done(timeout_s=5.0, poll_s=0.0)
        link.send_job(job)
    lines = read_ledger(out)
    assert [ln["sha256"] for ln in lines] == [hashlib.sha256(job).hexdigest()] * 2
    assert [ln["outcome"] for ln in lines] == ["printed", "printed"]
    assert lines[0]["utc"].endswith("Z") and (out / LEDGER_NAME).read_text().count("\n") == 2


# ============================================================================ pictures when asked
def _print(t, job: bytes) -> None:
    link = AlpsLink(t, timeout_s=5.0).open()
    link.send_job(job)
    link.wait_until_done(timeout_s=5.0, poll_s=0.0)


def test_without_out_nothing_is_pictured(monkeypatch):
    """sim:// without out= decodes and prints but renders nothing (the field review measured
    3.2 GB and 12-29 s per layer when every sheet was rendered at full resolution)."""
    film = pytest.importorskip("drivers.alps.film")

    def boom(*args, **kw):
        raise AssertionError("rendered without being asked")
    monkeypatch.setattr(film, "render_reflected", boom)
    monkeypatch.setattr(film, "render_film", boom)
    t = open_transport("sim://alps-md5500")
    _print(t, tiny_job())
    (record,) = t.simulator.printed
    assert record.decoded is not None and record.reflected is None and record.film is None


def test_out_pictures_at_the_preview_dpi_and_render_dpi_full(tmp_path):
    """With out= the sheet is pictured at 150 dpi (square pixels) unless render_dpi says
    otherwise; render=1 pictures without writing files."""
    from PIL import Image

    from drivers.alps.simulator import PREVIEW_DPI

    plane = np.zeros((24, 48), bool)
    plane[4:16, 8:32] = True                      # 12 rows x 24 dots: a square at 1200 x 600
    job = encode_job(AlpsJob(1200, "ohp", "a4", 48, 24, [Pass("black", plane)]))
    t = open_transport(f"sim://alps-md5500?out={tmp_path}")
    _print(t, job)
    (record,) = t.simulator.printed
    f = 600 // PREVIEW_DPI                        # rows per pixel; twice as many dots across
    assert record.reflected.shape == (24 // f, 48 // (2 * f), 3)
    assert record.reflected.dtype == np.uint8
    dark = record.reflected.mean(axis=2) < 128
    assert dark.sum() == (12 // f) ** 2           # the square stays square
    png = np.asarray(Image.open(record.paths["reflected"]))
    assert np.array_equal(png, record.reflected)
    full = open_transport("sim://alps-md5500?render=1&render_dpi=full")
    _print(full, job)
    (record,) = full.simulator.printed
    assert record.reflected.shape == (24, 24, 3) and not record.paths   # 600 dpi, no files


def test_only_the_latest_sheets_keep_their_decoded_planes():
    """A long job holds the planes of the last KEEP_DECODED sheets only (packed, about 19 MB
    per 5-pass A4 sheet); the older records keep their bytes, which decode to the same planes."""
    from drivers.alps.decoder import decode_job
    from drivers.alps.simulator import KEEP_DECODED

    sim = SimulatedAlps(render=False)
    link = AlpsLink(SimTransport(sim), timeout_s=5.0).open()
    for n in range(KEEP_DECODED + 2):
        link.send_job(tiny_job(("black",), width=16, rows=4 + n))
        link.wait_until_done(timeout_s=5.0, poll_s=0.0)
    assert [r.decoded is not None for r in sim.printed] == [False] * 2 + [True] * KEEP_DECODED
    again = decode_job(sim.printed[0].data)
    assert [p.ink for p in again.passes] == sim.printed[0].inks == ["black"]
    np.testing.assert_array_equal(decode_job(sim.printed[-1].data).passes[0].plane,
                                  sim.printed[-1].decoded.passes[0].plane)
