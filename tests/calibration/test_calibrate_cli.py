"""``multilayer calibrate`` end to end on synthetic scans, its errors, and compute using the result.

Synthetic scans (calibration.synthetic) come from known parameters: the chart attenuated through
the model in linear light, then rotated, warped in perspective, blurred, noised and unevenly lit
(light falls by 10 % across the chart; ``calibrate fit`` flat-fields every scan with a plane fitted
to the white gutters between the patches, so the fall-off does not leak into A and beta).
"""

from __future__ import annotations

import json
import shutil
import tomllib
from types import SimpleNamespace

import numpy as np
import pytest

from commands import main

TILE = "borosilicate-4in"
A = np.array([0.55, 0.60, 0.68])
SIGMA = np.array([0.040, 0.050, 0.060])
BETA = np.array([0.030, 0.036, 0.045])
COUNTS = (0, 1, 2, 4, 8)
ANGLES = {0: 7.0, 1: -12.0, 2: 95.0, 4: 181.0, 8: -80.0}


@pytest.fixture(autouse=True)
def sandbox_profiles(tmp_path, monkeypatch):
    monkeypatch.setenv("MULTILAYER_PROFILE_DIR", str(tmp_path / "user-profiles"))


def _save(path, img):
    from PIL import Image

    Image.fromarray(np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)).save(path)


def _scans(chart, folder, spacing, seed=0, **kw):
    from calibration.synthetic import synthetic_scan

    rng = np.random.default_rng(seed)
    paths = {}
    for n in COUNTS:
        img, _ = synthetic_scan(chart, A=A, sigma_per_mm=SIGMA, beta_per_mm=BETA,
                                depth_mm=n * spacing, rng=rng, angle_deg=ANGLES[n],
                                perspective=0.06, blur_px=1.0, noise=0.01, light_gradient=0.1, **kw)
        paths[n] = folder / f"scan_{n}.png"
        _save(paths[n], img)
    return paths


@pytest.fixture(scope="module")
def chart_dir(tmp_path_factory):
    """A 150 dpi chart for a test printer, and five synthetic scans of it."""
    from calibration.chart import make_chart
    from profiles import load_tile

    folder = tmp_path_factory.mktemp("chart")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MULTILAYER_PROFILE_DIR", str(folder / "no-profiles"))
        tile = load_tile(TILE)
    chart = make_chart(SimpleNamespace(id="test-150dpi", dpi=150), tile, seed=0)
    chart.layout["printer"], chart.layout["tile"] = "test-150dpi", TILE
    chart.write(folder)
    paths = _scans(chart, folder, tile.layer_spacing_mm)
    return folder, paths, tile


def _args(paths, counts=COUNTS):
    return [f"{paths[n]}={n}" for n in counts]


@pytest.fixture(scope="module")
def fitted(chart_dir, tmp_path_factory):
    folder, paths, _ = chart_dir
    out = tmp_path_factory.mktemp("fit")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MULTILAYER_PROFILE_DIR", str(out / "no-profiles"))
        code = main(["calibrate", "fit", str(folder), *_args(paths), "--out", str(out)])
    return code, out


def test_fit_recovers_the_parameters(fitted, capsys):
    code, out = fitted
    assert code == 0
    cal = tomllib.loads((out / "calibration.toml").read_text())
    got = cal["model"]
    np.testing.assert_allclose(got["A"], A, rtol=0.05)
    np.testing.assert_allclose(got["sigma_per_mm"], SIGMA, rtol=0.05)
    np.testing.assert_allclose(got["beta_per_mm"], BETA, rtol=0.05)
    assert cal["fit"]["dE00_mean"] < 1.0 and cal["fit"]["dE00_p95"] < 1.0
    assert cal["tile"] == TILE and cal["printer"] == "test-150dpi" and cal["chart"] == "fab-chart-v1"
    assert cal["layers"] == list(COUNTS)
    assert (out / "fit.png").is_file()
    assert sorted(p.name for p in out.glob("overlay_*.png")) == sorted(f"overlay_scan_{n}.png" for n in COUNTS)


def test_fit_has_no_bias_in_A_and_honest_uncertainties(fitted):
    """Known parameters, 10 % light fall-off, blur, noise, perspective: every parameter within
    0.8 % of the truth and within 3 of its reported standard deviations. (Normalising the light
    field to its brightest corner left A 1-1.5 % off at 5-8 reported sigmas.)"""
    _, out = fitted
    cal = tomllib.loads((out / "calibration.toml").read_text())
    for key, std_key, truth in (("A", "A_std", A), ("sigma_per_mm", "sigma_std_per_mm", SIGMA),
                                ("beta_per_mm", "beta_std_per_mm", BETA)):
        got, std = np.asarray(cal["model"][key]), np.asarray(cal["fit"][std_key])
        assert np.abs(got / truth - 1).max() < 0.008, (key, got / truth - 1)
        assert np.all(np.abs(got - truth) < 3 * std), (key, (got - truth) / std)


def _foreign_scan(chart_dir, n=4):
    """A scan of the same printer's chart printed with --seed 1 (same fiducials, patches elsewhere)."""
    from calibration.chart import make_chart
    from calibration.synthetic import synthetic_scan

    folder, _, tile = chart_dir
    path = folder / f"seed1_scan_{n}.png"
    if not path.exists():
        other = make_chart(SimpleNamespace(id="test-150dpi", dpi=150), tile, seed=1)
        img, _ = synthetic_scan(other, A=A, sigma_per_mm=SIGMA, beta_per_mm=BETA,
                                depth_mm=n * tile.layer_spacing_mm, rng=np.random.default_rng(3),
                                angle_deg=33.0, perspective=0.06, blur_px=1.0, noise=0.01,
                                light_gradient=0.1)
        _save(path, img)
    return path


def test_a_scan_of_another_chart_is_named_and_nothing_written(chart_dir, tmp_path, capsys):
    folder, paths, _ = chart_dir
    foreign = _foreign_scan(chart_dir)
    out = tmp_path / "out"
    scans = [f"{paths[0]}=0", f"{paths[1]}=1", f"{paths[2]}=2", f"{foreign}=4", f"{paths[8]}=8"]
    assert main(["calibrate", "fit", str(folder), *scans, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    line = [t for t in err.splitlines() if "error" in t]
    assert len(line) == 1 and "seed1_scan_4.png (N = 4) does not show the same chart" in line[0]
    assert "nothing written" in line[0] and "Traceback" not in err
    assert not out.exists()
    # the user insists: written, with the problem kept in calibration.toml
    assert main(["calibrate", "fit", str(folder), *scans, "--out", str(out),
                 "--accept-inconsistent"]) == 0
    assert "warning: seed1_scan_4.png (N = 4)" in capsys.readouterr().err
    cal = tomllib.loads((out / "calibration.toml").read_text())
    assert any("seed1_scan_4.png" in t for t in cal["fit"]["inconsistent"])


def test_swapped_tile_counts_are_named_and_nothing_written(chart_dir, tmp_path, capsys):
    folder, paths, _ = chart_dir
    out = tmp_path / "out"
    scans = [f"{paths[0]}=0", f"{paths[1]}=1", f"{paths[4]}=2", f"{paths[2]}=4", f"{paths[8]}=8"]
    assert main(["calibrate", "fit", str(folder), *scans, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "scan_4.png (N = 2) and scan_2.png (N = 4) look swapped" in err and "nothing written" in err
    assert not out.exists()


def test_fit_prints_uncertainties_and_the_held_out_table(chart_dir, tmp_path, capsys):
    folder, paths, _ = chart_dir
    assert main(["calibrate", "fit", str(folder), *_args(paths, (0, 1, 8)), "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "±" in text and "held-out CIEDE2000" in text and "worst held-out patches" in text
    assert "multilayer calibrate apply" in text


def test_without_flat_field_the_light_fall_off_biases_the_fit(chart_dir, tmp_path):
    """The flat field matters: without it, A is off by about 5 % (measured 5.6 % in red)."""
    folder, paths, _ = chart_dir
    assert main(["calibrate", "fit", str(folder), *_args(paths), "--out", str(tmp_path),
                 "--no-flat-field"]) == 0
    got = tomllib.loads((tmp_path / "calibration.toml").read_text())["model"]
    assert np.abs(np.asarray(got["A"]) / A - 1).max() > 0.03


def _unreadable(folder, paths, tmp):
    bad = tmp / "scan_2.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 20)
    return [f"{paths[0]}=0", f"{paths[1]}=1", f"{bad}=2", f"{paths[4]}=4"], "scan_2.png"


def _no_chart(folder, paths, tmp):
    rng = np.random.default_rng(5)
    empty = tmp / "empty.png"
    _save(empty, np.clip(0.6 + rng.normal(0, 0.05, (400, 400, 3)), 0, 1))
    return [f"{paths[0]}=0", f"{empty}=1", f"{paths[2]}=2", f"{paths[4]}=4"], "empty.png"


@pytest.mark.parametrize("make", [
    _unreadable,
    _no_chart,
    lambda f, p, t: ([f"{p[0]}=0", f"{p[1]}", f"{p[2]}=2", f"{p[4]}=4"], "depth is missing"),
    lambda f, p, t: ([f"{p[0]}=0", f"{p[1]}=one", f"{p[2]}=2"], "whole number"),
    lambda f, p, t: ([f"{p[0]}=0", f"{p[1]}=1"], "need scans at 3 or more depths, got 2"),
    lambda f, p, t: ([f"{p[1]}=1", f"{p[2]}=2", f"{p[4]}=4"], "N = 0"),
    lambda f, p, t: ([f"{p[0]}=0", f"{p[1]}=1", f"{p[2]}=1"], "more than one scan for N = 1"),
], ids=["unreadable", "no-chart", "missing-depth", "bad-depth", "two-depths", "no-zero", "duplicate"])
def test_bad_input_exits_2_and_writes_nothing(chart_dir, tmp_path, capsys, make):
    from profiles import load_tile, user_profile_dir

    folder, paths, _ = chart_dir
    scans, expect = make(folder, paths, tmp_path)
    out = tmp_path / "out"
    assert main(["calibrate", "fit", str(folder), *scans, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert expect in err and "nothing written" in err and "Traceback" not in err
    assert not out.exists()
    assert not (user_profile_dir() / "tiles").exists()
    assert load_tile(TILE).airlight.calibrated is False


def test_scan_without_the_chart_says_so(chart_dir, tmp_path, capsys):
    folder, paths, _ = chart_dir
    scans, _ = _no_chart(folder, paths, tmp_path)
    assert main(["calibrate", "fit", str(folder), *scans, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.lower()
    assert "empty.png" in err and ("chart" in err or "fiducial" in err)


def test_missing_chart_json_exits_2(tmp_path, chart_dir, capsys):
    _, paths, _ = chart_dir
    assert main(["calibrate", "fit", str(tmp_path), *_args(paths)]) == 2
    assert "chart.json" in capsys.readouterr().err


def test_apply_then_compute_uses_the_calibration(fitted, tmp_path, spot_path, capsys):
    from profiles import load_tile, user_profile_dir

    _, out = fitted
    cal = tomllib.loads((out / "calibration.toml").read_text())["model"]
    shipped = load_tile(TILE).airlight  # nominal: derived from Fresnel for the tile's assembly
    assert main(["calibrate", "apply", str(out / "calibration.toml"), "--tile", TILE]) == 0
    shown = capsys.readouterr().out
    assert "old" in shown and "new" in shown
    assert f"{shipped.sigma_per_mm[0]:.5f}" in shown  # the shipped sigma, as old
    tile = load_tile(TILE)
    assert tile.path == str((user_profile_dir() / "tiles" / f"{TILE}.toml").resolve())
    assert tile.airlight.calibrated is True
    np.testing.assert_allclose(tile.airlight.A, cal["A"], rtol=1e-12)
    np.testing.assert_allclose(tile.airlight.sigma_per_mm, cal["sigma_per_mm"], rtol=1e-12)
    np.testing.assert_allclose(tile.airlight.beta_per_mm, cal["beta_per_mm"], rtol=1e-12)

    stack = tmp_path / "stack"
    assert main(["compute", str(spot_path), "--out", str(stack), "--layers", "4",
                 "--resolution", "48", "--tile", TILE, "--quiet"]) == 0
    assert "not calibrated" not in capsys.readouterr().err
    data = json.loads((stack / "stack.json").read_text())
    assert data["steps"]["absorption"]["calibrated"] is True
    air = data["tile"]["airlight"]
    assert air["calibrated"] is True
    np.testing.assert_allclose(air["A"], cal["A"], rtol=1e-12)
    np.testing.assert_allclose(air["sigma_per_mm"], cal["sigma_per_mm"], rtol=1e-12)
    np.testing.assert_allclose(air["beta_per_mm"], cal["beta_per_mm"], rtol=1e-12)


def test_apply_with_an_invalid_file_changes_nothing(fitted, tmp_path, capsys):
    from profiles import user_profile_dir

    _, out = fitted
    bad = tmp_path / "calibration.toml"
    bad.write_text((out / "calibration.toml").read_text().replace("sigma_per_mm = [", "sigma_per_mm = [-1.0, "))
    assert main(["calibrate", "apply", str(bad), "--tile", TILE]) == 2
    assert "sigma_per_mm" in capsys.readouterr().err
    assert not (user_profile_dir() / "tiles").exists()
    assert main(["calibrate", "apply", str(tmp_path / "missing.toml"), "--tile", TILE]) == 2


def test_print_correction_round_trips_through_the_applied_model(fitted):
    """compensate_absorption with the applied parameters, then apparent_colour at that layer's
    depth, gives the target compressed into the reference depth's range (layers up to the
    reference reach it exactly; deeper ones get it clipped to their own visible range)."""
    from calibration.store import apply_calibration
    from fab.absorption import AirlightModel, apparent_colour, compensate_absorption, visible_range
    from profiles import load_tile

    _, out = fitted
    apply_calibration(out / "calibration.toml", TILE)
    tile = load_tile(TILE)
    model = AirlightModel.from_profile(tile.airlight)
    rng = np.random.default_rng(0)
    colours = rng.uniform(0, 1, (200, 3)).astype(np.float32)
    ref = 3 * tile.layer_spacing_mm
    lo_ref, hi_ref = visible_range(model, ref)
    target = lo_ref + colours * (hi_ref - lo_ref)
    for layer in range(4):
        d = layer * tile.layer_spacing_mm
        K = compensate_absorption(colours, d, model, ref)
        assert K.min() >= 0 and K.max() <= 1
        np.testing.assert_allclose(apparent_colour(model, K, d), target, atol=2e-6)
    # a layer behind the reference sees a narrower range: the target clipped into it
    d = 6 * tile.layer_spacing_mm
    K = compensate_absorption(colours, d, model, ref)
    lo, hi = visible_range(model, d)
    assert K.max() == 1.0 and K.min() == 0.0
    np.testing.assert_allclose(apparent_colour(model, K, d), np.clip(target, lo, hi), atol=2e-6)


def test_chart_command_writes_at_the_printer_dpi(tmp_path, capsys):
    from PIL import Image

    from profiles import load_printer, load_tile

    out = tmp_path / "chart"
    assert main(["calibrate", "chart", "--printer", "alps-md5500", "--tile", TILE, "--out", str(out)]) == 0
    layout = json.loads((out / "chart.json").read_text())
    assert layout["printer"] == "alps-md5500" and layout["tile"] == TILE
    printer, tile = load_printer("alps-md5500"), load_tile(TILE)
    with Image.open(out / "chart.png") as im:
        w, h = im.size
        assert round(im.info["dpi"][0]) == printer.dpi
    assert w == round((tile.width_mm - 2 * tile.margin_mm) / 25.4 * printer.dpi)
    assert main(["calibrate", "chart", "--printer", "nope", "--tile", TILE, "--out", str(out)]) == 2


@pytest.fixture(scope="module")
def alps_scans(tmp_path_factory):
    """Scans of the chart 'calibrate run' writes for alps-md5500 (600 dpi), seed 0."""
    from calibration.chart import make_chart
    from profiles import load_printer, load_tile

    src = tmp_path_factory.mktemp("scanner")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MULTILAYER_PROFILE_DIR", str(src / "no-profiles"))
        tile, printer = load_tile(TILE), load_printer("alps-md5500")
    chart = make_chart(printer, tile, seed=0)
    paths = _scans(chart, src, tile.layer_spacing_mm, seed=1, scale=0.25)
    _save(src / "nothing.png", np.full((300, 300, 3), 0.5))
    return src, paths


def test_guided_run_asks_for_each_scan_rejects_a_bad_one_and_applies(alps_scans, tmp_path,
                                                                      monkeypatch, capsys):
    """``calibrate run`` with the prompts answered by a fake operator who drops the scans in place
    (the first answer for 2 tiles is a scan without the chart: it must be asked for again)."""
    import builtins

    from profiles import load_tile

    src, paths = alps_scans
    out = tmp_path / "run"
    queue = [paths[0], paths[1], src / "nothing.png", paths[2], paths[4], paths[8]]
    prompts = []

    def operator(prompt=""):
        prompts.append(prompt)
        if prompt.startswith("apply"):
            raise AssertionError("--yes must not ask")
        target = out / prompt.split("save as ")[1].split(",")[0].rsplit("/", 1)[-1]
        shutil.copy(queue.pop(0), target)
        return ""

    monkeypatch.setattr(builtins, "input", operator)
    code = main(["calibrate", "run", "--printer", "alps-md5500", "--tile", TILE, "--out", str(out),
                 "--depths", "0,1,2,4,8", "--yes"])
    assert code == 0, capsys.readouterr().err
    assert not queue
    assert len(prompts) == 6 and "2 tiles" in prompts[2] and "2 tiles" in prompts[3]
    assert "please rescan" in capsys.readouterr().err
    assert load_tile(TILE).airlight.calibrated is True
    got = tomllib.loads((out / "calibration.toml").read_text())["model"]
    np.testing.assert_allclose(got["sigma_per_mm"], SIGMA, rtol=0.05)


def test_guided_run_prints_the_chart_and_watches_a_folder(alps_scans, tmp_path, capsys):
    """--device sends the chart as a one-tile job (here to a file); --watch takes each new image
    in the folder; when no further scan arrives in time: exit 2, nothing fitted or applied."""
    import threading
    import time

    from profiles import load_tile

    src, paths = alps_scans
    watch, out, job = tmp_path / "inbox", tmp_path / "run", tmp_path / "chart.job"
    watch.mkdir()

    def scanner():  # files already in the folder when the routine starts watching are ignored
        deadline = time.monotonic() + 120
        while not job.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)
        shutil.copy(paths[0], watch / "IMG_0001.png")

    t = threading.Thread(target=scanner)
    t.start()
    code = main(["calibrate", "run", "--printer", "alps-md5500", "--tile", TILE, "--out", str(out),
                 "--watch", str(watch), "--timeout", "4", "--device", f"file://{job}", "--yes"])
    t.join()
    err = capsys.readouterr().err
    assert code == 2
    assert job.is_file() and job.stat().st_size > 10000
    assert "IMG_0001.png: chart found" in err and "no new scan appeared" in err
    assert not (out / "calibration.toml").exists()
    assert load_tile(TILE).airlight.calibrated is False
