"""The band-by-band PNG writer, read back by Pillow (an independent decoder)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from fab.exchange.png_rows import PngRowWriter, sub_filtered


@pytest.mark.parametrize("bands", [[37], [1, 5, 31], [10, 10, 10, 7]])
def test_rows_written_in_bands_read_back_exactly(tmp_path, bands):
    rng = np.random.default_rng(len(bands))
    h, w = sum(bands), 23
    image = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
    image[5:9] = 0  # flat runs, as layers have
    path = tmp_path / "layer.png"
    with PngRowWriter(path, w, h) as out:
        r = 0
        for n in bands:
            out.write(image[r:r + n])
            r += n
    with Image.open(path) as im:
        assert im.mode == "RGBA" and im.size == (w, h)
        np.testing.assert_array_equal(np.asarray(im), image)


def test_large_layer_spans_several_idat_chunks(tmp_path):
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (300, 1200, 4), dtype=np.uint8)  # ~1.4 MB deflated: two chunks
    path = tmp_path / "big.png"
    with PngRowWriter(path, 1200, 300, level=1) as out:
        for r in range(0, 300, 64):
            out.write(image[r:r + 64])
    assert path.read_bytes().count(b"IDAT") >= 2
    with Image.open(path) as im:
        np.testing.assert_array_equal(np.asarray(im), image)


def test_sub_filter_against_the_specification():
    rows = np.array([[[10, 20, 30, 40], [5, 25, 30, 255], [0, 0, 0, 0]]], np.uint8)
    got = np.frombuffer(sub_filtered(rows), np.uint8)
    # filter byte 1, then each byte less the byte 4 before it, mod 256
    want = [1, 10, 20, 30, 40, (5 - 10) % 256, 5, 0, 215, (0 - 5) % 256, (0 - 25) % 256, 226, 1]
    assert got.tolist() == want


def test_wrong_width_too_many_or_missing_rows_are_refused(tmp_path):
    path = tmp_path / "x.png"
    out = PngRowWriter(path, 8, 4)
    with pytest.raises(ValueError, match="rows must be"):
        out.write(np.zeros((2, 7, 4), np.uint8))
    out.write(np.zeros((3, 8, 4), np.uint8))
    with pytest.raises(ValueError, match="5 rows for a 4-row image"):
        out.write(np.zeros((2, 8, 4), np.uint8))
    with pytest.raises(ValueError, match="3 of 4 rows"):
        out.close()


def _png(path, rows_with_filters, width):
    """A PNG from hand-filtered rows: [(filter byte, raw row bytes of the FILTERED data)]."""
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    raw = b"".join(bytes([f]) + r.tobytes() for f, r in rows_with_filters)
    head = struct.pack(">IIBBBBB", width, len(rows_with_filters), 8, 6, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", head) + chunk(b"IDAT", zlib.compress(raw))
                     + chunk(b"IEND", b""))


def test_row_reader_reads_the_writers_files_band_by_band(tmp_path):
    from fab.exchange.png_rows import iter_png_rows

    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (301, 123, 4), dtype=np.uint8)
    img[100:200] = (10, 20, 30, 255)
    with PngRowWriter(tmp_path / "a.png", 123, 301) as w:
        for r in range(0, 301, 77):
            w.write(img[r:r + 77])
    for band in (1, 50, 256, 1000):
        got = list(iter_png_rows(tmp_path / "a.png", band))
        assert [r0 for r0, _ in got] == list(range(0, 301, band))
        np.testing.assert_array_equal(np.concatenate([rows for _, rows in got]), img)


def test_row_reader_undoes_none_sub_and_up_as_pillow_does(tmp_path):
    from fab.exchange.png_rows import iter_png_rows

    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (6, 9, 4), dtype=np.uint8)
    flat = img.reshape(6, 36)
    rows = [(0, flat[0]), (2, (flat[1].astype(int) - flat[0]) % 256), (1, None), (2, None), (0, flat[4]), (1, None)]
    filtered = []
    for i, (f, r) in enumerate(rows):
        if f == 1:
            r = flat[i].astype(int).copy()
            r[4:] = (flat[i][4:].astype(int) - flat[i][:-4]) % 256
        elif f == 2 and r is None:
            r = (flat[i].astype(int) - flat[i - 1]) % 256
        filtered.append((f, np.asarray(r, np.uint8)))
    _png(tmp_path / "m.png", filtered, 9)
    with Image.open(tmp_path / "m.png") as im:
        np.testing.assert_array_equal(np.asarray(im), img)            # the reference decoder agrees
    np.testing.assert_array_equal(np.concatenate([b for _, b in iter_png_rows(tmp_path / "m.png", 4)]), img)


def test_row_reader_leaves_paeth_rgb_and_damage_to_the_caller(tmp_path):
    from fab.exchange.png_rows import PngDamaged, PngRowsUnsupported, iter_png_rows

    img = np.random.default_rng(4).integers(0, 256, (40, 30, 4), dtype=np.uint8)
    Image.fromarray(img).save(tmp_path / "pillow.png")        # Pillow's adaptive filters use Paeth
    with pytest.raises(PngRowsUnsupported):
        list(iter_png_rows(tmp_path / "pillow.png"))
    Image.fromarray(img[..., :3]).save(tmp_path / "rgb.png")
    with pytest.raises(PngRowsUnsupported):
        list(iter_png_rows(tmp_path / "rgb.png"))
    with PngRowWriter(tmp_path / "ok.png", 30, 40) as w:
        w.write(img)
    data = (tmp_path / "ok.png").read_bytes()
    cases = {"truncated": data[:len(data) // 2], "flipped": data[:60] + bytes([data[60] ^ 0xFF]) + data[61:],
             "signature": b"GIF89a" + data[6:]}
    for name, bad in cases.items():
        (tmp_path / "bad.png").write_bytes(bad)
        with pytest.raises(PngDamaged):
            list(iter_png_rows(tmp_path / "bad.png"))

