"""The simulated ESC/P2 flatbed behind ``sim://escp2``: framing, decode, render, ledger, faults."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from drivers.escp2.decoder import crop
from drivers.escp2.encoder import Escp2Job, encode_job
from drivers.escp2.opcodes import remote_block, remote_bytes
from drivers.escp2.render import INK_TRANSMITTANCE, WHITE_REFLECTANCE, srgb_encode
from drivers.escp2.simulator import SimulatedEscp2, read_ledger
from drivers.transports import open_transport
from drivers.transports.errors import Disconnected, ShortWrite, TransportTimeout
from drivers.transports.sim import SimTransport

WHITE_CODE = 0x40    # a test value: the real white channel byte is unknown (unverified)


def make_job(seed: int = 0, *, shape=(20, 13), **kw) -> Escp2Job:
    rng = np.random.default_rng(seed)
    white = rng.integers(0, 4, shape).astype(np.uint8)
    white[:, :2] = 0                                             # no white: transparent there
    cyan = rng.integers(0, 4, shape).astype(np.uint8)
    cyan[white == 0] = 0
    cyan[0, 0] = 3                                              # the inked box starts at (0, 0)
    args = dict(planes={"white": white, "cyan": cyan}, white_code=WHITE_CODE, top_dots=4,
                left_dots=6, band_lines=8)
    args.update(kw)
    return Escp2Job(720, 720, **args)


def assert_printed_planes(record, job: Escp2Job) -> None:
    rows, cols = job.shape
    back = crop(record.decoded, job.top_dots, job.left_dots, rows, cols, inks=job.planes)
    for ink, plane in job.planes.items():
        np.testing.assert_array_equal(back[ink], plane, err_msg=ink)


def write_in_chunks(t, data: bytes, size: int) -> None:
    for i in range(0, len(data), size):
        t.write(data[i:i + size], 1.0)


# ============================================================================ through sim://
def test_sim_uri_prints_the_job_with_white_as_alpha():
    t = open_transport("sim://escp2?white_code=0x40", timeout_s=1)
    assert isinstance(t, SimTransport) and isinstance(t.simulator, SimulatedEscp2)
    sim = t.simulator
    assert sim.white_code == 0x40
    job = make_job()
    write_in_chunks(t, encode_job(job), 97)
    assert sim.rejected == [] and len(sim.printed) == 1 and sim.pending_job_bytes == b""
    rec = sim.printed[-1]
    assert_printed_planes(rec, job)
    assert rec.box == (job.top_dots, job.left_dots, *job.shape)
    alpha = rec.image[..., 3]
    np.testing.assert_allclose(alpha, job.planes["white"] / 3.0, atol=1e-6)
    assert (alpha[:, :2] == 0).all() and (alpha > 0).any()
    # a full cyan dot over full white: 0.9 * cyan transmittance, sRGB-encoded
    r, c = np.argwhere((job.planes["cyan"] == 3) & (job.planes["white"] == 3))[0]
    expected = srgb_encode(WHITE_REFLECTANCE * np.array(INK_TRANSMITTANCE["cyan"]))
    np.testing.assert_allclose(rec.image[r, c, :3], expected, atol=1e-6)
    t.close()


def test_a_read_waits_its_deadline_and_returns_nothing():
    t = open_transport("sim://escp2", timeout_s=1)
    assert t.drain() == b""
    start = time.monotonic()
    with pytest.raises(TransportTimeout):
        t.read(1, 0.05)
    assert 0.05 <= time.monotonic() - start < 0.5


def test_byte_by_byte_framing_two_jobs_and_a_standalone_remote_block():
    sim = SimulatedEscp2(white_code=WHITE_CODE, render=False)
    first = make_job(1)
    second = make_job(2, remote=False, pre_init=False)
    nozzle_check = remote_block(remote_bytes("NC", params=b"\x00\x00"))
    stream = encode_job(first) + nozzle_check + encode_job(second)
    for i in range(len(stream)):
        assert sim.host_write(stream[i:i + 1]) == 1
    assert sim.rejected == [] and len(sim.printed) == 2 and sim.pending_job_bytes == b""
    assert_printed_planes(sim.printed[0], first)
    assert_printed_planes(sim.printed[1], second)
    assert sim.printed[0].decoded.remote_commands == ["LD", "SN", "FP", "LD", "JE"]
    assert sim.printed[1].decoded.remote_commands == []
    assert sim.remote_log == [[("NC", b"\x00\x00")]]


def test_end_sequence_inside_raster_data_is_data():
    bits = np.unpackbits(np.frombuffer(b"\x80\x0c\x1b\x40\x11", np.uint8))
    plane = np.tile(bits, (3, 1))                                # literal 80 0C 1B 40 11
    job = Escp2Job(720, 720, {"black": plane}, bits=1, remote=False, pre_init=False)
    data = encode_job(job)
    assert data.count(b"\x0c\x1b@") > 1
    sim = SimulatedEscp2(render=False)
    sim.host_write(data[:data.index(b"\x0c\x1b@") + 3])          # a false end at a write boundary
    assert sim.printed == [] and sim.rejected == []
    sim.host_write(data[data.index(b"\x0c\x1b@") + 3:])
    assert len(sim.printed) == 1 and sim.rejected == []
    assert_printed_planes(sim.printed[0], job)


def test_out_folder_gets_png_and_ledger(tmp_path):
    from PIL import Image

    out = tmp_path / "prints"
    t = open_transport(f"sim://escp2-dcs1309?white_code=64&out={out}", timeout_s=1)
    data = encode_job(make_job(3))
    t.write(data, 1.0)
    rec = t.simulator.printed[-1]
    png = out / "job-000-printed.png"
    assert rec.paths["printed"] == png
    with Image.open(png) as im:
        assert im.mode == "RGBA" and im.size == (13, 20)
    (line,) = read_ledger(out)
    assert line["sha256"] == rec.sha256 and line["bytes"] == len(data)
    assert line["inks"] == ["white", "cyan"] and line["outcome"] == "printed"
    assert line["model"] == "escp2-dcs1309" and line["dpi"] == [720, 720]
    assert sorted(p.name for p in out.iterdir()) == ["job-000-printed.png", "printed.jsonl"]


# ============================================================================ rejections
def test_undecodable_job_is_rejected_and_the_next_one_prints():
    sim = SimulatedEscp2(white_code=WHITE_CODE, render=False)
    good = encode_job(make_job(4))
    bad = bytearray(good)
    at = bad.index(b"\x1b(v")                                  # in the raster section
    bad[at + 2] = ord("Z")                                     # unknown ESC ( Z
    sim.host_write(bytes(bad) + good)
    assert len(sim.rejected) == 1 and len(sim.printed) == 1
    assert f"offset {at} " in sim.rejected[0].message and "1b 28 5a" in sim.rejected[0].message
    assert sim.rejected[0].data == bytes(bad)
    sim.host_write(encode_job(make_job(5, white_code=0x41)))    # unknown colour byte 0x41
    assert "unknown colour byte 0x41" in sim.rejected[-1].message


def test_reject_fault_rejects_one_job():
    t = open_transport("sim://escp2?white_code=0x40&fault=reject&after=1&render=0")
    sim = t.simulator
    data = encode_job(make_job(6))
    for _ in range(3):
        t.write(data, 1.0)
    assert [r.index for r in sim.rejected] == [1] and "reject" in sim.rejected[0].message
    assert [r.index for r in sim.printed] == [0, 2]


# ============================================================================ faults
def test_cable_pulled_raises_disconnected_until_power_cycle():
    t = open_transport("sim://escp2?white_code=0x40&fault=cable_pulled&after=1&render=0")
    sim = t.simulator
    data = encode_job(make_job(7))
    t.write(data[:100], 1.0)
    with pytest.raises(Disconnected):
        t.write(data[100:], 1.0)
    assert not sim.connected and sim.printed == []
    assert len(sim.transfers[-1]) == (len(data) - 100) // 2      # half of it went out
    with pytest.raises(Disconnected):
        t.write(data, 1.0)
    with pytest.raises(Disconnected):
        t.read(1, 0.01)
    sim.power_cycle()
    assert sim.connected and sim.pending_job_bytes == b""
    t.write(data, 1.0)
    assert len(sim.printed) == 1 and sim.rejected == []


def test_stall_is_a_short_write():
    t = open_transport("sim://escp2?fault=stall&after=2&render=0")
    t.write(b"\x1b@", 1.0)
    t.write(b"\x1b(G\x01\x00\x01", 1.0)
    with pytest.raises(ShortWrite) as info:
        t.write(b"\x1b(U\x05\x00\x02\x02\x02\xa0\x05", 1.0)
    assert info.value.sent == 0
    assert t.simulator.stalled
    t.simulator.power_cycle()
    t.write(encode_job(make_job(8, planes={"cyan": np.ones((2, 2), np.uint8)})), 1.0)
    assert len(t.simulator.printed) == 1


def test_sim_uri_options_are_checked():
    with pytest.raises(ValueError, match="unknown simulator option"):
        open_transport("sim://escp2?colour=red")
    with pytest.raises(ValueError, match="unknown fault"):
        open_transport("sim://escp2?fault=explode")
    with pytest.raises(ValueError, match="white_code"):
        open_transport("sim://escp2?white_code=white")
    with pytest.raises(ValueError, match="already the colour byte"):
        open_transport("sim://escp2?white_code=0x02")
    with pytest.raises(ValueError, match="unknown simulated model"):
        open_transport("sim://escp3")
    assert type(open_transport("sim://alps-md5500?render=0").simulator).__name__ == "SimulatedAlps"


@pytest.mark.parametrize("query, named", [({"after": "x"}, "after='x'"), ({"after": "-1"}, "after='-1'"),
                                          ({"render": "maybe"}, "render='maybe'"),
                                          ({"white_code": "0x1ff"}, "white_code='0x1ff'"),
                                          ({"colour": "1"}, "unknown simulator option")])
def test_simulator_values_are_checked_and_the_parameter_named(query, named):
    from drivers.escp2.simulator import SimulatedEscp2

    with pytest.raises(ValueError, match=re.escape(named)):
        SimulatedEscp2.from_query("escp2", query)
