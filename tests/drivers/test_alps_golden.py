"""Golden bytes: tiny jobs written out by hand from the spec (alps-rgl.md 1.1, 1.2).

Each expected byte string is assembled from the spec's command list, not from the encoder, so
these tests pin the grammar: header order, row trimming, PackBits only when strictly shorter,
blank-row skips, compression-mode switches (reset at every pass), V only on the image's final
row and only when that row holds data (ppmtomd 1.6, spec 1.2), backfeeds between passes, the
0x80 flag on the last pass only, the single eject, and the multiPlane cassette list with one
barcode per pass (spec 1.1 item 5).
"""

from __future__ import annotations

import numpy as np
import pytest

from drivers.alps.decoder import RglError, decode_job
from drivers.alps.encoder import encode_job
from drivers.alps.job import AlpsJob, Pass
from drivers.alps.opcodes import TransferMode
from drivers.alps.packbits import packbits_encode


def hx(text: str) -> bytes:
    return bytes.fromhex(text)


def bits(*rows: str) -> np.ndarray:
    """Rows of '0'/'1' characters -> (rows, cols) bool plane."""
    return np.array([[c == "1" for c in r.replace(" ", "")] for r in rows], dtype=bool)


END = hx("1B 2A 72 43" "0C" "1B 25 00 58" "1B 65")  # end raster, eject, leave RGL, reset


def header(width: int, length: int, *, nul: bool = True, mode: int = 0x04,
           extra: str = "") -> bytes:
    return (hx("1B 25 80 41")                                   # enter RGL
            + hx("1B 2A 74 03 52") + (b"\x00" if nul else b"")  # 600 dpi (+ stray NUL)
            + hx("1B 26 6C 08 01 4D")                           # media OHP
            + hx("1B 26 6C 04 00 41")                           # paper A4
            + hx("1B 26 6C") + length.to_bytes(2, "little") + hx("50")   # page length
            + hx("1B 26 61") + width.to_bytes(2, "little") + hx("4D")    # page width
            + hx(extra)                                          # cassettes / shifts
            + hx("1B 1A 00 00 43")                               # curl correction: apply
            + hx("1B 2A 72") + bytes([mode]) + hx("55")          # transfer mode
            + hx("1B 2A 72 00 41"))                              # start raster


def passes_bytes(codes: list[int], rows: bytes) -> bytes:
    """Select (flag 0x80 on the last pass) + the same rows for each pass, backfeeds between."""
    out = b""
    for k, code in enumerate(codes):
        flag = 0x80 if k == len(codes) - 1 else 0x00
        out += (hx("1B 1A 00 00 0C") if k else b"") + bytes([0x1B, 0x1A, code, flag, 0x72]) + rows
    return out


# 16 x 3, two passes. White: row 0 = FF 00 -> trimmed to FF, raw (PackBits 00 FF is not
# shorter); row 1 blank; row 2 = 0C 0C, raw (FF 0C is not strictly shorter), after a skip of 1,
# sent with V (row 2 is the image's final row). Cyan: row 0 blank; row 1 = AA AA, sent with W
# (its last data row, but not the image's final row); row 2, the final row, is blank: no V.
WHITE_16x3 = bits("1111111100000000", "0000000000000000", "0000110000001100")
CYAN_16x3 = bits("0000000000000000", "1010101010101010", "0000000000000000")
GOLDEN_16x3 = (
    header(16, 3)
    + hx("1B 1A 0B 00 72")                       # select white, not last
    + hx("1B 2A 62 00 00 4D")                    # compression: raw (first data row)
    + hx("1B 2A 62 01 00 57 FF")                 # W, 1 byte
    + hx("1B 2A 62 01 00 59")                    # skip 1 blank row
    + hx("1B 2A 62 02 00 56 0C 0C")              # V, 2 bytes (0C is data here)
    + hx("1B 1A 00 00 0C")                       # backfeed
    + hx("1B 1A 01 80 72")                       # select cyan, last pass
    + hx("1B 2A 62 00 00 4D")                    # the mode starts unset again in a new pass
    + hx("1B 2A 62 01 00 59")
    + hx("1B 2A 62 02 00 57 AA AA")
    + END)


def job_16x3() -> AlpsJob:
    return AlpsJob(600, "ohp", "a4", 16, 3, [Pass("white", WHITE_16x3), Pass("cyan", CYAN_16x3)])


def test_two_pass_16x3_golden():
    assert encode_job(job_16x3()) == GOLDEN_16x3


def test_16x3_decodes_with_one_eject_despite_0c_bytes():
    assert GOLDEN_16x3.count(b"\x0c") == 4   # backfeed terminator, 2 row data bytes, the eject
    d = decode_job(GOLDEN_16x3)
    assert (d.ejects, d.backfeeds, d.stray_nul, d.reset) == (1, 1, True, True)
    assert [(p.ink, p.flag) for p in d.passes] == [("white", 0x00), ("cyan", 0x80)]
    assert (d.passes[0].plane == WHITE_16x3).all() and (d.passes[1].plane == CYAN_16x3).all()


# 64 x 6, one pass: PackBits / raw switching. Row 0 FF x 8 -> PackBits F9 FF; row 1 eight
# different bytes -> raw (PackBits would be 9); row 2 blank; row 3 seven 00 then 01 ->
# PackBits FA 00 00 01 after a skip of 1; row 4 F0 then zeros -> trimmed to F0, raw, W;
# row 5 (the final row) blank, never sent, so no V in this job.
ROWS_64 = [b"\xff" * 8, bytes.fromhex("123456789abcdef0"), bytes(8), bytes(7) + b"\x01",
           b"\xf0" + bytes(7), bytes(8)]
PLANE_64 = np.unpackbits(np.frombuffer(b"".join(ROWS_64), np.uint8).reshape(6, 8), axis=1) > 0
BODY_64 = (
    hx("1B 1A 00 80 72")                          # black, the only (so last) pass
    + hx("1B 2A 62 02 00 4D") + hx("1B 2A 62 02 00 57 F9 FF")
    + hx("1B 2A 62 00 00 4D") + hx("1B 2A 62 08 00 57 12 34 56 78 9A BC DE F0")
    + hx("1B 2A 62 02 00 4D") + hx("1B 2A 62 01 00 59") + hx("1B 2A 62 04 00 57 FA 00 00 01")
    + hx("1B 2A 62 00 00 4D") + hx("1B 2A 62 01 00 57 F0")
    + END)


@pytest.mark.parametrize("nul", [True, False])
def test_packbits_and_mode_switches_golden(nul):
    job = AlpsJob(600, "ohp", "a4", 64, 6, [Pass("black", PLANE_64)])
    data = encode_job(job, stray_nul=nul)
    assert data == header(64, 6, nul=nul) + BODY_64
    d = decode_job(data)
    assert d.stray_nul is nul and (d.passes[0].plane == PLANE_64).all()


def test_multiplane_header_cassettes_and_shift_golden():
    """Five inks: multiPlane, the cassette list (barcodes in print order), x shift > 0 sent,
    y shift 0 omitted; four backfeeds; the flag on the fifth pass only."""
    one = np.zeros((1, 8), bool)
    one[0, 0] = True                                              # 80
    inks = ["white", "cyan", "magenta", "yellow", "black"]
    job = AlpsJob(600, "ohp", "a4", 8, 1, [Pass(i, one) for i in inks],
                  transfer_mode=TransferMode.MULTI_PLANE, cassettes=[16, 3, 2, 1, 0], x_shift=100)
    row = hx("1B 2A 62 00 00 4D") + hx("1B 2A 62 01 00 56 80")
    expected = (header(8, 1, mode=0x08, extra="1B 26 6C 05 00 43 10 03 02 01 00"
                                             "1B 26 61 64 00 4C")
                + passes_bytes([0x0B, 0x01, 0x02, 0x03, 0x00], row) + END)
    assert encode_job(job) == expected
    d = decode_job(expected)
    assert d.cassettes == [16, 3, 2, 1, 0] and (d.x_shift, d.y_shift) == (100, 0)
    assert d.backfeeds == 4 and [p.flag for p in d.passes] == [0, 0, 0, 0, 0x80]


@pytest.mark.parametrize("row, packed", [
    (b"\xff" * 8, "F9 FF"),
    (bytes(7) + b"\x01", "FA 00 00 01"),
    (b"AB", "01 41 42"),
    (b"ABBB", "00 41 FE 42"),                     # a literal, then a repeat of 3
    (b"ABBC", "03 41 42 42 43"),                  # a pair inside a literal stays literal
    (b"\x07" * 128, "81 07"),
    (b"\x07" * 129, "82 07 FF 07"),               # never a repeat of one: 127 + 2
    (b"\x07" * 131, "81 07 FE 07"),
    (bytes(range(130)), "7F " + bytes(range(128)).hex(" ") + " 01 80 81"),
])
def test_packbits_golden(row, packed):
    assert packbits_encode(row) == hx(packed)


def test_two_white_passes_make_a_multiplane_job_listing_white_twice():
    """White twice, then C, M, Y: five passes, so multiPlane (ppmtomd counts passes, not
    cassettes), and the cassette list has one barcode per pass in print order: white (16 =
    0x10) twice, then cyan 3, magenta 2, yellow 1. The 2-row planes end in a blank row: no V."""
    two = np.zeros((2, 8), bool)
    two[0, :] = True                                              # FF, then a blank final row
    inks = ["white", "white", "cyan", "magenta", "yellow"]
    job = AlpsJob(600, "ohp", "a4", 8, 2, [Pass(i, two) for i in inks],
                  transfer_mode=TransferMode.MULTI_PLANE, cassettes=[16, 16, 3, 2, 1])
    row = hx("1B 2A 62 00 00 4D") + hx("1B 2A 62 01 00 57 FF")   # raw: PackBits 00 FF not shorter
    expected = (header(8, 2, mode=0x08, extra="1B 26 6C 05 00 43 10 10 03 02 01")
                + passes_bytes([0x0B, 0x0B, 0x01, 0x02, 0x03], row) + END)
    assert encode_job(job) == expected
    d = decode_job(expected)
    assert d.cassettes == [16, 16, 3, 2, 1] and [p.v_row for p in d.passes] == [None] * 5


@pytest.mark.parametrize("cassettes, match", [
    ([16, 3, 2, 1], "cassette list of its passes"),               # white listed once
    ([3, 16, 16, 2, 1], "cassette list of its passes"),           # not in print order
])
def test_the_encoder_writes_only_the_per_pass_cassette_list(cassettes, match):
    one = np.ones((1, 8), bool)
    inks = ["white", "white", "cyan", "magenta", "yellow"]
    job = AlpsJob(600, "ohp", "a4", 8, 1, [Pass(i, one) for i in inks],
                  transfer_mode=TransferMode.MULTI_PLANE, cassettes=cassettes)
    with pytest.raises(ValueError, match=match):
        encode_job(job)
    colour = AlpsJob(600, "ohp", "a4", 8, 1, [Pass(i, one) for i in inks])   # 5 in colourPlane
    with pytest.raises(ValueError, match="at most 4 passes"):
        encode_job(colour)


def test_the_decoder_takes_either_cassette_list_form_but_not_a_wrong_one():
    """A reader takes what real drivers send: one barcode per pass (ppmtomd) or one per
    cassette; a list naming a cassette no pass uses, or missing one, is refused."""
    one = np.ones((1, 8), bool)
    inks = ["white", "white", "cyan", "magenta", "yellow"]
    data = encode_job(AlpsJob(600, "ohp", "a4", 8, 1, [Pass(i, one) for i in inks],
                              transfer_mode=TransferMode.MULTI_PLANE,
                              cassettes=[16, 16, 3, 2, 1]))
    listed = hx("1B 26 6C 05 00 43 10 10 03 02 01")
    assert data.count(listed) == 1
    distinct = data.replace(listed, hx("1B 26 6C 04 00 43 10 03 02 01"))
    assert decode_job(distinct).cassettes == [16, 3, 2, 1]
    for bad in ("1B 26 6C 05 00 43 10 10 03 02 00", "1B 26 6C 03 00 43 10 03 02"):
        with pytest.raises(RglError, match="does not name the cassettes"):
            decode_job(data.replace(listed, hx(bad)))


def test_finish_lists_the_finish_ii_barcode_as_ppmtomd():
    """The glossy finish (select 0x0E) is listed as barcode 19 (Finish II), as ppmtomd 1.6
    lists it; 17 (the first Finish cassette) is only a status name."""
    from drivers.alps.encoder import cassette_list
    from drivers.alps.status import ink_for_barcode

    assert cassette_list(["white", "cyan", "magenta", "yellow", "finish"]) == [16, 3, 2, 1, 19]
    assert ink_for_barcode(19) == "finish" and ink_for_barcode(17) == "finish-1"
