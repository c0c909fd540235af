"""Dry-run pictures: a decoded sheet back on the stack grid, and the files written from layers."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from drivers.alps.decoder import decode_job
from drivers.alps.encoder import encode_job
from drivers.alps.film import RIBBON_TRANSMITTANCE, WHITE_REFLECTANCE, render_reflected
from drivers.alps.job import AlpsJob, Pass
from drivers.jobs.dryrun import (THUMB_MAX, TILE_THUMB_MAX, printed_layer_rgba,
                                 write_dry_run_pictures)
from fab.colour import linear_to_srgb, srgb_to_linear
from fab.evaluate import composite_stack
from fab.preview import PAD, sheet_size

PAGE = (30, 40)                      # page rows, cols (dots)
BOX = (3, 5, 18, 24)                 # row0, col0, rows, cols: 2.25 x 2.4 dots per pixel
SHAPE = (8, 10)
SQUARE = (4, 13, 6, 17)              # white square, box dots: rows [4, 13), cols [6, 17)
CYAN_COLS = (6, 11)                  # cyan over the square's left part
C = np.array(RIBBON_TRANSMITTANCE["cyan"])


def sheet(white=True):
    """Decoded job: white square under a cyan part, cyan without white and ink off the tile."""
    r0, c0 = BOX[:2]
    white_p, cyan = np.zeros(PAGE, bool), np.zeros(PAGE, bool)
    white_p[r0 + SQUARE[0]:r0 + SQUARE[1], c0 + SQUARE[2]:c0 + SQUARE[3]] = True
    cyan[r0 + SQUARE[0]:r0 + SQUARE[1], c0 + CYAN_COLS[0]:c0 + CYAN_COLS[1]] = True
    cyan[r0 + 15:r0 + 17, c0 + 2:c0 + 20] = True       # cyan on clear film, inside the box
    white_p[0:r0, :] = white_p[:, 0:c0] = True          # outside the box: must not count
    cyan[r0 + BOX[2]:, :] = True
    passes = ([Pass("white", white_p)] if white else []) + [Pass("cyan", cyan)]
    return decode_job(encode_job(AlpsJob(600, "ohp", "a4", PAGE[1], PAGE[0], passes)))


def overlap(n_px, n_dots):
    """(n_px, n_dots): length of dot d's interval [d, d+1) inside pixel i's [i f, (i+1) f)."""
    f = n_dots / n_px
    lo, hi = np.arange(n_px)[:, None] * f, (np.arange(n_px)[:, None] + 1) * f
    d = np.arange(n_dots)[None, :]
    return np.clip(np.minimum(hi, d + 1) - np.maximum(lo, d), 0, None)


def interval(n_px, n_dots, a, b):
    """(n_px,): fraction of each pixel covered by the dot interval [a, b)."""
    f = n_dots / n_px
    i = np.arange(n_px)
    return np.clip(np.minimum((i + 1) * f, b) - np.maximum(i * f, a), 0, None) / f


def test_alpha_is_the_white_square_area_fraction():
    out = printed_layer_rgba(sheet(), BOX, SHAPE)
    assert out.shape == SHAPE + (4,) and out.dtype == np.float32
    expected = np.outer(interval(SHAPE[0], BOX[2], *SQUARE[:2]),
                        interval(SHAPE[1], BOX[3], *SQUARE[2:]))
    np.testing.assert_allclose(out[..., 3], expected, atol=1e-6)
    # column 2 spans dots [4.8, 7.2): the square's edge at 6 cuts it halfway
    assert out[2, 2, 3] == pytest.approx(0.5, abs=1e-6)
    assert out[2, 4, 3] == pytest.approx(1.0, abs=1e-6)
    assert np.all(out[..., 3][expected == 0] == 0) and np.all(out[..., :3][expected == 0] == 0)


def test_colour_is_the_linear_mean_of_the_render_over_the_covered_area():
    dec = sheet()
    out = printed_layer_rgba(dec, BOX, SHAPE)
    lin = srgb_to_linear(render_reflected(dec, box=BOX)).astype(np.float64)
    r0, c0, rows, cols = BOX
    mask = dec.passes[0].plane[r0:r0 + rows, c0:c0 + cols].astype(np.float64)
    wr, wc = overlap(SHAPE[0], rows), overlap(SHAPE[1], cols)
    num = np.einsum("id,jc,dck->ijk", wr, wc, lin * mask[..., None])
    den = np.einsum("id,jc,dc->ij", wr, wc, mask)
    hit = den > 0
    ref = linear_to_srgb(num[hit] / den[hit][:, None])
    np.testing.assert_allclose(out[hit][:, :3], ref, atol=2e-4)
    # by hand: pixel column 4 spans dots [9.6, 12): 1.4 dots white + cyan, 1.0 dot white only
    b = WHITE_REFLECTANCE
    np.testing.assert_allclose(srgb_to_linear(out[3, 3, :3]), b * C ** 2, atol=2e-4)
    np.testing.assert_allclose(srgb_to_linear(out[3, 4, :3]), (1.4 * b * C ** 2 + b) / 2.4,
                               atol=2e-4)
    np.testing.assert_allclose(srgb_to_linear(out[3, 6, :3]), [b] * 3, atol=2e-4)


def test_without_white_alpha_is_any_ink():
    out = printed_layer_rgba(sheet(white=False), BOX, SHAPE)
    cyan = np.zeros(BOX[2:])
    cyan[SQUARE[0]:SQUARE[1], CYAN_COLS[0]:CYAN_COLS[1]] = 1
    cyan[15:17, 2:20] = 1
    expected = overlap(SHAPE[0], BOX[2]) @ cyan @ overlap(SHAPE[1], BOX[3]).T / (2.25 * 2.4)
    np.testing.assert_allclose(out[..., 3], expected, atol=1e-6)
    inside = expected > 0.999     # cyan over the default white card, squared
    np.testing.assert_allclose(srgb_to_linear(out[inside][:, :3]),
                               np.broadcast_to(WHITE_REFLECTANCE * C ** 2, (inside.sum(), 3)),
                               atol=2e-4)


def test_box_outside_the_page_is_refused():
    with pytest.raises(ValueError):
        printed_layer_rgba(sheet(), (20, 5, 18, 24), SHAPE)


def layers():
    h, w = 40, 56
    out = np.zeros((3, h, w, 4), np.float32)
    out[0, 5:20, 8:24] = (0.9, 0.1, 0.1, 1.0)
    out[1, 10:30, 15:40] = (0.1, 0.8, 0.2, 0.5)
    out[2, 8:36, 20:50] = (0.1, 0.2, 0.9, 1.0)
    return list(out)


def read(path):
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        return im.mode, np.asarray(im)


def test_dry_run_pictures(tmp_path):
    lay, z, pitch = layers(), [0.0, 2.0, 4.0], 0.1
    paths = write_dry_run_pictures(tmp_path / "dry", lay, z, pitch, 35.0,
                                   tile_labels=["front", "middle", "back"])
    names = {p.name for p in paths}
    views = ["t00_p000", "t30_p000", "t30_p090", "t30_p180", "t30_p270", "t35_p000", "t35_p180"]
    assert names == ({f"tile_{k:02d}.png" for k in range(3)} | {"assembled_sheet.png"}
                     | {f"assembled_{v}.png" for v in views})
    assert all(p.is_file() for p in paths) and not [p for p in (tmp_path / "dry").iterdir()
                                                    if p.name.startswith(".")]
    for k in range(3):
        mode, img = read(tmp_path / "dry" / f"tile_{k:02d}.png")
        assert mode == "RGBA" and img.shape == (40, 56, 4)
        np.testing.assert_array_equal(img, np.rint(lay[k] * 255).astype(np.uint8))
    for v in views:
        mode, img = read(tmp_path / "dry" / f"assembled_{v}.png")
        assert mode == "RGB" and img.shape == (40, 56, 3)

    _, straight = read(tmp_path / "dry" / "assembled_t00_p000.png")
    comp = composite_stack(np.stack(lay), z, pitch, 0.0, 0.0)
    solid, clear = comp[..., 3] > 1 - 1e-6, comp[..., 3] == 0
    assert solid.sum() > 500 and clear.sum() > 200
    np.testing.assert_allclose(straight[solid] / 255.0, comp[solid][:, :3], atol=1 / 255 + 1e-6)
    grey = straight[clear]                    # see-through: the mid-grey checker shows
    assert np.all(grey == grey[:, :1]) and set(np.unique(grey)) <= {107, 148}
    _, oblique = read(tmp_path / "dry" / "assembled_t30_p000.png")
    assert np.abs(oblique.astype(int) - straight).max() > 50

    mode, img = read(tmp_path / "dry" / "assembled_sheet.png")
    top, bottom = sheet_size(40, 56, 7, 1, THUMB_MAX), sheet_size(40, 56, 3, 1, TILE_THUMB_MAX)
    assert mode == "RGB"
    assert img.shape == (top[0] + bottom[0] - PAD, max(top[1], bottom[1]), 3)


def test_dry_run_checks_its_inputs(tmp_path):
    with pytest.raises(ValueError):
        write_dry_run_pictures(tmp_path, layers(), [0.0, 1.0], 0.1, 30.0)
    with pytest.raises(ValueError):
        write_dry_run_pictures(tmp_path, layers(), [0.0, 1.0, 2.0], 0.1, 30.0, tile_labels=["a"])
