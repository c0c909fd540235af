"""Sheet placement: page sizes, centring, resampling, choke, marks and mirroring."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from drivers.raster.sheet import (choke, layout_sheet, marks_plane, page_dots, place,
                                  resample_bilinear, resample_nearest)


def test_page_dots_by_resolution():
    assert page_dots("a4", 600) == (6372, 4800)
    assert page_dots("a4", 300) == (3186, 2400)
    assert page_dots("a4", 1200) == (6372, 9600)
    with pytest.raises(ValueError):
        page_dots("custom", 600)


def test_layout_centres_the_tile_and_knows_the_paper_position():
    lay = layout_sheet(101.6, 101.6, 600, "a4")
    assert (lay.tile_rows, lay.tile_cols) == (2400, 2400)
    assert lay.tile_box == (1986, 1200, 2400, 2400)
    x, y = lay.paper_offset_mm
    assert x == pytest.approx((80 + 1200) * 25.4 / 600)
    assert y == pytest.approx((284 + 1986) * 25.4 / 600)
    odd = layout_sheet(50.0, 30.0, 600, "a4", mirror=True)
    r0, c0, rows, cols = odd.tile_box
    assert c0 == odd.page_cols - odd.col0_view - cols
    with pytest.raises(ValueError, match="do not fit"):
        layout_sheet(200.0, 200.0, 600, "a4")


def test_resample_nearest_and_bilinear():
    img = np.arange(12, dtype=float).reshape(3, 4)
    out = resample_nearest(img, 1.0, (7, 10), 25.4 * 2, fill=-1)     # 0.5 mm dots over 1 mm px
    assert out[0, 0] == 0 and out[5, 7] == img[2, 3] and (out[6] == -1).all()
    assert (out[:, 8:] == -1).all()
    lin = resample_bilinear(np.dstack([img]), 1.0, (6, 8), 25.4 * 2)[..., 0]
    assert lin[1, 1] == pytest.approx(img[0, 0] + 0.25 * (1 + 4))    # 0.25 px past pixel 0
    valid = np.ones((3, 4), bool)
    valid[:, 3] = False
    filled = resample_bilinear(np.dstack([img]), 1.0, (6, 8), 25.4 * 2, valid=valid)[..., 0]
    assert filled[:, 6:].max() <= img[:, 2].max()                    # the invalid column ignored


@pytest.mark.parametrize("r", [0, 1, 2, 3, 4, 7, 16, 17, 21])
def test_choke_is_a_disk_erosion(r):
    rng = np.random.default_rng(r)
    mask = ndimage.binary_dilation(rng.random((120, 90)) < 0.02, iterations=6 + r)
    mask[:, :5 + 2 * r] = True                                      # touches the border
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    expected = (ndimage.binary_erosion(mask, structure=yy ** 2 + xx ** 2 <= r ** 2,
                                       border_value=0) if r else mask)
    assert np.array_equal(choke(mask, r), expected)
    assert expected.any() and not expected.all()


def test_marks_outside_the_tile_and_mirrored_as_a_whole():
    lay = layout_sheet(101.6, 101.6, 600, "a4")
    marks = marks_plane(lay, "layer 7")
    r0, c0, rows, cols = lay.tile_box
    assert not marks[r0 - 40:r0 + rows + 40, c0 - 40:c0 + cols + 40].any()
    quads = [marks[:r0, :c0], marks[:r0, c0 + cols:], marks[r0 + rows:, :c0],
             marks[r0 + rows:, c0 + cols:]]
    assert all(q.any() for q in quads)
    above, left = marks[:r0, c0:c0 + cols], marks[r0:r0 + rows, :c0]   # the corner bracket:
    assert above[:, :cols // 2].any() and not above[:, cols // 2:].any()  # top-left corner only
    assert left[:rows // 2].any() and not left[rows // 2:].any()
    mirrored = marks_plane(layout_sheet(101.6, 101.6, 600, "a4", mirror=True), "layer 7")
    assert np.array_equal(mirrored, marks[:, ::-1])
    tile = np.zeros((rows, cols), bool)
    tile[:10, :20] = True
    m = layout_sheet(101.6, 101.6, 600, "a4", mirror=True)
    assert place(tile, m)[r0:r0 + 10, c0 + cols - 20:c0 + cols].all()


# ------------------------------------------------------------------ 1200 x 600 dpi (code 04)
def test_1200_dpi_doubles_only_the_width():
    """Spec 1.4: at 1200 the paper table doubles the width only; a 4 in tile is 4800 x 2400
    dots (not 4800 x 4800, 8 in tall) and lands where the 600 dpi one does, in mm."""
    fine, base = layout_sheet(101.6, 101.6, 1200, "a4"), layout_sheet(101.6, 101.6, 600, "a4")
    assert (fine.row_dpi, fine.col_dpi) == (600, 1200)
    assert (fine.page_rows, fine.page_cols) == (6372, 9600)
    assert (fine.tile_rows, fine.tile_cols) == (2400, 4800)
    assert fine.tile_box == (1986, 2400, 2400, 4800)
    assert fine.paper_offset_mm == pytest.approx(base.paper_offset_mm)
    six = layout_sheet(152.4, 152.4, 1200, "a4")                 # was refused as not fitting A4
    assert (six.tile_rows, six.tile_cols) == (3600, 7200)


def test_1200_dpi_marks_and_resampling_keep_their_size_in_mm():
    def extent_mm(plane, dpi_rows, dpi_cols):
        rows, cols = np.flatnonzero(plane.any(1)), np.flatnonzero(plane.any(0))
        return ((rows[-1] + 1 - rows[0]) * 25.4 / dpi_rows, (cols[-1] + 1 - cols[0]) * 25.4 / dpi_cols)

    fine, base = layout_sheet(101.6, 101.6, 1200, "a4"), layout_sheet(101.6, 101.6, 600, "a4")
    for label in (None, "layer 3  borosilicate-4in"):
        a = extent_mm(marks_plane(fine, label), 600, 1200)
        b = extent_mm(marks_plane(base, label), 600, 600)
        assert a == pytest.approx(b, abs=2 * 25.4 / 1200)        # within a dot or two
    img = np.arange(6, dtype=float).reshape(2, 3)                # 1 mm pixels
    out = resample_nearest(img, 1.0, (2 * 2, 3 * 4), (25.4 * 2, 25.4 * 4))   # 0.5 mm x 0.25 mm dots
    expected = img.repeat(2, 0).repeat(4, 1)                     # the same mm, independently
    assert np.array_equal(out, expected)
    lin = resample_bilinear(np.dstack([img]), 1.0, (4, 12), (25.4 * 2, 25.4 * 4))[..., 0]
    v = np.clip((np.arange(4) + 0.5) * 0.5 - 0.5, 0, 1)[:, None]   # dot centres in pixels, down
    u = np.clip((np.arange(12) + 0.5) * 0.25 - 0.5, 0, 2)[None, :]  # and across
    assert lin == pytest.approx(3 * v + u, abs=1e-6)             # img is the plane 3 y + x


def test_bilinear_channels_first_is_the_same_values():
    rng = np.random.default_rng(5)
    v = rng.random((37, 23, 3)).astype(np.float32)
    valid = rng.random((37, 23)) < 0.8
    for dpi in (25.4 * 3, (25.4 * 2, 25.4 * 4), 25.4 / 2):        # up, anisotropic, box-filtered
        inter = resample_bilinear(v, 1.0, (50, 70), dpi, valid=valid)
        planes = resample_bilinear(v, 1.0, (50, 70), dpi, valid=valid, channels_first=True)
        assert len(planes) == 3
        for c in range(3):
            assert planes[c].flags.c_contiguous and np.array_equal(planes[c], inter[..., c])


@pytest.mark.parametrize("mirror, dpi", [(False, 600), (True, 600), (False, 1200)])
def test_marks_and_placement_band_by_band_are_the_whole_page(mirror, dpi):
    from drivers.raster.sheet import SheetMarks, tile_rows_in

    lay = layout_sheet(50.0, 30.0, dpi, "postcard", mirror=mirror)
    whole_marks = marks_plane(lay, "layer 7  tile")
    tile = np.random.default_rng(1).random((lay.tile_rows, lay.tile_cols)) < 0.3
    whole = place(tile, lay, whole_marks)
    marks = SheetMarks(lay, "layer 7  tile")
    for step in (1, 97, lay.page_rows):
        bands = []
        for top in range(0, lay.page_rows, step):
            rows = (top, min(top + step, lay.page_rows))
            t0, t1 = tile_rows_in(lay, rows)
            bands.append(place(tile[t0:t1], lay, marks.rows(*rows), rows))
        np.testing.assert_array_equal(np.concatenate(bands), whole, err_msg=f"{step}")


def test_bilinear_rows_of_a_band_are_those_of_the_whole():
    from drivers.raster.sheet import RowWindow, bilinear_prefilter, bilinear_rows, nearest_valid

    rng = np.random.default_rng(2)
    v = rng.random((41, 29)).astype(np.float32)
    valid = rng.random((41, 29)) < 0.7
    for dpi in (25.4 * 3, 25.4 / 2):                   # up, and box-filtered
        shape = (60, 45)
        whole = resample_bilinear(v[..., None], 1.0, shape, dpi, valid=valid)[..., 0]
        pre = bilinear_prefilter(v, 1.0, dpi, nearest_valid(valid))
        for rows in ((0, 1), (7, 31), (59, 60), (0, 60)):
            band = bilinear_rows(pre, 1.0, shape, dpi, RowWindow(rows, 0, 41))
            np.testing.assert_array_equal(band, whole[rows[0]:rows[1]])
