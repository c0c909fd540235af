"""The ink model (Yule-Nielsen Neugebauer with dot gain) and the simulated printer's physical
ribbons, against independent references: the driver's own print model, brute-force averages of
simulated dots, and analytic cases."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.alps.decoder import decode_job
from drivers.alps.encoder import encode_job
from drivers.alps.film import RIBBON_TRANSMITTANCE, WHITE_REFLECTANCE, render_reflected
from drivers.alps.film_physics import SimulatedRibbons, read_simulated_ribbons, render_reflected_physical
from drivers.alps.job import AlpsJob, Pass
from drivers.raster.halftone import blue_noise_threshold
from drivers.raster.inks import as_printed, nominal_inks
from fab.ink_model import InkModel, demichel_weights
from drivers.raster.separation import expected_reflectance
from fab.colour import delta_e_2000, linear_to_srgb, srgb_to_linear

CMY = ("cyan", "magenta", "yellow")


def test_nominal_model_is_the_drivers_print_model():
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 1, (500, 3))
    want = expected_reflectance({ink: a[:, k] for k, ink in enumerate(CMY)}, RIBBON_TRANSMITTANCE,
                                WHITE_REFLECTANCE)
    np.testing.assert_allclose(nominal_inks().reflectance(a), np.asarray(want).reshape(a.shape), atol=1e-12)


def test_demichel_weights_are_the_overlap_areas_of_independent_dots():
    rng = np.random.default_rng(1)
    a = np.array([0.2, 0.55, 0.7])
    dots = rng.uniform(size=(400_000, 3)) < a          # brute force: independent random dots
    code = dots[:, 0] * 1 + dots[:, 1] * 2 + dots[:, 2] * 4
    counted = np.bincount(code, minlength=8) / len(code)
    np.testing.assert_allclose(demichel_weights(a), counted, atol=3e-3)
    assert demichel_weights(a).sum() == pytest.approx(1.0)


def _measured_like() -> InkModel:
    prim = nominal_inks().primaries.copy()
    prim[3] *= 1.15                      # trapping: the cyan-magenta overprint is lighter
    prim = np.minimum(prim, 0.95)
    knots = np.linspace(0, 1, 5)
    gain = np.array([knots + 0.2 * 4 * knots * (1 - knots) * s for s in (1.0, 0.8, 0.6)])
    return InkModel(CMY, prim, 1.7, knots, gain, source="test")


def test_yule_nielsen_and_gain_cases():
    m = _measured_like()
    # solids and bare white are the primaries whatever n and the gain
    for p in range(8):
        cov = np.array([(p >> k) & 1 for k in range(3)], float)
        np.testing.assert_allclose(m.reflectance(cov), m.primaries[p], rtol=1e-12)
    # one ink at half cover: the Yule-Nielsen mix of white and solid at the gained coverage
    g = float(np.interp(0.5, m.gain_knots, m.gain[0]))
    P0, P1, n = m.primaries[0], m.primaries[1], m.yule_nielsen_n
    want = ((1 - g) * P0 ** (1 / n) + g * P1 ** (1 / n)) ** n
    np.testing.assert_allclose(m.reflectance([0.5, 0, 0]), want, rtol=1e-12)


def test_separation_inverts_a_measured_model_inside_its_gamut():
    m = _measured_like()
    rng = np.random.default_rng(2)
    cov = rng.uniform(0.02, 0.98, (2000, 3))
    srgb = linear_to_srgb(m.reflectance(cov).astype(np.float32)).astype(np.float64)
    got = m.separate(srgb)
    de = delta_e_2000(linear_to_srgb(m.reflectance(got).astype(np.float32)), srgb)
    assert de.mean() < 0.3 and np.percentile(de, 95) < 0.8


@pytest.mark.parametrize("bad, message", [
    ({"primaries": np.ones((7, 3))}, "primaries"),
    ({"yule_nielsen_n": 0.5}, "yule_nielsen_n"),
    ({"gain_knots": np.array([0.0, 0.6, 0.5, 1.0])}, "gain_knots"),
    ({"gain": np.array([[0, 0.7, 0.6, 1.0]] * 3)}, "gain must be"),
])
def test_bad_models_are_refused(bad, message):
    kw = dict(inks=CMY, primaries=nominal_inks().primaries, yule_nielsen_n=1.0,
              gain_knots=np.array([0.0, 0.3, 0.6, 1.0]), gain=np.array([[0, 0.3, 0.6, 1.0]] * 3))
    kw.update(bad)
    with pytest.raises(ValueError, match=message):
        InkModel(**kw)


def _sheet(cov=(0.3, 0.6, 0.45), size=96, white=True):
    planes = [Pass("white", np.ones((size, size), bool))] if white else []
    for k, ink in enumerate(CMY):
        planes.append(Pass(ink, blue_noise_threshold(np.full((size, size), cov[k]), seed=11 + 7 * k)))
    return decode_job(encode_job(AlpsJob(600, "ohp", "a4", size, size, planes)))


def test_ideal_ribbons_render_as_the_driver_assumes():
    ideal = SimulatedRibbons({k: RIBBON_TRANSMITTANCE[k] for k in CMY}, (WHITE_REFLECTANCE,) * 3)
    for white in (True, False):
        d = _sheet(white=white)
        np.testing.assert_allclose(render_reflected_physical(d, ideal, 150), render_reflected(d, 150), atol=2e-6)


def test_scattering_and_spread_behave_physically():
    d = _sheet(size=320)
    base = dict(transmittance={k: RIBBON_TRANSMITTANCE[k] for k in CMY},
                white_reflectance=(WHITE_REFLECTANCE,) * 3)
    ideal = srgb_to_linear(render_reflected_physical(d, SimulatedRibbons(**base), 150)).mean((0, 1))
    # wide scattering: light leaves through the mean transmittance: R = W T (mean T) per dot,
    # averaged: W * mean(T) ** 2 >= ... brute force on the dot planes
    planes = {p.ink: p.plane[:320, :320] for p in d.passes}
    T = np.ones((320, 320, 3))
    for ink in CMY:
        T *= np.where(planes[ink][..., None], np.array(RIBBON_TRANSMITTANCE[ink]), 1.0)
    wide = srgb_to_linear(render_reflected_physical(d, SimulatedRibbons(**base, scatter_dots=16.0), 150))
    want = WHITE_REFLECTANCE * T.mean((0, 1)) ** 2                   # mean over the sheet
    np.testing.assert_allclose(wide[20:-20, 20:-20].mean((0, 1)), want, rtol=0.02)
    assert np.all(wide.mean((0, 1)) < ideal)                       # Yule-Nielsen darkens halftones
    spread = srgb_to_linear(render_reflected_physical(d, SimulatedRibbons(**base, spread_dots=0.8,
                                                                         spread_gain=1.4), 150)).mean((0, 1))
    assert np.all(spread < ideal)                                  # dot gain darkens too


def test_simulated_ribbons_file(tmp_path):
    good = tmp_path / "inks.toml"
    good.write_text('kind = "simulated-ribbons"\nspread_dots = 0.5\n[transmittance]\n'
                    'cyan = [0.1, 0.7, 0.9]\nmagenta = [0.9, 0.1, 0.6]\nyellow = [0.95, 0.9, 0.1]\n')
    r = read_simulated_ribbons(good)
    assert r.spread_dots == 0.5 and r.transmittance["cyan"] == (0.1, 0.7, 0.9)
    for text, message in [("kind = 'x'", "kind"), ("not toml [", "not a TOML"),
                          ('kind = "simulated-ribbons"\nspred_dots = 1\n[transmittance]\ncyan = [0.1, 0.7, 0.9]',
                           "unknown key"),
                          ('kind = "simulated-ribbons"\n[transmittance]\ncyan = [0.1, 0.7]', "three numbers"),
                          ('kind = "simulated-ribbons"\ntrap = 2\n[transmittance]\ncyan = [0.1, 0.7, 0.9]', "trap")]:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ValueError, match=message) as info:
            read_simulated_ribbons(bad)
        assert str(bad) in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(ValueError, match="cannot read"):
        read_simulated_ribbons(tmp_path / "missing.toml")


def test_as_printed_keeps_reachable_colours_and_maps_white_to_the_underbase():
    from fab.colour import to_uint8

    m = _measured_like()
    rng = np.random.default_rng(4)
    reachable = to_uint8(linear_to_srgb(m.reflectance(rng.uniform(0.05, 0.95, (300, 3))).astype(np.float32)))
    back = as_printed(m, reachable)
    de = delta_e_2000(back / 255.0, reachable / 255.0)
    assert de.mean() < 0.3 and de.max() < 1.5
    white = as_printed(m, np.array([[255, 255, 255]], np.uint8))[0]
    want = to_uint8(linear_to_srgb(m.white().astype(np.float32)))
    assert np.abs(white.astype(int) - want).max() <= 1


def test_preview_with_a_printer_shows_its_measured_inks(tmp_path, monkeypatch, capsys):
    from commands import main
    from commands.preview_surface import _as_printed
    from drivers.raster.inks_file import write_inks_toml

    monkeypatch.setenv("MULTILAYER_PROFILE_DIR", str(tmp_path / "profiles"))
    layer = np.zeros((4, 4, 4), np.uint8)
    layer[..., :3], layer[..., 3] = 255, 255
    images, text = _as_printed([layer], "alps-md5500")
    assert "not calibrated" in text
    nominal_white = images[0][0, 0, :3].copy()
    dim = _measured_like()
    dim = InkModel(dim.inks, dim.primaries * 0.8, dim.yule_nielsen_n, dim.gain_knots, dim.gain)
    path = tmp_path / "inks.toml"
    write_inks_toml(path, dim, "alps-md5500", {"dE00_mean": 0.2})
    assert main(["calibrate", "inks", "apply", str(path), "--printer", "alps-md5500"]) == 0
    images, text = _as_printed([layer], "alps-md5500")
    assert "calibrated (" in text
    assert np.all(images[0][0, 0, :3] < nominal_white)       # the measured, dimmer underbase
    assert images[0][0, 0, 3] == 255
