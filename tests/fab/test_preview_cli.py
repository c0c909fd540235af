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


def expected_sheet(n_views, n_rows, h=H, w=W):
    """Sheet size from the layout documented in fab.preview (thumbnails unscaled here)."""
    col = max(w, preview.MIN_COL_W)
    return (preview.PAD + n_rows * (h + preview.PAD) + preview.CAPTION_LINES * preview.LINE_H
            + preview.PAD, preview.LABEL_W + n_views * (col + preview.PAD) + preview.PAD)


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
        assert (im.height, im.width) == expected_sheet(9, 2)  # look, printed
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
        assert (im.height, im.width) == expected_sheet(2, 2)


def test_contact_sheet_downscales_large_stacks():
    cells = [[np.zeros((600, 300, 3), np.float32)] * 3] * 2
    sheet = preview.contact_sheet(cells, ["a", "b", "c"], [["x"], ["y"]], thumb_max=256)
    assert sheet.shape[:2] == expected_sheet(2, 3, h=200, w=100)  # factor ceil(600 / 256) = 3
    assert sheet.shape[:2] == preview.sheet_size(600, 300, 2, 3, 256)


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
        assert (im.height, im.width) == expected_sheet(9, 4)  # mesh, look, printed, defects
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
    assert "adapted" in capsys.readouterr().out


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
