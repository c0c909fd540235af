"""Fitting the airlight model, and storing / applying the result (no scans involved)."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from calibration.fit import CalibrationError, fit_airlight

TRUE = {"A": np.array([0.55, 0.62, 0.70]), "sigma_per_mm": np.array([0.040, 0.050, 0.062]),
        "beta_per_mm": np.array([0.030, 0.036, 0.046])}
SPACING = 3.302  # borosilicate-4in: 3.175 mm tile + 0.127 mm film


@pytest.fixture(autouse=True)
def sandbox_profiles(tmp_path, monkeypatch):
    monkeypatch.setenv("MULTILAYER_PROFILE_DIR", str(tmp_path / "user-profiles"))


def synthetic(n=100, tiles=(0, 1, 2, 4, 8), noise=0.002, seed=1, true=TRUE):
    rng = np.random.default_rng(seed)
    K = rng.uniform(0, 1, (n, 3))
    K[:4] = 0.0
    K[4:8] = 1.0
    meas = {}
    for t in tiles:
        d = t * SPACING
        meas[d] = (K * np.exp(-true["sigma_per_mm"] * d) + true["A"] * (1 - np.exp(-true["beta_per_mm"] * d))
                   + rng.normal(0, noise, K.shape))
    return K, meas


@pytest.fixture(scope="module")
def fitted():
    K, meas = synthetic()
    return fit_airlight(K, meas, seed=0), K, meas


def test_recovers_known_parameters(fitted):
    fit, K, _ = fitted
    for key, std in (("A", fit.A_std), ("sigma_per_mm", fit.sigma_std), ("beta_per_mm", fit.beta_std)):
        got = getattr(fit, key)
        np.testing.assert_allclose(got, TRUE[key], rtol=0.05, err_msg=key)
        assert np.all(np.abs(got - TRUE[key]) < 5 * std + 1e-9), (key, got, std)  # honest errors
        assert np.all(std > 0)
    # the max is ~2.4: a held-out black patch whose K is its own noisy depth-0 reading; dark
    # greys are where a 0.002 linear noise shows most in CIEDE2000
    assert fit.dE00["mean"] < 1.0 and fit.dE00["p95"] < 1.0 and fit.dE00["max"] < 3.0
    assert set(fit.dE00_per_depth) == {SPACING * t for t in (1, 2, 4, 8)}
    assert fit.n_holdout == 20 and fit.n_train == 80 and fit.holdout.sum() == 20
    assert len(fit.worst) == 5 and fit.worst[0]["dE00"] >= fit.worst[-1]["dE00"]
    assert np.all(fit.rms_residual < 0.003)
    assert "held-out CIEDE2000" in fit.summary()


def test_holdout_is_seeded_and_can_be_given():
    K, meas = synthetic(n=40)
    a = fit_airlight(K, meas, seed=3)
    b = fit_airlight(K, meas, seed=3)
    assert np.array_equal(a.holdout, b.holdout)
    mask = np.zeros(40, bool)
    mask[::5] = True
    c = fit_airlight(K, meas, holdout=mask)
    assert np.array_equal(c.holdout, mask)


def test_held_out_error_reflects_a_wrong_model():
    """Measurements from a model with a per-depth colour shift the fit cannot follow give a
    visibly larger held-out CIEDE2000 (the metric is not trivially small)."""
    K, meas = synthetic(noise=0.0)
    bent = {d: m + (0.03 * (i % 2)) * np.array([1, -1, 0]) for i, (d, m) in enumerate(meas.items())}
    assert fit_airlight(K, bent).dE00["mean"] > 1.0


@pytest.mark.parametrize("tiles,message", [
    ((0, 1), "need scans at 3 or more depths, got 2"),
    ((0,), "need scans at 3 or more depths, got 1"),
    ((1, 2, 4), "need a scan at depth 0"),
])
def test_too_few_depths_or_no_depth_zero(tiles, message):
    K, meas = synthetic(tiles=tiles)
    with pytest.raises(CalibrationError, match=message):
        fit_airlight(K, meas)


def test_bad_input_is_refused():
    K, meas = synthetic(n=30)
    bad = dict(meas)
    bad[SPACING] = bad[SPACING][:10]
    with pytest.raises(CalibrationError, match="shape"):
        fit_airlight(K, bad)
    bad = {d: m.copy() for d, m in meas.items()}
    bad[0.0][3, 1] = np.nan
    with pytest.raises(CalibrationError, match="NaN"):
        fit_airlight(K, bad)


def test_parameter_on_a_bound_is_an_error():
    """A clear medium (no attenuation at all in red) leaves sigma on its lower bound."""
    true = {k: v.copy() for k, v in TRUE.items()}
    true["sigma_per_mm"][0] = 0.0
    true["beta_per_mm"][0] = 0.0
    K, meas = synthetic(true=true, noise=0.0)
    with pytest.raises(CalibrationError, match=r"channel r: (sigma_per_mm|beta_per_mm|A) .* bound"):
        fit_airlight(K, meas)


# --- store ---------------------------------------------------------------------------------------

def _write(tmp_path, fit, tile="borosilicate-4in"):
    from calibration.store import write_calibration

    return write_calibration(tmp_path / "calibration.toml", fit, printer_id="alps-md5500",
                             tile_id=tile, chart_version="fab-chart-v1",
                             depths=fit.depths_mm, scans=[f"scan_{t}.png" for t in (0, 1, 2, 4, 8)],
                             layers=[0, 1, 2, 4, 8])


def test_calibration_file_round_trips(tmp_path, fitted):
    from calibration.store import read_calibration

    fit = fitted[0]
    path = _write(tmp_path, fit)
    raw = tomllib.loads(path.read_text())
    assert raw["schema"] == 1 and raw["tile"] == "borosilicate-4in" and raw["printer"] == "alps-md5500"
    assert raw["chart"] == "fab-chart-v1" and raw["layers"] == [0, 1, 2, 4, 8]
    assert set(raw["model"]) == {"A", "sigma_per_mm", "beta_per_mm"}
    assert {"dE00_mean", "dE00_median", "dE00_p95", "dE00_max", "n_train", "A_std"} <= set(raw["fit"])
    cal = read_calibration(path)
    np.testing.assert_allclose(cal.A, fit.A, rtol=1e-12)
    np.testing.assert_allclose(cal.sigma_per_mm, fit.sigma_per_mm, rtol=1e-12)
    np.testing.assert_allclose(cal.beta_per_mm, fit.beta_per_mm, rtol=1e-12)
    assert not list(tmp_path.glob(".*tmp"))  # atomic: no temp file left


@pytest.mark.parametrize("edit,message", [
    (lambda t: t.replace("schema = 1", "schema = 2"), "schema"),
    (lambda t: t.replace("[model]", "[modle]"), r"\[model\]"),
    (lambda t: t.replace("A = [", "A = [1.5, "), "model.A"),
    (lambda t: t + "\n[[[", "not valid TOML"),
    (lambda t: t.replace('tile = "borosilicate-4in"', "tile = 3"), "'tile'"),
])
def test_invalid_calibration_is_refused_and_nothing_applied(tmp_path, fitted, edit, message):
    from calibration.store import apply_calibration, read_calibration
    from profiles import load_tile, user_profile_dir

    path = _write(tmp_path, fitted[0])
    path.write_text(edit(path.read_text()))
    with pytest.raises(CalibrationError, match=message):
        read_calibration(path)
    with pytest.raises(CalibrationError, match=message):
        apply_calibration(path, "borosilicate-4in")
    assert not (user_profile_dir() / "tiles").exists()
    assert load_tile("borosilicate-4in").airlight.calibrated is False


def test_apply_writes_a_user_override_that_loads(tmp_path, fitted):
    from calibration.store import apply_calibration
    from profiles import load_tile, user_profile_dir

    fit = fitted[0]
    path = _write(tmp_path, fit)
    shipped = load_tile("borosilicate-4in")
    old, new, written = apply_calibration(path, "borosilicate-4in")
    assert written == user_profile_dir() / "tiles" / "borosilicate-4in.toml"
    assert old == shipped.airlight and not old.calibrated
    tile = load_tile("borosilicate-4in")
    assert tile.path == str(written.resolve()) and tile.airlight == new
    assert tile.airlight.calibrated is True
    np.testing.assert_allclose(tile.airlight.A, fit.A, rtol=1e-12)
    np.testing.assert_allclose(tile.airlight.sigma_per_mm, fit.sigma_per_mm, rtol=1e-12)
    np.testing.assert_allclose(tile.airlight.beta_per_mm, fit.beta_per_mm, rtol=1e-12)
    assert str(path.resolve()) in tile.airlight.source and tile.airlight.source.startswith("calibration ")
    # everything else still comes from the shipped profile
    assert (tile.thickness_mm, tile.film_thickness_mm, tile.name) == \
        (shipped.thickness_mm, shipped.film_thickness_mm, shipped.name)
    raw = tomllib.loads(written.read_text())
    assert raw["inherits"] == "borosilicate-4in" and set(raw) == {"schema", "id", "inherits", "airlight"}
    # applying again (a newer calibration) replaces the override, keeping a backup
    old2, _, _ = apply_calibration(path, "borosilicate-4in")
    assert old2.calibrated and (written.parent / "borosilicate-4in.toml.bak").is_file()


def test_apply_keeps_other_user_overrides(tmp_path, fitted):
    from calibration.store import apply_calibration
    from profiles import load_tile, user_profile_dir

    tiles = user_profile_dir() / "tiles"
    tiles.mkdir(parents=True)
    (tiles / "borosilicate-4in.toml").write_text(
        'schema = 1\nid = "borosilicate-4in"\ninherits = "borosilicate-4in"\n[cost]\nper_tile = 9.5\n')
    apply_calibration(_write(tmp_path, fitted[0]), "borosilicate-4in")
    tile = load_tile("borosilicate-4in")
    assert tile.cost_per_tile == 9.5 and tile.airlight.calibrated


def test_apply_to_another_tile_is_refused(tmp_path, fitted):
    from calibration.store import apply_calibration
    from profiles import user_profile_dir

    with pytest.raises(CalibrationError, match="measured on tile 'borosilicate-4in', not 'acrylic-100mm'"):
        apply_calibration(_write(tmp_path, fitted[0]), "acrylic-100mm")
    assert not (user_profile_dir() / "tiles").exists()


def test_apply_restores_when_the_result_does_not_load(tmp_path, fitted, monkeypatch):
    """If load_tile does not show the new values, the previous state comes back."""
    import profiles

    from calibration.store import apply_calibration
    from profiles import user_profile_dir

    real = profiles.load_tile
    calls = []

    def fake(name):
        calls.append(name)
        t = real(name)
        if len(calls) == 2:  # the verification load: pretend the override was ignored
            from dataclasses import replace
            return replace(t, airlight=replace(t.airlight, calibrated=False))
        return t

    monkeypatch.setattr(profiles, "load_tile", fake)
    with pytest.raises(CalibrationError, match="restored"):
        apply_calibration(_write(tmp_path, fitted[0]), "borosilicate-4in")
    assert not (user_profile_dir() / "tiles" / "borosilicate-4in.toml").exists()


def test_plot_is_written(tmp_path, fitted):
    from PIL import Image

    from calibration.report import plot_fit

    fit, _, meas = fitted
    p = plot_fit(fit, meas, tmp_path / "fit.png", layer_spacing_mm=SPACING)
    im = np.asarray(Image.open(p).convert("RGB"))
    assert im.shape[0] > 300 and im.shape[1] > 900
    assert (np.abs(im.astype(int) - [200, 40, 40]).sum(-1) < 30).sum() > 100  # red curve and dots drawn


# --- the fit plot -------------------------------------------------------------------------------

def _dark(img, level: int = 160) -> np.ndarray:
    return (np.asarray(img.convert("RGB")).max(axis=2) < level)


def _text_mask(text: str, rotate: bool = False) -> np.ndarray:
    """Fully covered pixels of ``text`` as PIL's default font draws it (black on white), cropped
    (so grey text, whose covered pixels are darker than :func:`_dark`'s level, matches too)."""
    from PIL import Image, ImageDraw

    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    x0, y0, x1, y1 = probe.textbbox((0, 0), text)
    im = Image.new("RGB", (x1 + 4, y1 + 4), "white")
    ImageDraw.Draw(im).text((2, 2), text, fill=(0, 0, 0))
    if rotate:
        im = im.rotate(90, expand=True)
    m = _dark(im, 60)
    rows, cols = np.nonzero(m)
    return m[rows.min():rows.max() + 1, cols.min():cols.max() + 1]


def _count(haystack: np.ndarray, needle: np.ndarray) -> int:
    """How many places in a dark-pixel mask hold the needle's dark pixels (all of them)."""
    from scipy.signal import fftconvolve

    hits = fftconvolve(haystack.astype(float), needle[::-1, ::-1].astype(float), mode="valid")
    return int((hits > needle.sum() - 0.5).sum())


def test_fit_plot_labels_its_axes_and_has_a_key(fitted):
    """The fit plot names its y axis (in each of the 3 panels), gives the depth in mm under the
    tile counts, and has a key naming the held-out patches (text searched for in the image)."""
    from calibration.report import render_fit

    fit, _, meas = fitted
    img = render_fit(fit, meas, layer_spacing_mm=SPACING)
    dark = _dark(img)
    assert _count(dark, _text_mask("apparent linear value (printed white = 1)", rotate=True)) == 3
    assert _count(dark, _text_mask(f"{8 * SPACING:.1f}")) >= 3       # 26.4 mm, once per panel
    assert _count(dark, _text_mask("depth in mm")) >= 3
    assert _count(dark, _text_mask("held-out patch")) == 1


def test_a_calibrated_laminated_tile_stays_laminated(tmp_path, fitted):
    """The override inherits the shipped laminated file, which inherits borosilicate-4in: the
    measured numbers replace the derived ones, the assembly is kept."""
    from calibration.store import apply_calibration
    from profiles import load_tile

    fit = fitted[0]
    shipped = load_tile("borosilicate-4in-laminated")
    old, new, written = apply_calibration(_write(tmp_path, fit, tile="borosilicate-4in-laminated"),
                                          "borosilicate-4in-laminated")
    assert old == shipped.airlight and not old.calibrated and old.source.startswith("nominal")
    tile = load_tile("borosilicate-4in-laminated")
    assert tile.path == str(written.resolve()) and tile.airlight == new and new.calibrated
    np.testing.assert_allclose(tile.airlight.sigma_per_mm, fit.sigma_per_mm, rtol=1e-12)
    assert (tile.assembly, tile.film_mounting) == ("laminated", "bonded")
    assert tile.to_manifest()["assembly"] == "laminated"
    assert tile.layer_spacing_mm == shipped.layer_spacing_mm
    # the air-gap tile it is printed like is untouched
    assert load_tile("borosilicate-4in").airlight.calibrated is False
