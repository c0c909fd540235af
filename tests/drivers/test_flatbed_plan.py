"""Flatbed layer planning: white = coverage, choke, modes, mirror, the print file, ESC/P2 dots."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.flatbed.plan import escp2_planes, plan_flatbed_layer, print_file, tile_dots
from drivers.flatbed.rip_checks import inspect_print_file, printed_layer_from_tiff
from flatbed_testing import blocks, tiff_facts, write_flatbed_profile
from profiles import load_printer, load_tile


@pytest.fixture(scope="module")
def tile(tmp_path_factory):
    from jobs_testing import write_tiny_profiles

    return load_tile(write_tiny_profiles(tmp_path_factory.mktemp("p"))[1])


def printer(tmp_path, **kw):
    return load_printer(write_flatbed_profile(tmp_path / "printers", **kw))


def layer(h=40, w=40, seed=0, smooth=False):
    """A layer with a soft-edged disc of random (or smoothly varying) colour and partial
    coverage at the rim."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    r = np.hypot(yy - h / 2 + 0.5, xx - w / 2 + 0.5)
    alpha = np.clip((h * 0.35 - r) / 2.0, 0, 1)
    rgba = np.zeros((h, w, 4), np.uint8)
    if smooth:
        rgba[..., 0], rgba[..., 1], rgba[..., 2] = 40 + 4 * yy, 200 - 3 * xx, 128
    else:
        rgba[..., :3] = rng.integers(0, 256, (h, w, 3))
    rgba[..., 3] = np.rint(alpha * 255)
    return rgba


def test_white_is_the_coverage_at_print_resolution(tmp_path, tile):
    p = printer(tmp_path)
    rgba = layer()
    pitch = tile.width_mm / rgba.shape[1]
    plan = plan_flatbed_layer(rgba, pitch, p, tile, 0)
    rows, cols = tile_dots(tile, p.dpi)
    assert plan.shape == (rows, cols) == (283, 283)          # 20 mm at 360 dpi
    want = blocks(rgba[..., 3] / 255.0, rows, cols, pitch, p.dpi)
    np.testing.assert_allclose(plan.white, want, atol=1e-6)
    # no colour ink where there is no coverage; ink = coverage x (1 - rgb)
    assert (plan.rgb[want == 0] == 1).all()


def test_choke_keeps_white_inside(tmp_path, tile):
    p = printer(tmp_path, choke=0.5)                          # 0.5 mm = 7 dots at 360 dpi
    rgba = layer()
    plan = plan_flatbed_layer(rgba, tile.width_mm / 40, p, tile, 0)
    assert p.choke_dots() == 7
    from scipy import ndimage

    covered = plan.coverage >= 1.0
    inner = ndimage.distance_transform_edt(covered) > 7
    assert (plan.white[inner] == 1).all()
    assert (plan.white <= plan.coverage + 1e-7).all() and (plan.white[plan.coverage == 0] == 0).all()
    near_bare = ndimage.distance_transform_edt(plan.coverage > 0) <= 7
    assert (plan.white[near_bare] == 0).all()                 # no white within 7 dots of bare glass
    assert plan.coverage[near_bare].any()                     # ... though the layer has ink there


@pytest.mark.parametrize("mode", ["only", "flood", "none"])
def test_white_modes(tmp_path, tile, mode):
    p = printer(tmp_path, mode=mode)
    plan = plan_flatbed_layer(layer(), tile.width_mm / 40, p, tile, 0)
    if mode == "flood":
        assert (plan.white == 1).all()
    elif mode == "none":
        assert not plan.white.any()
    else:
        assert plan.white.any() and (plan.rgb == 1).all()    # white only: no colour ink
    facts = tiff_facts(print_file(plan, p, tile))
    assert facts["names"] == ([] if mode == "none" else ["Spot 1"])


def test_mirror_reverses_columns(tmp_path, tile):
    rgba = layer()
    rgba[:, :10, 3] = 255                                    # an asymmetric band on the left
    a = plan_flatbed_layer(rgba, tile.width_mm / 40, printer(tmp_path / "a"), tile, 0)
    b = plan_flatbed_layer(rgba, tile.width_mm / 40, printer(tmp_path / "b", mirror=True), tile, 0)
    np.testing.assert_array_equal(b.white, a.white[:, ::-1])
    np.testing.assert_array_equal(b.rgb, a.rgb[:, ::-1])


def test_print_file_passes_the_rip_checks_and_reads_back_as_the_layer(tmp_path, tile):
    p = printer(tmp_path)
    rgba = layer(smooth=True)
    plan = plan_flatbed_layer(rgba, tile.width_mm / 40, p, tile, 0)
    data = print_file(plan, p, tile)
    problems, tif = inspect_print_file(data, p, tile)
    assert problems == []
    back = printed_layer_from_tiff(data, p, (40, 40))
    # the dot grid (5.9 dots per pixel) does not align with the pixels: compare away from edges
    alpha = rgba[..., 3] / 255.0
    assert np.abs(back[..., 3] - alpha).mean() < 0.01
    from scipy import ndimage

    inside = ndimage.binary_erosion(alpha == 1, iterations=1)
    np.testing.assert_allclose(back[inside, 3], 1.0, atol=1e-4)
    np.testing.assert_allclose(back[inside, :3], rgba[inside, :3] / 255.0, atol=0.03)


def test_rip_checks_find_each_mismatch(tmp_path, tile):
    good = printer(tmp_path / "good")
    plan = plan_flatbed_layer(layer(), tile.width_mm / 40, good, tile, 0)
    data = print_file(plan, good, tile)
    for kw, word in (({"dpi": 720}, "resolution"), ({"bits": 8}, "16-bit"),
                     ({"model": "cmyk"}, "colour model")):
        other = printer(tmp_path / word, **kw)
        problems, _ = inspect_print_file(data, other, tile)
        assert any(word in p for p in problems), problems
    problems, _ = inspect_print_file(data[: len(data) // 3], good, tile)
    assert problems[0].startswith("truncated")


def test_escp2_dots_average_to_the_ink_amount(tmp_path, tile):
    p = printer(tmp_path, dpi=720)
    rgba = np.zeros((40, 40, 4), np.uint8)
    rgba[..., :3] = (200, 120, 60)
    rgba[..., 3] = 255
    plan = plan_flatbed_layer(rgba, tile.width_mm / 40, p, tile, 3)
    planes = escp2_planes(plan, ("cyan", "magenta", "yellow", "black"), 2)
    assert set(planes) >= {"cyan", "magenta", "yellow", "white"}
    assert all(v.dtype == np.uint8 and v.max() <= 3 for v in planes.values())
    assert planes["white"].mean() == pytest.approx(3.0, abs=1e-9)   # full white: large dots
    from drivers.flatbed.plan import _cmyk

    amounts = _cmyk(plan, ("cyan", "magenta", "yellow", "black"), plan.shape)
    for ink in ("cyan", "magenta", "yellow"):
        assert planes[ink].mean() / 3 == pytest.approx(amounts[ink].mean(), abs=0.01)


@pytest.mark.parametrize("kw, pixels", [
    ({"choke": 0.5}, 40),                              # layer pixels larger than dots, a choke
    ({"mode": "only", "choke": 0.3}, 40),
    ({"choke": 0.2, "mirror": True}, 40),
    ({"model": "cmyk"}, 500),                          # dots larger than layer pixels: box filter
    ({"mode": "flood"}, 283),                          # one dot per layer pixel
])
def test_a_plan_made_in_bands_of_rows_is_the_whole_plan(tmp_path, tile, kw, pixels):
    """Band-by-band planning (bounded memory for large tiles) gives the whole plan's dots."""
    from drivers.flatbed.plan import _cmyk

    p = printer(tmp_path, **kw)
    rgba = layer(pixels, pixels, seed=3)
    pitch = tile.width_mm / pixels
    whole = plan_flatbed_layer(rgba, pitch, p, tile, 0)
    rows = whole.shape[0]
    inks = ("cyan", "magenta", "yellow", "black")
    whole_ink = _cmyk(whole, inks, whole.shape)
    for step in (1, 7, 50):
        parts = [plan_flatbed_layer(rgba, pitch, p, tile, 0, rows=(r, r + step)) for r in range(0, rows, step)]
        for name in ("rgb", "white", "coverage", "ink_mask"):
            np.testing.assert_array_equal(np.concatenate([getattr(b, name) for b in parts]),
                                          getattr(whole, name), err_msg=f"{name}, bands of {step}")
        banded_ink = [_cmyk(b, inks, b.shape) for b in parts]
        for ink in inks:
            np.testing.assert_array_equal(np.concatenate([b[ink] for b in banded_ink]), whole_ink[ink])


@pytest.mark.parametrize("kw", [{"choke": 0.5}, {"model": "cmyk", "bits": 8}, {"mode": "none"}])
def test_the_print_file_made_in_bands_is_the_whole_one_byte_for_byte(tmp_path, tile, kw):
    from drivers.flatbed.plan import print_file_in_bands
    from drivers.flatbed.tiff import STRIP_ROWS, read_print_tiff

    p = printer(tmp_path, **kw)
    rgba = layer(40, 40, seed=4)
    pitch = tile.width_mm / 40
    whole = print_file(plan_flatbed_layer(rgba, pitch, p, tile, 0), p, tile)
    for band in (STRIP_ROWS, 100, 7):
        data, coverage = print_file_in_bands(rgba, pitch, p, tile, 0, band_rows=band)
        assert data == whole, band
    back = read_print_tiff(data)
    assert back.compression == 8 and back.shape == tile_dots(tile, p.dpi)
    assert coverage == pytest.approx(float(plan_flatbed_layer(rgba, pitch, p, tile, 0).coverage.mean()), abs=1e-6)
    import io
    import tifffile

    with tifffile.TiffFile(io.BytesIO(data)) as tf:   # compressed strips of STRIP_ROWS rows, as RIPs read
        page = tf.pages.first
        assert page.rowsperstrip == STRIP_ROWS and len(page.dataoffsets) == -(-page.shape[0] // STRIP_ROWS)


@pytest.mark.parametrize("kw", [{"choke": 0.3}, {"model": "cmyk", "mirror": True}])
def test_the_rip_reads_a_print_file_strip_by_strip_as_whole(tmp_path, tile, kw):
    """The simulated RIP's preview and the dry run's printed layer, read strip by strip, are
    those of the file read whole."""
    from drivers.flatbed.rip_checks import _opaque, _print_rgb, inspect_and_preview, preview_image
    from drivers.flatbed.tiff import read_print_tiff
    from drivers.jobs.dryrun import resample_printed

    p = printer(tmp_path, **kw)
    rgba = layer(40, 40, seed=6)
    data = print_file(plan_flatbed_layer(rgba, tile.width_mm / 40, p, tile, 0), p, tile)
    problems, preview = inspect_and_preview(data, p, tile, max_side=50)
    whole_problems, tif = inspect_print_file(data, p, tile)
    assert problems == whole_problems == []
    np.testing.assert_array_equal(preview, preview_image(tif, p.white_channel_name, mirrored=p.mirror,
                                                         max_side=50))
    # the dry run's layer against the whole-file formula
    tif = read_print_tiff(data, inverted=p.white_inverted)
    rgb, cover = _print_rgb(tif), _opaque(tif, p.white_channel_name)
    ink = np.clip(1.0 - rgb.min(axis=2), 0.0, 1.0)
    amount = np.maximum(np.clip(cover / max(p.white_density, 1e-6), 0.0, 1.0), ink)[..., None]
    colour = np.where(amount > 0, 1.0 - (1.0 - rgb) / np.maximum(amount, 1e-6), 1.0)
    if p.mirror:
        colour, cover = colour[:, ::-1], cover[:, ::-1]
    want = resample_printed(np.clip(colour, 0.0, 1.0), cover, (33, 47))
    np.testing.assert_allclose(printed_layer_from_tiff(data, p, (33, 47)), want, atol=2e-5)
    # a truncated file is refused by the strip reader too
    problems, preview = inspect_and_preview(data[: len(data) // 2], p, tile)
    assert preview is None and problems and "truncated" in problems[0]
