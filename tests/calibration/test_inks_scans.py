"""``calibrate inks fit`` on scans a user might hand it: turned, mirrored, warped, and bad ones
(another chart, partial, saturated, very dark, unreadable), each refused in one line, exit 2,
nothing written; and the readers of the routine's files fuzzed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from commands import main

PRINTER = "alps-md5500"
TILE = "borosilicate-4in"
RIBBONS = Path(__file__).resolve().parents[2] / "examples" / "simulated-ribbons" / "realistic.toml"


@pytest.fixture(autouse=True)
def sandbox_profiles(tmp_path, monkeypatch):
    monkeypatch.setenv("MULTILAYER_PROFILE_DIR", str(tmp_path / "user-profiles"))


@pytest.fixture(scope="module")
def printed(tmp_path_factory):
    """(chart folder, the printed sheet's picture at 150 dpi as float sRGB): one print."""
    from PIL import Image

    base = tmp_path_factory.mktemp("inkscan")
    inks = RIBBONS
    chart, out = base / "chart", base / "sim"
    assert main(["calibrate", "inks", "chart", "--printer", PRINTER, "--tile", TILE, "--out", str(chart)]) == 0
    assert main(["calibrate", "inks", "print", str(chart), "--device",
                 f"sim://alps-md5500?inks={inks}&out={out}&render_dpi=150"]) == 0
    (picture,) = out.glob("job-*-reflected.png")
    with Image.open(picture) as im:
        return chart, np.asarray(im.convert("RGB"), np.float64) / 255.0


def _save(path, img):
    from PIL import Image

    Image.fromarray(np.clip(np.rint(np.asarray(img) * 255), 0, 255).astype(np.uint8)).save(path)
    return path


def _fit(chart, scan, out, capsys):
    code = main(["calibrate", "inks", "fit", str(chart), str(scan), "--out", str(out)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.slow
@pytest.mark.parametrize("turn", ["rot90", "rot180", "mirror", "warped"])
def test_turned_mirrored_and_warped_scans_are_found_and_fit(printed, tmp_path, turn, capsys):
    from calibration.chart import Chart
    from calibration.synthetic import synthetic_scan

    chart, sheet = printed
    if turn == "rot90":
        scan = np.rot90(sheet)
    elif turn == "rot180":
        scan = np.rot90(sheet, 2)
    elif turn == "mirror":
        scan = sheet[:, ::-1]
    else:  # rotated 7 deg, in perspective, blurred, noisy, unevenly lit
        rgba = np.dstack([np.rint(sheet * 255), np.full(sheet.shape[:2], 255)]).astype(np.uint8)
        layout = {"size_mm": [sheet.shape[1] * 25.4 / 150, sheet.shape[0] * 25.4 / 150]}
        scan, _ = synthetic_scan(Chart(rgba, 150, layout), A=0.0, sigma_per_mm=0.0, beta_per_mm=0.0, depth_mm=0.0,
                                 rng=np.random.default_rng(1), angle_deg=7.0, perspective=0.03, blur_px=0.6,
                                 noise=0.004, light_gradient=0.04, scale=1.3)
    out = tmp_path / "fit"
    code, text, err = _fit(chart, _save(tmp_path / "scan.png", scan), out, capsys)
    assert code == 0, err
    toml = (out / "inks.toml").read_text()
    assert "[model]" in toml and (out / "fit.png").is_file()
    mean = float(text.split("CIEDE2000 mean ")[1].split(",")[0])
    assert mean < 1.0, text


def _refused(chart, scan_path, tmp_path, capsys, *words):
    out = tmp_path / "out"
    code, text, err = _fit(chart, scan_path, out, capsys)
    assert code == 2, (text, err)
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert str(scan_path) in lines[0] or str(chart) in lines[0], lines[0]
    for word in words:
        assert word in lines[0], lines[0]
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.slow
def test_another_chart_is_refused(printed, tmp_path, capsys):
    chart, sheet = printed
    # an ink chart of another seed: the same fiducials, the patches elsewhere
    other = tmp_path / "other"
    assert main(["calibrate", "inks", "chart", "--printer", PRINTER, "--tile", TILE, "--out", str(other),
                 "--seed", "5"]) == 0
    _refused(other, _save(tmp_path / "scan.png", sheet), tmp_path, capsys, "another chart")
    # the airlight chart, printed as its picture shows it
    air = tmp_path / "air"
    assert main(["calibrate", "chart", "--printer", PRINTER, "--tile", TILE, "--out", str(air)]) == 0
    from PIL import Image

    with Image.open(air / "chart.png") as im:
        picture = np.asarray(im.convert("RGB"), np.float64) / 255.0
    _refused(chart, _save(tmp_path / "air.png", np.pad(picture, ((80, 80), (80, 80), (0, 0)), constant_values=1.0)),
             tmp_path, capsys)


@pytest.mark.slow
@pytest.mark.parametrize("bad, words", [
    ("partial", ("whole chart",)),
    ("saturated", ("saturated",)),
    ("dark", ("dark",)),
    ("blank", ("no chart found",)),
    ("text", ("cannot read",)),
])
def test_bad_scans_are_refused_in_one_line(printed, tmp_path, capsys, bad, words):
    chart, sheet = printed
    path = tmp_path / "scan.png"
    if bad == "partial":
        _save(path, sheet[:, : sheet.shape[1] // 2 + 40])
    elif bad == "saturated":
        _save(path, np.clip(sheet * 1.6, 0, 1))
    elif bad == "dark":
        _save(path, sheet * 0.08)
    elif bad == "blank":
        _save(path, np.ones_like(sheet) * 0.9)
    else:
        path.write_text("not an image")
    _refused(chart, path, tmp_path, capsys, *words)


def test_chart_layout_reader_refuses_damage_in_one_line(tmp_path):
    from calibration.chart import LayoutError
    from calibration.ink_chart import load_ink_layout, make_ink_chart
    from drivers.raster.inks import nominal_inks
    from profiles import load_printer, load_tile

    layout = make_ink_chart(load_printer(PRINTER), load_tile(TILE), ("cyan", "magenta", "yellow"),
                            nominal_inks()).layout
    text = json.dumps(layout)
    rng = np.random.default_rng(0)
    damaged = [text[:len(text) // 2], "[]", "{}", json.dumps({**layout, "kind": "chart"}),
               json.dumps({**layout, "dpi": 10 ** 9}), json.dumps({**layout, "size_mm": [1e9, 5]}),
               json.dumps({**layout, "patches": layout["patches"][:3]}),
               json.dumps({**layout, "patches": [{**layout["patches"][0], "box_px": [0, 0, 10 ** 7, 5]}]
                           + layout["patches"][1:]}),
               json.dumps({**layout, "patches": [{**layout["patches"][0], "coverage": {"cyan": 2}}]
                           + layout["patches"][1:]})]
    for _ in range(40):  # random byte damage
        b = bytearray(text.encode())
        for i in rng.integers(0, len(b), 3):
            b[i] = int(rng.integers(0, 256))
        damaged.append(b.decode("latin-1"))
    path = tmp_path / "chart.json"
    for d in damaged:
        path.write_text(d, encoding="latin-1")
        try:
            load_ink_layout(path)
        except LayoutError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)


def test_inks_toml_reader_refuses_damage_in_one_line(tmp_path):
    from drivers.raster.inks import nominal_inks
    from drivers.raster.inks_file import inks_toml_text, read_inks_toml

    text = inks_toml_text(nominal_inks(), PRINTER, {"dE00_mean": 0.3})
    path = tmp_path / "inks.toml"
    path.write_text(text)
    assert read_inks_toml(path).model.inks == ("cyan", "magenta", "yellow")
    rng = np.random.default_rng(1)
    cases = [text.replace("yule_nielsen_n = 1.0", "yule_nielsen_n = 0.2"),
             text.replace('kind = "ink-calibration"', 'kind = "airlight-calibration"'),
             text.replace("primaries = [[", "primaries = [[2.0, "), text.replace("[model]", "[modle]"),
             text.replace("gain_knots = [0.0, 1.0]", "gain_knots = [0.0, 0.5]"), "", "schema = 1\n"]
    for _ in range(60):
        b = bytearray(text.encode())
        for i in rng.integers(0, len(b), 2):
            b[i] = int(rng.integers(32, 127))
        cases.append(b.decode())
    for case in cases:
        path.write_text(case)
        try:
            read_inks_toml(path)
        except ValueError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc), str(exc)


def test_apply_refuses_another_printers_inks_and_writes_nothing(tmp_path, capsys):
    from drivers.raster.inks import nominal_inks
    from drivers.raster.inks_file import stored_inks_path, write_inks_toml

    path = tmp_path / "inks.toml"
    write_inks_toml(path, nominal_inks(), "some-other-printer", {"dE00_mean": 0.3})
    assert main(["calibrate", "inks", "apply", str(path), "--printer", PRINTER]) == 2
    err = capsys.readouterr().err
    assert "nothing applied" in err and len(err.strip().splitlines()) == 1
    assert not stored_inks_path(PRINTER).exists()


def test_the_icc_profile_is_made_by_argyll_when_it_is_installed(printed, tmp_path, capsys):
    import shutil

    chart, sheet = printed
    out = tmp_path / "fit"
    code, text, err = _fit(chart, _save(tmp_path / "scan.png", sheet), out, capsys)
    assert code == 0, err
    ti3 = (out / "inks.ti3").read_text()
    assert ti3.startswith("CTI3") and 'COLOR_REP "CMY_XYZ"' in ti3 and "NUMBER_OF_SETS 281" in ti3
    if shutil.which("colprof") is None:
        assert "colprof is not installed" in text and not (out / "inks.icc").exists()
        pytest.skip("ArgyllCMS (colprof) is not installed: the profile itself is not checked")
    icc = (out / "inks.icc").read_bytes()
    assert icc[36:40] == b"acsp" and icc[12:16] == b"prtr" and icc[16:20] == b"CMY "  # an output CMY profile
