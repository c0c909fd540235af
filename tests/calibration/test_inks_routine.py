"""The ink calibration end to end on simulated printers whose ribbons differ from the driver's:
chart, simulated print, the printed sheet as the scan, fit, apply, then colours sent through
``print-layer`` compared with what that printer puts on the film.

The printers' ribbons (:mod:`drivers.alps.film_physics`) are physical, dot by dot: out-of-band
absorption, dot spread, trapping and light scattered in the underbase, not the model the fit
uses. The colours asked are a ColorChecker and colours inside the printer's gamut: patches of
random coverage printed on that printer and read off its film (its own colours, so reachable).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from commands import main

PRINTER = "alps-md5500"
TILE = "borosilicate-4in"
CMY = ("cyan", "magenta", "yellow")

#: Simulated printers' own ribbons (examples/simulated-ribbons/): realistic (out-of-band
#: absorption 20-35% over the double pass, dot gain, scattering that acts as Yule-Nielsen n about
#: 1.7-2, trapping); another not looked at while the routine was built (a warm film white,
#: heavier gain and trapping); a harsh one whose gamut misses several ColorChecker colours.
RIBBONS = Path(__file__).resolve().parents[2] / "examples" / "simulated-ribbons"
REALISTIC, WARM, NARROW = "realistic.toml", "warm-white.toml", "narrow-gamut.toml"
SCAN_DPI = 150
CELL_PX = 300      # a patch of the test layers: 12.7 mm at 600 dpi


@pytest.fixture(autouse=True)
def sandbox_profiles(tmp_path, monkeypatch):
    monkeypatch.setenv("MULTILAYER_PROFILE_DIR", str(tmp_path / "user-profiles"))


def _sim(tmp_path, inks_file, name):
    out = tmp_path / name
    return out, f"sim://alps-md5500?inks={inks_file}&out={out}&render_dpi={SCAN_DPI}"


def _sheet(out):
    from PIL import Image

    (picture,) = sorted(out.glob("job-*-reflected.png"))
    with Image.open(picture) as im:
        return np.asarray(im.convert("RGB"), np.float64) / 255.0, picture


def _patch_layer(colours_srgb):
    """A layer of 8 x 8 patches of these colours (sRGB in [0, 1]), each CELL_PX square."""
    side = 8
    img = np.zeros((side * CELL_PX, side * CELL_PX, 4), np.uint8)
    for i, c in enumerate(colours_srgb):
        r, q = divmod(i, side)
        img[r * CELL_PX:(r + 1) * CELL_PX, q * CELL_PX:(q + 1) * CELL_PX, :3] = np.rint(np.asarray(c) * 255)
        img[r * CELL_PX:(r + 1) * CELL_PX, q * CELL_PX:(q + 1) * CELL_PX, 3] = 255
    return img


def _read_patches(sheet, n):
    """Mean sRGB of the central half of each test patch on the sheet picture, the tile where
    the sheet layout puts it."""
    from drivers.raster.sheet import layout_sheet
    from fab.colour import linear_to_srgb, srgb_to_linear
    from profiles import load_printer, load_tile

    printer, tile = load_printer(PRINTER), load_tile(TILE)
    r0, c0, _, _ = layout_sheet(tile.width_mm, tile.height_mm, printer.dpi, printer.paper, printer.mirror).tile_box
    lin = srgb_to_linear(sheet.astype(np.float32))
    f = SCAN_DPI / printer.dpi
    top, left, cell = r0 * f, c0 * f, CELL_PX * f
    out = []
    for i in range(n):
        r, q = divmod(i, 8)
        a, b = int(top + (r + 0.25) * cell), int(top + (r + 0.75) * cell)
        c, d = int(left + (q + 0.25) * cell), int(left + (q + 0.75) * cell)
        out.append(lin[a:b, c:d].reshape(-1, 3).mean(axis=0))
    return linear_to_srgb(np.array(out, np.float32)).astype(np.float64)


def _print_png(tmp_path, img, device, name):
    from PIL import Image

    png = tmp_path / f"{name}.png"
    Image.fromarray(img, "RGBA").save(png)
    assert main(["print-layer", str(png), "--tile", TILE, "--device", device, "--quiet"]) == 0


def _in_gamut_colours(tmp_path, inks_file, rng, n=40):
    """Colours this printer can make: random coverages printed on it (exactly, no separation)
    and read off its film."""
    from drivers.alps.plan import plan_layer
    from drivers.alps.send import send_job
    from profiles import load_printer, load_tile

    printer, tile = load_printer(PRINTER), load_tile(TILE)
    cov = rng.uniform(0.0, 1.0, (n, 3))
    img = _patch_layer(np.ones((n, 3)))
    coverage = {ink: np.zeros(img.shape[:2], np.float32) for ink in CMY}
    for i, c in enumerate(cov):
        r, q = divmod(i, 8)
        for k, ink in enumerate(CMY):
            coverage[ink][r * CELL_PX:(r + 1) * CELL_PX, q * CELL_PX:(q + 1) * CELL_PX] = c[k]
    plan = plan_layer(img, tile.width_mm / img.shape[1], printer, tile, 0, coverage=coverage)
    out, device = _sim(tmp_path, inks_file, "gamut")
    send_job(device, plan.encode(), printer, inks=[p.ink for p in plan.job.passes], tile_id=TILE)
    sheet, _ = _sheet(out)
    return np.round(_read_patches(sheet, n) * 255) / 255


def _errors(tmp_path, asked, inks_file, name):
    from fab.colour import delta_e_2000

    out, device = _sim(tmp_path, inks_file, name)
    _print_png(tmp_path, _patch_layer(asked), device, name)
    sheet, _ = _sheet(out)
    return delta_e_2000(_read_patches(sheet, len(asked)), asked)


@pytest.mark.slow
@pytest.mark.parametrize("ribbons", [REALISTIC, WARM, NARROW], ids=["realistic", "unseen-warm", "narrow-gamut"])
def test_the_routine_brings_printed_colours_to_the_asked_ones(tmp_path, ribbons, capsys):
    from calibration.chart import colorchecker_srgb

    inks_file = RIBBONS / ribbons
    chart = tmp_path / "chart"
    assert main(["calibrate", "inks", "chart", "--printer", PRINTER, "--tile", TILE, "--out", str(chart)]) == 0
    out, device = _sim(tmp_path, inks_file, "chart-print")
    assert main(["calibrate", "inks", "print", str(chart), "--device", device]) == 0
    _, scan = _sheet(out)
    result = tmp_path / "fit"
    assert main(["calibrate", "inks", "fit", str(chart), str(scan), "--out", str(result)]) == 0
    fitted = capsys.readouterr().out
    assert "held-out patches" in fitted
    for name in ("inks.toml", "fit.png", "inks.ti3"):
        assert (result / name).is_file()

    _, cc = colorchecker_srgb()
    asked = np.concatenate([np.round(cc * 255) / 255, _in_gamut_colours(tmp_path, inks_file, np.random.default_rng(7))])
    before = _errors(tmp_path, asked, inks_file, "before")
    assert main(["calibrate", "inks", "apply", str(result / "inks.toml"), "--printer", PRINTER]) == 0
    after = _errors(tmp_path, asked, inks_file, "after")
    report = {part: {"before": [float(np.mean(before[s])), float(np.percentile(before[s], 95))],
                     "after": [float(np.mean(after[s])), float(np.percentile(after[s], 95))]}
              for part, s in (("colorchecker", slice(0, 24)), ("in gamut", slice(24, None)))}
    # how far each ColorChecker colour lies outside this printer's gamut, by the fitted inks:
    # no calibration brings an unreachable colour closer than that
    from fab.colour import srgb_decode_exact
    from drivers.raster.inks_file import read_inks_toml
    from fab.colour import delta_e_2000, linear_to_srgb

    model = read_inks_toml(result / "inks.toml").model
    reach = model.reflectance(model.solve(srgb_decode_exact(asked[:24])))
    outside = delta_e_2000(linear_to_srgb(reach.astype(np.float32)), asked[:24])
    inside = outside < 0.5
    report["colorchecker inside its gamut"] = {"n": int(inside.sum()), "after": [
        float(np.mean(after[:24][inside])), float(np.percentile(after[:24][inside], 95))]}
    print(json.dumps(report))
    mean, p95 = report["in gamut"]["after"]
    assert mean <= 1.5 and p95 <= 3.5, report
    mean, p95 = report["colorchecker"]["after"]
    if ribbons == NARROW:   # its p95 is its gamut's: the colours it can reach must meet the bound
        assert mean <= 1.5, report
        mean, p95 = report["colorchecker inside its gamut"]["after"]
        assert inside.sum() >= 12
    assert mean <= 1.5 and p95 <= 3.5, report
    assert np.all(after[:24] <= outside + 1.0), (after[:24], outside)    # the nearest it can reach
    for part in ("colorchecker", "in gamut"):
        assert report[part]["before"][0] > 3 * report[part]["after"][0], report   # the inks mattered
