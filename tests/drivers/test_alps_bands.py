"""The ALPS sheet made and encoded band by band is the whole sheet, dot for dot and byte for byte.

References, made whole and independently of the bands: :func:`alps_testing.whole_sheet_planes`
(each step of the plan on the whole tile or page at once) and ``encode_job(band_rows=None)`` of
jobs holding those whole planes (whose bytes the ppmtomd goldens and the independent decoder
check elsewhere). The layers are real: Spot, computed as the 5-layer tiny stack.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from alps_testing import FakePrinter, whole_sheet_planes
from drivers.alps.decoder import decode_job
from drivers.alps.encoder import cassette_list, encode_job, encode_rows, transfer_mode_for
from drivers.alps.job import AlpsJob, BandedPlane, Pass
from drivers.alps.opcodes import TransferMode
from drivers.alps.plan import plan_layer


@dataclass(frozen=True)
class Tile:
    id: str = "tiny"
    width_mm: float = 20.0
    height_mm: float = 20.0


#: Bands that do not divide the page (3082 rows on a postcard), and one larger than the page.
BANDS = (7, 333, 512, 5000)


@pytest.fixture(scope="module")
def layers(tiny_stack):
    """The tiny Spot stack's layers (64 x 64 px over 20 mm) and their pixel pitch."""
    from fab.exchange.stack_folder import read_stack

    stack = read_stack(tiny_stack)
    return [np.asarray(im) for im in stack.images], stack.pixel_pitch_mm


def printer(**kw) -> FakePrinter:
    return replace(FakePrinter(paper="postcard"), **kw)


def whole_job(plan, planes: dict[str, np.ndarray]) -> AlpsJob:
    """The plan's job with the whole reference planes in its passes."""
    return replace(plan.job, passes=[Pass(p.ink, planes[p.ink]) for p in plan.job.passes])


def assert_planes_equal(plan, planes: dict[str, np.ndarray], coverage: dict[str, float]):
    assert list(plan.planes) == list(planes)
    for ink, plane in planes.items():
        np.testing.assert_array_equal(plan.planes[ink], plane, err_msg=ink)
    assert plan.coverage == coverage


# ------------------------------------------------------------------------------ the plan
@pytest.mark.parametrize("name, kw, plan_kw", [
    ("two white passes, blue noise (5 passes, multiPlane)", {}, {}),
    ("one white pass (4 passes, colourPlane)", {"white_passes": 1}, {}),
    ("error diffusion", {"white_passes": 1}, {"halftone": "error-diffusion"}),
    ("mirrored, Based White over the colour", {"based_white_code": 0x1C}, {"mirror": True}),
    ("CMYK, a wide choke (the distance-transform erosion)",
     {"colour_inks": ("black", "cyan", "magenta", "yellow"), "white_passes": 1,
      "choke_dots": 20}, {}),
    ("no registration marks", {"registration_marks": False}, {}),
    ("1200 x 600 dpi, no white", {"dpi": 1200, "white_passes": 0}, {}),
])
def test_the_banded_plan_is_the_whole_sheet(layers, name, kw, plan_kw):
    images, pitch = layers
    p = printer(**kw)
    rgba = images[2]
    plan = plan_layer(rgba, pitch, p, Tile(), 2, **plan_kw)
    planes, coverage = whole_sheet_planes(rgba, pitch, p, Tile(), 2, **plan_kw)
    assert any(planes[i][plan.tile_box_dots[0]:].any() for i in planes)
    assert_planes_equal(plan, planes, coverage)
    reference = encode_job(whole_job(plan, planes), select_codes=plan.select_codes,
                           band_rows=None)
    for band_rows in BANDS:
        assert plan.encode(band_rows=band_rows) == reference, (name, band_rows)


def test_dots_larger_than_layer_pixels_box_filter_the_layer_first(layers):
    """A 1024 px layer over 20 mm: 2.2 layer pixels per dot, so the coverage is box-filtered
    (at the layer's pixels, once) before the bands are resampled."""
    images, pitch = layers
    fine = np.repeat(np.repeat(images[1], 16, axis=0), 16, axis=1)
    fine[..., :3] = np.roll(fine[..., :3], 5, axis=1)      # colour edges inside the pixels
    p = printer(white_passes=1)
    plan = plan_layer(fine, pitch / 16, p, Tile(), 1)
    planes, coverage = whole_sheet_planes(fine, pitch / 16, p, Tile(), 1)
    assert_planes_equal(plan, planes, coverage)
    assert coverage["cyan"] > 0


def test_coverage_is_counted_whether_or_not_the_plan_was_encoded(layers):
    images, pitch = layers
    p = printer(halftone="error-diffusion")
    counted_alone = plan_layer(images[3], pitch, p, Tile(), 3).coverage
    plan = plan_layer(images[3], pitch, p, Tile(), 3)
    data = plan.encode(band_rows=100)
    assert plan.coverage == counted_alone == whole_sheet_planes(images[3], pitch, p, Tile(), 3)[1]
    assert plan.encode() == data


def test_an_empty_layer_is_marks_only_in_every_band(layers):
    _, pitch = layers
    empty = np.zeros((64, 64, 4), np.uint8)
    plan = plan_layer(empty, pitch, printer(), Tile(), 4)
    planes, coverage = whole_sheet_planes(empty, pitch, printer(), Tile(), 4)
    assert_planes_equal(plan, planes, coverage)
    assert all(v == 0 for v in coverage.values())
    assert plan.encode(band_rows=333) == encode_job(whole_job(plan, planes), band_rows=None)


# --------------------------------------------------------------------------- the encoder
def banded(plane: np.ndarray) -> BandedPlane:
    """A plane that hands out its rows band by band (copies, as a plan makes them)."""
    return BandedPlane(plane.shape, lambda n: (plane[r:r + n].copy()
                                               for r in range(0, plane.shape[0], n)))


@pytest.fixture(scope="module")
def real_planes(layers):
    """Whole planes of a real layer: (page rows, cols), each with data in many rows."""
    images, pitch = layers
    planes, _ = whole_sheet_planes(images[1], pitch, printer(colour_inks=(
        "cyan", "magenta", "yellow", "black")), Tile(), 1)
    return planes


def job_of(passes: list[tuple[str, np.ndarray]], page_rows: int, cols: int) -> AlpsJob:
    inks = [ink for ink, _ in passes]
    mode = transfer_mode_for(len(inks))
    return AlpsJob(600, "ohp", "postcard", cols, page_rows, [Pass(i, p) for i, p in passes],
                   transfer_mode=mode,
                   cassettes=cassette_list(inks) if mode == TransferMode.MULTI_PLANE else [])


def encoder_cases(planes: dict[str, np.ndarray]) -> dict[str, list[tuple[str, np.ndarray]]]:
    white, cyan, magenta, yellow, black = (planes[i] for i in ("white", "cyan", "magenta",
                                                               "yellow", "black"))
    rows = np.flatnonzero(cyan.any(1))
    last_data = int(rows[len(rows) // 2])           # a data row inside the tile
    ends_in_data = slice(0, last_data + 1)          # a plane whose final row holds data: V
    blank = np.zeros_like(white)
    return {
        "white twice then CMY (multiPlane)": [("white", white), ("white", white),
                                              ("cyan", cyan), ("magenta", magenta),
                                              ("yellow", yellow)],
        "four passes (colourPlane)": [("white", white), ("cyan", cyan), ("magenta", magenta),
                                      ("yellow", yellow)],
        "mirrored, seven passes": [(i, p[:, ::-1]) for i, p in
                                   [("cyan", cyan), ("magenta", magenta), ("yellow", yellow),
                                    ("black", black), ("white", white), ("white", white),
                                    ("white", white)]],
        "an empty pass, a short plane ending in a data row (V)": [
            ("white", white), ("black", blank), ("cyan", cyan[ends_in_data]),
            ("yellow", yellow[ends_in_data])],
        "one row only": [("white", white[last_data:last_data + 1]), ("cyan", blank[:1])],
    }


@pytest.mark.parametrize("case", ["white twice then CMY (multiPlane)", "four passes (colourPlane)",
                                  "mirrored, seven passes",
                                  "an empty pass, a short plane ending in a data row (V)",
                                  "one row only"])
def test_banded_planes_encode_to_the_whole_plane_bytes(real_planes, case):
    passes = encoder_cases(real_planes)[case]
    page_rows, cols = real_planes["white"].shape
    whole = job_of(passes, page_rows, cols)
    reference = encode_job(whole, band_rows=None)
    d = decode_job(reference)
    for p, q in zip(whole.passes, d.passes):         # the reference itself decodes to the planes
        np.testing.assert_array_equal(q.plane[:p.plane.shape[0]], p.plane)
        assert q.v_row == (p.plane.shape[0] - 1 if p.plane[-1].any() else None)
    for band_rows in (1, 2, 7, 333, 512, page_rows + 1):
        job = job_of([(i, banded(p)) for i, p in passes], page_rows, cols)
        assert encode_job(job, band_rows=band_rows) == reference, (case, band_rows)
        assert encode_job(whole, band_rows=band_rows) == reference, (case, band_rows)


def test_blank_rows_across_bands_are_one_skip_and_v_is_only_the_final_row():
    """A skip count carried over several blank bands, the compression mode carried over a band
    boundary, and a data row at the end of a band that is not the plane's final row."""
    plane = np.zeros((40, 64), bool)
    plane[3, :40] = True                # PackBits
    plane[4, ::3] = True                # raw
    plane[9] = True                     # the last row of a band of 5 or 10: W, not V
    plane[31, 1::2] = True              # after 21 blank rows
    plane[39, :2] = True                # the final row: V
    reference = encode_rows(plane)
    for band_rows in (1, 3, 5, 10, 40):
        assert encode_rows(banded(plane), band_rows) == reference
    job = job_of([("cyan", plane)], 40, 64)
    d = decode_job(encode_job(job, band_rows=3))
    assert d.passes[0].v_row == 39 and d.passes[0].data_rows == 5
    np.testing.assert_array_equal(d.passes[0].plane, plane)


def test_bands_that_do_not_add_up_or_are_not_bool_are_refused():
    plane = np.zeros((6, 16), bool)
    short = BandedPlane((6, 16), lambda n: iter([plane[:4]]))
    with pytest.raises(ValueError, match="bands hold 4 rows, its plane 6"):
        encode_job(job_of([("cyan", short)], 6, 16))
    wrong = BandedPlane((6, 16), lambda n: iter([plane.astype(np.uint8)]))
    with pytest.raises(ValueError, match="2-D bool array of 16 dots, got uint8"):
        encode_job(job_of([("cyan", wrong)], 6, 16))
    np.testing.assert_array_equal(np.asarray(banded(plane)), plane)
