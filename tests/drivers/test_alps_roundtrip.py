"""encode_job -> decode_job round-trips random planes bit for bit; the decoder checks grammar."""

from __future__ import annotations

import time

import numpy as np
import pytest

from drivers.alps.decoder import RglError, decode_job
from drivers.alps.encoder import encode_job
from drivers.alps.job import AlpsJob, Pass
from drivers.alps.opcodes import BY_NAME, TransferMode, command_bytes

INKS = ["white", "cyan", "magenta", "yellow", "black"]


def random_job(rows: int, cols: int, n_passes: int, seed: int, page_rows: int | None = None,
               **kw) -> AlpsJob:
    rng = np.random.default_rng(seed)
    passes = []
    for k in range(n_passes):
        density = rng.choice([0.0, 0.01, 0.3, 0.5, 0.97, 1.0])
        plane = rng.random((rows, cols)) < density
        plane[rng.random(rows) < 0.3] = False                    # blank rows, leading and inner
        if k % 2:
            plane[-max(1, rows // 4):] = False                    # trailing blank rows
        if cols >= 16 and rows > 2:
            plane[1, : cols // 2] = True                          # long runs -> PackBits
        passes.append(Pass(INKS[k], plane))
    mode = TransferMode.MULTI_PLANE if n_passes > 4 else TransferMode.COLOUR_PLANE
    cass = [16, 3, 2, 1, 0][:n_passes] if n_passes > 4 else []
    return AlpsJob(600, "ohp", "a4", cols, page_rows or rows, passes, transfer_mode=mode,
                   cassettes=cass, **kw)


@pytest.mark.parametrize("rows, cols, n, seed", [
    (1, 1, 1, 0), (3, 16, 2, 1), (7, 13, 3, 2), (40, 100, 4, 3), (64, 257, 5, 4),
    (5, 2400, 2, 5), (20, 1031, 4, 6),
])
def test_round_trip_bit_identical(rows, cols, n, seed):
    job = random_job(rows, cols, n, seed, page_rows=rows + 3, x_shift=seed, y_shift=2 * seed)
    d = decode_job(encode_job(job))
    back = d.to_job()
    assert (back.dpi, back.media, back.paper, back.page_width_dots, back.page_length_dots) == \
        (600, "ohp", "a4", cols, rows + 3)
    assert (back.transfer_mode, back.cassettes, back.x_shift, back.y_shift) == \
        (job.transfer_mode, job.cassettes, job.x_shift, job.y_shift)
    assert d.ejects == 1 and d.backfeeds == n - 1
    assert [p.flag for p in d.passes] == [0] * (n - 1) + [0x80]
    for original, decoded in zip(job.passes, d.passes):
        assert decoded.ink == original.ink
        assert decoded.plane.shape == (rows + 3, cols)
        # V marks the image's final row (row rows - 1), only when it holds data (ppmtomd)
        assert decoded.v_row == (rows - 1 if original.plane[-1].any() else None)
        assert np.array_equal(decoded.plane[:rows], original.plane)
        assert not decoded.plane[rows:].any()
    assert encode_job(back) == encode_job(job)                   # and back again, same bytes


def test_6in_tile_four_passes_round_trip_and_time():
    """A 6 in tile at 600 dpi (3600 x 3600 dots) on A4, 4 passes; times printed, not asserted."""
    from drivers.raster.halftone import blue_noise_threshold
    from drivers.raster.sheet import layout_sheet, place

    lay = layout_sheet(152.4, 152.4, 600, "a4")
    y, x = np.mgrid[0:3600, 0:3600] / 3600.0
    covs = [np.ones_like(x), 0.5 + 0.5 * np.sin(6 * x) * np.cos(5 * y), x * y, 1 - x]
    job = AlpsJob(600, "ohp", "a4", lay.page_cols, lay.page_rows,
                  [Pass(i, place(blue_noise_threshold(c, k), lay))
                   for k, (i, c) in enumerate(zip(INKS, covs))])
    t0 = time.perf_counter()
    data = encode_job(job)
    t1 = time.perf_counter()
    d = decode_job(data)
    t2 = time.perf_counter()
    print(f"\n6 in tile, 4 passes: encode {t1 - t0:.2f} s, decode {t2 - t1:.2f} s, "
          f"{len(data) / 1e6:.2f} MB")
    assert all(np.array_equal(a.plane, b.plane) for a, b in zip(job.passes, d.passes))


# ------------------------------------------------------------------------- rejections
def small_job(**kw) -> bytes:
    white = np.zeros((3, 16), bool)
    white[0, :8] = white[2, 4:6] = True
    cyan = np.zeros((3, 16), bool)
    cyan[1, ::2] = True
    return encode_job(AlpsJob(600, "ohp", "a4", 16, 3, [Pass("white", white), Pass("cyan", cyan)]),
                      **kw)


def cmd(name: str, *values: int) -> bytes:
    return command_bytes(name, *values)


def once(data: bytes, old: bytes, new: bytes) -> bytes:
    assert data.count(old) == 1, old
    return data.replace(old, new)


def test_small_job_is_valid():
    assert decode_job(small_job()).ejects == 1


def test_rejects_unknown_byte_with_offset():
    data = small_job()
    with pytest.raises(RglError, match=r"offset 4 .*0x42") as err:
        decode_job(data[:4] + b"\x42" + data[4:])
    assert err.value.offset == 4


def test_rejects_unknown_escape_command():
    data = small_job()
    cut = data.index(cmd("select_pass", 0x0B, 0))
    with pytest.raises(RglError, match="unknown or truncated command 1b 2a 62 00 00 5a"):
        decode_job(data[:cut] + b"\x1b\x2a\x62\x00\x00\x5a" + data[cut:])


def test_rejects_two_ejects():
    data = small_job()
    end = cmd("end_raster") + cmd("eject")
    with pytest.raises(RglError, match="second eject"):
        decode_job(once(data, end, end + cmd("eject")))


def test_rejects_eject_between_passes():
    data = small_job()
    bf = cmd("backfeed", 0, 0)
    with pytest.raises(RglError, match="eject in the raster section"):
        decode_job(once(data, bf, cmd("eject") + bf))


def test_rejects_missing_backfeed():
    with pytest.raises(RglError, match="not preceded by a backfeed"):
        decode_job(once(small_job(), cmd("backfeed", 0, 0), b""))


def test_rejects_flag_on_two_passes_and_missing_flag():
    data = small_job()
    with pytest.raises(RglError, match="only the last pass has 0x80"):
        decode_job(once(data, cmd("select_pass", 0x0B, 0), cmd("select_pass", 0x0B, 0x80)))
    with pytest.raises(RglError, match="lacks the 0x80 flag"):
        decode_job(once(data, cmd("select_pass", 0x01, 0x80), cmd("select_pass", 0x01, 0)))


def test_rejects_row_past_the_page():
    data = once(small_job(), cmd("page_length", 3), cmd("page_length", 2))
    with pytest.raises(RglError, match="row 2 is past the page"):
        decode_job(data)


def test_rejects_row_wider_than_the_page():
    data = once(small_job(), cmd("page_width", 16), cmd("page_width", 12))
    with pytest.raises(RglError, match="wider than the page"):
        decode_job(data)


def test_rejects_1200_dpi_with_white_in_encoder_and_decoder():
    job = AlpsJob(1200, "ohp", "a4", 16, 3, [Pass("white", np.ones((3, 16), bool))])
    with pytest.raises(ValueError, match="spot ink"):
        encode_job(job)
    data = once(small_job(), cmd("resolution", 3), cmd("resolution", 4))
    with pytest.raises(RglError, match="1200 dpi with spot ink"):
        decode_job(data)
    cyan_only = AlpsJob(1200, "ohp", "a4", 16, 3, [Pass("cyan", np.ones((3, 16), bool))])
    assert decode_job(encode_job(cyan_only)).dpi == 1200


def test_rejects_raster_outside_start_and_end_raster():
    data = small_job()
    row = cmd("compression", 0, 0)
    with pytest.raises(RglError, match="outside start/end raster"):
        decode_job(once(data, cmd("start_raster", 0), row + cmd("start_raster", 0)))


def test_rejects_truncation_and_rows_after_v():
    data = small_job()
    with pytest.raises(RglError, match="truncated"):
        decode_job(data[:-12])
    bf = cmd("backfeed", 0, 0)
    extra = command_bytes("row", payload=b"\x01")
    with pytest.raises(RglError, match="after the pass's V"):
        decode_job(once(data, bf, extra + bf))


def test_stray_nul_only_after_resolution():
    data = small_job()
    assert decode_job(small_job(stray_nul=False)).stray_nul is False
    media = cmd("media", 8, 1)
    with pytest.raises(RglError, match="unknown byte 0x00"):
        decode_job(once(data, media, media + b"\x00"))


def test_packbits_0x80_in_a_row_is_rejected():
    data = small_job()
    bf = cmd("backfeed", 0, 0)
    bad = cmd("compression", 2, 0) + command_bytes("last_row", payload=b"\x80\x01")
    cut = data.index(bf)
    prefix = data[:cut]
    # replace the white pass's last row (V) by a PackBits row holding a 0x80 control
    v_at = prefix.rindex(b"\x1b\x2a\x62")
    with pytest.raises(RglError, match="PackBits control byte 0x80"):
        decode_job(prefix[:v_at] + bad + data[cut:])


def test_opcode_table_is_the_source_of_the_bytes():
    assert BY_NAME["backfeed"].terminator == 0x0C and BY_NAME["eject"].prefix == b"\x0c"


def test_rejects_single_plane_and_too_many_inks_for_colourplane():
    data = small_job()
    with pytest.raises(RglError, match="transfer mode 0x00"):
        decode_job(once(data, cmd("transfer_mode", 4), cmd("transfer_mode", 0)))
    five = random_job(4, 16, 5, 0)
    five.transfer_mode, five.cassettes = TransferMode.COLOUR_PLANE, []
    with pytest.raises(ValueError, match="at most 4 passes"):
        encode_job(five)


def test_decoded_planes_are_kept_packed_and_unpack_by_rows():
    job = random_job(40, 1031, 3, 9)
    d = decode_job(encode_job(job))
    for original, decoded in zip(job.passes, d.passes):
        assert decoded.packed.shape == (40, 129) and decoded.packed.dtype == np.uint8
        np.testing.assert_array_equal(decoded.plane, original.plane)
        for r0, r1 in ((0, 1), (7, 23), (39, 40)):
            np.testing.assert_array_equal(decoded.rows(r0, r1), original.plane[r0:r1])
