"""The flatbed print file: TIFF tags, spot channel resources and values, read back independently."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.flatbed.psd_resources import (ResourceError, SpotChannel, encode_resources,
                                           spot_channels)
from drivers.flatbed.tiff import encode_print_tiff, read_print_tiff
from flatbed_testing import tiff_facts

RNG = np.random.default_rng(5)


@pytest.mark.parametrize("model,bits", [("rgb", 16), ("rgb", 8), ("cmyk", 16)])
def test_tags_and_values_read_back_with_tifffile(model, bits):
    h, w = 37, 53
    colour = RNG.random((h, w, 3 if model == "rgb" else 4))
    white = RNG.random((h, w))
    size = (w / 300 * 25.4, h / 300 * 25.4)
    data = encode_print_tiff(colour, [(SpotChannel("Spot 1"), white)], size_mm=size,
                             colour_model=model, bits=bits)
    f = tiff_facts(data)
    n = colour.shape[2]
    assert (f["width"], f["height"], f["samples"]) == (w, h, n + 1)
    assert f["photometric"] == (2 if model == "rgb" else 5)
    assert f["unit"] == 2 and f["xres"] == pytest.approx(300, rel=1e-6)
    assert f["yres"] == pytest.approx(300, rel=1e-6)
    assert list(np.atleast_1d(f["extra"])) == [0]            # unspecified data, not alpha
    assert f["names"] == ["Spot 1"] and f["kinds"] == [2]    # named, and a spot channel
    assert f["icc"] == (model == "rgb")
    top = (1 << bits) - 1
    assert f["array"].dtype == (np.uint16 if bits == 16 else np.uint8)
    # within one step of the scale (the encoder rounds in float32)
    np.testing.assert_allclose(f["array"][..., n], white * top, atol=0.51)
    np.testing.assert_allclose(f["array"][..., :n], colour * top, atol=0.51)


def test_size_is_the_tile_even_off_the_dot_grid():
    # 100 mm at 720 dpi is 2834.6 dots: 2835 pixels, and the resolution makes them 100.000 mm
    data = encode_print_tiff(np.ones((5, 2835, 3)), [], size_mm=(100.0, 5 / 720 * 25.4),
                             bits=8, compression="none")
    f = tiff_facts(data)
    assert f["width"] / f["xres"] * 25.4 == pytest.approx(100.0, abs=1e-6)
    assert f["names"] == [] and f["extra"] is None


def test_inverted_spot_channel():
    white = RNG.random((8, 9))
    data = encode_print_tiff(np.ones((8, 9, 3)), [(SpotChannel("White"), white)],
                             size_mm=(9.0, 8.0), inverted=True)
    raw = tiff_facts(data)["array"][..., 3]
    np.testing.assert_array_equal(raw, np.rint((1 - white) * 65535))
    back = read_print_tiff(data, inverted=True)
    np.testing.assert_allclose(back.spots["White"], white, atol=1 / 65535)


def test_resources_round_trip_and_unicode_names():
    chans = [SpotChannel("Spot 1", (250, 250, 250), 100), SpotChannel("Weiß 2", (0, 128, 255), 40)]
    got = spot_channels(encode_resources(chans))
    assert got == chans


def test_reader_rejects_broken_files(tmp_path):
    data = encode_print_tiff(RNG.random((20, 20, 3)), [(SpotChannel("Spot 1"), RNG.random((20, 20)))],
                             size_mm=(5.0, 5.0))
    for cut in (len(data) // 2, 100, 7):
        with pytest.raises(ValueError, match="cannot read the TIFF"):
            read_print_tiff(data[:cut])
    path = tmp_path / "x.tif"
    path.write_bytes(b"not a tiff at all")
    with pytest.raises(ValueError, match=str(path)):
        read_print_tiff(path)
    with pytest.raises(ResourceError, match="8BIM"):
        spot_channels(b"XXXX" + b"\0" * 20)


def test_unnamed_extra_channel_is_refused():
    import io

    import tifffile

    buf = io.BytesIO()
    tifffile.imwrite(buf, np.zeros((4, 4, 4), np.uint8), photometric="rgb", extrasamples=[0],
                     resolution=(300, 300), resolutionunit="INCH")
    with pytest.raises(ValueError, match="no Photoshop image resources"):
        read_print_tiff(buf.getvalue())


def test_bad_arguments():
    with pytest.raises(ValueError, match="colour model"):
        encode_print_tiff(np.ones((2, 2, 3)), [], size_mm=(1, 1), colour_model="lab")
    with pytest.raises(ValueError, match="must be"):
        encode_print_tiff(np.ones((2, 2, 4)), [], size_mm=(1, 1))
    with pytest.raises(ValueError, match="spot channel"):
        encode_print_tiff(np.ones((2, 2, 3)), [(SpotChannel("Spot 1"), np.ones((3, 2)))],
                          size_mm=(1, 1))
