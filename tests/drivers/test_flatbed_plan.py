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
