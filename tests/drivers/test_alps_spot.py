"""A real stack (Spot, 9 layers at 256 px) planned on borosilicate-4in tiles at 600 dpi.

Checks: 9 jobs that the independent decoder reads back to the planned planes bit for bit; the
white plane is the layer's alpha resampled and eroded by the choke (against scipy.ndimage's
erosion); marks lie outside the tile, identical in every pass; and the reflected picture of the
printed film, blurred over its halftone, matches the layer's colour (mean CIEDE2000 < 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy import ndimage

from drivers.alps.decoder import decode_job
from drivers.alps.film import render_reflected
from drivers.alps.plan import plan_layer
from fab.colour import delta_e_2000, linear_to_srgb, srgb_to_linear
from alps_testing import FakePrinter

pytestmark = pytest.mark.slow
DPI = 600
DOT_MM = 25.4 / DPI


@dataclass
class Planned:
    rgba: np.ndarray
    data: bytes
    packed: dict[str, np.ndarray]       # np.packbits of LayerPlan.planes (8x smaller to keep)
    box: tuple[int, int, int, int]
    order: list[str]


@pytest.fixture(scope="session")
def spot(tmp_path_factory):
    from commands import main
    from fab.exchange.stack_folder import read_stack
    from profiles import load_tile

    out = tmp_path_factory.mktemp("spot") / "stack"
    assert main(["compute", "examples/spot/spot_triangulated.obj", "--out", str(out),
                 "--layers", "9", "--resolution", "256", "--view", "+x", "--quiet"]) == 0
    stack = read_stack(out)
    tile = load_tile("borosilicate-4in")
    planned = []
    for k, rgba in enumerate(stack.images):
        plan = plan_layer(rgba, stack.pixel_pitch_mm, FakePrinter(), tile, k)
        planned.append(Planned(rgba, plan.encode(),
                               {i: np.packbits(p, axis=1) for i, p in plan.planes.items()},
                               plan.tile_box_dots, [p.ink for p in plan.job.passes]))
    return stack, tile, planned, FakePrinter()


def nearest_alpha(rgba: np.ndarray, pitch: float, rows: int, cols: int) -> np.ndarray:
    """Independent nearest resampling: the layer pixel under each dot centre."""
    ri = np.floor((np.arange(rows) + 0.5) * DOT_MM / pitch).astype(int)
    ci = np.floor((np.arange(cols) + 0.5) * DOT_MM / pitch).astype(int)
    ink = rgba[..., 3] >= 128
    out = np.zeros((rows, cols), bool)
    ok_r, ok_c = ri < ink.shape[0], ci < ink.shape[1]
    out[np.ix_(ok_r, ok_c)] = ink[np.ix_(ri[ok_r], ci[ok_c])]
    return out


def crop(plane: np.ndarray, box) -> np.ndarray:
    r0, c0, rows, cols = box
    return plane[r0:r0 + rows, c0:c0 + cols]


def test_nine_jobs_decode_to_the_planned_planes(spot):
    _, tile, planned, _ = spot
    assert len(planned) == 9
    for p in planned:
        d = decode_job(p.data)
        assert [q.ink for q in d.passes] == p.order == ["white", "white", "cyan", "magenta",
                                                        "yellow"]
        assert d.ejects == 1 and d.backfeeds == 4 and [q.flag for q in d.passes][-1] == 0x80
        for q in d.passes:
            assert np.array_equal(np.packbits(q.plane, axis=1), p.packed[q.ink])
        assert p.box[2:] == (2400, 2400)                        # 101.6 mm at 600 dpi


def test_white_is_alpha_eroded_by_the_choke(spot):
    stack, _, planned, printer = spot
    r = printer.choke_dots
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    disk = yy ** 2 + xx ** 2 <= r ** 2
    for p in planned:
        white = crop(np.unpackbits(p.packed["white"], axis=1).astype(bool), p.box)
        alpha = nearest_alpha(p.rgba, stack.pixel_pitch_mm, *p.box[2:])
        expected = ndimage.binary_erosion(alpha, structure=disk, border_value=0)
        assert np.array_equal(white, expected)
        for ink in ("cyan", "magenta", "yellow"):               # colour only where the layer is
            colour = crop(np.unpackbits(p.packed[ink], axis=1).astype(bool), p.box)
            assert not (colour & ~alpha).any()


def test_marks_outside_the_tile_and_in_every_pass(spot):
    _, _, planned, _ = spot
    for p in planned:
        planes = {i: np.unpackbits(v, axis=1).astype(bool) for i, v in p.packed.items()}
        r0, c0, rows, cols = p.box
        outside = np.ones_like(planes["white"])
        gap = 40                                                # 2 mm clear around the tile
        outside[r0 - gap:r0 + rows + gap, c0 - gap:c0 + cols + gap] = False
        ring = np.zeros_like(outside)
        ring[r0 - gap:r0 + rows + gap, c0 - gap:c0 + cols + gap] = True
        ring[r0:r0 + rows, c0:c0 + cols] = False
        marks = planes["white"] & outside
        assert marks.sum() > 4 * 2 * 140 * 3                   # four crosses at least
        for plane in planes.values():
            assert not (plane & ring).any()                     # nothing just outside the tile
            assert np.array_equal(plane & outside, marks)       # same marks in every pass
        # the four crosses: one in each quadrant around the tile
        for rs in (slice(0, r0), slice(r0 + rows, None)):
            for cs in (slice(0, c0), slice(c0 + cols, None)):
                assert marks[rs, cs].any()


def film_delta_e(rgba: np.ndarray, data: bytes, box, pitch: float, sigma: float = 3.0):
    """Mean CIEDE2000 of the blurred reflected film against the layer where alpha > 0.

    The film is rendered from the decoded job (only around the layer's ink, to save time),
    averaged in linear light with a Gaussian normalised over the layer's ink mask (so the clear
    film around a shape does not bleed in), and read at the layer's pixel centres.
    """
    d = decode_job(data)
    m = nearest_alpha(rgba, pitch, *box[2:])
    rr, cc = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
    pad = int(4 * sigma)
    r0, r1 = max(rr[0] - pad, 0), min(rr[-1] + 1 + pad, box[2])
    c0, c1 = max(cc[0] - pad, 0), min(cc[-1] + 1 + pad, box[3])
    sub = (box[0] + r0, box[1] + c0, r1 - r0, c1 - c0)
    lin = srgb_to_linear(render_reflected(d, box=sub))
    w = m[r0:r1, c0:c1].astype(np.float32)
    num = np.stack([ndimage.gaussian_filter(lin[..., c] * w, sigma) for c in range(3)], -1)
    blur = num / np.maximum(ndimage.gaussian_filter(w, sigma), 1e-6)[..., None]
    sel = rgba[..., 3] > 0
    yy, xx = np.nonzero(sel)
    ry = ((yy + 0.5) * pitch / DOT_MM).astype(int) - r0         # dot under each pixel centre
    rx = ((xx + 0.5) * pitch / DOT_MM).astype(int) - c0
    seen = linear_to_srgb(blur[ry, rx])
    return float(np.mean(delta_e_2000(rgba[yy, xx, :3] / 255.0, seen))), int(sel.sum())


def test_reflected_film_matches_the_layer(spot):
    stack, _, planned, _ = spot
    results = [film_delta_e(p.rgba, p.data, p.box, stack.pixel_pitch_mm) for p in planned]
    print("\nfilm vs layer, mean CIEDE2000 per layer (pixels):",
          ", ".join(f"{de:.2f} ({n})" for de, n in results))
    for de, n in results:
        assert n > 0 and de < 6.0
    total = sum(de * n for de, n in results) / sum(n for _, n in results)
    assert total < 6.0


def test_error_diffusion_film_matches_too(spot):
    stack, tile, planned, printer = spot
    p = planned[2]
    plan = plan_layer(p.rgba, stack.pixel_pitch_mm, printer, tile, 2,
                      halftone="error-diffusion")
    de, _ = film_delta_e(p.rgba, plan.encode(), plan.tile_box_dots, stack.pixel_pitch_mm)
    print(f"\nerror diffusion, layer 2: mean CIEDE2000 {de:.2f}")
    assert de < 6.0
