"""Calibration chart, chart location in scans, patch sampling and scan checks.

References are independent of the code under test: the true homography comes from the synthetic
scanner, the expected patch colours from fab.absorption's model applied to the chart's nominal
colours (times the known light field), the ColorChecker colours from colour-science by a different
conversion path, and geometry checks (overlap, symmetry) are done from the layout numbers alone.
"""

from __future__ import annotations

import itertools
import json
import warnings
from collections import Counter
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from calibration.chart import CHART_VERSION, LayoutError, load_layout, make_chart
from calibration.detect import ChartNotFound, apply_homography, locate_chart
from calibration.sample import overlay, sample_patches
from calibration.scans import ScanError, check_scan, read_scan
from calibration.synthetic import light_field, synthetic_scan
from fab.absorption import AirlightModel, apparent_colour
from profiles.loader import load_tile
from testdata import shared

PRINTER = SimpleNamespace(dpi=150)  # stand-in printer: modest resolution keeps tests fast
TILE = load_tile("borosilicate-4in")
BORO = dict(A=0.5, sigma_per_mm=0.046, beta_per_mm=0.046)  # strong haze
DEPTH_8 = 8 * TILE.layer_spacing_mm


@pytest.fixture(scope="module")
def chart():
    return make_chart(PRINTER, TILE, seed=0)


def _centres(layout) -> np.ndarray:
    return np.array([[(p["rect_mm"][0] + p["rect_mm"][2]) / 2, (p["rect_mm"][1] + p["rect_mm"][3]) / 2]
                     for p in layout["patches"]])


def _srgb_to_linear_ref(c):
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


# --- the chart ----------------------------------------------------------------------------------

def test_chart_has_required_patches(chart):
    L = chart.layout
    assert L["version"] == CHART_VERSION
    kinds = Counter(p["kind"] for p in L["patches"])
    assert kinds["colorchecker"] == 24
    assert kinds["grey"] >= 8
    for k in ("ramp-r", "ramp-g", "ramp-b"):
        assert kinds[k] >= 5
    assert kinds["white"] >= 4 and kinds["black"] >= 4
    assert [p["id"] for p in L["patches"]] == list(range(len(L["patches"])))
    for p in L["patches"]:
        c = np.array(p["srgb"])
        if p["kind"] == "grey":
            assert c[0] == c[1] == c[2] and 0 < c[0] < 1
        if p["kind"].startswith("ramp-"):
            ch = "rgb".index(p["kind"][-1])
            assert c[ch] > 0 and np.all(np.delete(c, ch) == 0)
        if p["kind"] == "white":
            assert np.all(c == 1)
        if p["kind"] == "black":
            assert np.all(c == 0)
    json.dumps(L)  # JSON-able


def test_colorchecker_colours_match_colour_science(chart):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import colour
    cc = colour.CCS_COLOURCHECKERS["ColorChecker24 - After November 2014"]
    names = list(cc.data)
    XYZ = colour.xyY_to_XYZ(np.array([cc.data[n] for n in names]))
    # a different path: generic RGB conversion, Bradford adaptation, D50 given as source
    ref = colour.XYZ_to_RGB(XYZ, colour.RGB_COLOURSPACES["sRGB"], illuminant=cc.illuminant,
                            chromatic_adaptation_transform="Bradford", apply_cctf_encoding=True)
    ours = [p for p in chart.layout["patches"] if p["kind"] == "colorchecker"]
    assert [p["name"] for p in ours] == names
    got = np.array([p["srgb"] for p in ours])
    # compared in linear light (the sRGB curve is steep near 0, where CATs differ a little)
    assert np.abs(_srgb_to_linear_ref(got) - _srgb_to_linear_ref(np.clip(ref, 0, 1))).max() < 0.01
    # the neutral row is neutral and ordered white -> black
    neutral = got[18:24].mean(axis=1)
    assert np.all(np.diff(neutral) < 0) and np.abs(got[18:24] - neutral[:, None]).max() < 0.02


def test_geometry_inside_and_disjoint(chart):
    L = chart.layout
    w, h = L["size_mm"]
    assert (w, h) == pytest.approx((TILE.width_mm - 2 * TILE.margin_mm, TILE.height_mm - 2 * TILE.margin_mm))
    assert chart.image.shape == (round(h / 25.4 * 150), round(w / 25.4 * 150), 4)
    assert chart.image.dtype == np.uint8 and np.all(chart.image[..., 3] == 255)
    rects = np.array([p["rect_mm"] for p in L["patches"]])
    assert np.all(rects[:, :2] >= 0) and np.all(rects[:, 2] <= w) and np.all(rects[:, 3] <= h)
    assert np.all(rects[:, 2] > rects[:, 0]) and np.all(rects[:, 3] > rects[:, 1])
    for a, b in itertools.combinations(range(len(rects)), 2):
        ra, rb = rects[a], rects[b]
        gap = max(rb[0] - ra[2], ra[0] - rb[2], rb[1] - ra[3], ra[1] - rb[3])
        assert gap >= 1.0, f"patches {a} and {b} are not separated by a gutter"
    for f in L["fiducials"]:
        (cx, cy), r = f["centre_mm"], f["radius_mm"]
        assert r >= 3.0  # several mm: survives blur
        assert r <= cx <= w - r and r <= cy <= h - r
        for rc in rects:  # distance from disc centre to rectangle > radius: no overlap
            dx = max(rc[0] - cx, 0, cx - rc[2])
            dy = max(rc[1] - cy, 0, cy - rc[3])
            assert np.hypot(dx, dy) > r + 1.0
    # the printed pixels at each patch centre are its nominal colour
    px = 25.4 / chart.dpi
    for p, (x, y) in zip(L["patches"], _centres(L)):
        assert np.all(chart.image[int(y / px), int(x / px), :3] == np.rint(np.array(p["srgb"]) * 255))


def test_fiducials_fix_orientation_including_mirror(chart):
    """No symmetry of the chart's rectangle other than the identity (rotations by 90/180/270 deg,
    mirrors) maps the fiducial pattern (centres and radii) onto itself."""
    L = chart.layout
    w, h = L["size_mm"]
    c = np.array([[f["centre_mm"][0] - w / 2, f["centre_mm"][1] - h / 2] for f in L["fiducials"]])
    r = np.array([f["radius_mm"] for f in L["fiducials"]])
    ops = [np.array(m) for m in ([[0, -1], [1, 0]], [[-1, 0], [0, -1]], [[0, 1], [-1, 0]],
                                 [[-1, 0], [0, 1]], [[1, 0], [0, -1]], [[0, 1], [1, 0]], [[0, -1], [-1, 0]])]
    for m in ops:
        t = c @ m.T
        d = np.hypot(*(t[:, None, :] - c[None, :, :]).transpose(2, 0, 1))
        j = d.argmin(axis=1)
        same = (d[np.arange(len(c)), j] < 1.0) & (np.abs(r[j] - r) < 0.05 * r)
        assert not same.all(), f"fiducials symmetric under {m.tolist()}"


def test_layout_reproducible_and_shuffled():
    a, b, c = (make_chart(PRINTER, TILE, seed=s) for s in (5, 5, 6))
    assert a.layout == b.layout and np.array_equal(a.image, b.image)
    assert [p["srgb"] for p in a.layout["patches"]] == [p["srgb"] for p in c.layout["patches"]]
    moved = sum(p["rect_mm"] != q["rect_mm"] for p, q in zip(a.layout["patches"], c.layout["patches"]))
    assert moved > 0.8 * len(a.layout["patches"])
    # shuffled: the canonical order (ColorChecker first) is not laid out row by row
    ys = [p["rect_mm"][1] for p in a.layout["patches"][:24]]
    assert ys != sorted(ys)


def test_write_and_load_layout(chart, tmp_path):
    chart.write(tmp_path / "out")
    layout = load_layout(tmp_path / "out" / "chart.json")
    assert layout == json.loads(json.dumps(chart.layout))
    im = np.asarray(Image.open(tmp_path / "out" / "chart.png"))
    assert np.array_equal(im, chart.image)
    assert not [p for p in (tmp_path / "out").iterdir() if p.name not in ("chart.png", "chart.json")]


def test_load_layout_errors_name_the_file(chart, tmp_path):
    with pytest.raises(LayoutError, match="nothere.json"):
        load_layout(tmp_path / "nothere.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(LayoutError, match="bad.json.*JSON"):
        load_layout(bad)
    broken = json.loads(json.dumps(chart.layout))
    del broken["patches"][3]["rect_mm"]
    (tmp_path / "b2.json").write_text(json.dumps(broken))
    with pytest.raises(LayoutError, match=r"b2.json.*patches\[3\].*rect_mm"):
        load_layout(tmp_path / "b2.json")
    broken = json.loads(json.dumps(chart.layout))
    broken["patches"][0]["rect_mm"] = [0, 0, 500, 5]
    (tmp_path / "b3.json").write_text(json.dumps(broken))
    with pytest.raises(LayoutError, match="b3.json.*inside"):
        load_layout(tmp_path / "b3.json")


# --- location and sampling ----------------------------------------------------------------------

@pytest.mark.parametrize("depth_mm", [0.0, DEPTH_8], ids=["0 tiles", "8 tiles"])
@pytest.mark.parametrize("angle", [0, 37, 90, 180, 263])
def test_locate_and_sample_synthetic(chart, angle, depth_mm):
    L = chart.layout
    rng = np.random.default_rng(angle + int(depth_mm))
    scan, H_true = synthetic_scan(chart, **BORO, depth_mm=depth_mm, rng=rng, angle_deg=angle,
                                  perspective=0.12, blur_px=1.5, noise=0.01, light_gradient=0.3)
    located = locate_chart(scan, L)
    cent = _centres(L)
    err = np.hypot(*(apply_homography(located.homography, cent) - apply_homography(H_true, cent)).T)
    w, h = L["size_mm"]
    size_mm = L["pitch_mm"] - L["gutter_mm"]
    ends = apply_homography(H_true, [[w / 2, h / 2], [w / 2 + size_mm, h / 2]])
    assert 35 < np.hypot(*(ends[1] - ends[0])) < 60  # patches of about 50 px in this scan
    assert err.max() < 2.0, f"homography off by {err.max():.2f} px"
    assert located.residual_px < 1.0 and located.fiducials_px.shape == (len(L["fiducials"]), 2)

    means, spread = sample_patches(scan, located, L)
    assert means.shape == spread.shape == (len(L["patches"]), 3)
    model = AirlightModel(np.full(3, 0.5), np.full(3, 0.046), np.full(3, 0.046))
    nominal = _srgb_to_linear_ref([p["srgb"] for p in L["patches"]])
    expect = apparent_colour(model, nominal, depth_mm) * light_field(cent, L["size_mm"], 0.3)[:, None]
    assert np.abs(means - expect).max() < 0.008
    assert np.all(spread < 0.03)
    assert check_scan(scan, located, L) == []


def test_sample_without_gradient_matches_model_tightly(chart):
    L = chart.layout
    scan, _ = synthetic_scan(chart, **BORO, depth_mm=4 * TILE.layer_spacing_mm,
                             rng=np.random.default_rng(9), angle_deg=-15, blur_px=1.0, noise=0.005)
    means, _ = sample_patches(scan, locate_chart(scan, L), L)
    model = AirlightModel(np.full(3, 0.5), np.full(3, 0.046), np.full(3, 0.046))
    expect = apparent_colour(model, _srgb_to_linear_ref([p["srgb"] for p in L["patches"]]),
                             4 * TILE.layer_spacing_mm)
    assert np.abs(means - expect).max() < 0.004


def test_robust_mean_ignores_dust(chart):
    L = chart.layout
    scan, _ = synthetic_scan(chart, **BORO, depth_mm=0.0, rng=np.random.default_rng(2), angle_deg=10)
    located = locate_chart(scan, L)
    clean, _ = sample_patches(scan, located, L)
    dusty = scan.copy()
    r = np.random.default_rng(3)
    ys, xs = r.integers(0, scan.shape[0], 4000), r.integers(0, scan.shape[1], 4000)
    dusty[ys, xs] = r.choice([0.0, 1.0], size=(4000, 1))
    got, _ = sample_patches(dusty, located, L)
    assert np.abs(got - clean).max() < 0.01


def _box_outline_px(H, rect, shrink=0.3, n=60):
    """Scan pixels (rows, cols) along a patch's sampled box, from the TRUE homography."""
    x0, y0, x1, y1 = rect
    dx, dy = shrink * (x1 - x0), shrink * (y1 - y0)
    x0, y0, x1, y1 = x0 + dx, y0 + dy, x1 - dx, y1 - dy
    t = np.linspace(0, 1, n, endpoint=False)
    pts = np.concatenate([np.c_[x0 + t * (x1 - x0), np.full(n, y0)], np.c_[np.full(n, x1), y0 + t * (y1 - y0)],
                          np.c_[x1 - t * (x1 - x0), np.full(n, y1)], np.c_[np.full(n, x0), y1 - t * (y1 - y0)]])
    p = np.rint(apply_homography(H, pts)).astype(int)
    return p[:, 1], p[:, 0]


def test_overlay_boxes_show_on_every_patch_and_mark_held_out(chart):
    """Every sampled box is visible whatever the patch colour (the green boxes used to vanish on
    green patches): along each box, the overlay differs from the patch's own colour by more than
    150 (RGB distance, 0-255) at most of the outline; held-out patches carry magenta marks and
    fitted ones none."""
    L = chart.layout
    scan, H_true = synthetic_scan(chart, **BORO, depth_mm=0.0, rng=np.random.default_rng(4), angle_deg=30)
    located = locate_chart(scan, L)
    held = np.zeros(len(L["patches"]), bool)
    held[::5] = True
    ov = overlay(scan, located, L, holdout=held).astype(float)
    assert ov.shape == scan.shape
    s255 = scan.astype(float) * 255
    green = [i for i, p in enumerate(L["patches"]) if p["srgb"] == [0.0, 1.0, 0.0]]
    assert green  # the chart has pure green patches
    for i, p in enumerate(L["patches"]):
        rows, cols = _box_outline_px(H_true, p["rect_mm"])
        x0, y0, x1, y1 = p["rect_mm"]
        centre = np.rint(apply_homography(H_true, [(x0 + x1) / 2, (y0 + y1) / 2])).astype(int)
        own = s255[centre[1], centre[0]]
        # the line is 3 px wide: look at the outline pixel and its 4 neighbours
        best = np.zeros(len(rows))
        for dr, dc in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)):
            best = np.maximum(best, np.linalg.norm(ov[rows + dr, cols + dc] - own, axis=1))
        assert np.mean(best > 150) > 0.8, (p["name"], np.mean(best > 150))
        box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
        magenta = ((ov[box][..., 0] == 255) & (ov[box][..., 1] == 0) & (ov[box][..., 2] == 255)).sum()
        assert (magenta > 10) if held[i] else (magenta == 0), (p["name"], held[i], magenta)


# --- no chart, bad files, unusable scans --------------------------------------------------------

def test_no_chart_in_noise(chart):
    noise = np.random.default_rng(0).random((500, 600, 3)).astype(np.float32)
    with pytest.raises(ChartNotFound, match="noise.png: no chart found"):
        locate_chart(noise, chart.layout, source="noise.png")
    with pytest.raises(ChartNotFound):
        locate_chart(np.ones((300, 300, 3), np.float32), chart.layout)


def test_no_chart_in_colorchecker_photo(chart):
    path = shared("colour_checker", "wikimedia_cc0_scan", "ColorChecker.jpg")
    scan = read_scan(path)
    with pytest.raises(ChartNotFound, match="ColorChecker.jpg: no chart found") as e:
        locate_chart(scan, chart.layout, source=str(path))
    assert isinstance(e.value, ScanError)


def test_read_scan_errors_name_the_file(tmp_path):
    bad = tmp_path / "garbage.png"
    bad.write_bytes(b"\x89PNG not really an image")
    with pytest.raises(ScanError, match="garbage.png"):
        read_scan(bad)
    with pytest.raises(ScanError, match="missing.tif.*no such file"):
        read_scan(tmp_path / "missing.tif")
    Image.fromarray(np.zeros((20, 30, 3), np.uint8)).save(tmp_path / "small.png")
    with pytest.raises(ScanError, match="small.png.*too small"):
        read_scan(tmp_path / "small.png")


def test_read_scan_formats(tmp_path):
    rgb = np.random.default_rng(1).integers(0, 256, (80, 90, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(tmp_path / "a.png")
    got = read_scan(tmp_path / "a.png")
    assert got.dtype == np.float32 and got.shape == (80, 90, 3)
    assert np.abs(got - rgb / 255.0).max() < 1e-6
    Image.fromarray(np.dstack([rgb, np.full((80, 90), 128, np.uint8)])).save(tmp_path / "b.png")
    assert np.abs(read_scan(tmp_path / "b.png") - rgb / 255.0).max() < 1e-6
    g16 = (np.arange(80 * 90, dtype=np.uint16).reshape(80, 90) * 9)
    Image.fromarray(g16).save(tmp_path / "c.png")
    with pytest.raises(ScanError, match="c.png: one channel only"):  # grey cannot calibrate colour
        read_scan(tmp_path / "c.png")


def test_check_scan_flags_over_exposure(chart):
    L = chart.layout
    scan, _ = synthetic_scan(chart, **BORO, depth_mm=0.0, rng=np.random.default_rng(5), angle_deg=20,
                             blur_px=1.0, noise=0.01)
    lin = _srgb_to_linear_ref(scan) * 1.8  # 1.8x exposure
    over = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * np.clip(lin, 0, 1) ** (1 / 2.4) - 0.055)
    over = np.clip(over, 0, 1).astype(np.float32)
    problems = check_scan(over, locate_chart(over, L), L)
    assert any(p.startswith("exposure: over-exposed") for p in problems), problems
    assert not any(p.startswith(("coverage", "focus")) for p in problems)


def test_check_scan_flags_tiny_and_blurred_chart(chart):
    L = chart.layout
    tiny, H_true = synthetic_scan(chart, **BORO, depth_mm=0.0, rng=np.random.default_rng(6),
                                  angle_deg=20, blur_px=1.0, noise=0.01, scale=0.3, canvas=(700, 900))
    located = locate_chart(tiny, L)
    cent = _centres(L)
    assert np.abs(apply_homography(located.homography, cent) - apply_homography(H_true, cent)).max() < 1.0
    problems = check_scan(tiny, located, L)
    assert any(p.startswith("coverage") and "fills only" in p for p in problems), problems
    blurred, _ = synthetic_scan(chart, **BORO, depth_mm=0.0, rng=np.random.default_rng(7),
                                angle_deg=20, blur_px=6.0, noise=0.01)
    problems = check_scan(blurred, locate_chart(blurred, L), L)
    assert any(p.startswith("focus") for p in problems), problems
