"""``multilayer compute`` and ``multilayer preview`` on volumes, end to end."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest
import tifffile
from scipy import ndimage

from commands import main
from fab.exchange.stack_folder import read_stack
from fab.volume.encoding import rgba_to_transmittance
from fab.volume.transfer import TransferFunction
from testdata import shared


def _blob_npz(path, spacing=(1.5, 0.8, 1.1)):
    """A smooth blob on a (20, 26, 22) grid with its spacing and an oriented affine."""
    rng = np.random.default_rng(4)
    data = ndimage.gaussian_filter(rng.uniform(0, 1, (20, 26, 22)), 2.0)
    zz, yy, xx = np.meshgrid(*(np.linspace(-1, 1, n) for n in data.shape), indexing="ij")
    data = (data - data.min()) / (data.max() - data.min()) * np.exp(-2 * (xx**2 + yy**2 + zz**2))
    affine = np.diag([*spacing, 1.0])
    np.savez(path, data=data.astype(np.float32), index_to_world=affine)
    return data.astype(np.float32), affine


def test_a_volume_becomes_a_volume_stack_that_conserves_its_absorbance(tmp_path, capsys):
    values, affine = _blob_npz(tmp_path / "blob.npz")
    out = tmp_path / "stack"
    code = main(["compute", str(tmp_path / "blob.npz"), "--out", str(out), "--layers", "5",
                 "--resolution", "160", "--transfer", "grey", "--peak-od", "1.0"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "volume layers" in captured.out and "look at it" in captured.out
    stack = read_stack(out)
    assert stack.kind == "volume" and stack.n_layers == 5 and stack.width_px == 160
    np.testing.assert_allclose(stack.z_mm, np.arange(5) * stack.tile["layer_spacing_mm"])
    entry = stack.steps["volume"]
    assert entry["encoding"]["name"] == "transmittance-over-white"
    tf = TransferFunction.from_description(entry["transfer"])
    assert tf.window is not None and tf.density_od_per_mm > 0
    # conservation through the whole command, 8-bit images included: the stack's optical density
    # summed over its area is the volume's, voxel by voxel (mu * slice thickness * stack area)
    od = -np.log10(np.stack([rgba_to_transmittance(im) for im in stack.images]))
    stack_total = od.sum(axis=(0, 1, 2)) * stack.pixel_pitch_mm ** 2
    mu = tf.absorbance(values)
    voxel_area = affine[0, 0] * affine[1, 1] * entry["scale_xy"] ** 2
    # viewed from +z the layers are parallel to axes 0 and 1; path along axis 2
    volume_total = mu.sum(axis=(0, 1, 2)) * affine[2, 2] * voxel_area
    np.testing.assert_allclose(stack_total, volume_total, rtol=0.03)
    # the darkest straight ray is the requested peak (99.9th percentile of the columns)
    assert od.sum(axis=0).max() == pytest.approx(1.0, rel=0.1)
    # model_to_stack takes the volume's world centre to the middle of the tile and the stack
    centre = affine @ np.array([*(np.array(values.shape) - 1) / 2, 1.0])
    placed = np.asarray(stack.model_to_stack) @ centre
    half = stack.width_px * stack.pixel_pitch_mm / 2
    assert placed[0] == pytest.approx(half, abs=2) and placed[1] == pytest.approx(half, abs=2)


def test_preview_renders_the_stack_backlit_beside_the_volume(tmp_path, capsys):
    _blob_npz(tmp_path / "blob.npz")
    out = tmp_path / "stack"
    assert main(["compute", str(tmp_path / "blob.npz"), "--out", str(out), "--layers", "7",
                 "--resolution", "200", "--transfer", "grey", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["preview", str(out), "--views", "0,0;30,90", "--preview-px", "100"]) == 0
    text = capsys.readouterr().out
    assert "dE mean" in text
    report = json.loads((out / "preview" / "scores.json").read_text())
    assert report["kind"] == "volume"
    straight, oblique = report["views"]
    assert straight["object_fraction"] > 0.2
    assert straight["delta_e_mean"] < 2.0 and oblique["delta_e_mean"] < 4.0
    for name in ("view_t00_p000_stack.png", "view_t00_p000_volume.png",
                 "view_t30_p090_delta_e.png", "contact_sheet.png"):
        assert (out / "preview" / name).is_file()


def test_a_volume_without_spacing_warns_and_still_computes(tmp_path, capsys):
    np.save(tmp_path / "cube.npy", np.pad(np.ones((6, 6, 6), np.float32), 3))
    code = main(["compute", str(tmp_path / "cube.npy"), "--out", str(tmp_path / "s"),
                 "--layers", "3", "--resolution", "64", "--quiet"])
    err = capsys.readouterr().err
    assert code == 0
    assert "warning:" in err and "1 mm" in err


@pytest.mark.parametrize("extra, words", [
    (["--transfer", "no-such-preset"], ["no-such-preset", "grey"]),
    (["--window", "5000,10"], ["nothing in the volume absorbs", "window"]),
    (["--no-graphcut"], ["--no-graphcut", "mesh"]),
    (["--layers", "0"], ["layers"]),
    (["--tile", "no-such-tile"], ["no-such-tile"]),
    (["--printer", "no-such-printer"], ["no-such-printer"]),
])
def test_bad_volume_input_is_a_clear_error_and_writes_nothing(tmp_path, capsys, extra, words):
    _blob_npz(tmp_path / "blob.npz")
    out = tmp_path / "stack"
    size = [] if "--printer" in extra else ["--resolution", "64"]
    code = main(["compute", str(tmp_path / "blob.npz"), "--out", str(out), "--quiet", *size,
                 *extra])
    err = capsys.readouterr().err
    assert code == 2
    for word in words:
        assert word in err
    assert not out.exists()


@pytest.mark.parametrize("make, words", [
    (lambda p: np.save(p.with_suffix(".npy"), np.zeros((6, 8, 8), np.float32)),
     ["nothing in the volume absorbs", "every voxel has the value 0"]),
    (lambda p: np.save(p.with_suffix(".npy"), np.full((6, 8, 8), 40, np.int16)),
     ["nothing in the volume absorbs", "value 40"]),
    (lambda p: tifffile.imwrite(p.with_suffix(".tif"), np.arange(64, dtype=np.uint8).reshape(8, 8),
                                photometric="minisblack"),
     ["one 8 x 8 image", "not a volume"]),
])
def test_volumes_that_cannot_make_a_stack_are_refused_in_one_line(tmp_path, capsys, make, words):
    """An all-zero volume printed a solid grey block (its automatic window was width 1 around 0);
    a single-page TIFF made 17 identical layers stretched 51 x in depth."""
    make(tmp_path / "vol")
    path = next(tmp_path.glob("vol.*"))
    out = tmp_path / "stack"
    code = main(["compute", str(path), "--out", str(out), "--quiet", "--resolution", "32"])
    err = capsys.readouterr().err
    lines = err.splitlines()            # the reader's warnings too are left unsaid
    assert code == 2 and len(lines) == 1 and str(path) in lines[0], err
    for word in words:
        assert word in lines[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == [path.name]


def test_an_unreadable_dicom_file_names_the_file(tmp_path, capsys):
    bad = tmp_path / "broken.dcm"
    bad.write_bytes(b"\0" * 128 + b"DICM" + b"\x02\x00\x10\x00garbage")
    code = main(["compute", str(bad), "--out", str(tmp_path / "s"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "broken.dcm" in err
    assert not (tmp_path / "s").exists()


def test_bad_window_argument_is_refused_by_the_parser(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["compute", "x.npy", "--out", str(tmp_path / "s"), "--window", "40,0"])
    assert exit_info.value.code == 2
    assert "width" in capsys.readouterr().err


def test_a_ct_slice_in_hounsfield_units_takes_the_bone_preset(tmp_path, capsys):
    path = shared("volumes", "dicom", "CT_small.dcm")
    out = tmp_path / "ct"
    assert main(["compute", str(path), "--out", str(out), "--layers", "3", "--resolution", "96"]) == 0
    assert "transfer ct-bone" in capsys.readouterr().err
    stack = read_stack(out)
    assert stack.source["units"] == "HU"
    np.testing.assert_allclose(stack.source["spacing_mm"], [5.0, 0.661468, 0.661468], rtol=1e-5)
    assert any(im[..., 3].any() for im in stack.images)


@pytest.mark.slow
def test_mni_brain_on_17_acrylic_tiles_at_direct_jet_resolution_matches_its_rendering(
        tmp_path, capsys):
    """The issue's figure: the MNI brain as 17 layers on 100 x 100 x 3 mm acrylic at the DCS
    Direct Jet's 720 dpi; straight on, the backlit stack matches the direct volume rendering."""
    from profiles import load_printer

    path = shared("volumes", "mni152", "mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz")
    dpi = load_printer("dcs-directjet-1309").dpi
    out = tmp_path / "brain"
    assert main(["compute", str(path), "--out", str(out), "--layers", "17", "--tile",
                 "acrylic-100mm", "--printer", "dcs-directjet-1309", "--transfer", "mri-brain",
                 "--quiet"]) == 0
    stack = read_stack(out)
    assert stack.n_layers == 17 and stack.kind == "volume"
    assert stack.width_px == stack.height_px == round(100 / 25.4 * dpi)
    assert stack.pixel_pitch_mm == pytest.approx(25.4 / dpi)
    np.testing.assert_allclose(stack.z_mm, np.arange(17) * 3.0)
    assert stack.extra["seconds"]["project"] > 0
    capsys.readouterr()
    assert main(["preview", str(out), "--views", "0,0;30,0"]) == 0
    views = json.loads((out / "preview" / "scores.json").read_text())["views"]
    straight = views[0]
    assert straight["theta_deg"] == 0 and straight["object_fraction"] > 0.3
    assert straight["delta_e_mean"] < 2.0
    assert math.isfinite(views[1]["delta_e_mean"])


def test_the_bundled_mr_example_matches_its_rendering(tmp_path, capsys):
    """examples/emri (shipped with the project): 10 tiles, straight on within dE00 2 of the
    direct rendering of the DICOM file."""
    from testdata import ROOT

    out = tmp_path / "emri"
    assert main(["compute", str(ROOT / "examples" / "emri" / "emri_small.dcm"), "--out", str(out),
                 "--layers", "10", "--resolution", "256", "--quiet"]) == 0
    assert "no pixel spacing" in capsys.readouterr().err
    assert main(["preview", str(out), "--views", "0,0"]) == 0
    [straight] = json.loads((out / "preview" / "scores.json").read_text())["views"]
    assert straight["object_fraction"] > 0.5 and straight["delta_e_mean"] < 2.0


def test_a_dicom_series_folder_computes_with_its_slice_spacing(tmp_path, capsys):
    """Six CT slices 2.5 mm apart in a folder, file names unrelated to position."""
    import copy

    import pydicom
    from pydicom.uid import generate_uid

    base = pydicom.dcmread(shared("volumes", "dicom", "CT_small.dcm"))
    iop = np.asarray(base.ImageOrientationPatient, float)
    normal = np.cross(iop[:3], iop[3:])
    folder = tmp_path / "series"
    folder.mkdir()
    for k, name in enumerate(["c.dcm", "a.dcm", "f.dcm", "b.dcm", "e.dcm", "d.dcm"]):
        ds = copy.deepcopy(base)
        ds.ImagePositionPatient = [f"{v:.4f}" for v in np.asarray(base.ImagePositionPatient,
                                                                     float) + 2.5 * k * normal]
        ds.SOPInstanceUID = generate_uid()
        ds.file_meta.MediaStorageSOPInstanceUID = ds.SOPInstanceUID
        ds.save_as(folder / name, enforce_file_format=True)
    out = tmp_path / "stack"
    assert main(["compute", str(folder), "--out", str(out), "--layers", "3", "--resolution",
                 "96", "--quiet"]) == 0
    stack = read_stack(out)
    assert stack.source["format"] == "dicom-series" and stack.source["units"] == "HU"
    np.testing.assert_allclose(sorted(stack.source["spacing_mm"]), [0.661468, 0.661468, 2.5],
                               rtol=1e-4)
    # a changed file changes the recorded hash of the series
    before = stack.source["sha256"]
    (folder / "a.dcm").write_bytes((folder / "a.dcm").read_bytes() + b"\0")
    assert main(["compute", str(folder), "--out", str(out), "--layers", "3", "--resolution",
                 "96", "--quiet"]) == 0
    assert read_stack(out).source["sha256"] != before


def test_preview_without_the_source_renders_the_stack_alone(tmp_path, capsys):
    _blob_npz(tmp_path / "blob.npz")
    out = tmp_path / "stack"
    assert main(["compute", str(tmp_path / "blob.npz"), "--out", str(out), "--layers", "3",
                 "--resolution", "64", "--quiet"]) == 0
    (tmp_path / "blob.npz").unlink()
    capsys.readouterr()
    assert main(["preview", str(out), "--views", "0,0"]) == 0
    err = capsys.readouterr().err
    assert "not found" in err and "stack only" in err
    report = json.loads((out / "preview" / "scores.json").read_text())
    assert report["source"] is None and "delta_e_mean" not in report["views"][0]
    assert main(["preview", str(out), "--source", str(tmp_path / "missing.npz")]) == 2


def test_density_from_a_transfer_file_and_auto_overriding_it(tmp_path, capsys):
    values, affine = _blob_npz(tmp_path / "blob.npz")
    ramp = tmp_path / "ramp.toml"
    ramp.write_text('schema = 1\nname = "fixed"\nunits = "value"\n[window]\nlevel = 0.5\n'
                    'width = 1.0\n[ink]\ndensity_od_per_mm = 0.05\n'
                    'ramp = [[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]]\n')
    for extra, expect in (([], 0.05), (["--density", "auto"], None), (["--density", "0.2"], 0.2)):
        out = tmp_path / f"s{len(extra)}{extra[-1] if extra else ''}"
        assert main(["compute", str(tmp_path / "blob.npz"), "--out", str(out), "--layers", "3",
                     "--resolution", "64", "--transfer", str(ramp), "--quiet", *extra]) == 0
        stack = read_stack(out)
        density = stack.steps["volume"]["transfer"]["density_od_per_mm"]
        if expect is None:      # automatic: the darkest column reaches the default peak OD 1.5
            assert density != pytest.approx(0.05)
            assert stack.extra["peak_column_od"] == pytest.approx(1.5, rel=1e-3)
        else:
            assert density == pytest.approx(expect)


def test_a_hounsfield_preset_on_an_mr_volume_warns(tmp_path, capsys):
    from testdata import ROOT

    assert main(["compute", str(ROOT / "examples" / "emri" / "emri_small.dcm"), "--out",
                 str(tmp_path / "s"), "--transfer", "ct-bone", "--resolution", "64",
                 "--quiet"]) in (0, 2)
    err = capsys.readouterr().err
    assert "ct-bone has its window in Hounsfield units" in err and "arbitrary units" in err


def test_preview_refuses_a_source_of_another_shape_and_warns_about_other_bytes(tmp_path, capsys):
    """``preview --source OTHER`` rendered and scored a file whose sha256 and shape differed
    from the manifest's without a word."""
    _blob_npz(tmp_path / "blob.npz")
    out = tmp_path / "stack"
    assert main(["compute", str(tmp_path / "blob.npz"), "--out", str(out), "--layers", "3",
                 "--resolution", "64", "--quiet"]) == 0
    recorded = json.loads((out / "stack.json").read_text())["source"]
    assert recorded["shape"] == [20, 26, 22]
    capsys.readouterr()

    np.savez(tmp_path / "other.npz", data=np.ones((8, 9, 10), np.float32))
    code = main(["preview", str(out), "--views", "0,0", "--source", str(tmp_path / "other.npz")])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1, err
    assert str(tmp_path / "other.npz") in err[0]
    assert "8 x 9 x 10" in err[0] and "20 x 26 x 22" in err[0]
    assert not (out / "preview").exists()

    values, affine = _blob_npz(tmp_path / "blob.npz")
    np.savez(tmp_path / "edited.npz", data=values * 0.9, index_to_world=affine)
    assert hashlib.sha256((tmp_path / "edited.npz").read_bytes()).hexdigest() != recorded["sha256"]
    assert main(["preview", str(out), "--views", "0,0", "--source",
                 str(tmp_path / "edited.npz")]) == 0
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "sha256 differs" in warnings[0] and "edited.npz" in warnings[0]
    report = json.loads((out / "preview" / "scores.json").read_text())
    assert report["source_matches_manifest"] is False and "sha256" in report["source_note"]

    assert main(["preview", str(out), "--views", "0,0"]) == 0      # the manifest's own file
    assert "warning:" not in capsys.readouterr().err
    assert json.loads((out / "preview" / "scores.json").read_text())["source_matches_manifest"]

    (tmp_path / "blob.npz").write_bytes((tmp_path / "other.npz").read_bytes())   # replaced
    assert main(["preview", str(out), "--views", "0,0"]) == 0
    err = capsys.readouterr().err
    assert "made from a 20 x 26 x 22 one" in err and "stack only" in err


def test_compute_on_an_image_lists_the_mesh_and_the_volume_formats(tmp_path, capsys):
    """``compute image.png`` listed only the mesh formats."""
    from PIL import Image

    Image.new("RGB", (8, 8)).save(tmp_path / "image.png")
    code = main(["compute", str(tmp_path / "image.png"), "--out", str(tmp_path / "s"), "--quiet"])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1 and str(tmp_path / "image.png") in err[0]
    for suffix in (".obj", ".stl", ".glb", ".nii.gz", ".dcm", ".tif", ".npy", ".npz"):
        assert suffix in err[0]
    assert "folder of DICOM or TIFF slices" in err[0] and not (tmp_path / "s").exists()
