"""plan_layer on a small synthetic layer: pass order, transfer mode, mirror / Based White rules."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from drivers.alps.decoder import decode_job
from drivers.alps.opcodes import TransferMode
from drivers.alps.plan import plan_layer
from drivers.raster.sheet import choke, resample_nearest
from alps_testing import FakePrinter

PITCH = 101.6 / 64        # 64 x 64 layer pixels over a 4 in tile


@dataclass(frozen=True)
class FakeTile:
    id: str = "test-tile-4in"
    width_mm: float = 101.6
    height_mm: float = 101.6


@pytest.fixture(scope="module")
def make_printer():
    return lambda **kw: replace(FakePrinter(), **kw)


@pytest.fixture(scope="module")
def fake_tile():
    return FakeTile()


@pytest.fixture(scope="module")
def layer() -> np.ndarray:
    """A disc with a colour ramp, off centre (so a mirror shows), on a clear layer."""
    yy, xx = np.mgrid[0:64, 0:64]
    rgba = np.zeros((64, 64, 4), np.uint8)
    disc = (yy - 30) ** 2 + (xx - 22) ** 2 < 15 ** 2
    rgba[..., 0] = 60 + 3 * xx
    rgba[..., 1] = 200 - 2 * yy
    rgba[..., 2] = 120
    rgba[..., 3] = np.where(disc, 255, 0)
    return rgba


def tile_crop(plane, box):
    r0, c0, rows, cols = box
    return plane[r0:r0 + rows, c0:c0 + cols]


def test_front_view_order_mode_and_round_trip(layer, make_printer, fake_tile):
    plan = plan_layer(layer, PITCH, make_printer(), fake_tile, 3)
    job = plan.job
    assert [p.ink for p in job.passes] == ["white", "white", "cyan", "magenta", "yellow"]
    # five passes of four cassettes: multiPlane, one barcode per pass (ppmtomd 1.6's form)
    assert job.transfer_mode == TransferMode.MULTI_PLANE and job.cassettes == [16, 16, 3, 2, 1]
    assert (job.dpi, job.media, job.paper) == (600, "ohp", "a4")
    assert plan.tile_box_dots == (1986, 1200, 2400, 2400)
    d = decode_job(plan.encode())
    for p, q in zip(job.passes, d.passes):
        assert np.array_equal(p.plane, q.plane)
    alpha = resample_nearest(layer[..., 3] >= 128, PITCH, (2400, 2400), 600, fill=False)
    assert np.array_equal(tile_crop(plan.planes["white"], plan.tile_box_dots), choke(alpha, 2))
    for ink in ("cyan", "magenta", "yellow"):
        assert not (tile_crop(plan.planes[ink], plan.tile_box_dots) & ~alpha).any()
    assert set(plan.coverage) == {"white", "cyan", "magenta", "yellow"}
    assert 0.1 < plan.coverage["white"] < 0.2                 # the disc: pi 15^2 / 64^2 = 0.17


def test_cmyk_with_white_is_multiplane_with_cassettes(layer, make_printer, fake_tile):
    printer = make_printer(colour_inks=("black", "yellow", "magenta", "cyan"), white_passes=1)
    plan = plan_layer(layer, PITCH, printer, fake_tile, 0)
    assert [p.ink for p in plan.job.passes] == ["white", "cyan", "magenta", "yellow", "black"]
    assert plan.job.transfer_mode == TransferMode.MULTI_PLANE
    assert plan.job.cassettes == [16, 3, 2, 1, 0]
    d = decode_job(plan.encode())
    assert d.cassettes == [16, 3, 2, 1, 0] and d.backfeeds == 4


def test_up_to_four_passes_are_colourplane_and_more_than_seven_are_refused(
        layer, make_printer, fake_tile):
    plan = plan_layer(layer, PITCH, make_printer(white_passes=1), fake_tile, 0)
    assert [p.ink for p in plan.job.passes] == ["white", "cyan", "magenta", "yellow"]
    assert plan.job.transfer_mode == TransferMode.COLOUR_PLANE and plan.job.cassettes == []
    assert decode_job(plan.encode()).transfer_mode == TransferMode.COLOUR_PLANE
    seven = plan_layer(layer, PITCH, make_printer(white_passes=4), fake_tile, 0)
    assert seven.job.cassettes == [16, 16, 16, 16, 3, 2, 1]
    with pytest.raises(ValueError, match="make 8 passes; a sheet takes 1 to 7"):
        plan_layer(layer, PITCH, make_printer(white_passes=4, colour_inks=(
            "cyan", "magenta", "yellow", "black")), fake_tile, 0)


def test_reverse_view_with_white_needs_based_white(layer, make_printer, fake_tile):
    with pytest.raises(ValueError, match="Based White"):
        plan_layer(layer, PITCH, make_printer(mirror=True), fake_tile, 0)
    with pytest.raises(ValueError, match="Based White"):
        plan_layer(layer, PITCH, make_printer(), fake_tile, 0, mirror=True)


def test_reverse_view_with_based_white_code(layer, make_printer, fake_tile):
    front = plan_layer(layer, PITCH, make_printer(), fake_tile, 1)
    back = plan_layer(layer, PITCH, make_printer(mirror=True, based_white_code=0x1C),
                      fake_tile, 1)
    assert [p.ink for p in back.job.passes] == ["cyan", "magenta", "yellow", "based-white",
                                                 "based-white"]
    assert back.select_codes == {"based-white": 0x1C}
    # the whole sheet is mirrored, marks and label included (the page is symmetric here)
    assert np.array_equal(back.planes["based-white"], front.planes["white"][:, ::-1])
    d = decode_job(back.encode(), select_codes=back.select_codes)
    assert [p.ink for p in d.passes][-1] == "based-white" and d.passes[3].code == 0x1C


def test_reverse_view_without_white_is_fine(layer, make_printer, fake_tile):
    plan = plan_layer(layer, PITCH, make_printer(white_passes=0), fake_tile, 0, mirror=True)
    assert [p.ink for p in plan.job.passes] == ["cyan", "magenta", "yellow"]


def test_no_registration_marks_leaves_only_the_label(layer, make_printer, fake_tile):
    with_marks = plan_layer(layer, PITCH, make_printer(), fake_tile, 0)
    without = plan_layer(layer, PITCH, make_printer(registration_marks=False), fake_tile, 0)
    r0, c0, rows, cols = without.tile_box_dots
    outside = without.planes["white"].copy()
    outside[r0:r0 + rows, c0:c0 + cols] = False
    assert outside[:r0].sum() == 0                                # nothing above the tile
    assert outside[r0 + rows:].sum() > 0                          # the label below it
    assert with_marks.planes["white"].sum() > without.planes["white"].sum()


def test_bad_profiles_are_refused(layer, make_printer, fake_tile):
    with pytest.raises(ValueError, match="600 dpi"):
        plan_layer(layer, PITCH, make_printer(dpi=1200), fake_tile, 0)
    with pytest.raises(ValueError, match="colour inks"):
        plan_layer(layer, PITCH, make_printer(colour_inks=("cyan", "white")), fake_tile, 0)
    with pytest.raises(ValueError, match=r"\(H, W, 4\) uint8"):
        plan_layer(layer[..., :3], PITCH, make_printer(), fake_tile, 0)


def test_empty_layer_prints_marks_only(make_printer, fake_tile):
    plan = plan_layer(np.zeros((64, 64, 4), np.uint8), PITCH, make_printer(), fake_tile, 8)
    assert all(v == 0.0 for v in plan.coverage.values())
    assert all(not tile_crop(p, plan.tile_box_dots).any() for p in plan.planes.values())
    assert decode_job(plan.encode()).ejects == 1


@pytest.mark.parametrize("fill", [False, True])
def test_per_colour_separation_plans_the_same_sheet_as_the_per_pixel_path(
        tiny_stack, monkeypatch, fill):
    """A real layer (Spot, and the same layer inked all over), planned through the fast
    per-colour separation and through the old per-pixel one: the same dots in every pass."""
    from scipy import ndimage

    import drivers.alps.plan as plan_module
    from drivers.raster.separation import separate
    from fab.exchange.stack_folder import read_stack
    from profiles import load_printer

    stack = read_stack(tiny_stack)
    rgba = stack.images[2].copy()
    if fill:                       # every pixel inked, with the colour of the nearest inked one
        ink = rgba[..., 3] >= 128
        near = ndimage.distance_transform_edt(~ink, return_distances=False, return_indices=True)
        rgba = rgba[near[0], near[1]]
        rgba[..., 3] = 255
    printer = replace(load_printer("alps-md5500"), colour_inks=("cyan", "magenta", "yellow",
                                                                "black"))
    tile = FakeTile("tiny", 20.0, 20.0)
    fast = plan_layer(rgba, stack.pixel_pitch_mm, printer, tile, 2)
    monkeypatch.setattr(plan_module, "separate_uint8",
                        lambda rgb, *a, **k: separate(rgb / 255.0, *a, **k))
    old = plan_layer(rgba, stack.pixel_pitch_mm, printer, tile, 2)
    assert set(fast.planes) == set(old.planes) == {"white", "cyan", "magenta", "yellow", "black"}
    for ink in fast.planes:
        assert np.array_equal(fast.planes[ink], old.planes[ink]), ink
    assert fast.coverage == old.coverage and fast.coverage["cyan"] > 0
    assert fast.encode() == old.encode()


def test_1200_dpi_plans_the_tile_at_1200_across_and_600_down(layer, make_printer, fake_tile):
    """RGL code 04 is 1200 x 600: the 4 in tile is 4800 dots across and 2400 rows down, each
    dot takes the layer pixel under its centre (computed here from the mm, independently), and
    the simulator's picture at 600 dpi shows the disc round, not squashed."""
    from drivers.alps.film import render_reflected

    printer = make_printer(dpi=1200, white_passes=0)
    plan = plan_layer(layer, PITCH, printer, fake_tile, 0)
    assert plan.tile_box_dots == (1986, 2400, 2400, 4800)
    assert (plan.job.dpi, plan.job.page_length_dots, plan.job.page_width_dots) == (1200, 6372, 9600)
    rows = np.floor((np.arange(2400) + 0.5) * 25.4 / 600 / PITCH).astype(int)
    cols = np.floor((np.arange(4800) + 0.5) * 25.4 / 1200 / PITCH).astype(int)
    alpha = layer[..., 3][rows][:, cols] >= 128
    inked = np.zeros_like(alpha)
    for ink in ("cyan", "magenta", "yellow"):
        inked |= tile_crop(plan.planes[ink], plan.tile_box_dots)
    assert not (inked & ~alpha).any() and inked.sum() > 0.5 * alpha.sum()
    d = decode_job(plan.encode())
    assert (d.row_dpi, d.col_dpi) == (600, 1200)
    picture = render_reflected(d, 600, box=plan.tile_box_dots)    # on a white card
    assert picture.shape == (2400, 2400, 3)                       # square pixels
    inked = picture.mean(axis=2) < 0.9
    rr, cc = np.flatnonzero(inked.any(1)), np.flatnonzero(inked.any(0))
    assert (rr[-1] - rr[0]) == pytest.approx(cc[-1] - cc[0], abs=45)   # the disc is round
    six = plan_layer(layer, 152.4 / 64, printer, FakeTile("six", 152.4, 152.4), 0)
    assert six.tile_box_dots[2:] == (3600, 7200)                  # a 6 in tile fits A4
