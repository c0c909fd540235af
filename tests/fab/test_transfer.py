"""Transfer functions: windowing, ramps, automatic windows, presets and the TOML file format.

References are written out here independently of the code: the window formula by hand, the ramp
by a plain loop with an explicit segment search, the automatic window by np.percentile of the
non-background voxels.
"""

from __future__ import annotations

import importlib.resources
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fab.volume.transfer import (PRESET_NAMES, TransferError, TransferFunction, Window,
                                 list_presets, load_transfer)

SHIPPED = Path(str(importlib.resources.files("profiles") / "transfer"))

USER_TOML = """\
schema = 1
name = "my-ramp"
description = "a test ramp"
units = "HU"

[window]
level = 100.0
width = 200

[ink]
density_od_per_mm = 0.03
ramp = [
  [0.0, 0.0, 0.0, 0.0],
  [0.5, 0.2, 0.4, 0.6],
  [1.0, 0.5, 0.8, 1.0],
]
"""


def ramp_reference(points, t):
    """Piecewise-linear ramp at one t: explicit segment search, constant beyond the ends."""
    if t <= points[0][0]:
        return list(points[0][1:])
    if t >= points[-1][0]:
        return list(points[-1][1:])
    for (t0, *a0), (t1, *a1) in zip(points, points[1:]):
        if t0 <= t <= t1:
            f = (t - t0) / (t1 - t0)
            return [x0 + f * (x1 - x0) for x0, x1 in zip(a0, a1)]
    raise AssertionError("no segment")


def make(ramp, window=Window(0.5, 1.0), **kw):
    return TransferFunction(name="t", source="test", units="value", ramp=np.array(ramp),
                            window=window, **kw)


# --- window --------------------------------------------------------------------------------------

def test_window_apply_matches_hand_formula():
    w = Window(level=40.0, width=400.0)             # spans -160 .. 240
    v = np.array([[-3000.0, -160.0, -159.0, -100.0], [0.0, 40.0, 239.0, 240.0],
                  [241.0, 1e6, -np.inf, np.inf]])
    lo = 40.0 - 400.0 / 2
    expected = [[min(max((x - lo) / 400.0, 0.0), 1.0) for x in row] for row in v.tolist()]
    assert expected[0] == [0.0, 0.0, 1 / 400, 60 / 400] and expected[1][1] == 0.5
    t = w.apply(v)
    assert t.shape == v.shape and t.dtype == np.float32
    np.testing.assert_allclose(t, expected, rtol=1e-6, atol=1e-7)
    assert t[0, 1] == 0.0 and t[1, 3] == 1.0 and t[2, 2] == 0.0 and t[2, 3] == 1.0
    # integer volumes, NaN (no ink), scalars
    ti = w.apply(np.array([-1024, -160, 40, 140, 3071], np.int16))
    np.testing.assert_allclose(ti, [0.0, 0.0, 0.5, 0.75, 1.0], rtol=1e-6)
    assert w.apply(np.array([np.nan, 40.0], np.float32)).tolist() == [0.0, 0.5]
    assert w.apply(140.0).shape == () and float(w.apply(140.0)) == pytest.approx(0.75)


@pytest.mark.parametrize("width", [0.0, -5.0, math.nan, math.inf])
def test_window_width_must_be_positive_and_finite(width):
    with pytest.raises(TransferError, match="width"):
        Window(10.0, width)


# --- ramp ----------------------------------------------------------------------------------------

RAMP = [[0.1, 0.0, 0.0, 0.2],
        [0.4, 0.5, 0.1, 1.0],
        [0.5, 0.5, 0.3, 0.0],
        [0.9, 1.0, 0.0, 0.6]]


def test_relative_absorbance_matches_independent_piecewise_linear():
    tf = make(RAMP)                                    # window 0 .. 1: t = v inside it
    values = [-1.0, 0.0, 0.05, 0.1, 0.25, 0.4, 0.45, 0.5, 0.7, 0.9, 0.95, 1.0, 3.0]
    expected = [ramp_reference(RAMP, min(max(v, 0.0), 1.0)) for v in values]
    assert expected[0] == [0.0, 0.0, 0.2] and expected[-1] == [1.0, 0.0, 0.6]   # constant ends
    assert expected[4] == pytest.approx([0.25, 0.05, 0.6])                      # hand check
    r = tf.relative_absorbance(np.array(values))
    assert r.shape == (len(values), 3) and r.dtype == np.float32
    np.testing.assert_allclose(r, expected, atol=1e-6)
    grid = np.array(values).reshape(13, 1, 1)
    assert tf.relative_absorbance(grid).shape == (13, 1, 1, 3)
    assert tf.relative_absorbance(0.25).shape == (3,)


def test_ramp_through_a_real_window():
    tf = make(RAMP, window=Window(level=100.0, width=200.0))    # 0 .. 200
    for v in (-50.0, 10.0, 30.0, 90.0, 150.0, 199.0, 500.0):
        t = min(max(v / 200.0, 0.0), 1.0)
        np.testing.assert_allclose(tf.relative_absorbance(np.array([v]))[0],
                                   ramp_reference(RAMP, t), atol=1e-6)


@pytest.mark.parametrize("dtype", [np.int16, np.uint8, np.uint16])
def test_integer_table_path_equals_direct_evaluation(dtype):
    rng = np.random.default_rng(3)
    info = np.iinfo(dtype)
    big = rng.integers(max(info.min, -1100), min(info.max, 2000), size=(40, 60, 50)).astype(dtype)
    tf = make(RAMP, window=Window(level=120.0, width=300.0))
    fast = tf.relative_absorbance(big)                 # > 65536 voxels: table lookup
    direct = np.concatenate([tf.relative_absorbance(chunk) for chunk in big])   # small chunks
    assert fast.shape == big.shape + (3,) and fast.dtype == np.float32
    np.testing.assert_array_equal(fast, direct.reshape(fast.shape))
    floats = tf.relative_absorbance(big.astype(np.float64))
    np.testing.assert_allclose(fast, floats, atol=1e-6)


def test_absorbance_is_density_times_relative_and_needs_both_resolved():
    tf = make(RAMP)
    v = np.linspace(-0.2, 1.2, 29)
    expected = 0.04 * np.array([ramp_reference(RAMP, min(max(x, 0.0), 1.0)) for x in v])
    np.testing.assert_allclose(tf.with_density(0.04).absorbance(v), expected, atol=1e-7)
    with pytest.raises(TransferError, match="density_od_per_mm"):
        tf.absorbance(v)
    auto = make(RAMP, window=None, density_od_per_mm=0.1)
    for call in (auto.relative_absorbance, auto.absorbance):
        with pytest.raises(TransferError, match="window"):
            call(v)
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(TransferError, match="density_od_per_mm"):
            tf.with_density(bad)


# --- automatic window ----------------------------------------------------------------------------

def test_auto_window_is_percentiles_of_non_background_voxels():
    rng = np.random.default_rng(7)
    vol = np.zeros((20, 30, 40), np.int16)              # background 0, the minimum
    vol[5:15, 5:25, 5:35] = rng.integers(1, 900, size=(10, 20, 30))
    for pct in ((1.0, 99.5), (10.0, 60.0)):
        tf = make(RAMP, window=None, percentiles=pct).resolve_window(vol)
        lo, hi = np.percentile(vol[vol > 0].astype(np.float64), pct)
        assert 1 <= lo < hi <= 899
        assert tf.window.level == pytest.approx((lo + hi) / 2, rel=1e-12)
        assert tf.window.width == pytest.approx(hi - lo, rel=1e-12)
        assert tf.percentiles == pct                   # kept after resolving
    vol[0, 0, 0] = -200                                # a lower minimum: the zeros now count
    w = make(RAMP, window=None).resolve_window(vol).window
    lo, hi = np.percentile(vol[vol > -200].astype(np.float64), [1.0, 99.5])
    assert lo == 0.0 and w.level == pytest.approx((lo + hi) / 2, rel=1e-12)
    assert w.width == pytest.approx(hi - lo, rel=1e-12)


def test_auto_window_excludes_the_minimum_and_handles_degenerate_data():
    tf = make(RAMP, window=None)
    vol = np.zeros(1000)
    vol[:300] = np.linspace(10.0, 20.0, 300)
    lo, hi = np.percentile(vol[:300], [1.0, 99.5])
    w = tf.resolve_window(vol).window
    assert (w.level - w.width / 2, w.level + w.width / 2) == pytest.approx((lo, hi))
    # percentiles coincide: width 1 centred on the value
    assert tf.resolve_window(np.r_[np.zeros(10), np.full(500, 7.0)]).window == Window(7.0, 1.0)
    # a constant volume (all background) has nothing to window: a solid block was printed
    for value in (0.0, 3.0):
        with pytest.raises(TransferError, match="nothing in the volume absorbs: every voxel has "
                                                f"the value {value:g}"):
            tf.resolve_window(np.full((4, 4), value))
    # NaN voxels are ignored
    w = tf.resolve_window(np.r_[vol, np.nan]).window
    assert (w.level - w.width / 2, w.level + w.width / 2) == pytest.approx((lo, hi))
    with pytest.raises(TransferError, match="window"):
        tf.resolve_window(np.array([]))
    fixed = make(RAMP)
    assert fixed.resolve_window(vol) == fixed


def test_auto_window_on_large_volumes_is_sampled_deterministically():
    rng = np.random.default_rng(11)
    vol = rng.uniform(0.0, 1000.0, 2_500_000).astype(np.float32)
    vol[:100_000] = -1000.0                            # background
    tf = make(RAMP, window=None)
    a, b = tf.resolve_window(vol).window, tf.resolve_window(vol).window
    assert a == b
    lo, hi = np.percentile(vol[vol > -1000.0], [1.0, 99.5])
    assert a.level - a.width / 2 == pytest.approx(lo, abs=1.0)     # sampling error ~0.1
    assert a.level + a.width / 2 == pytest.approx(hi, abs=1.0)


# --- copies, descriptions ------------------------------------------------------------------------

def test_with_window_and_immutability():
    tf = make(RAMP, window=None)
    fixed = tf.with_window(5.0, 2.0)
    assert fixed.window == Window(5.0, 2.0) and tf.window is None
    with pytest.raises(TransferError, match="width"):
        tf.with_window(5.0, 0.0)
    with pytest.raises(ValueError):
        fixed.ramp[0, 0] = 0.5                         # read-only
    assert hash(fixed) == hash(tf.with_window(5.0, 2.0))


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_describe_round_trips_through_json(name):
    tf = load_transfer(name)
    variants = [tf, tf.resolve_window(np.arange(-1000, 2000)), tf.with_density(0.015),
                tf.with_window(1.5, 3.0).with_density(0.2)]
    for v in variants:
        d = json.loads(json.dumps(v.describe()))
        assert d == v.describe()
        back = TransferFunction.from_description(d)
        assert back == v and back.describe() == d
        np.testing.assert_array_equal(back.ramp, v.ramp)
        assert back.ramp.dtype == np.float64 and back.ramp.shape[1] == 4
    d = tf.describe()
    assert set(d) >= {"name", "source", "units", "window", "ramp", "density_od_per_mm",
                      "description"}
    assert d["source"] == f"preset {name}" and d["density_od_per_mm"] is None
    if tf.window is None:
        assert d["window"] == {"auto": True, "percentiles": [1.0, 99.5]}
    else:
        assert d["window"] == {"level": tf.window.level, "width": tf.window.width}


def test_round_trip_keeps_percentiles_after_resolving():
    tf = make(RAMP, window=None, percentiles=(2.0, 98.0)).resolve_window(np.arange(100.0))
    assert TransferFunction.from_description(tf.describe()) == tf


@pytest.mark.parametrize("edit, key", [
    (lambda d: d.pop("ramp"), "ramp"),
    (lambda d: d.update(ramp=[[0.0, 0, 0, 0]]), "ramp"),
    (lambda d: d.update(ramp=[[0.0, 0, 0, 0], [0.5, 1, 1, "x"]]), "ramp[1]"),
    (lambda d: d.update(window={"level": 1.0}), "window.width"),
    (lambda d: d.update(window={"level": 1.0, "width": -2.0}), "window.width"),
    (lambda d: d.update(window={"auto": True, "level": 1.0}), "window.level"),
    (lambda d: d.update(window=[1, 2]), "window"),
    (lambda d: d.update(units="mm"), "units"),
    (lambda d: d.update(density_od_per_mm=-1), "density_od_per_mm"),
    (lambda d: d.update(colour="red"), "colour"),
    (lambda d: d.update(percentiles=[50, 50]), "percentiles"),
])
def test_from_description_rejects_malformed_input_naming_the_key(edit, key):
    d = load_transfer("ct-bone").describe()
    edit(d)
    with pytest.raises(TransferError) as info:
        TransferFunction.from_description(d)
    assert key in str(info.value) and str(info.value).startswith("transfer description")


# --- presets -------------------------------------------------------------------------------------

def test_every_shipped_file_is_a_listed_preset():
    assert sorted(p.stem for p in SHIPPED.glob("*.toml")) == sorted(PRESET_NAMES)
    assert list_presets() == list(PRESET_NAMES)


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_presets_load(name):
    tf = load_transfer(name)
    assert tf.name == name and tf.source == f"preset {name}" and tf.description
    assert tf.density_od_per_mm is None
    assert tf.ramp[:, 1:].max() == 1.0 and tf.ramp[0, 1:].tolist() == [0.0, 0.0, 0.0]
    assert tf.units == ("HU" if name.startswith("ct-") else "value")
    assert (tf.window is None) == (name in ("grey", "mri-brain"))


def hu(tf, *values):
    return tf.relative_absorbance(np.array(values, np.float64))


def test_ct_presets_do_what_their_comments_say():
    bone = load_transfer("ct-bone")
    r = hu(bone, -1000, -100, 40, 150, 300, 700, 1500, 3000)
    assert (r[:4] == 0).all()                           # air, fat, soft tissue: clear
    assert (np.diff(r[3:7, 2]) > 0).all() and r[6, 2] == 1.0 and r[7, 2] == 1.0
    assert (r[6, 0] < r[6, 1] < r[6, 2])                # ivory: blue most, red least
    soft = load_transfer("ct-soft-tissue")
    assert soft.window.level == 40.0 and 350 <= soft.window.width <= 450
    r = hu(soft, -1000, -100, -50, 0, 40, 60, 240, 1000)
    assert (r[:3] == 0).all() and (np.diff(r[2:7, 2]) > 0).all()
    assert r[6].tolist() == r[7].tolist() and r[7, 2] == 1.0    # bone saturates
    assert (r[4, 0] < r[4, 1] <= r[4, 2])                 # warm red: green/blue absorbed more


def test_mri_and_grey_presets_on_a_synthetic_t1():
    # background 0, CSF ~60, grey matter ~120, white matter ~170 (T1: white matter brightest)
    vol = np.zeros((30, 30, 30))
    vol[5:25, 5:25, 5:25] = 120.0
    vol[10:20, 10:20, 10:20] = 170.0
    vol[5:8, 5:25, 5:25] = 60.0
    vol[5, 5, 5], vol[24, 24, 24] = 50.0, 180.0
    brain = load_transfer("mri-brain").resolve_window(vol)
    csf, gm, wm = hu(brain, 60.0, 120.0, 170.0)
    assert csf[2] < 0.05 and 0.2 < gm[2] < 0.8 and wm[2] > 0.9
    assert hu(brain, 0.0)[0].tolist() == [0.0, 0.0, 0.0]
    assert wm[0] < wm[1] < wm[2] and wm[0] >= 0.8      # slightly warm, nearly neutral
    grey = load_transfer("grey").resolve_window(vol)
    r = hu(grey, 0.0, 120.0, 1e6)
    assert r[0].tolist() == [0.0] * 3 and r[2].tolist() == [1.0] * 3
    assert r[1, 0] == r[1, 1] == r[1, 2]


def test_unknown_preset_lists_the_presets(tmp_path):
    with pytest.raises(TransferError) as info:
        load_transfer("ct-bones")
    msg = str(info.value)
    assert "ct-bones" in msg and all(n in msg for n in PRESET_NAMES) and "'ct-bone'" in msg
    missing = tmp_path / "nope.toml"
    with pytest.raises(TransferError) as info:
        load_transfer(missing)
    assert "nope.toml" in str(info.value) and "mri-brain" in str(info.value)


# --- user files ----------------------------------------------------------------------------------

def test_user_toml_loads_and_round_trips(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(USER_TOML, encoding="utf-8")
    tf = load_transfer(path)
    assert tf == load_transfer(str(path))
    assert tf.source == str(path.resolve()) and tf.name == "my-ramp" and tf.units == "HU"
    assert tf.window == Window(100.0, 200.0) and tf.density_od_per_mm == 0.03
    np.testing.assert_array_equal(tf.ramp, [[0, 0, 0, 0], [0.5, 0.2, 0.4, 0.6], [1, 0.5, 0.8, 1]])
    assert TransferFunction.from_description(json.loads(json.dumps(tf.describe()))) == tf
    # 150 HU -> t = 0.75, halfway between the last two points; times the density
    np.testing.assert_allclose(tf.absorbance(np.array([150.0]))[0],
                               0.03 * np.array([0.35, 0.6, 0.8]), rtol=1e-6)


AUTO = '[window]\nlevel = 100.0\nwidth = 200\n'

BAD = {
    "unknown top key": (("units = \"HU\"", "units = \"HU\"\ncolor = 1"), "color"),
    "unknown window key": (("level = 100.0", "levle = 100.0"), "levle"),
    "unknown ink key": (("density_od_per_mm", "density"), "density"),
    "unknown table": (("[ink]", "[inks]"), "inks"),
    "bad schema": (("schema = 1", "schema = 2"), "schema"),
    "schema as string": (("schema = 1", 'schema = "1"'), "schema"),
    "missing schema": (("schema = 1", ""), "schema"),
    "bad units": (('units = "HU"', 'units = "hu"'), "units"),
    "missing name": (('name = "my-ramp"', ""), "name"),
    "t not increasing": (("[1.0, 0.5, 0.8, 1.0]", "[0.4, 0.5, 0.8, 1.0]"), "ramp[2]"),
    "t repeated": (("[1.0, 0.5, 0.8, 1.0]", "[0.5, 0.5, 0.8, 1.0]"), "ramp[2]"),
    "t out of range": (("[1.0, 0.5, 0.8, 1.0]", "[1.5, 0.5, 0.8, 1.0]"), "ramp[2]"),
    "negative absorbance": (("[0.5, 0.2, 0.4, 0.6]", "[0.5, 0.2, -0.4, 0.6]"), "ramp[1]"),
    "absorbance above 1": (("[1.0, 0.5, 0.8, 1.0]", "[1.0, 0.5, 0.8, 1.5]"), "ramp"),
    "all clear": (("[0.5, 0.2, 0.4, 0.6],\n  [1.0, 0.5, 0.8, 1.0]", "[1.0, 0, 0, 0]"), "ramp"),
    "point of 3": (("[0.5, 0.2, 0.4, 0.6]", "[0.5, 0.2, 0.4]"), "ramp[1]"),
    "one point": (("[0.5, 0.2, 0.4, 0.6],\n  [1.0, 0.5, 0.8, 1.0],", ""), "ramp"),
    "nan": (("[0.5, 0.2, 0.4, 0.6]", "[0.5, nan, 0.4, 0.6]"), "ramp[1]"),
    "missing ramp": (("ramp = [", "CUT"), "ramp"),
    "width zero": (("width = 200", "width = 0"), "width"),
    "width negative": (("width = 200", "width = -10.0"), "width"),
    "width missing": (("width = 200", ""), "width"),
    "auto plus level": (("width = 200", "width = 200\nauto = true"), "level"),
    "auto not bool": ((AUTO, '[window]\nauto = "yes"\n'), "auto"),
    "percentiles reversed": ((AUTO, "[window]\nauto = true\npercentiles = [99.5, 1.0]\n"),
                             "percentiles"),
    "percentiles above 100": ((AUTO, "[window]\nauto = true\npercentiles = [1, 101]\n"),
                              "percentiles"),
    "percentiles one number": ((AUTO, "[window]\nauto = true\npercentiles = [1]\n"),
                               "percentiles"),
    "percentiles without auto": (("width = 200", "width = 200\npercentiles = [1, 99]"),
                                 "percentiles"),
    "missing window": ((AUTO, ""), "window"),
    "density zero": (("density_od_per_mm = 0.03", "density_od_per_mm = 0"), "density_od_per_mm"),
    "not toml": (("ramp = [", "ramp = [[[["), "TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_invalid_files_name_the_file_and_the_key(tmp_path, case):
    (old, new), key = BAD[case]
    assert old in USER_TOML, old
    path = tmp_path / "my.toml"
    text = USER_TOML.replace(old, new, 1)
    if case == "missing ramp":
        text = text[:text.index("CUT")]                 # [ink] with only the density
    path.write_text(text, encoding="utf-8")
    with pytest.raises(TransferError) as info:
        load_transfer(path)
    msg = str(info.value)
    assert msg.startswith(str(path.resolve())), msg
    assert key in msg, msg


def test_typo_gets_a_suggestion(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text(USER_TOML.replace("level = 100.0", "levle = 100.0"), encoding="utf-8")
    with pytest.raises(TransferError, match=r"typo\.toml: unknown key \[window\] levle "
                                            r"\(did you mean 'level'\?\)"):
        load_transfer(path)


def test_increase_message_shows_both_values(tmp_path):
    path = tmp_path / "my.toml"
    path.write_text(USER_TOML.replace("[1.0, 0.5, 0.8, 1.0]", "[0.4, 0.5, 0.8, 1.0]"),
                    encoding="utf-8")
    with pytest.raises(TransferError, match=r"my\.toml: \[ink\] ramp\[2\]: t must increase "
                                            r"\(0\.4 after 0\.5\)"):
        load_transfer(path)


def test_constructor_checks_its_fields():
    with pytest.raises(TransferError, match=r"test: ramp\[1\]: t must increase"):
        make([[0.5, 0, 0, 1], [0.2, 0, 0, 1]])
    with pytest.raises(TransferError, match="test: units"):
        TransferFunction("t", "test", "mm", np.array(RAMP), None)
    with pytest.raises(TransferError, match="test: percentiles"):
        make(RAMP, percentiles=(5.0, 5.0))


def test_transfer_error_is_a_value_error():
    assert issubclass(TransferError, ValueError)
