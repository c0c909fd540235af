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
