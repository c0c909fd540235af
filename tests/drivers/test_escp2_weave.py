"""ESC/P2 encoder against what Epson heads take: the weave and ``(D``, ``JE``, ``(e``, white.

Each stream is read back by the independent decoder, which places band rows at the ``(D``
pitch, and the exact bytes are checked against ``shared/specs/escp2.md`` where they are short.
"""

from __future__ import annotations

import numpy as np
import pytest

from drivers.escp2.decoder import crop, decode_job, tokenize
from drivers.escp2.encoder import Escp2Job, encode_job
from drivers.escp2.white import unverified_white_message, white_code_hazard

REMOTE_ENTER = b"\x1b(R\x08\x00\x00REMOTE1"


def le32(v: int) -> bytes:
    return int(v).to_bytes(4, "little")


def planes_of(seed: int, shape, inks=("cyan", "black")) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    out = {}
    for ink in inks:
        a = rng.integers(0, 4, shape).astype(np.uint8)
        a[rng.random(shape) < 0.3] = 0
        out[ink] = a
    return out


def params(data: bytes, name: str) -> tuple:
    (t,) = [t for t in tokenize(data) if t.name == name]
    return t.values


# ============================================================================ the weave
def test_printer_weave_by_default_declares_the_raster_pitch_and_sends_1_line_bands():
    planes = planes_of(1, (30, 17))
    # band_lines = 90, as the DCS profile gives: printer weave does not use it
    data = encode_job(Escp2Job(720, 720, planes, band_lines=90, top_dots=3, left_dots=2))
    assert params(data, "microweave") == (1,)                       # (i 01: printer weave
    assert params(data, "raster_resolution") == (14400, 20, 20)     # the 1/720" raster pitch
    bands = [t for t in tokenize(data) if t.name == "raster"]
    assert bands and all(t.values[4] == 1 for t in bands)           # 1-line bands only
    d = decode_job(data)
    assert d.row_pitch == 1 and d.microweave == 1
    back = crop(d, 3, 2, 30, 17, inks=planes)
    for ink, plane in planes.items():
        np.testing.assert_array_equal(back[ink], plane, err_msg=ink)


@pytest.mark.parametrize("dpi_y, nozzles", [(720, 90), (720, 3), (1440, 5), (360, 4)])
def test_interleave_declares_the_heads_nozzle_pitch_and_fills_the_rows(dpi_y, nozzles):
    """A 180 dpi head (the R1800's and R2400's): ``(D 14400 80``, passes s = dpi_y / 180 rows
    apart, each row printed exactly once."""
    planes = planes_of(dpi_y + nozzles, (45, 13))
    job = Escp2Job(720, dpi_y, planes, weave="interleave", nozzle_pitch_dpi=180,
                   band_lines=nozzles, top_dots=1)
    data = encode_job(job)
    assert params(data, "microweave") == (0,)
    assert params(data, "raster_resolution") == (14400, 80, 20)     # 1/180" nozzles, 1/720" dots
    d = decode_job(data)
    s = dpi_y // 180
    assert d.row_pitch == s and d.overprinted_dots == 0
    back = crop(d, 1, 0, 45, 13, inks=planes)
    for ink, plane in planes.items():
        np.testing.assert_array_equal(back[ink], plane, err_msg=ink)
    assert max(b.lines for b in d.bands) <= nozzles
    # the passes: group g of s * nozzles rows, pass k at row g + k, moving down only
    starts = sorted({b.y - 1 for b in d.bands})
    group = s * nozzles
    assert all((y % group) < s for y in starts)
    assert [b.y for b in d.bands] == sorted(b.y for b in d.bands)


def test_interleaved_passes_byte_by_byte():
    """4 rows at 720 dpi, a 360 dpi head, 2 nozzles: rows 0 and 2, then ``ESC(v 1``, rows 1
    and 3 (1-bit, each row one PackBits literal)."""
    rows = [0b10000000, 0b01000000, 0b00100000, 0b00010000]
    plane = np.unpackbits(np.array(rows, np.uint8)[:, None], axis=1)
    data = encode_job(Escp2Job(720, 720, {"black": plane}, bits=1, weave="interleave",
                               nozzle_pitch_dpi=360, band_lines=2, remote=False, pre_init=False))
    assert b"\x1b(D\x04\x00\x40\x38\x28\x14" in data                 # 14400, 40 (1/360"), 20
    raster = (b"\x1b(V\x04\x00" + le32(0)
              + b"\x1b($\x04\x00" + le32(0) + b"\x1bi\x00\x01\x01\x01\x00\x02\x00"
              + b"\x00\x80" + b"\x00\x20" + b"\r"
              + b"\x1b(v\x04\x00" + le32(1)
              + b"\x1b($\x04\x00" + le32(1) + b"\x1bi\x00\x01\x01\x01\x00\x02\x00"
              + b"\x00\x80" + b"\x00\x20" + b"\r"                    # columns 1..: 1000 / 0010
              + b"\x0c\x1b@")
    assert data.endswith(raster)
    np.testing.assert_array_equal(decode_job(data).planes["black"], plane)


@pytest.mark.parametrize("kw, match", [
    ({"weave": "interleave"}, "needs nozzle_pitch_dpi"),
    ({"weave": "interleave", "nozzle_pitch_dpi": 7}, "must divide dpi_y"),
    ({"weave": "interleave", "nozzle_pitch_dpi": 50}, "must divide dpi_y"),   # 14400/50 > 255
    ({"weave": "none"}, "weave must be one of printer, interleave"),
])
def test_weave_settings_are_checked(kw, match):
    with pytest.raises(ValueError, match=match):
        encode_job(Escp2Job(720, 720, {"cyan": np.ones((2, 2), np.uint8)}, **kw))


# ============================================================================ end of job, dots
def test_the_job_ends_with_je():
    data = encode_job(Escp2Job(720, 720, {"cyan": np.ones((2, 2), np.uint8)}))
    assert data.endswith(b"\r\x0c\x1b@" + REMOTE_ENTER + b"LD\x00\x00" + b"JE\x01\x00\x00"
                         + b"\x1b\x00\x00\x00")
    assert decode_job(data).remote_commands[-2:] == ["LD", "JE"]


def test_two_bit_dots_get_a_variable_dot_size():
    one = {"cyan": np.ones((2, 2), np.uint8)}
    assert params(encode_job(Escp2Job(720, 720, one)), "dot_size") == (0, 0x10)
    assert params(encode_job(Escp2Job(720, 720, one, dot_size=0x12)), "dot_size") == (0, 0x12)
    assert params(encode_job(Escp2Job(720, 720, one, bits=1)), "dot_size") == (0, 0)
    with pytest.raises(ValueError, match=r"variable-dot size in \(e: one of 0x10, 0x11, 0x12"):
        encode_job(Escp2Job(720, 720, one, dot_size=0))


# ============================================================================ white
def test_the_placeholder_white_byte_is_the_r1800_black():
    assert "black" in white_code_hazard(0x40) and "R1800" in white_code_hazard(0x40)
    assert white_code_hazard(0x41) is None
    message = unverified_white_message("dcs-directjet-1309", 0x40, "dcs.toml")
    assert "\n" not in message and "unverified" in message and "dcs.toml" in message
    assert "prints black" in message and "--allow-unverified-white" in message
    assert "prints black" not in unverified_white_message("p", 0x41)


def test_white_on_0x40_still_encodes_and_the_decoder_says_what_it_is():
    planes = {"white": np.ones((2, 3), np.uint8) * 3, "cyan": np.eye(2, 3, dtype=np.uint8)}
    data = encode_job(Escp2Job(720, 720, planes, white_code=0x40))   # the profiles' placeholder
    d = decode_job(data, white_code=0x40)
    np.testing.assert_array_equal(d.planes["white"], planes["white"])
    assert len(d.notes) == 1 and "prints black" in d.notes[0]
    assert set(decode_job(data).planes) == {"black", "cyan"}         # what an R1800 would do
