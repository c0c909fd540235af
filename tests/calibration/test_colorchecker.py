"""Reading a physical ColorChecker Classic from a photo, given its four corners."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.colorchecker import reference_names
from testdata import shared

# Outer corners of the patch grid in the 1280 x 904 CC0 image (x right, y down, pixels), found by
# inspecting the image: intensity profiles (max of R, G, B; patches > 60, black card ~27) along
# rows y = 65, 225, 830 and columns x = 50, 215, 1070, 1150 give the patch edges, e.g. dark skin
# spans x 43..222, y 59..234; bluish green ends at x 1240, starts at y 56; white starts at x 37,
# ends at y 840; black (darker than the card: < 22) spans x ..1242, y ..838. Accurate to ~2 px.
CORNERS = [(43, 59), (1240, 56), (1242, 838), (37, 841)]  # TL dark skin, TR, BR black, BL white


@pytest.fixture(scope="module")
def photo():
    from PIL import Image

    path = shared("colour_checker", "wikimedia_cc0_scan", "ColorChecker.jpg")
    return np.asarray(Image.open(path).convert("RGB"))


def _normalise(srgb, ref_srgb):
    """Per-channel tone curve from the neutral row: piecewise-linear in log-linear-light through
    (measured, reference) of white, neutral 5, 3.5 and black. Nothing else of the reference is used."""
    from fab.colour import linear_to_srgb, srgb_to_linear

    m = srgb_to_linear(srgb).astype(float)
    r = srgb_to_linear(ref_srgb).astype(float)
    out = np.zeros_like(m)
    idx = [23, 22, 21, 18]
    for c in range(3):
        xs = np.log(np.maximum(m[idx, c], 1e-4))
        order = np.argsort(xs)
        out[:, c] = np.exp(np.interp(np.log(np.maximum(m[:, c], 1e-4)), xs[order],
                                     np.log(r[idx, c])[order]))
    return np.asarray(linear_to_srgb(np.clip(out, 0, 1)), float)


def _matches(photo, corners):
    from scipy.optimize import linear_sum_assignment

    from calibration.colorchecker import read_colorchecker, reference_srgb
    from fab.colour import delta_e_2000

    srgb, names = read_colorchecker(photo, corners)
    ref = reference_srgb()
    D = delta_e_2000(_normalise(srgb, ref)[:, None, :], ref[None, :, :])
    rank = np.argsort(D, axis=1)
    me = np.arange(24)
    rows, cols = linear_sum_assignment(D[:18, :18])  # one-to-one over the 18 chromatic patches
    return srgb, names, {
        "nearest": int((rank[:, 0] == me).sum()),
        "top2": int((rank[:, :2] == me[:, None]).any(1).sum()),
        "top3": int((rank[:, :3] == me[:, None]).any(1).sum()),
        "assigned_self": int((cols == rows).sum())}


def test_names_are_the_reference_order():
    from calibration.colorchecker import reference_names
    from fab.colour import _colour_science

    names = reference_names()
    assert len(names) == 24 and names[0] == "dark skin" and names[5] == "bluish green"
    assert names == list(_colour_science().CCS_COLOURCHECKERS[
        "ColorChecker24 - After November 2014"].data)


def test_cc0_photo_patches_come_out_in_reference_order(photo):
    """What this checks, honestly: the image is a brightened, saturation-boosted edit whose three
    lightest neutrals (white, 8, 6.5) are all clipped at ~255, so they cannot be told apart and
    "every patch is nearest to its own reference" is not reachable. Measured: 18 of 24 nearest,
    23 of 24 within the two nearest, all 24 within the three nearest; and the optimal one-to-one
    assignment of the 18 chromatic patches to the 18 chromatic references is the identity. A
    chart read upside down or mirrored gets 1-5 of 18 (test below), so this does fail."""
    srgb, names, m = _matches(photo, CORNERS)
    assert srgb.shape == (24, 3) and len(names) == 24
    assert m["assigned_self"] == 18
    assert m["nearest"] >= 18
    assert m["top2"] >= 23
    assert m["top3"] == 24
    grey = srgb[18:].mean(axis=1)
    assert np.all(np.diff(grey) <= 1e-3), grey            # white -> black never gets lighter
    unclipped = grey[2:]                                   # neutral 6.5 .. black
    assert np.all(np.diff(unclipped) < -0.02), grey        # strictly darker once out of clipping


@pytest.mark.parametrize("shift", [2, 1, 3])
def test_wrong_orientation_does_not_match(photo, shift):
    """Corners rotated by 90/180/270 degrees (the chart read in the wrong orientation)."""
    corners = CORNERS[shift:] + CORNERS[:shift]
    _, _, m = _matches(photo, corners)
    assert m["assigned_self"] <= 6


def test_robust_mean_ignores_specks():
    from calibration.colorchecker import robust_mean

    rng = np.random.default_rng(0)
    s = np.full((400, 3), 0.5) + rng.normal(0, 0.01, (400, 3))
    s[:20] = [1.0, 0.0, 1.0]  # dust / scratch pixels
    np.testing.assert_allclose(robust_mean(s), 0.5, atol=0.003)
    assert abs(s.mean(0)[1] - 0.5) > 0.02  # the plain mean would not


def test_bad_corners_are_refused(photo):
    from calibration.colorchecker import read_colorchecker

    with pytest.raises(ValueError, match="clockwise"):
        read_colorchecker(photo, [CORNERS[1], CORNERS[0], CORNERS[3], CORNERS[2]])
    with pytest.raises(ValueError, match="4"):
        read_colorchecker(photo, CORNERS[:3])
    with pytest.raises(ValueError, match="outside"):
        read_colorchecker(photo, [(x + 2000, y) for x, y in CORNERS])


def test_colorchecker_command_reads_the_photo(capsys):
    import json

    from commands import main

    photo = shared("colour_checker", "wikimedia_cc0_scan", "ColorChecker.jpg")
    corners = ";".join(f"{x},{y}" for x, y in CORNERS)
    assert main(["calibrate", "colorchecker", str(photo), "--corners", corners, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["patches"]
    assert [r["name"] for r in rows] == reference_names()
    assert main(["calibrate", "colorchecker", str(photo), "--corners", "1,2;3,4;5,6"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "four corners" in err
    assert main(["calibrate", "colorchecker", str(photo) + ".missing", "--corners", corners]) == 2


# --- finding the chart without --corners --------------------------------------------------------

def test_the_chart_is_found_in_the_photo(photo):
    """No corners given: the four found corners agree with the hand-measured ones (themselves
    good to ~2 px) within 6 px (0.5 % of the chart), and the patches read through them come out
    in reference order as well as through the hand-measured corners."""
    from calibration.colorchecker_find import find_colorchecker

    found = find_colorchecker(photo.astype(np.float32) / 255.0)
    assert found.swatches >= 22
    assert np.abs(found.corners_px - np.array(CORNERS, float)).max() < 6.0, found.corners_px
    _, _, m = _matches(photo, found.corners_px)
    assert m["assigned_self"] == 18 and m["nearest"] >= 18 and m["top3"] == 24


def test_colorchecker_command_finds_the_chart(capsys):
    import json

    from commands import main

    photo = shared("colour_checker", "wikimedia_cc0_scan", "ColorChecker.jpg")
    assert main(["calibrate", "colorchecker", str(photo), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["corners"] == "found" and len(data["patches"]) == 24
    assert np.abs(np.array(data["corners_px"]) - np.array(CORNERS, float)).max() < 6.0


def _warp(img, angle_deg, scale, persp, cast, rng, canvas=(900, 1100)):
    """The photo placed in a larger noisy canvas by a known homography (rotation, scale,
    perspective) with a colour cast; returns the image and the homography photo px -> canvas px
    (continuous coordinates, pixel k spanning [k, k + 1))."""
    from scipy import ndimage

    h, w = img.shape[:2]
    a = np.radians(angle_deg)
    C = np.array([[1, 0, -w / 2], [0, 1, -h / 2], [0, 0, 1]])
    P = np.array([[1, 0, 0], [0, 1, 0], [persp / w, 0.5 * persp / h, 1]])
    R = np.array([[scale * np.cos(a), -scale * np.sin(a), canvas[1] / 2],
                  [scale * np.sin(a), scale * np.cos(a), canvas[0] / 2], [0, 0, 1]])
    H = R @ P @ C
    rr, cc = np.mgrid[0:canvas[0], 0:canvas[1]].astype(float)
    q = np.stack([cc + 0.5, rr + 0.5, np.ones_like(cc)], -1) @ np.linalg.inv(H).T
    x, y = q[..., 0] / q[..., 2] - 0.5, q[..., 1] / q[..., 2] - 0.5
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    out = np.empty(canvas + (3,))
    for c in range(3):
        v = ndimage.map_coordinates(img[..., c].astype(float) / 255.0, [y, x], order=1)
        out[..., c] = np.where(inside, v * cast[c], 0.3 + 0.3 * cc / canvas[1])
    out += rng.normal(0, 0.01, out.shape)
    return np.clip(out, 0, 1).astype(np.float32), H


@pytest.mark.parametrize("angle,scale,persp,cast", [
    (180, 0.5, 0.0, (1, 1, 1)),              # upside down
    (-90, 0.45, 0.1, (1, 1, 1)),             # turned, in perspective
    (200, 0.35, -0.2, (0.7, 0.9, 1.1)),      # upside down, perspective, a blue cast
    (290, 0.2, 0.2, (0.6, 0.6, 0.6)),        # small, turned, dark
])
def test_the_chart_is_found_turned_warped_and_cast(photo, angle, scale, persp, cast):
    from calibration.colorchecker_find import find_colorchecker
    from calibration.detect import apply_homography

    img, H = _warp(photo, angle, scale, persp, cast, np.random.default_rng(abs(angle)))
    truth = apply_homography(H, np.array(CORNERS, float))
    found = find_colorchecker(img)
    assert np.abs(found.corners_px - truth).max() < 6.0 * max(scale, 0.5), (found.corners_px, truth)


def test_no_colorchecker_is_said_so(photo):
    from calibration.chart import make_chart
    from calibration.colorchecker_find import ColorCheckerNotFound, find_colorchecker
    from calibration.synthetic import synthetic_scan
    from profiles import load_tile

    noise = np.random.default_rng(0).random((500, 600, 3)).astype(np.float32)
    with pytest.raises(ColorCheckerNotFound, match="noise.png: no ColorChecker found"):
        find_colorchecker(noise, source="noise.png")
    ours = make_chart(type("P", (), {"dpi": 100})(), load_tile("borosilicate-4in"), seed=0)
    scan, _ = synthetic_scan(ours, A=0.5, sigma_per_mm=0.04, beta_per_mm=0.04, depth_mm=0.0,
                             rng=np.random.default_rng(1))
    with pytest.raises(ColorCheckerNotFound, match="no ColorChecker found"):  # not a ColorChecker
        find_colorchecker(scan)


@pytest.mark.parametrize("corners,expect", [
    ("nan,59;1240,56;1242,838;37,841", "top-left corner (nan, 59) is not a finite number"),
    ("43,59;inf,56;1242,838;37,841", "top-right corner (inf, 56) is not a finite number"),
    ("43,59;1240,56;1240,56;37,841", "top-right and bottom-right corners are (almost) the same"),
    ("43,59;640,58;1240,56;37,841", "do not make a convex quadrilateral"),     # three in a line
    ("43,59;1240,56;37,841;1242,838", "do not make a convex quadrilateral"),   # crossed
    ("43,59;53,59;53,69;43,69", "are (almost) the same point"),                # 10 px: too small
    ("43,59;83,59;83,79;43,79", "only 20 px on its shortest side"),
])
def test_bad_corners_get_one_clear_line(capsys, corners, expect):
    from commands import main

    photo = shared("colour_checker", "wikimedia_cc0_scan", "ColorChecker.jpg")
    assert main(["calibrate", "colorchecker", str(photo), "--corners", corners]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and expect in err and "ColorChecker.jpg" in err, err


# --- single-channel (raw Bayer) images ----------------------------------------------------------

def _mosaic(rgb, pattern="RGGB"):
    """Bayer mosaic of a linear (H, W, 3) image: each pixel keeps the one channel its filter passes."""
    idx = {"R": 0, "G": 1, "B": 2}
    out = np.zeros(rgb.shape[:2])
    for k, (dr, dc) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        out[dr::2, dc::2] = rgb[dr::2, dc::2, idx[pattern[k]]]
    return out


def _srgb_ref(lin):
    lin = np.asarray(lin, float)
    return np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)


@pytest.mark.parametrize("pattern", ["RGGB", "GBRG"])
def test_a_bayer_tiff_is_demosaiced_not_read_as_grey(tmp_path, pattern):
    """A raw mosaic that declares its CFA (TIFF/EP CFAPattern) is demosaiced: two flat colours
    come back as those colours (sRGB-encoded), not as grey."""
    import tifffile

    from calibration.scans import read_scan

    lin = np.zeros((96, 128, 3))
    lin[:, :64] = (0.8, 0.2, 0.1)
    lin[:, 64:] = (0.1, 0.3, 0.9)
    raw = np.round(_mosaic(lin, pattern) * 4095).astype(np.uint16)       # 12-bit sensor
    codes = bytes("RGB".index(ch) for ch in pattern)
    path = tmp_path / "raw.tif"
    tifffile.imwrite(path, raw, photometric=32803,
                     extratags=[(33421, "H", 2, (2, 2)), (33422, "B", 4, codes), (50717, "I", 1, 4095)])
    got = read_scan(path)
    assert got.shape == (96, 128, 3)
    np.testing.assert_allclose(got[40:56, 8:56], np.broadcast_to(_srgb_ref((0.8, 0.2, 0.1)), (16, 48, 3)), atol=0.01)
    np.testing.assert_allclose(got[40:56, 72:120], np.broadcast_to(_srgb_ref((0.1, 0.3, 0.9)), (16, 48, 3)), atol=0.01)


def test_a_single_channel_tiff_without_a_pattern_is_refused(tmp_path, capsys):
    import tifffile

    from commands import main

    lin = np.zeros((96, 128, 3))
    lin[:, :64] = (0.8, 0.2, 0.1)
    path = tmp_path / "mosaic.tif"
    tifffile.imwrite(path, np.round(_mosaic(lin) * 65535).astype(np.uint16))
    assert main(["calibrate", "colorchecker", str(path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "mosaic.tif: one channel only" in err
    assert "Bayer" in err and "Traceback" not in err
