"""Tests of ``multilayer preview`` (commands.preview) and the contact-sheet drawing (fab.preview)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from PIL import Image

from fab import preview
from commands import preview as preview_cli
from fab.exchange.stack_folder import write_stack
from fab.stack import Stack

H, W = 40, 60
PITCH = 0.5
COLOUR = (200, 60, 30)


def make_stack(source_file="quad.obj"):
    images = [np.zeros((H, W, 4), np.uint8) for _ in range(4)]
    images[0][10:30, 15:45] = (*COLOUR, 255)  # a rectangle on the front layer
    return Stack(kind="surface", images=images, z_mm=np.array([0.0, 1.0, 2.0, 3.0]),
                 pixel_pitch_mm=PITCH, theta_max_deg=42.0, tile={"id": "test"},
                 source={"file": source_file, "sha256": ""})


def run_cli(argv):
    parser = argparse.ArgumentParser(prog="multilayer")
    sub = parser.add_subparsers(dest="command", required=True)
    preview_cli.add_parser(sub)
    args = parser.parse_args(["preview", *argv])
    return args.func(args)


def expected_sheet(n_views, n_rows, h=H, w=W, header_lines=0):
    """Sheet size from the layout documented in fab.preview (thumbnails unscaled here)."""
    col = max(w, preview.MIN_COL_W)
    top = header_lines * preview.LINE_H + preview.PAD if header_lines else 0
    return (top + preview.PAD + n_rows * (h + preview.PAD) + preview.CAPTION_LINES * preview.LINE_H
            + preview.PAD, preview.LABEL_W + n_views * (col + preview.PAD) + preview.PAD)


def assert_sheet_with_header(image, n_views, n_rows, h=H, w=W):
    """The preview's sheet: the layout plus a header of one line or more (what the look assumes)."""
    bare_h, bare_w = expected_sheet(n_views, n_rows, h, w)
    extra = image.height - bare_h - preview.PAD
    assert image.width == bare_w
    assert extra >= preview.LINE_H and extra % preview.LINE_H == 0, (image.size, bare_h)


def test_parse_views_and_names():
    assert preview_cli.parse_views("30,0; 40,90;") == [(30.0, 0.0), (40.0, 90.0)]
    assert preview_cli.parse_views("30,-90") == [(30.0, 270.0)]
    for bad in ("30", "a,b", "95,0", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            preview_cli.parse_views(bad)
    assert preview_cli.view_name(30, 90) == "view_t30_p090"
    assert preview_cli.view_name(0, 0) == "view_t00_p000"


def test_default_views_clamp_to_the_cone():
    assert len(preview_cli.default_views(42.0)) == 9
    views = preview_cli.default_views(35.0)
    assert views[0] == (0.0, 0.0)
    assert {t for t, _ in views[1:]} == {30.0, 35.0}
    assert {t for t, _ in preview_cli.default_views(25.0)[1:]} == {25.0}
    assert len(preview_cli.default_views(25.0)) == 5


def test_preview_without_mesh(tmp_path, capsys):
    folder = write_stack(make_stack(source_file="missing.obj"), tmp_path / "stk")
    assert run_cli([str(folder)]) == 0
    out_dir = folder / "preview"
    captured = capsys.readouterr()
    assert "stack only" in captured.err
    assert "view_t30_p090" in captured.out
    with Image.open(out_dir / "contact_sheet.png") as im:
        assert_sheet_with_header(im, 9, 2)  # look, printed
    scores = json.loads((out_dir / "scores.json").read_text())
    assert scores["mesh"] is None and len(scores["views"]) == 9
    straight = np.asarray(Image.open(out_dir / "view_t00_p000_printed.png"))
    assert tuple(straight[20, 30, :3]) == COLOUR
    assert straight[0, 0, 0] != COLOUR[0]  # background shows where the stack is clear
    front_cover = (20 * 30) / (H * W)
    assert scores["views"][0]["stack_covered_fraction"] == pytest.approx(front_cover)
    assert not list(out_dir.glob("*.tmp"))  # atomic writes left nothing behind


def test_preview_views_and_out_options(tmp_path):
    folder = write_stack(make_stack(), tmp_path / "stk")
    out = tmp_path / "pngs"
    assert run_cli([str(folder), "--views", "30,0;10,270", "--out", str(out)]) == 0
    for name in ("view_t30_p000_look.png", "view_t30_p000_printed.png", "view_t10_p270_look.png"):
        assert (out / name).is_file()
    assert not (folder / "preview").exists()
    with Image.open(out / "contact_sheet.png") as im:
        assert_sheet_with_header(im, 2, 2)


def test_contact_sheet_downscales_large_stacks():
    cells = [[np.zeros((600, 300, 3), np.float32)] * 3] * 2
    sheet = preview.contact_sheet(cells, ["a", "b", "c"], [["x"], ["y"]], thumb_max=256)
    assert sheet.shape[:2] == expected_sheet(2, 3, h=200, w=100)  # factor ceil(600 / 256) = 3
    assert sheet.shape[:2] == preview.sheet_size(600, 300, 2, 3, 256)
    # a header adds its lines above the grid, wrapped to the sheet's width; the grid is unchanged
    with_header = preview.contact_sheet(cells, ["a", "b", "c"], [["x"], ["y"]], thumb_max=256,
                                        header=["short", "a long line " * 12])
    assert with_header.shape[1] == sheet.shape[1]
    lines = (with_header.shape[0] - sheet.shape[0] - preview.PAD) // preview.LINE_H
    assert lines >= 3 and with_header.shape[:2] == preview.sheet_size(600, 300, 2, 3, 256, lines)
    np.testing.assert_array_equal(with_header[-sheet.shape[0] + preview.PAD:], sheet[preview.PAD:])


def test_overlay_marks_survive_reduction():
    mask = np.zeros((8, 8), bool)
    mask[3, 5] = True
    assert preview.reduce_image(mask, 4, "max").tolist() == [[False, True], [False, False]]
    img = np.arange(16, dtype=np.float32).reshape(4, 4)
    np.testing.assert_allclose(preview.reduce_image(img, 2), [[2.5, 4.5], [10.5, 12.5]])


@pytest.mark.parametrize("damage", ["bad_json", "missing_folder", "missing_layer"])
def test_unreadable_stack_exits_2_naming_the_folder(tmp_path, capsys, damage):
    folder = tmp_path / "broken_stack"
    if damage != "missing_folder":
        write_stack(make_stack(), folder)
        if damage == "bad_json":
            (folder / "stack.json").write_text("{ not json", encoding="utf-8")
        else:
            (folder / "layer_02.png").unlink()
    assert run_cli([str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(folder) in err[0]


def test_preview_with_mesh(tmp_path, capsys):
    pytest.importorskip("fab.exchange.mesh_files")
    import trimesh

    folder = write_stack(make_stack(), tmp_path / "stk")
    # the quad the front layer shows: pixels rows 10..29, cols 15..44 at z = 0 (model = stack)
    x0, x1, y0, y1 = 15 * PITCH + 0.1, 45 * PITCH - 0.1, 10 * PITCH + 0.1, 30 * PITCH - 0.1
    quad = trimesh.Trimesh([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]],
                           [[0, 1, 2], [0, 2, 3]], process=False)
    quad.export(folder / "quad.obj")
    assert run_cli([str(folder)]) == 0
    out_dir = folder / "preview"
    with Image.open(out_dir / "contact_sheet.png") as im:
        assert_sheet_with_header(im, 9, 4)  # mesh, look, printed, defects
    assert (out_dir / "view_t40_p180_mesh.png").is_file()
    scores = json.loads((out_dir / "scores.json").read_text())
    assert scores["mesh"].endswith("quad.obj")
    for view in scores["views"]:
        assert view["object_px"] > 0
        assert view["cracks"] == 0 and view["ghosts"] == 0
        assert view["look"]["pixels"] > 0 and view["look"]["adapted_mean"] is not None
    # one flat front layer through clear air (no airlight in this tile record): the look is the
    # printed colour lit by the whole cone, so adapting changes nothing and both match the mesh
    straight = scores["views"][0]
    assert straight["look"]["raw_mean"] == pytest.approx(straight["delta_e_mean"], abs=0.05)
    # one flat colour against the grey the colourless quad renders as: a gain per channel alone
    # already maps the one onto the other
    assert straight["look"]["von_kries_mean"] < 0.1 and straight["look"]["adapted_mean"] < 0.1
    # a flat rectangle has no lightness spread to keep: contrast kept is not a number (null)
    assert straight["look"]["contrast_kept"] is None
    out = capsys.readouterr().out
    assert "adapted" in out and "vKries" in out and "kept" in out and "SSIM" in out
    assert max(len(line) for line in out.splitlines()[:-1]) <= 120  # the table, not the last line


AIRLIGHT = {"A": [0.5, 0.4, 0.3], "sigma_per_mm": [0.05, 0.05, 0.05], "beta_per_mm": [0.04, 0.05, 0.06]}


def _lin(srgb8):
    from fab.colour import srgb_to_linear

    return srgb_to_linear(np.asarray(srgb8, np.float32) / 255.0)


def test_the_look_is_the_stack_seen_through_its_medium(tmp_path):
    """Front layer: its own colour (nothing in front of it). Elsewhere: the background through
    the whole stack (4 layers 1 mm apart: 4 mm) plus the airlight, times the room light."""
    from fab.colour import linear_to_srgb

    stack = make_stack(source_file="missing.obj")
    stack.tile = {"id": "test", "airlight": AIRLIGHT, "refractive_index": 1.5}
    folder = write_stack(stack, tmp_path / "stk")
    assert run_cli([str(folder), "--views", "0,0", "--background", "white", "--light", "0.5"]) == 0
    look = np.asarray(Image.open(folder / "preview" / "view_t00_p000_look.png")).astype(float)
    A, s, b = (np.array(AIRLIGHT[k]) for k in ("A", "sigma_per_mm", "beta_per_mm"))
    behind = 0.5 * (1.0 * np.exp(-s * 4.0) + A * (1 - np.exp(-b * 4.0)))
    np.testing.assert_allclose(look[0, 0, :3], 255 * linear_to_srgb(behind), atol=1.0)
    np.testing.assert_allclose(look[20, 30, :3], 255 * linear_to_srgb(0.5 * _lin(COLOUR)), atol=1.0)
    scores = json.loads((folder / "preview" / "scores.json").read_text())
    assert scores["look"]["room_light"] == [0.5, 0.5, 0.5]
    assert scores["look"]["airlight"]["A"] == AIRLIGHT["A"]


def test_a_deeper_layer_looks_darker_and_milkier_than_printed(tmp_path):
    stack = make_stack(source_file="missing.obj")
    stack.tile = {"id": "test", "airlight": AIRLIGHT, "refractive_index": 1.5}
    stack.images[3][0:8, 48:60] = (*COLOUR, 255)  # the same colour on the back layer, 3 mm deep
    folder = write_stack(stack, tmp_path / "stk")
    assert run_cli([str(folder), "--views", "0,0", "--quiet"]) == 0
    look = np.asarray(Image.open(folder / "preview" / "view_t00_p000_look.png"))[3, 55, :3]
    A, s, b = (np.array(AIRLIGHT[k]) for k in ("A", "sigma_per_mm", "beta_per_mm"))
    from fab.colour import linear_to_srgb

    # the front rectangle is farther from that pixel (6.5 px) than the light cone reaches at
    # 3 mm (3 tan(41.8 deg) = 2.7 mm = 5.4 px): lit fraction 1
    expected = _lin(COLOUR) * np.exp(-s * 3.0) + A * (1 - np.exp(-b * 3.0))
    np.testing.assert_allclose(look, 255 * linear_to_srgb(expected), atol=1.0)


def test_large_stacks_preview_on_a_bounded_grid(tmp_path, capsys):
    images = [np.zeros((900, 1200, 4), np.uint8) for _ in range(3)]
    images[0][300:600, 400:800] = (*COLOUR, 255)
    images[1][::2, ::2] = (255, 255, 255, 255)  # a fine checker: averages to half coverage
    stack = Stack(kind="surface", images=images, z_mm=np.array([0.0, 1.0, 2.0]), pixel_pitch_mm=0.1,
                  theta_max_deg=40.0, tile={"id": "test"}, source={"file": "missing.obj"})
    folder = write_stack(stack, tmp_path / "big")
    assert run_cli([str(folder), "--views", "0,0;30,0"]) == 0
    scores = json.loads((folder / "preview" / "scores.json").read_text())
    assert scores["preview_px"] == [384, 512]
    assert scores["preview_pitch_mm"] == pytest.approx(0.1 * 1200 / 512)
    with Image.open(folder / "preview" / "view_t00_p000_look.png") as im:
        assert im.size == (512, 384)
    assert "view 2/2" in capsys.readouterr().err  # progress
    printed = np.asarray(Image.open(folder / "preview" / "view_t00_p000_printed.png")).astype(float)
    # the checker layer shows as a half-covered grey over the checkerboard, not as aliasing
    corner = printed[10:40, 10:40, 0]
    assert corner.std() < 25


@pytest.mark.parametrize("option, value", [("--background", "purple"), ("--light", "-1"),
                                           ("--preview-px", "0")])
def test_bad_room_options_are_refused(tmp_path, option, value, capsys):
    from commands import main

    folder = write_stack(make_stack(), tmp_path / "stk")
    with pytest.raises(SystemExit) as exc:
        main(["preview", str(folder), option, value])
    assert exc.value.code == 2
    assert option in capsys.readouterr().err


def test_reducing_area_averaged_layers_by_two_is_averaging_the_print_by_four():
    from fab.appearance.stack_look import look_layers

    rng = np.random.default_rng(0)
    images = [np.zeros((64, 48, 4), np.uint8) for _ in range(2)]
    for im in images:
        im[..., :3] = rng.integers(0, 256, im[..., :3].shape)
        im[..., 3] = np.where(rng.random((64, 48)) > 0.5, 255, 0)
    direct = look_layers(images, 0.1, 16)
    twice = look_layers(images, 0.1, 32).reduced(16)
    assert twice.shape == direct.shape == (16, 12)
    np.testing.assert_allclose(twice.alpha, direct.alpha, atol=1e-6)
    np.testing.assert_allclose(twice.colour * twice.alpha[..., None], direct.colour * direct.alpha[..., None],
                               atol=1e-5)
    assert twice.pitch_mm == pytest.approx(direct.pitch_mm) and twice.factor == pytest.approx(4.0)


# --- the medium the look assumes: the assembly and the room's surround ---------------------------

def test_the_surround_scales_the_airlight_the_stack_was_computed_for(tmp_path, capsys):
    """The look behind the stack is exp(-sigma d) + S A (1 - exp(-beta d)): S from the stack's
    steps.surround unless --surround says otherwise; the summary, scores.json, the sheet and
    the page say which."""
    from fab.colour import linear_to_srgb

    stack = make_stack(source_file="missing.obj")
    stack.tile = {"id": "test", "airlight": AIRLIGHT, "refractive_index": 1.5, "assembly": "air-gap",
                  "film_mounting": "loose"}
    stack.steps = {"surround": 0.25}
    folder = write_stack(stack, tmp_path / "stk")
    A, s, b = (np.array(AIRLIGHT[k]) for k in ("A", "sigma_per_mm", "beta_per_mm"))
    for argv, surround, origin in (([], 0.25, "stack"), (["--surround", "3"], 3.0, "--surround")):
        assert run_cli([str(folder), "--views", "0,0", "--background", "white", *argv]) == 0
        out = capsys.readouterr().out
        look = np.asarray(Image.open(folder / "preview" / "view_t00_p000_look.png")).astype(float)
        behind = np.exp(-s * 4.0) + surround * A * (1 - np.exp(-b * 4.0))
        np.testing.assert_allclose(look[0, 0, :3], 255 * linear_to_srgb(np.minimum(behind, 1.0)), atol=1.0)
        scores = json.loads((folder / "preview" / "scores.json").read_text())
        assert scores["look"]["surround"] == surround and scores["look"]["surround_from"] == origin
        assert scores["look"]["assembly"] == "air-gap" and scores["look"]["film_mounting"] == "loose"
        np.testing.assert_allclose(scores["look"]["airlight"]["A"], surround * A)
        first = out.splitlines()[0]
        assert "air-gap, loose film" in first and f"surround {surround:g}" in first
        page = (folder / "preview" / "stack.html").read_text()
        data = json.loads(page.split('id="stack-data">', 1)[1].split("</script>", 1)[0].replace("<\\/", "</"))
        np.testing.assert_allclose(data["airlight"]["A"], surround * A)  # the shader's airlight
        assert f"surround {surround:g}" in data["medium"] and "air-gap" in data["medium"]
        assert "data.medium" in page  # the info line shows it


def test_a_stack_without_a_medium_has_nothing_to_scale(tmp_path, capsys):
    folder = write_stack(make_stack(source_file="missing.obj"), tmp_path / "stk")
    assert run_cli([str(folder), "--views", "0,0", "--surround", "2"]) == 0
    captured = capsys.readouterr()
    assert "nothing to scale" in captured.err
    scores = json.loads((folder / "preview" / "scores.json").read_text())
    assert scores["look"]["airlight"] is None and scores["look"]["assembly"] is None
    assert "clear glass" in captured.out.splitlines()[0]


@pytest.mark.parametrize("value", ["-0.5", "10.5", "nan", "inf", "bright", ""])
def test_a_bad_surround_is_one_line_and_nothing_is_written(tmp_path, capsys, value):
    from commands import main

    folder = write_stack(make_stack(), tmp_path / "stk")
    with pytest.raises(SystemExit) as exc:
        main(["preview", str(folder), f"--surround={value}"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "--surround" in lines[0] and "Traceback" not in err, err
    assert not (folder / "preview").exists()


@pytest.mark.parametrize("value", ['"loud"', "50", "-1"])
def test_a_damaged_recorded_surround_is_refused_in_one_line(tmp_path, capsys, value):
    folder = write_stack(make_stack(), tmp_path / "stk")
    manifest = json.loads((folder / "stack.json").read_text())
    manifest["steps"]["surround"] = json.loads(value)
    (folder / "stack.json").write_text(json.dumps(manifest))
    assert run_cli([str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "steps.surround" in err[0] and str(folder) in err[0]
    assert not (folder / "preview").exists()


# --- the judge on a real stack: contrast kept, SSIM of lightness, von Kries ----------------------

@pytest.fixture(scope="module")
def spot_stack(tmp_path_factory, spot_path):
    """Spot, 5 layers, 96 px, printed as its albedo (no corrections), on borosilicate-4in."""
    from commands import main

    out = tmp_path_factory.mktemp("spot") / "stk"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "5", "--resolution", "96",
                 "--view", "+x", "--quiet", "--no-shadow-correction", "--no-absorption"]) == 0
    return out


def _scores(folder, capsys, *extra):
    assert run_cli([str(folder), "--views", "0,0;30,90", "--quiet", "--no-html", *extra]) == 0
    capsys.readouterr()
    return json.loads((folder / "preview" / "scores.json").read_text())


def test_the_judge_reports_contrast_ssim_and_von_kries(spot_stack, capsys):
    from fab.appearance.judge import ADAPTATIONS

    scores = _scores(spot_stack, capsys)
    assert scores["look"]["adaptations"]["adapted"] == ADAPTATIONS["adapted"]
    assert scores["look"]["adaptations"]["von_kries"] == ADAPTATIONS["von_kries"]
    of = scores["look"]["adaptation_of"]
    assert of["adapted_mean"] == "adapted" and of["von_kries_mean"] == "von_kries"
    assert of["contrast_kept"] == of["ssim_lightness"] == of["raw_mean"] == "none"
    assert set(of) <= set(scores["look"]["adaptations"]) | set(scores["views"][0]["look"])
    assert all(v in scores["look"]["adaptations"] for v in of.values())
    assert scores["look"]["assembly"] == "air-gap" and scores["look"]["surround"] == 1.0
    for view in scores["views"]:
        look = view["look"]
        assert 0.0 < look["contrast_kept"] < 1.5
        assert look["contrast_kept"] == pytest.approx(look["contrast_look"] / look["contrast_albedo"])
        assert 0.0 < look["ssim_lightness"] <= 1.0
        # both adaptations are least squares in linear RGB, not in CIEDE2000: neither need win
        assert 0.0 <= look["von_kries_mean"] <= look["von_kries_p95"] < 100.0
        assert len(look["von_kries_gain"]) == 3 and all(g > 0 for g in look["von_kries_gain"])


def test_a_mid_grey_stack_keeps_far_less_contrast(spot_stack, tmp_path, capsys):
    """The same stack with every layer printed mid grey (coverage kept): no object contrast."""
    import shutil

    real = _scores(spot_stack, capsys)
    grey = tmp_path / "grey"
    shutil.copytree(spot_stack, grey, ignore=shutil.ignore_patterns("preview"))
    for path in sorted(grey.glob("layer_*.png")):
        rgba = np.asarray(Image.open(path)).copy()
        rgba[..., :3] = 128
        Image.fromarray(rgba).save(path)
    manifest = json.loads((grey / "stack.json").read_text())
    flat = _scores(grey, capsys, "--mesh", manifest["source"]["file"])
    for r, g in zip(real["views"], flat["views"]):
        assert r["look"]["contrast_kept"] > 0.4
        assert g["look"]["contrast_kept"] < 0.5 * r["look"]["contrast_kept"]
        assert g["look"]["ssim_lightness"] < r["look"]["ssim_lightness"]


def test_washed_out_oblique_views_of_air_gapped_tiles_get_a_note():
    from commands.preview_surface import veil_note

    def row(theta, kept):
        return {"view": f"view_t{theta:02d}", "theta_deg": float(theta), "look": {"contrast_kept": kept}}

    rows = [row(0, 0.9), row(30, 0.55), row(40, 0.33), row(40, 0.5)]
    note = veil_note(rows, "air-gap")
    assert note and "33%" in note and "40 deg" in note and "air gaps" in note
    assert veil_note(rows, "laminated") is None and veil_note(rows, None) is None
    assert veil_note([row(0, 0.2), row(40, 0.45)], "air-gap") is None       # straight on does not count
    assert veil_note([row(40, None)], "air-gap") is None
