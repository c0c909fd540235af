"""ESC/P2 encoder and decoder: hand-assembled bytes from the spec, round trips, rejections."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.escp2.decoder import Escp2DecodeError, crop, decode_job, tokenize
from drivers.escp2.encoder import Escp2Job, encode_job, job_summary, pack_rows
from drivers.escp2.opcodes import COLOR_CODES, INK_ORDER

WHITE_CODE = 0x40    # a test value: the real white channel byte is unknown (unverified)


def le32(v: int) -> bytes:
    return int(v).to_bytes(4, "little")


# The tiny job, written by hand from shared/specs/escp2.md: one cyan row [0, 3, 0, 1, 2] at
# 720 x 720 dpi, 2 bits, top_dots=1, left_dots=2 (page 2 x 7 dots).
TINY_RASTER = (b"\x1b($\x04\x00" + le32(3)                        # first inked column: 2 + 1
               + b"\x1bi\x02\x01\x02\x01\x00\x01\x00"            # cyan, comp 1, 2 bits, 1 B, 1 line
               + b"\x00\xc6"                                     # literal 1: 11 00 01 10
               + b"\r")
TINY_JOB = (b"\x1b@"
            + b"\x1b(G\x01\x00\x01"
            + b"\x1b(U\x05\x00\x02\x02\x02\xa0\x05"              # 1440/2 = 720 dpi, base 1440
            + b"\x1b(S\x08\x00" + le32(7) + le32(2)              # width, length in 1/720"
            + b"\x1b(V\x04\x00" + le32(1)
            + TINY_RASTER
            + b"\x0c\x1b@")
TINY_PLANE = np.array([[0, 3, 0, 1, 2]], np.uint8)


def tiny_job(**kw) -> Escp2Job:
    return Escp2Job(720, 720, {"cyan": TINY_PLANE}, top_dots=1, left_dots=2, **kw)


def offset_of(data: bytes, needle: bytes, nth: int = 0) -> int:
    at = -1
    for _ in range(nth + 1):
        at = data.index(needle, at + 1)
    return at


# ============================================================================ hand-assembled
def test_hand_assembled_tiny_job_decodes_to_the_plane():
    d = decode_job(TINY_JOB)
    assert (d.dpi_x, d.dpi_y, d.bits) == (720, 720, 2)
    assert (d.page_length_dots, d.page_width_dots) == (2, 7)
    expected = np.zeros((2, 7), np.uint8)
    expected[1, 2:7] = TINY_PLANE[0]
    assert list(d.planes) == ["cyan"]
    np.testing.assert_array_equal(d.planes["cyan"], expected)
    assert d.commands == ["reset", "graphics", "units", "paper_dimensions", "vertical_absolute",
                          "horizontal_absolute", "raster", "cr", "ff", "reset"]
    assert d.remote_commands == [] and not d.pre_init


def test_encoder_writes_exactly_the_hand_assembled_band():
    data = encode_job(tiny_job())
    assert data.count(b"\x1bi") == 1
    assert TINY_RASTER in data
    assert b"\x1b(V\x04\x00" + le32(1) + TINY_RASTER in data
    np.testing.assert_array_equal(crop(decode_job(data), 1, 2, 1, 5)["cyan"], TINY_PLANE)


def test_encoder_header_and_trailer_bytes_follow_the_spec():
    data = encode_job(tiny_job(sn_params=b"\x00\x01\x02", fp_margin=-80))
    pre_init = b"\x00\x00\x00\x1b\x01@EJL 1284.4\n@EJL     \n"
    remote_enter = b"\x1b(R\x08\x00\x00REMOTE1"
    head = (pre_init + b"\x1b@"
            + remote_enter + b"LD\x00\x00" + b"SN\x03\x00\x00\x01\x02" + b"FP\x03\x00\x00\xb0\xff"
            + b"\x1b\x00\x00\x00"
            + b"\x1b(G\x01\x00\x01"
            + b"\x1b(U\x05\x00\x02\x02\x02\xa0\x05"
            + b"\x1b(K\x02\x00\x00\x02"                              # colour
            + b"\x1b(i\x01\x00\x01" + b"\x1bU\x01" + b"\x1b(s\x01\x00\x00"   # printer weave
            + b"\x1b(e\x02\x00\x00\x10"                                 # variable dots
            + b"\x1b(C\x04\x00" + le32(2)
            + b"\x1b(c\x08\x00" + le32(0) + le32(2)
            + b"\x1b(S\x08\x00" + le32(7) + le32(2)
            + b"\x1b(D\x04\x00\x40\x38\x14\x14")           # 14400, raster pitch 14400/720 = 20
    assert data.startswith(head)
    assert data.endswith(b"\r\x0c\x1b@" + remote_enter + b"LD\x00\x00" + b"JE\x01\x00\x00"
                         + b"\x1b\x00\x00\x00")
    bare = encode_job(tiny_job(pre_init=False, remote=False))
    assert bare.startswith(b"\x1b@\x1b(G") and bare.endswith(b"\r\x0c\x1b@")


def test_rows_are_packbits_encoded_one_by_one():
    plane = np.tile(np.array([1, 0] * 8, np.uint8), (2, 1))          # each row: AA AA
    data = encode_job(Escp2Job(720, 720, {"black": plane}, bits=1, remote=False, pre_init=False,
                               weave="interleave", nozzle_pitch_dpi=720))   # one 2-line band
    # per row "FF AA" (a run of 2); the band as one string would have been "FD AA"
    assert b"\x1bi\x00\x01\x01\x02\x00\x02\x00" + b"\xff\xaa\xff\xaa" + b"\r" in data
    assert b"(K\x02\x00\x00\x01" in data                               # black only: grey mode


def test_empty_bands_are_skipped_with_a_relative_move():
    plane = np.zeros((4, 3), np.uint8)
    plane[0, 0] = plane[3, 2] = 1
    data = encode_job(Escp2Job(360, 720, {"magenta": plane}, bits=1, band_lines=1, top_dots=2,
                               remote=False, pre_init=False))
    assert data.count(b"\x1bi") == 2
    assert b"\x1b(V\x04\x00" + le32(2) in data and b"\x1b(v\x04\x00" + le32(3) in data
    d = decode_job(data)
    assert d.commands.count("vertical_relative") == 1
    assert [(b.y, b.x) for b in d.bands] == [(2, 0), (5, 2)]
    np.testing.assert_array_equal(crop(d, 2, 0, 4, 3)["magenta"], plane)


def test_pack_rows_msb_first():
    np.testing.assert_array_equal(pack_rows(np.array([[3, 0, 1, 2, 1]]), 2), [[0xC6, 0x40]])
    np.testing.assert_array_equal(pack_rows(np.array([[1, 0, 1, 1, 0, 0, 0, 0, 1]]), 1),
                                  [[0xB0, 0x80]])


# ============================================================================ round trips
def random_planes(rng, inks, shape, bits, empty_rows=()):
    planes = {}
    for ink in inks:
        a = rng.integers(0, 2 ** bits, shape).astype(np.uint8)
        a[rng.random(shape) < 0.4] = 0
        for r0, r1 in empty_rows:
            a[r0:r1] = 0
        planes[ink] = a
    return planes


CASES = [
    # bits, inks, shape, band_lines, top, left, dpi_x, dpi_y, white_first
    (2, ("white", "cyan", "magenta", "yellow", "black"), (40, 37), 8, 5, 3, 720, 720, True),
    (1, ("white", "black", "light-cyan"), (33, 13), 5, 0, 9, 1440, 720, False),
    (2, ("red", "light-black", "light-magenta"), (17, 1), 64, 11, 0, 360, 1440, True),
    (1, ("cyan",), (9, 250), 4, 2, 7, 720, 360, True),
    (2, ("white",), (21, 31), 3, 1, 1, 720, 720, False),
]


@pytest.mark.parametrize("bits, inks, shape, band_lines, top, left, dpi_x, dpi_y, white_first",
                         CASES)
@pytest.mark.parametrize("weave", ["printer", "interleave"])
def test_random_planes_roundtrip_bit_identically(bits, inks, shape, band_lines, top, left, dpi_x,
                                                 dpi_y, white_first, weave):
    rng = np.random.default_rng(sum(shape) + bits)
    empty = [(band_lines, min(shape[0], 3 * band_lines))]        # empty rows
    planes = random_planes(rng, inks, shape, bits, empty)
    job = Escp2Job(dpi_x, dpi_y, planes, bits=bits, white_code=WHITE_CODE, top_dots=top,
                   left_dots=left, band_lines=band_lines, white_first=white_first, weave=weave,
                   nozzle_pitch_dpi=180)                        # a 180 dpi head when interleaving
    d = decode_job(encode_job(job), white_code=WHITE_CODE)
    assert d.row_pitch == (dpi_y // 180 if weave == "interleave" else 1)
    assert all(b.lines == 1 for b in d.bands) if weave == "printer" else \
        max(b.lines for b in d.bands) <= band_lines
    assert (d.dpi_x, d.dpi_y, d.bits) == (dpi_x, dpi_y, bits)
    assert (d.page_length_dots, d.page_width_dots) == (top + shape[0], left + shape[1])
    back = crop(d, top, left, *shape, inks=inks)
    for ink in inks:
        np.testing.assert_array_equal(back[ink], planes[ink], err_msg=ink)
        full = d.planes.get(ink)
        if full is not None:                                     # nothing outside the window
            assert np.count_nonzero(full) == np.count_nonzero(planes[ink])
    assert d.overprinted_dots == 0
    for b in d.bands:                                           # no blank band is sent
        assert d.planes[b.ink][b.y:b.y + d.row_pitch * b.lines:d.row_pitch,
                               b.x:b.x + b.width].any()
    assert not any(b.y - top in range(*empty[0]) for b in d.bands if weave == "printer")
    # band order: white first or last within each band, colours in table order
    by_y: dict[int, list[str]] = {}
    for b in d.bands:
        by_y.setdefault(b.y, []).append(b.ink)
    for y, order in by_y.items():
        colours = [i for i in order if i != "white"]
        assert colours == [i for i in INK_ORDER if i in colours]
        if "white" in order and colours:
            assert order[0 if white_first else -1] == "white", (y, order)


def test_larger_page_and_all_zero_plane():
    planes = {"black": np.zeros((5, 6), np.uint8), "yellow": np.eye(5, 6, dtype=np.uint8) * 3}
    job = Escp2Job(720, 720, planes, top_dots=2, left_dots=1, page_width_dots=40,
                   page_length_dots=30)
    d = decode_job(encode_job(job))
    assert (d.page_length_dots, d.page_width_dots) == (30, 40)
    assert list(d.planes) == ["yellow"]                             # no band for a blank plane
    back = crop(d, 2, 1, 5, 6, inks=planes)
    for ink in planes:
        np.testing.assert_array_equal(back[ink], planes[ink])
    s = job_summary(job)
    assert s["inks"]["yellow"] == {"dots": 5, "levels": [0, 0, 5]}
    assert s["inks"]["black"]["dots"] == 0 and s["bytes"] == len(encode_job(job))


def test_empty_job_decodes_without_bands():
    d = decode_job(encode_job(Escp2Job(720, 720, {"cyan": np.zeros((3, 3), np.uint8)})))
    assert d.planes == {} and d.bits is None and d.bands == []


REMOTE_IR = b"\x1b(R\x08\x00\x00REMOTE1" + b"IR\x02\x00\x00\x03" + b"\x1b\x00\x00\x00"
D_720 = b"\x1b(D\x04\x00\x40\x38\x14\x14"                       # 14400, 20, 20: 1/720"


@pytest.mark.parametrize("edit, skipped", [
    ((b"\x1b@\x1b(G", b"\x1b@\x1b@\x1b(G"), []),                    # ESC @ twice at the start
    ((b"\x1b@\x1b(G", b"\x1b@" + REMOTE_IR + b"\x1b(G"), ["remote:IR"]),
    ((b"\x1b(S\x08\x00" + le32(7) + le32(2),
      b"\x1b(S\x08\x00" + le32(7) + le32(2) + b"\x1b(m\x01\x00\x03"), ["ESC(m"]),
    ((b"\x1b(S", D_720 + b"\x1b(C\x04\x00" + le32(2) + b"\x1b(S"), []),   # (D before (C
])
def test_what_real_drivers_send_decodes_the_same(edit, skipped):
    old, new = edit
    job = TINY_JOB.replace(old, new, 1)
    if b"REMOTE1" in job:                               # a job that opened remote mode closes it
        job += REMOTE_IR
    d = decode_job(job)
    np.testing.assert_array_equal(d.planes["cyan"], decode_job(TINY_JOB).planes["cyan"])
    assert d.skipped_names == skipped
    for c in d.skipped:                                 # each named where it starts
        assert job[c.offset:].startswith(b"IR" if c.name == "remote:IR" else b"\x1b(m")


@pytest.mark.parametrize("code, ink", [(0x08, "blue"), (0x30, "light-light-black"),
                                       (0x40, "black")])
def test_colour_bytes_real_drivers_send(code, ink):
    d = decode_job(TINY_JOB.replace(b"\x1bi\x02", b"\x1bi" + bytes([code])))
    assert list(d.planes) == [ink] and d.bands[0].color == code


def test_decoder_reads_the_other_layouts():
    """1-byte ESC(U (1/3600" units) and 2-byte (C/(S/(V forms, from the spec's syntax."""
    job = (b"\x1b@\x1b(G\x01\x00\x01" + b"\x1b(U\x01\x00\x05"          # 3600 / 5 = 720 dpi
           + b"\x1b(C\x02\x00\x03\x00" + b"\x1b(S\x04\x00\x08\x00\x03\x00"
           + b"\x1b(V\x02\x00\x02\x00" + b"\x1b($\x04\x00" + le32(4)
           + b"\x1bi\x04\x01\x01\x01\x00\x01\x00\x00\xf0\r\x0c\x1b@")
    d = decode_job(job)
    assert (d.dpi_x, d.dpi_y, d.bits, d.page_length_dots, d.page_width_dots) == (720, 720, 1, 3, 8)
    expected = np.zeros((3, 8), np.uint8)
    expected[2, 4:8] = 1
    np.testing.assert_array_equal(d.planes["yellow"], expected)


# ============================================================================ rejections
def test_unknown_byte_is_named_with_its_offset():
    bad = TINY_JOB.replace(b"\r\x0c", b"\r\x07\x0c")
    at = offset_of(bad, b"\r\x07") + 1
    with pytest.raises(Escp2DecodeError, match=rf"offset {at} .*unknown byte 0x07") as info:
        decode_job(bad)
    assert info.value.offset == at and not info.value.truncated
    assert "07 0c 1b 40" in str(info.value)                          # the hexdump


def test_unknown_command_and_bad_length():
    bad = TINY_JOB.replace(TINY_RASTER, TINY_RASTER + b"\x1b(Z\x01\x00\x00")
    with pytest.raises(Escp2DecodeError, match=r"unknown command 1b 28 5a .*raster section"
                       ) as info:
        decode_job(bad)
    assert info.value.offset == offset_of(TINY_JOB, TINY_RASTER) + len(TINY_RASTER)
    with pytest.raises(Escp2DecodeError, match=r"unknown command 1b 51 .*not length-prefixed"):
        decode_job(TINY_JOB.replace(b"\x1b(G", b"\x1bQ\x1b(G"))
    with pytest.raises(Escp2DecodeError, match=r"graphics: n16 = 2, expected 1"):
        decode_job(TINY_JOB.replace(b"\x1b(G\x01\x00\x01", b"\x1b(G\x02\x00\x01\x00"))
    with pytest.raises(Escp2DecodeError, match=r"graphics: parameters 02, expected 01"):
        decode_job(TINY_JOB.replace(b"\x1b(G\x01\x00\x01", b"\x1b(G\x01\x00\x02"))


def test_every_truncation_is_reported_as_truncated():
    data = encode_job(tiny_job())
    for cut in range(len(data)):
        with pytest.raises(Escp2DecodeError) as info:
            decode_job(data[:cut])
        assert info.value.truncated, (cut, str(info.value))
        assert info.value.offset <= cut


def test_packbits_overrun_names_the_control_byte():
    bad = TINY_RASTER.replace(b"\x00\xc6", b"\x01\xc6\xc6")            # literal of 2 into 1 byte
    job = TINY_JOB.replace(TINY_RASTER, bad)
    at = offset_of(job, b"\x01\xc6\xc6")
    with pytest.raises(Escp2DecodeError, match=rf"offset {at} .*PackBits overrun") as info:
        decode_job(job)
    assert info.value.offset == at and not info.value.truncated
    with pytest.raises(Escp2DecodeError, match="0x80"):
        decode_job(TINY_JOB.replace(b"\x00\xc6", b"\x80\xc6"))


def test_unknown_colour_byte_is_named_unless_it_is_the_white_code():
    job = TINY_JOB.replace(b"\x1bi\x02", b"\x1bi\x41")
    with pytest.raises(Escp2DecodeError, match="unknown colour byte 0x41") as info:
        decode_job(job)
    assert info.value.offset == offset_of(job, b"\x1bi")
    assert list(decode_job(job, white_code=0x41).planes) == ["white"]
    assert decode_job(job, white_code=0x41).notes == []
    with pytest.raises(ValueError, match="already the colour byte of 'cyan'"):
        decode_job(TINY_JOB, white_code=COLOR_CODES["cyan"])


@pytest.mark.parametrize("edit, match", [
    ((b"\x1b(G\x01\x00\x01", b"\x1b(G\x01\x00\x01\x1b(G\x01\x00\x01"),
     r"graphics repeated \(first at offset 2\)"),
    ((b"\x1b(S\x08\x00" + le32(7), b"\x1b(S\x08\x00" + le32(5)), "outside the page"),
    ((b"\x0c\x1b@", b"\x0c\x1b@\x0d"), "after the end of the job"),
    ((b"\x1bi\x02\x01", b"\x1bi\x02\x00"), "compression 0"),
    ((b"\x1bi\x02\x01\x02", b"\x1bi\x02\x01\x03"), "bits = 3"),
    ((b"\x1b@\x1b(G", b"\x1b(G"), "starts with the pre-init or ESC @"),
    ((b"\x1b@\x1b(G", b"\x1b@\x1b(R\x08\x00\x00REMOTE1xx\x00\x00\x1b\x00\x00\x00\x1b(G"),
     "expected two capital letters"),
    ((b"\x1b(S", b"\x1b@\x1b(S"), "reset not allowed in the setup section"),
    ((b"\x1b(G\x01", b"\x1b(G\x02"), r"graphics: n16 = 2, expected 1"),
    ((b"\x1b(S\x08\x00", b"\x1b(R\x08\x00\x00REMOTE1LD\x00\x00\x1b\x00\x00\x00\x1b(S\x08\x00"),
     "remote mode only after ESC @ and before ESC[(]G"),
])
def test_grammar_violations(edit, match):
    old, new = edit
    assert old in TINY_JOB
    with pytest.raises(Escp2DecodeError, match=match):
        decode_job(TINY_JOB.replace(old, new, 1))


def test_remote_job_must_close_its_remote_block():
    data = encode_job(tiny_job())
    cut = data.rindex(b"\x1b(R")
    with pytest.raises(Escp2DecodeError, match="before its closing remote block") as info:
        decode_job(data[:cut])
    assert info.value.truncated
    assert [t.name for t in tokenize(data)][-4:] == ["remote_enter", "LD", "JE", "remote_exit"]


# ============================================================================ encoder checks
@pytest.mark.parametrize("kw, match", [
    ({"planes": {"orange": np.zeros((2, 2), np.uint8)}}, "unknown ink 'orange'"),
    ({"planes": {"white": np.zeros((2, 2), np.uint8)}}, "needs white_code"),
    ({"planes": {"white": np.zeros((2, 2), np.uint8)}, "white_code": 0x02},
     "already the colour byte of 'cyan'"),
    ({"planes": {"cyan": np.full((2, 2), 4, np.uint8)}}, r"values must be 0..3"),
    ({"planes": {"cyan": np.full((2, 2), 2, np.uint8)}, "bits": 1}, r"values must be 0..1"),
    ({"planes": {"cyan": np.zeros((2, 2), np.uint8), "black": np.zeros((2, 3), np.uint8)}},
     "same shape"),
    ({"dpi_x": 1000}, "dpi_x must divide 1440"),
    ({"dpi_y": 30}, "dpi_y must divide 1440"),
    ({"bits": 4}, "bits must be 1"),
    ({"planes": {}}, "at least one plane"),
    ({"band_lines": 0}, "band_lines"),
    ({"page_width_dots": 1}, "smaller than the planes"),
])
def test_encoder_rejects_bad_jobs(kw, match):
    args = {"dpi_x": 720, "dpi_y": 720, "planes": {"cyan": np.zeros((2, 2), np.uint8)}, **kw}
    with pytest.raises(ValueError, match=match):
        encode_job(Escp2Job(**args))
