"""ESC/P2 streams shaped like the ones real drivers send (Gutenprint 5.3.4: R1800, R2400, Pro 4880).

No capture is on disk, so each stream is assembled here byte by byte from
``shared/specs/escp2.md``, independently of :mod:`drivers.escp2.encoder`, with the structure the
field review found in the real ones: the pre-init with its own ``ESC @`` and then a second
``ESC @`` (byte 29); remote commands the decoder does not know (``IR EX PP MI PH IK``) beside
``SN``, ``LD`` and ``JE``; ``ESC(m``; ``(D`` right after ``(e``, before ``(C``; the head's true
nozzle pitch (180 dpi) with interleaved passes (R1800, R2400; the R2400 also pads short passes
with blank rows, as Gutenprint does) or printer weave with 1-line bands (Pro 4880); and the
colour bytes 0x08 (blue), 0x30 (light-light black) and 0x40 (black on subchannel 4, the R1800's
K). The truth is the small random planes each stream is built from.
"""

from __future__ import annotations

import numpy as np
import pytest

from drivers.escp2.decoder import Escp2DecodeError, decode_job
from drivers.escp2.render import INK_TRANSMITTANCE, WHITE_REFLECTANCE, srgb_encode
from drivers.escp2.simulator import SimulatedEscp2, read_ledger

REMOTE_ENTER = b"\x1b(R\x08\x00\x00REMOTE1"
REMOTE_EXIT = b"\x1b\x00\x00\x00"
#: The spec's pre-init (ending in its own ESC @), then the second ESC @ real drivers send.
PREAMBLE = b"\x00\x00\x00\x1b\x01@EJL 1284.4\n@EJL     \n\x1b@" + b"\x1b@"


def le16(v: int) -> bytes:
    return int(v).to_bytes(2, "little")


def le32(v: int) -> bytes:
    return int(v).to_bytes(4, "little")


def paren(letter: bytes, params: bytes) -> bytes:
    """``ESC ( letter n16 params``."""
    return b"\x1b(" + letter + le16(len(params)) + params


def remote(name: bytes, params: bytes = b"") -> bytes:
    """A remote command: two letters + n16 + params."""
    return name + le16(len(params)) + params


def pack(values, bits: int) -> bytes:
    """Dot values packed MSB first (the leftmost pixel in the high bits)."""
    per, out = 8 // bits, bytearray()
    for start in range(0, len(values), per):
        byte = 0
        for k, v in enumerate(values[start:start + per]):
            byte |= int(v) << (8 - bits * (k + 1))
        out.append(byte)
    return bytes(out)


def literal(row: bytes) -> bytes:
    """PackBits as literal runs only (control n-1, then n bytes, n <= 128)."""
    return b"".join(bytes([len(row[i:i + 128]) - 1]) + row[i:i + 128]
                    for i in range(0, len(row), 128))


def band(color: int, rows, bits: int = 2, blank_rows: int = 0) -> bytes:
    """``ESC i color 01 bits bytes16 lines16`` + PackBits rows + CR; ``blank_rows`` all-zero rows
    at the end, each as one repeat run (Gutenprint's padding of short passes)."""
    packed = [pack(r, bits) for r in rows]
    nbytes = len(packed[0])
    data = b"".join(literal(p) for p in packed)
    data += bytes([257 - nbytes, 0]) * blank_rows
    return (b"\x1bi" + bytes([color, 1, bits]) + le16(nbytes) + le16(len(rows) + blank_rows)
            + data + b"\r")


class Stream:
    """A stream and what it must decode to."""

    def __init__(self, name: str, data: bytes, planes: dict, shape, dpi, pitches, weave,
                 skipped, top=0):
        self.name, self.data, self.planes, self.shape = name, data, planes, shape
        self.dpi, self.pitches, self.weave = dpi, pitches, weave
        self.skipped, self.top = skipped, top


def truth(rng, inks, rows: int, cols: int) -> dict[str, np.ndarray]:
    out = {}
    for ink in inks:
        a = rng.integers(0, 4, (rows, cols)).astype(np.uint8)
        a[rng.random((rows, cols)) < 0.3] = 0
        out[ink] = a
    return out


def interleaved_raster(image: dict, codes: dict, *, x0: int, pitch: int, nozzles: int,
                       blank_rows: int = 0, home_ink: str | None = None) -> bytes:
    """Interleaved passes, as drivers fill 720 rows per inch with a 180 dpi head: pass k of a
    group prints rows k, k + pitch, ... (``nozzles`` rows), then ``ESC(v 1`` to the next pass;
    after ``pitch`` passes, ``ESC(v`` to the next group. ``home_ink`` is sent from column 0
    without ``ESC($`` (drivers omit it at position 0: CR put the head there)."""
    rows = next(iter(image.values())).shape[0]
    out, y = [], 0
    for group in range(0, rows, pitch * nozzles):
        for k in range(pitch):
            first = group + k
            if first >= rows:
                break
            if first != y:
                out.append(paren(b"v", le32(first - y)))
                y = first
            for ink, code in codes.items():
                picked = image[ink][first:group + pitch * nozzles:pitch]
                if ink == home_ink:
                    lines = [[0] * x0 + list(r) for r in picked]
                else:
                    out.append(paren(b"$", le32(x0)))
                    lines = [list(r) for r in picked]
                out.append(band(code, lines, blank_rows=blank_rows))
    return b"".join(out)


def page(plane_rows: int, plane_cols: int, image: dict, top: int, left: int, step: int = 1):
    """Full-page planes: the image's rows from ``top``, its columns from ``left`` every
    ``step`` columns."""
    out = {}
    for ink, a in image.items():
        p = np.zeros((plane_rows, plane_cols), np.uint8)
        p[top:top + a.shape[0], left:left + step * a.shape[1]:step] = a
        out[ink] = p
    return out


def r1800() -> Stream:
    """720 x 720 dpi, 180 dpi head (4 rows apart), 3 nozzles per pass, top margin 2 rows."""
    rng = np.random.default_rng(1800)
    codes = {"black": 0x40, "cyan": 0x02, "magenta": 0x01, "yellow": 0x04, "red": 0x07,
             "blue": 0x08}
    image = truth(rng, codes, 12, 16)
    head = (PREAMBLE
            + REMOTE_ENTER + remote(b"SN", b"\x00\x00\x00") + remote(b"IR", b"\x00\x03")
            + remote(b"EX", b"\x00\x00\x00\x00\x05\x00") + remote(b"PP", b"\x00\x01\x00")
            + remote(b"MI", b"\x00\x01\x00\x00") + REMOTE_EXIT
            + b"\x1b(G\x01\x00\x01"
            + b"\x1b(U\x05\x00\x02\x02\x02\xa0\x05"        # page, vertical, horizontal 1/720"
            + b"\x1b(K\x02\x00\x00\x02"
            + b"\x1b(i\x01\x00\x00"                         # no printer weave
            + b"\x1bU\x00"
            + b"\x1b(e\x02\x00\x00\x11"                     # variable dots
            + b"\x1b(D\x04\x00\x40\x38\x50\x14"             # 14400, 80 (1/180"), 20 (1/720")
            + b"\x1b(C\x04\x00" + le32(16)
            + b"\x1b(c\x08\x00" + le32(2) + le32(16)
            + b"\x1b(S\x08\x00" + le32(24) + le32(16)
            + b"\x1b(m\x01\x00\x03")
    raster = interleaved_raster(image, codes, x0=4, pitch=4, nozzles=3, home_ink="cyan")
    tail = (b"\x0c\x1b@" + REMOTE_ENTER + remote(b"IR", b"\x00\x02") + remote(b"LD")
            + remote(b"JE", b"\x00") + REMOTE_EXIT)
    return Stream("R1800", head + raster + tail, page(16, 24, image, 2, 4), (16, 24),
                  (720, 720), (4, 1), 0,
                  ["remote:IR", "remote:EX", "remote:PP", "remote:MI", "ESC(m"], top=2)


def r2400() -> Stream:
    """1440 x 720 dpi, ``(D`` on the 28800 base (160: 1/180" rows, 20: 1/1440" pixels), 2
    nozzles per pass padded to 3 with a blank row (which may fall below the page)."""
    rng = np.random.default_rng(2400)
    codes = {"black": 0x00, "light-black": 0x10, "light-light-black": 0x30,
             "light-cyan": 0x12, "light-magenta": 0x11, "yellow": 0x04}
    image = truth(rng, codes, 8, 24)
    head = (PREAMBLE
            + REMOTE_ENTER + remote(b"SN", b"\x00\x00\x00") + remote(b"IR", b"\x00\x03")
            + remote(b"PH", b"\x00\x00") + remote(b"IK", b"\x00\x02") + REMOTE_EXIT
            + b"\x1b(G\x01\x00\x01"
            + b"\x1b(U\x05\x00\x04\x04\x02\x40\x0b"        # base 2880: 1/720, 1/720, 1/1440
            + b"\x1b(K\x02\x00\x00\x02"
            + b"\x1b(i\x01\x00\x00"
            + b"\x1bU\x01" + b"\x1b(s\x01\x00\x02"
            + b"\x1b(e\x02\x00\x00\x10"
            + b"\x1b(D\x04\x00\x80\x70\xa0\x14"             # 28800, 160, 20
            + b"\x1b(C\x04\x00" + le32(10)
            + b"\x1b(c\x08\x00" + le32(0) + le32(10)
            + b"\x1b(S\x08\x00" + le32(20) + le32(10)       # 20/720" = 40 dots at 1440 dpi
            + b"\x1b(m\x01\x00\x01")
    raster = interleaved_raster(image, codes, x0=8, pitch=4, nozzles=2, blank_rows=1)
    tail = (b"\x0c\x1b@" + REMOTE_ENTER + remote(b"IR", b"\x00\x02") + remote(b"LD")
            + remote(b"JE", b"\x00") + REMOTE_EXIT)
    return Stream("R2400", head + raster + tail, page(10, 40, image, 0, 8), (10, 40),
                  (1440, 720), (4, 1), 0,
                  ["remote:IR", "remote:PH", "remote:IK", "ESC(m"])


def pro4880() -> Stream:
    """720 x 720 dpi under printer weave: ``(i 01``, ``(D`` at the raster pitch, 1-line bands,
    ``ESC(v 1`` between rows."""
    rng = np.random.default_rng(4880)
    codes = {"black": 0x00, "light-black": 0x10, "light-light-black": 0x30, "cyan": 0x02,
             "magenta": 0x01, "yellow": 0x04}
    image = truth(rng, codes, 6, 12)
    head = (PREAMBLE
            + REMOTE_ENTER + remote(b"SN", b"\x00\x00\x00") + remote(b"PP", b"\x00\x03\x00")
            + remote(b"EX", b"\x00\x00\x00\x00\x05\x00") + remote(b"IK", b"\x00\x01")
            + REMOTE_EXIT
            + b"\x1b(G\x01\x00\x01"
            + b"\x1b(U\x05\x00\x02\x02\x02\xa0\x05"
            + b"\x1b(K\x02\x00\x00\x02"
            + b"\x1b(i\x01\x00\x01"                         # printer weave
            + b"\x1bU\x00"
            + b"\x1b(e\x02\x00\x00\x12"
            + b"\x1b(D\x04\x00\x40\x38\x14\x14"             # 14400, 20, 20: the raster pitch
            + b"\x1b(C\x04\x00" + le32(8)
            + b"\x1b(c\x08\x00" + le32(1) + le32(8)
            + b"\x1b(S\x08\x00" + le32(16) + le32(8)
            + b"\x1b(m\x01\x00\x02")
    rows = []
    for r in range(6):
        if r:
            rows.append(paren(b"v", le32(1)))
        for ink, code in codes.items():
            rows.append(paren(b"$", le32(2)) + band(code, [list(image[ink][r])]))
    tail = (b"\x0c\x1b@" + REMOTE_ENTER + remote(b"IR", b"\x00\x02") + remote(b"LD")
            + remote(b"JE", b"\x00") + REMOTE_EXIT)
    return Stream("Pro 4880", head + b"".join(rows) + tail, page(8, 16, image, 1, 2), (8, 16),
                  (720, 720), (1, 1), 1,
                  ["remote:PP", "remote:EX", "remote:IK", "ESC(m", "remote:IR"], top=1)


STREAMS = [r1800(), r2400(), pro4880()]
IDS = [s.name for s in STREAMS]


def test_the_streams_have_the_structure_of_the_real_ones():
    for s in STREAMS:
        assert s.data.index(b"\x1b@", 28) == 29                     # the second ESC @
        assert s.data.index(b"\x1b(D") < s.data.index(b"\x1b(C")    # (D before (C
        assert b"\x1b(m\x01\x00" in s.data and s.data.endswith(b"JE\x01\x00\x00" + REMOTE_EXIT)
    blob = b"".join(s.data for s in STREAMS)
    for name in (b"IR", b"EX", b"PP", b"MI", b"PH", b"IK", b"JE"):
        assert name in blob
    colours = {b.ink: b for s in STREAMS for b in decode_job(s.data).bands}
    assert {colours["blue"].color, colours["light-light-black"].color} == {0x08, 0x30}


@pytest.mark.parametrize("stream", STREAMS, ids=IDS)
def test_decoder_reads_the_stream(stream):
    d = decode_job(stream.data)
    assert d.pre_init and (d.dpi_x, d.dpi_y, d.bits) == (*stream.dpi, 2)
    assert (d.page_length_dots, d.page_width_dots) == stream.shape
    assert (d.row_pitch, d.column_pitch) == stream.pitches and d.microweave == stream.weave
    assert d.top_margin_dots == stream.top
    assert set(d.planes) == set(stream.planes)
    for ink, plane in stream.planes.items():
        np.testing.assert_array_equal(d.planes[ink], plane, err_msg=ink)
    assert d.overprinted_dots == 0
    assert d.skipped_names == stream.skipped                        # what was skipped, said
    assert [c.params for c in d.skipped if c.name == "ESC(m"] == [stream.data[
        stream.data.index(b"\x1b(m") + 5:stream.data.index(b"\x1b(m") + 6]]
    assert d.remote_commands[-2:] == ["LD", "JE"]


def test_r1800_black_is_byte_0x40_on_subchannel_4():
    d = decode_job(STREAMS[0].data)
    assert {b.color for b in d.bands if b.ink == "black"} == {0x40}
    # the bands of a pass land 4 rows apart: a 3-line band covers rows y, y + 4, y + 8
    first = d.bands[0]
    assert (first.y, first.lines, d.row_pitch) == (2, 3, 4)


def expected_picture(planes: dict[str, np.ndarray]):
    """The nominal preview, computed from the truth: 0.9 * prod(1 - c (1 - t)), alpha = the
    largest coverage; cropped to the inked box."""
    any_dot = np.logical_or.reduce([p > 0 for p in planes.values()])
    rows, cols = np.flatnonzero(any_dot.any(axis=1)), np.flatnonzero(any_dot.any(axis=0))
    box = (int(rows[0]), int(cols[0]), int(rows[-1] - rows[0] + 1), int(cols[-1] - cols[0] + 1))
    window = (slice(box[0], box[0] + box[2]), slice(box[1], box[1] + box[3]))
    light = np.full((box[2], box[3], 3), WHITE_REFLECTANCE)
    alpha = np.zeros((box[2], box[3]))
    for ink, p in planes.items():
        c = p[window].astype(np.float64) / 3.0
        light = light * (1.0 - c[..., None] * (1.0 - np.asarray(INK_TRANSMITTANCE[ink])))
        alpha = np.maximum(alpha, c)
    return box, np.dstack([srgb_encode(light), alpha])


def test_simulator_prints_and_renders_all_three(tmp_path):
    sim = SimulatedEscp2(out=tmp_path)
    stream = b"".join(s.data for s in STREAMS)
    for start in range(0, len(stream), 37):                         # writes split anywhere
        sim.host_write(stream[start:start + 37])
    assert [r.message for r in sim.rejected] == []
    assert len(sim.printed) == 3 and sim.pending_job_bytes == b""
    ledger = read_ledger(tmp_path)
    for s, record, line in zip(STREAMS, sim.printed, ledger):
        box, picture = expected_picture(s.planes)
        assert record.box == box
        np.testing.assert_allclose(record.image, picture, atol=1e-5, err_msg=s.name)
        assert (tmp_path / f"job-{record.index:03d}-printed.png").is_file()
        assert line["skipped"] == s.skipped and line["dpi"] == list(s.dpi)


def test_an_unknown_command_between_bands_is_still_refused():
    data = STREAMS[0].data
    at = data.index(b"\r", data.index(b"\x1bi")) + 1                # after the first band
    bad = data[:at] + b"\x1b(Z\x02\x00\x00\x00" + data[at:]
    with pytest.raises(Escp2DecodeError, match=r"unknown command 1b 28 5a \(ESC\(Z\) in the "
                                               r"raster section") as info:
        decode_job(bad)
    assert info.value.offset == at


def test_white_code_0x40_reads_the_r1800_black_as_white_and_says_so():
    d = decode_job(STREAMS[0].data, white_code=0x40)
    assert "black" not in d.planes
    np.testing.assert_array_equal(d.planes["white"], STREAMS[0].planes["black"])
    (note,) = d.notes
    assert "0x40" in note and "R1800" in note and "prints black" in note
    assert decode_job(STREAMS[1].data, white_code=0x40).notes == []   # no 0x40 band there


def test_a_rejected_stream_takes_its_own_closing_remote_block():
    """After bytes that do not even tokenize, the simulator skips to the job's ``FF ESC @`` and
    the remote block behind it (here ``IR LD JE``, not the encoder's trailer), so the next job
    prints and no stray remote block is executed."""
    data = STREAMS[0].data
    at = data.index(b"\r", data.index(b"\x1bi")) + 1
    bad = data[:at] + b"\x07" + data[at:]
    sim = SimulatedEscp2(render=False)
    stream = bad + STREAMS[2].data
    for start in range(0, len(stream), 5):
        sim.host_write(stream[start:start + 5])
    assert len(sim.rejected) == 1 and sim.rejected[0].data == bad
    message = sim.rejected[0].message
    assert f"offset {at} " in message and "unknown byte 0x07" in message
    assert [r.decoded.skipped_names for r in sim.printed] == [STREAMS[2].skipped]
    assert sim.remote_log == [] and sim.pending_job_bytes == b""
