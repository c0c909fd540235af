"""The ESC/P2 path band by band: the stream made from bands of rows is the whole planes' stream.

Every reference is computed the whole-tile way, independently of the banded path: the stream of
``encode_job`` on whole planes (checked against hand-assembled bytes and the independent decoder
in test_escp2_roundtrip.py and test_escp2_weave.py), the halftone of the whole plane, and the
flatbed driver's job made as it was before bands (the whole plan, its planes, one job).
"""

from __future__ import annotations

import gc
import hashlib
import weakref
from dataclasses import replace

import numpy as np
import pytest

from drivers.escp2.decoder import crop, decode_job, tokenize
from drivers.escp2.encoder import (Escp2Job, PlaneBands, encode_job, iter_job, job_summary,
                                   job_trailer)
from drivers.flatbed.plan import escp2_job_in_bands, escp2_planes, plan_flatbed_layer, tile_dots
from drivers.raster.halftone import blue_noise_levels, blue_noise_threshold
from fab.exchange.stack_folder import read_stack
from flatbed_testing import write_flatbed_profile
from profiles import load_printer, load_tile

WHITE_CODE = 0x40
INKS = ("cyan", "magenta", "yellow", "black")


def params(data: bytes, name: str) -> tuple:
    (t,) = [t for t in tokenize(data) if t.name == name]
    return t.values


def command_names(data: bytes) -> list[str]:
    return [t.name for t in tokenize(data)]


def flatbed(tmp_path, **kw):
    """A tiny flatbed printer profile at 720 dpi (the 20 mm tile is 567 x 567 dots)."""
    kw.setdefault("dpi", 720)
    folder = tmp_path / f"printers-{hashlib.sha256(repr(sorted(kw.items())).encode()).hexdigest()[:8]}"
    return load_printer(write_flatbed_profile(folder, **kw))


@pytest.fixture(scope="module")
def tile(tiny_profiles):
    return load_tile(tiny_profiles[1])


@pytest.fixture(scope="module")
def stack(tiny_stack):
    return read_stack(tiny_stack)


@pytest.fixture(scope="module")
def spot_planes(stack, tile, tmp_path_factory):
    """bits -> the halftoned planes of layer 2 of the tiny Spot stack at 720 dpi (567 x 567),
    made whole; white cleared in rows 200:250 and every ink in rows 300:420 (the layer is inked
    in rows 177:478), so that bands with some ink without a dot and skipped passes (whole groups
    of them) across band edges occur."""
    p = flatbed(tmp_path_factory.mktemp("spot"))
    plan = plan_flatbed_layer(stack.images[2], stack.pixel_pitch_mm, p, tile, 2)
    out = {}
    for bits in (1, 2):
        planes = escp2_planes(plan, INKS, bits)
        planes["white"][200:250] = 0
        for plane in planes.values():
            plane[300:420] = 0
        out[bits] = planes
    return out


def banded(job: Escp2Job, band_rows: int, leave_out_blank: bool = True):
    """The job with its planes given band by band, as copies (so no band shares the whole
    planes' memory); inks without a dot in a band left out of it (or given as zeros)."""
    whole, calls = job.planes, []

    def planes_for(r0: int, r1: int) -> dict[str, np.ndarray]:
        calls.append((r0, r1))
        band = {ink: plane[r0:r1].copy() for ink, plane in whole.items()}
        return {ink: p for ink, p in band.items() if p.any() or not leave_out_blank}

    return replace(job, planes=PlaneBands(tuple(whole), job.shape, planes_for, band_rows)), calls


def spot_job(planes, **kw) -> Escp2Job:
    rows, cols = next(iter(planes.values())).shape
    return Escp2Job(720, 720, planes, white_code=WHITE_CODE, top_dots=3, left_dots=5,
                    page_length_dots=rows + 10, page_width_dots=cols + 9, **kw)


# ============================================================================ the encoder
@pytest.mark.parametrize("bits", [1, 2])
@pytest.mark.parametrize("white_first", [True, False])
@pytest.mark.parametrize("weave, band_lines", [("printer", 90), ("interleave", 16),
                                                ("interleave", 5)])
def test_the_banded_stream_is_the_whole_planes_stream(spot_planes, bits, white_first, weave,
                                                      band_lines):
    planes = spot_planes[bits]
    job = spot_job(planes, bits=bits, white_first=white_first, weave=weave,
                   nozzle_pitch_dpi=180, band_lines=band_lines, remote=bits == 2)
    whole = encode_job(job)
    group = 1 if weave == "printer" else 4 * band_lines          # 720 dpi rows, 180 dpi head
    # the case is what it should be: a first pass below the top, passes skipped
    assert params(whole, "vertical_absolute")[0] > job.top_dots
    assert max(t.values[0] for t in tokenize(whole) if t.name == "vertical_relative") > group
    for band_rows in (1, 7, 100, 512, 567, 10_000):
        for leave_out_blank in (True, False):
            job_in_bands, calls = banded(job, band_rows, leave_out_blank)
            data = b"".join(iter_job(job_in_bands))
            assert data == whole, (band_rows, leave_out_blank)
        step = -(-band_rows // group) * group
        assert calls == [(r, min(r + step, 567)) for r in range(0, 567, step)]
    d = decode_job(data, white_code=WHITE_CODE)
    back = crop(d, 3, 5, 567, 567, inks=planes)
    for ink, plane in planes.items():
        np.testing.assert_array_equal(back[ink], plane, err_msg=ink)


def test_the_first_printed_pass_in_a_later_band_moves_absolutely():
    """Bands without a dot before the first printed pass: ``ESC(V`` to it, then ``ESC(v`` moves
    counted from it across the next bands' empty rows."""
    plane = np.zeros((40, 6), np.uint8)
    plane[23, 1] = plane[24, 2] = plane[37, 5] = 2
    job = Escp2Job(720, 720, {"black": plane, "cyan": np.zeros_like(plane)}, top_dots=2,
                   remote=False, pre_init=False)
    whole = encode_job(job)
    for band_rows in (1, 3, 10, 24):
        assert encode_job(banded(job, band_rows)[0]) == whole, band_rows
    moves = [(t.name, t.values) for t in tokenize(whole) if t.name.startswith("vertical")]
    assert moves == [("vertical_absolute", (25,)), ("vertical_relative", (1,)),
                     ("vertical_relative", (13,))]


def test_a_job_with_no_dot_in_any_band_is_the_empty_job():
    job = Escp2Job(720, 720, {"cyan": np.zeros((9, 4), np.uint8)})
    assert encode_job(banded(job, 2)[0]) == encode_job(job)
    assert "raster" not in command_names(encode_job(job))


def test_bands_are_made_one_at_a_time_and_let_go():
    """The header comes before any band is made, each band's chunk from one call, and no band's
    planes are still referenced when the next one is made."""
    rng = np.random.default_rng(5)
    planes = {ink: rng.integers(0, 4, (50, 30)).astype(np.uint8) for ink in ("cyan", "white")}
    job = Escp2Job(720, 720, planes, white_code=WHITE_CODE, weave="interleave",
                   nozzle_pitch_dpi=360, band_lines=3)           # groups of 6 rows
    alive: list[weakref.ref] = []
    calls = []

    def planes_for(r0, r1):
        gc.collect()
        assert all(ref() is None for ref in alive), f"a band before rows {r0}:{r1} is alive"
        calls.append((r0, r1))
        band = {ink: plane[r0:r1].copy() for ink, plane in planes.items()}
        alive.extend(weakref.ref(p) for p in band.values())
        return band

    chunks = iter_job(replace(job, planes=PlaneBands(("cyan", "white"), (50, 30), planes_for, 8)))
    next(chunks)
    assert calls == []                                          # the header needs no band
    for n in range(1, 6):
        next(chunks)
        assert len(calls) == n
    assert calls == [(0, 12), (12, 24), (24, 36), (36, 48), (48, 50)]   # 8 rows: 2 groups
    assert list(chunks) == [job_trailer(job)]
    assert encode_job(replace(job, planes=PlaneBands(("cyan", "white"), (50, 30), planes_for, 8))) \
        == encode_job(job)


def test_job_summary_counts_band_by_band():
    rng = np.random.default_rng(2)
    planes = {"yellow": rng.integers(0, 4, (21, 8)).astype(np.uint8),
              "black": np.zeros((21, 8), np.uint8)}
    job = Escp2Job(720, 720, planes)
    assert job_summary(banded(job, 4)[0]) == job_summary(job)


def whole_job(**kw) -> Escp2Job:
    return Escp2Job(**{"dpi_x": 720, "dpi_y": 720,
                       "planes": {"cyan": np.zeros((6, 4), np.uint8)}, **kw})


@pytest.mark.parametrize("band, match", [
    ({"cyan": np.full((2, 4), 4, np.uint8)}, r"plane 'cyan': values must be 0..3 for bits=2, "
                                             r"got 4..4"),
    ({"cyan": np.zeros((2, 4), float)}, "plane 'cyan': expected a 2-D integer array"),
    ({"cyan": np.zeros((3, 4), np.uint8)}, r"plane 'cyan' has shape \(3, 4\) in rows 2:4, "
                                           r"expected \(2, 4\)"),
    ({"magenta": np.zeros((2, 4), np.uint8)}, "rows 2:4 have a plane 'magenta' the job does "
                                              "not list"),
])
def test_each_band_is_checked_as_whole_planes_are(band, match):
    def planes_for(r0, r1):
        return band if r0 == 2 else {"cyan": np.zeros((r1 - r0, 4), np.uint8)}

    job = whole_job(planes=PlaneBands(("cyan",), (6, 4), planes_for, 2))
    with pytest.raises(ValueError, match=match):
        encode_job(job)


@pytest.mark.parametrize("inks, kw, match", [
    (("orange",), {}, "unknown ink 'orange'"),
    (("white",), {}, "needs white_code"),
    (("white",), {"white_code": 0x02}, "already the colour byte of 'cyan'"),
    ((), {}, "at least one plane"),
    (("cyan",), {"page_width_dots": 1}, "smaller than the planes"),
])
def test_the_job_is_checked_before_any_band_is_made(inks, kw, match):
    """The messages of whole planes, at the call (before the header), no band made."""
    def planes_for(r0, r1):
        raise AssertionError("no band should be made")

    job = whole_job(planes=PlaneBands(inks, (6, 4), planes_for, 2), **kw)
    with pytest.raises(ValueError, match=match):
        iter_job(job)
    whole = whole_job(planes={ink: np.zeros((6, 4), np.uint8) for ink in inks}, **kw)
    with pytest.raises(ValueError, match=match):
        encode_job(whole)


# ============================================================================ the halftone
@pytest.mark.parametrize("levels", [1, 3])
def test_a_band_of_the_halftone_is_those_rows_of_the_whole_one(levels):
    rng = np.random.default_rng(levels)
    cov = rng.random((300, 70)).astype(np.float32)
    whole = blue_noise_levels(cov, levels, seed=1007)
    dots = blue_noise_threshold(cov, seed=3)
    for r0, r1 in ((0, 1), (127, 129), (5, 300), (128, 256), (299, 300), (40, 47)):
        np.testing.assert_array_equal(blue_noise_levels(cov[r0:r1], levels, 1007, row0=r0),
                                      whole[r0:r1], err_msg=f"{r0}:{r1}")
        np.testing.assert_array_equal(blue_noise_threshold(cov[r0:r1], 3, row0=r0), dots[r0:r1])
    assert not np.array_equal(blue_noise_levels(cov[5:300], levels, 1007), whole[5:300])


@pytest.mark.parametrize("kw", [{}, {"mirror": True, "choke": 0.2}, {"mode": "only"}])
def test_the_planes_of_a_planned_band_are_those_rows_of_the_whole_planes(stack, tile, tmp_path,
                                                                         kw):
    p = flatbed(tmp_path, **kw)
    image, pitch = stack.images[1], stack.pixel_pitch_mm
    whole = escp2_planes(plan_flatbed_layer(image, pitch, p, tile, 1), INKS, 2)
    rows = tile_dots(tile, 720)[0]
    assert whole and rows == 567
    for r0, r1 in ((0, 1), (283, 284), (100, 228), (500, 567)):
        band = escp2_planes(plan_flatbed_layer(image, pitch, p, tile, 1, rows=(r0, r1)), INKS, 2)
        for ink, plane in whole.items():
            want = plane[r0:r1]
            if want.any():
                np.testing.assert_array_equal(band[ink], want, err_msg=f"{ink} {r0}:{r1}")
            else:
                assert ink not in band


# ============================================================================ the flatbed driver
def job_the_whole_tile_way(image, pitch, printer, tile, k) -> tuple[bytes, dict[str, np.ndarray]]:
    """The ESC/P2 job of a tile as the driver made it before bands: the whole plan, its whole
    planes (the first colour ink's blank plane when none has a dot), one encode."""
    e = printer.escp2
    plan = plan_flatbed_layer(image, pitch, printer, tile, k)
    planes = escp2_planes(plan, tuple(e["inks"]), int(e["dot_bits"]))
    rows, cols = plan.shape
    if not planes:
        planes = {e["inks"][0]: np.zeros((rows, cols), np.uint8)}
    job = Escp2Job(dpi_x=plan.dpi, dpi_y=plan.dpi, planes=planes, bits=int(e["dot_bits"]),
                   white_code=int(e["white_channel_code"]) if "white" in planes else None,
                   band_lines=int(e["band_lines"]), white_first=not plan.mirror,
                   page_width_dots=cols, page_length_dots=rows)
    return encode_job(job), planes


@pytest.mark.parametrize("kw, layers", [
    ({}, (0, 2, 4)),
    ({"mirror": True, "choke": 0.3}, (2,)),                    # white last
    ({"dot_bits": 1, "inks": ("cyan", "magenta", "yellow")}, (3,)),
    ({"mode": "none"}, (2,)),                                  # no white
])
def test_prepare_gives_the_bytes_of_the_whole_tile_path(stack, tile, tmp_path, kw, layers):
    from drivers.flatbed.tile_driver import Escp2TileDriver

    p = flatbed(tmp_path, **kw)
    driver = Escp2TileDriver(p, tile, stack, f"file://{tmp_path / 'out.prn'}")
    rows, cols = tile_dots(tile, 720)
    for k in layers:
        want, planes = job_the_whole_tile_way(stack.images[k], stack.pixel_pitch_mm, p, tile, k)
        prepared = driver.prepare(k)
        assert prepared.data == want, k
        shares = ", ".join(f"{ink} {100 * float((plane > 0).mean()):.1f}%"
                           for ink, plane in planes.items())
        assert prepared.description.endswith(f"dots {shares}") and f"{cols} x {rows} dots" in prepared.description
        assert f"{len(want) / 1e6:.2f} MB" in prepared.description
    assert params(prepared.data, "colour_mode") == (0, 2)


@pytest.mark.parametrize("kw, colour_mode", [
    ({"inks": ("black", "cyan", "magenta", "yellow")}, 1),   # the first ink's blank plane: grey
    ({"inks": ("cyan", "magenta", "yellow", "black")}, 2),
    ({"inks": ("black", "cyan", "magenta", "yellow"), "mode": "flood"}, 2),   # white prints
])
def test_a_tile_without_colour_has_the_whole_tile_paths_inks(tile, tmp_path, kw, colour_mode):
    """The header's colour mode follows the inks that print (known only after the raster):
    grey for a job of black alone, as the whole tile's job had it."""
    p = flatbed(tmp_path, **kw)
    image = np.zeros((64, 64, 4), np.uint8)                    # no coverage anywhere
    pitch = tile.width_mm / 64
    want, planes = job_the_whole_tile_way(image, pitch, p, tile, 0)
    data, dots = escp2_job_in_bands(image, pitch, p, tile, 0, band_rows=100)
    assert data == want
    assert dots == ({"white": 567 * 567} if "mode" in kw else {kw["inks"][0]: 0})
    assert params(data, "colour_mode") == (0, colour_mode)


@pytest.mark.parametrize("band_rows", [7, 64, 566, 567, 4096])
def test_the_job_in_bands_does_not_depend_on_the_band_size(stack, tile, tmp_path, band_rows):
    p = flatbed(tmp_path, choke=0.2)
    want, planes = job_the_whole_tile_way(stack.images[1], stack.pixel_pitch_mm, p, tile, 1)
    data, dots = escp2_job_in_bands(stack.images[1], stack.pixel_pitch_mm, p, tile, 1,
                                    band_rows=band_rows)
    assert data == want
    assert dots == {ink: int(np.count_nonzero(plane)) for ink, plane in planes.items()}
