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

    from fab.cli import main

    photo = shared("colour_checker", "wikimedia_cc0_scan", "ColorChecker.jpg")
    corners = ";".join(f"{x},{y}" for x, y in CORNERS)
    assert main(["calibrate", "colorchecker", str(photo), "--corners", corners, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["patches"]
    assert [r["name"] for r in rows] == reference_names()
    with pytest.raises(SystemExit) as bad:  # argparse refuses three corners
        main(["calibrate", "colorchecker", str(photo), "--corners", "1,2;3,4;5,6"])
    assert bad.value.code == 2
    assert main(["calibrate", "colorchecker", str(photo) + ".missing", "--corners", corners]) == 2
