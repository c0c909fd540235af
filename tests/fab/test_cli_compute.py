"""``multilayer compute`` end to end: a real mesh to a stack folder, and bad input refused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from commands import main
from fab.exchange.stack_folder import read_stack


def test_compute_writes_a_stack_folder(tmp_path, spot_path, capsys):
    out = tmp_path / "spot"
    code = main(["compute", str(spot_path), "--out", str(out), "--layers", "5", "--resolution", "96",
                 "--view", "+x", "--tile", "acrylic-100mm", "--quiet"])
    assert code == 0
    stack = read_stack(out)
    assert stack.n_layers == 5 and stack.width_px == 96 and stack.height_px == 96
    assert stack.kind == "surface"
    assert stack.tile["id"] == "acrylic-100mm"
    assert stack.theta_max_deg == pytest.approx(np.degrees(np.arcsin(1 / stack.tile["refractive_index"])))
    np.testing.assert_allclose(np.diff(stack.z_mm), 3.0)
    alpha = np.stack(stack.images)[..., 3]
    assert set(np.unique(alpha)) <= {0, 255}  # binary coverage after the cut
    assert alpha.any(axis=0).sum() > 200
    data = json.loads((out / "stack.json").read_text())
    assert data["source"]["sha256"] and data["steps"]["method"] == "mean-view"
    assert data["steps"]["absorption"]["calibrated"] is False
    summary = capsys.readouterr().out
    assert "5 layers" in summary and "theta_max" in summary and "seconds:" in summary


def test_model_to_stack_maps_the_mesh_onto_its_layers(tmp_path, spot_path):
    """Every printed pixel lies over the model placed by model_to_stack (seen straight on)."""
    from fab.evaluate import render_mesh
    from fab.exchange.mesh_files import load_mesh

    out = tmp_path / "s"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "4", "--resolution", "80",
                 "--quiet", "--no-absorption", "--no-shadow-correction"]) == 0
    stack = read_stack(out)
    mesh = load_mesh(spot_path).transformed(stack.model_to_stack)
    _, covered = render_mesh(mesh, stack.height_px, stack.width_px, stack.pixel_pitch_mm, 0.0, 0, 0)
    printed = np.stack(stack.images)[..., 3].max(0) > 0
    assert (printed & ~covered).sum() == 0
    assert (covered & ~printed).sum() <= 0.01 * covered.sum()


@pytest.mark.parametrize("setup,args,message", [
    (lambda d: None, ["missing.obj"], "missing.obj"),
    (lambda d: (d / "empty.obj").write_text(""), ["empty.obj"], "empty.obj"),
    (lambda d: (d / "bad.stl").write_bytes(b"\x00garbage" * 10), ["bad.stl"], "bad.stl"),
    (lambda d: None, ["SPOT", "--tile", "no-such-tile"], "no-such-tile"),
    (lambda d: None, ["SPOT", "--view", "sideways"], "--view"),
    (lambda d: None, ["SPOT", "--theta-max", "95"], "theta-max"),
    (lambda d: None, ["SPOT", "--layers", "0"], "layers"),
])
def test_bad_input_is_refused_and_nothing_is_written(tmp_path, spot_path, capsys, setup, args, message):
    setup(tmp_path)
    args = [str(spot_path) if a == "SPOT" else (str(tmp_path / a) if a.endswith((".obj", ".stl")) else a)
            for a in args]
    out = tmp_path / "out"
    code = main(["compute", *args, "--out", str(out), "--resolution", "32", "--quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "error" in err
    assert not out.exists()
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".out")]


def test_colourless_obj_needs_a_default_colour(tmp_path, capsys):
    import trimesh

    path = tmp_path / "box.obj"
    trimesh.creation.box().export(path)
    out = tmp_path / "o"
    assert main(["compute", str(path), "--out", str(out), "--resolution", "32", "--quiet"]) == 2
    assert "no colour" in capsys.readouterr().err and not out.exists()
    assert main(["compute", str(path), "--out", str(out), "--resolution", "32", "--quiet",
                 "--default-colour", "#c87828", "--no-absorption", "--no-shadow-correction"]) == 0
    front = read_stack(out).images[0]
    assert tuple(front[front[..., 3] > 0][0, :3]) == (0xC8, 0x78, 0x28)


def test_bad_tile_profile_file_names_file_and_key(tmp_path, spot_path, capsys):
    from profiles import load_tile

    text = open(load_tile("acrylic-100mm").path).read().replace("thickness_mm = 3.0", "thicknes_mm = 3.0")
    bad = tmp_path / "acrylic-typo.toml"
    bad.write_text(text.replace('id = "acrylic-100mm"', 'id = "acrylic-typo"'))
    code = main(["compute", str(spot_path), "--tile", str(bad), "--out", str(tmp_path / "o"), "--quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "thicknes_mm" in err


def test_console_script_runs_as_a_module(tmp_path):
    result = subprocess.run([sys.executable, "-m", "commands", "compute", "--help"], capture_output=True, text=True)
    assert result.returncode == 0 and "--layers" in result.stdout


@pytest.mark.parametrize("extra", [["--bake", "ambient", "--resolution", "64"],
                                   ["--method", "overdraw", "--resolution", "64"],
                                   ["--view", "0,45,0", "--dpi", "20"]])
def test_compute_options_run_end_to_end(tmp_path, spot_path, extra):
    out = tmp_path / "s"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "3", "--quiet", *extra]) == 0
    stack = read_stack(out)
    assert stack.n_layers == 3 and np.stack(stack.images)[..., 3].any()


def test_compute_reads_a_gltf_scene_graph(tmp_path):
    from testdata import shared

    truck = shared("meshes", "khronos", "CesiumMilkTruck.glb")
    out = tmp_path / "truck"
    assert main(["compute", str(truck), "--out", str(out), "--layers", "4", "--resolution", "96",
                 "--view", "+x", "--quiet"]) == 0
    assert np.stack(read_stack(out).images)[..., 3].any()


def test_volume_options_with_a_mesh_are_an_error(tmp_path, capsys, spot_path):
    code = main(["compute", str(spot_path), "--out", str(tmp_path / "o"), "--transfer", "grey",
                 "--depth", "proportional", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "--transfer, --depth" in err and "volume options" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("view", ["-x", "-z"])
def test_a_view_written_with_a_leading_dash_is_the_view(tmp_path, spot_path, view):
    """``--view -x`` as the README writes it (argparse alone reads -x as an option)."""
    out = tmp_path / "spot"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "3", "--resolution", "48",
                 "--view", view, "--quiet"]) == 0
    assert json.loads((out / "stack.json").read_text())["steps"]["view"] == view


# --- the medium as it is built: the tile's assembly and the room's surround ----------------------

def test_compute_records_the_surround_and_the_assembly(tmp_path, spot_path):
    from profiles import load_tile

    out = tmp_path / "lam"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "3", "--resolution", "48",
                 "--tile", "borosilicate-4in-laminated", "--surround", "0.4", "--quiet"]) == 0
    data = json.loads((out / "stack.json").read_text())
    tile = load_tile("borosilicate-4in-laminated")
    assert data["steps"]["surround"] == 0.4
    assert data["tile"]["assembly"] == "laminated" and data["tile"]["film_mounting"] == "bonded"
    assert data["tile"]["airlight"]["A"] == list(tile.airlight.A)          # the tile's own record
    np.testing.assert_allclose(data["steps"]["absorption"]["A"], 0.4 * np.array(tile.airlight.A))
    np.testing.assert_allclose(data["steps"]["absorption"]["sigma_per_mm"], tile.airlight.sigma_per_mm)
    default = tmp_path / "default"
    assert main(["compute", str(spot_path), "--out", str(default), "--layers", "3", "--resolution", "48",
                 "--quiet"]) == 0
    data = json.loads((default / "stack.json").read_text())
    assert data["steps"]["surround"] == 1.0 and data["tile"]["assembly"] == "air-gap"
    assert data["tile"]["film_mounting"] == "loose"


def _refused_in_one_line(capsys, argv, out, needle):
    """``multilayer ARGV``: exit 2 (argparse's or the command's), one line naming ``needle``, no
    traceback, nothing written."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and needle in lines[0], err
    assert "Traceback" not in err
    assert not out.exists() and not [p for p in os.listdir(out.parent) if p.startswith(".out")]
    return lines[0]


@pytest.mark.parametrize("value", ["-1", "10.01", "nan", "inf", "-inf", "dim", "1,1,1", ""])
def test_a_bad_surround_is_refused_in_one_line(tmp_path, spot_path, capsys, value):
    out = tmp_path / "out"
    _refused_in_one_line(capsys, ["compute", str(spot_path), "--out", str(out), f"--surround={value}",
                                  "--resolution", "32", "--quiet"], out, "--surround")


def test_the_surround_is_a_mesh_option(tmp_path, capsys):
    from testdata import ROOT

    out = tmp_path / "out"
    line = _refused_in_one_line(capsys, ["compute", str(ROOT / "examples" / "emri" / "emri_small.dcm"),
                                         "--out", str(out), "--surround", "0.5", "--quiet"], out, "--surround")
    assert "mesh options" in line


@pytest.mark.parametrize("edit, key", [
    (lambda t: t.replace('assembly = "air-gap"', 'assembly = "airgap"'), "'assembly'"),
    (lambda t: t.replace('assembly = "air-gap"', 'assembly = "laminated"'), "'film.mounting'"),
    (lambda t: t.replace('mounting = "loose"', 'mounting = "lose"'), "'film.mounting'"),
    (lambda t: t.replace('mounting = "loose"', 'mountin = "loose"'), "'film.mountin'"),
    (lambda t: t.replace('assembly = "air-gap"', 'assembley = "air-gap"'), "'assembley'"),
])
def test_assembly_typos_in_a_tile_file_are_refused_in_one_line(tmp_path, spot_path, capsys, edit, key):
    from profiles import load_tile

    text = open(load_tile("borosilicate-4in").path, encoding="utf-8").read()
    bad = tmp_path / "boro-typo.toml"
    bad.write_text(edit(text).replace('id = "borosilicate-4in"', 'id = "boro-typo"'), encoding="utf-8")
    out = tmp_path / "out"
    line = _refused_in_one_line(capsys, ["compute", str(spot_path), "--tile", str(bad), "--out", str(out),
                                         "--resolution", "32", "--quiet"], out, str(bad))
    assert key in line


# --- depth-graded targets: fixing what the judge would choose ------------------------------------

@pytest.mark.parametrize("args, needle", [
    (["--contrast", "0"], "--contrast"), (["--contrast", "1.5"], "--contrast"), (["--contrast", "nan"], "--contrast"),
    (["--grading", "-0.1"], "--grading"), (["--grading", "2"], "--grading"),
    (["--contrast", "0.5", "--shadow-level", "0.5"], "--shadow-level"),
    (["--grading", "0.5", "--compress-layers", "3"], "--compress-layers"),
    (["--contrast", "0.5", "--corrections", "paper"], "--corrections look"),
    (["--optimise", "views", "--corrections", "paper"], "--corrections look"),
    (["--optimise", "yes"], "--optimise"),
])
def test_bad_target_options_are_refused_in_one_line(tmp_path, spot_path, capsys, args, needle):
    out = tmp_path / "out"
    _refused_in_one_line(capsys, ["compute", str(spot_path), "--out", str(out), *args, "--resolution", "32",
                                  "--quiet"], out, needle)


def test_fixed_targets_are_recorded_and_the_one_target_options_still_work(tmp_path, spot_path):
    out = tmp_path / "fixed"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "4", "--resolution", "64",
                 "--contrast", "0.55", "--grading", "0", "--quiet"]) == 0
    look = json.loads((out / "stack.json").read_text())["steps"]["look"]
    assert look["targets"] == "graded" and look["measured"] == []
    assert look["contrast_level"] == 0.55 and look["grading"] == 0.0
    assert len(look["tried"]) == 1 and len(look["layer_targets"]["offset"]) == 4
    out = tmp_path / "uniform"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "4", "--resolution", "64",
                 "--shadow-level", "0.5", "--quiet"]) == 0
    look = json.loads((out / "stack.json").read_text())["steps"]["look"]
    assert look["shadow_level"] == 0.5 and look["measured"] == ["reference_layers"]


def test_target_options_are_mesh_options(tmp_path, capsys):
    from testdata import ROOT

    out = tmp_path / "out"
    _refused_in_one_line(capsys, ["compute", str(ROOT / "examples" / "emri" / "emri_small.dcm"),
                                  "--out", str(out), "--contrast", "0.5", "--quiet"], out, "--contrast")


def test_the_optimisation_is_a_mesh_option(tmp_path, capsys):
    from testdata import ROOT

    out = tmp_path / "out"
    _refused_in_one_line(capsys, ["compute", str(ROOT / "examples" / "emri" / "emri_small.dcm"),
                                  "--out", str(out), "--optimise", "views", "--quiet"], out, "--optimise")


def test_the_optimisation_over_views_is_recorded_per_view(tmp_path, spot_path):
    out = tmp_path / "optimised"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "4", "--resolution", "48",
                 "--optimise", "views", "--quiet"]) == 0
    steps = json.loads((out / "stack.json").read_text())["steps"]
    record = steps["optimise"]
    assert record["mode"] == "views" and record["coverage"] == "binary"
    assert len(record["before"]) == len(record["after"]) == len(record["views"]) == 13
    assert record["views"][0][:2] == [0.0, 0.0]
    stack = read_stack(out)
    alphas = np.stack([im[..., 3] for im in stack.images])
    assert set(np.unique(alphas)) <= {0, 255}  # whole coverage: what the printers print
    plain = tmp_path / "plain"
    assert main(["compute", str(spot_path), "--out", str(plain), "--layers", "4", "--resolution", "48",
                 "--quiet"]) == 0
    assert json.loads((plain / "stack.json").read_text())["steps"]["optimise"] == {"mode": "none"}


@pytest.mark.parametrize("kind", ["mesh", "volume"])
def test_a_stack_too_big_for_its_disk_is_refused_before_any_work(tmp_path, spot_path, capsys, monkeypatch, kind):
    """With 1 MB free, a 9-layer stack at 600 dpi is refused at once in one line that names the
    output and how much it needs (4 bytes per pixel of every layer), and nothing is written; with
    room, the same command runs."""
    import shutil
    from collections import namedtuple

    from fab.surface.pipeline import place_surface

    usage = namedtuple("usage", "total used free")
    calls = []
    real = shutil.disk_usage

    def tight(path):
        calls.append(path)
        return usage(10 ** 9, 10 ** 9 - 10 ** 6, 10 ** 6)

    monkeypatch.setattr(shutil, "disk_usage", tight)
    out = tmp_path / "deep" / "stack"
    source = str(spot_path) if kind == "mesh" else str(Path(__file__).resolve().parents[2] / "examples" / "emri" / "emri_small.dcm")
    monkeypatch.setattr("fab.surface.pipeline.compute_surface_layers", lambda *a, **k: pytest.fail("work started"))
    assert main(["compute", source, "--out", str(out), "--layers", "9", "--dpi", "300", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(out) in err and "needs up to" in err and "1.0 MB is free" in err
    assert not out.exists() and not out.parent.exists() and calls
    if kind == "mesh":   # the figure is the layers' pixels at 4 bytes each
        from fab.exchange.mesh_files import load_mesh
        from fab.placement import parse_view
        from profiles import load_tile

        tile = load_tile("borosilicate-4in")
        placed = place_surface(load_mesh(spot_path), parse_view("+z"), tile, 9, None, 300, tile.critical_angle_deg)
        h, w = placed.placement.height_px, placed.placement.width_px
        assert f"9 layers of {w} x {h} px" in err
        said = float(err.split("needs up to ")[1].split(" MB")[0])
        assert said == pytest.approx(4 * 9 * h * w / 1e6, rel=0.02)
    monkeypatch.setattr(shutil, "disk_usage", real)


@pytest.mark.parametrize("value", ["0", "-2", "1.5", "two", "", "257", "²"])
def test_jobs_that_is_not_a_positive_whole_number_is_refused_in_one_line(tmp_path, spot_path, capsys, value):
    out = tmp_path / "out"
    _refused_in_one_line(capsys, ["compute", str(spot_path), "--out", str(out), f"--jobs={value}",
                                  "--resolution", "32", "--quiet"], out, "--jobs")


def test_jobs_is_a_mesh_option(tmp_path, capsys):
    from testdata import ROOT

    out = tmp_path / "out"
    _refused_in_one_line(capsys, ["compute", str(ROOT / "examples" / "emri" / "emri_small.dcm"),
                                  "--out", str(out), "--jobs", "2", "--quiet"], out, "--jobs")


def test_a_print_grid_finer_than_the_working_grid_is_made_in_bands(tmp_path, spot_path, capsys):
    """Past 1024 px the layers are written band by band: the folder reads back, the tiling is
    recorded, the coverage counted in bands is the coverage of the PNGs written."""
    out = tmp_path / "big"
    assert main(["compute", str(spot_path), "--out", str(out), "--layers", "3", "--resolution", "1100",
                 "--view", "+x", "--jobs", "2", "--quiet"]) == 0
    stack = read_stack(out)
    assert stack.n_layers == 3 and stack.width_px == 1100 and stack.height_px == 1100
    data = json.loads((out / "stack.json").read_text())
    assert data["steps"]["tiling"]["factor"] == 2 and data["steps"]["tiling"]["jobs"] == 2
    assert data["steps"]["tiling"]["working_grid_px"] == [550, 550]
    assert data["coverage_px"] == [int((im[..., 3] > 0).sum()) for im in stack.images]
    assert min(data["coverage_px"]) > 1000
    assert not [p for p in tmp_path.iterdir() if p.name != "big"]  # no temporary folder left


def test_a_failing_band_leaves_nothing_behind(tmp_path, spot_path, monkeypatch):
    """An error in the middle of the fine pass: no stack folder, no temporary folder, and an
    existing stack at --out untouched."""
    import fab.surface.tiled as tiled

    out = tmp_path / "big"
    out.mkdir()
    (out / "stack.json").write_text("{}")
    calls = []

    def failing(plan, caster, r0, r1):
        calls.append(r0)
        if len(calls) == 3:
            raise RuntimeError("band failed")
        return real(plan, caster, r0, r1)

    real = tiled.render_band
    monkeypatch.setattr(tiled, "render_band", failing)
    with pytest.raises(RuntimeError, match="band failed"):
        main(["compute", str(spot_path), "--out", str(out), "--layers", "2", "--resolution", "1100",
              "--quiet", "--no-shadow-correction", "--no-absorption", "--jobs", "1"])
    assert (out / "stack.json").read_text() == "{}" and sorted(p.name for p in tmp_path.iterdir()) == ["big"]
