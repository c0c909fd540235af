"""Tests for fab.exchange.volumes: NIfTI, TIFF, NumPy, detection and the common checks.

References are independent of the reader: nibabel's own affine and raw array for the MNI
template, NIfTI headers patched byte by byte (scl_slope/scl_inter at offsets 112/116), arrays
written here with tifffile/numpy and known content. DICOM is in test_volume_dicom.py.
"""

from __future__ import annotations

import gzip
import json
import struct

import nibabel as nib
import numpy as np
import pytest
import tifffile
from testdata import shared

from fab.exchange.volumes import (VOLUME_SUFFIXES, Volume, VolumeLoadError, is_volume_path,
                                  load_volume)

MNI = ("volumes", "mni152", "mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz")


def unoriented(ds, dr, dc) -> np.ndarray:
    """The contract's affine for (slice, row, col) arrays without orientation."""
    return np.array([[0, 0, dc, 0], [0, -dr, 0, 0], [-ds, 0, 0, 0], [0, 0, 0, 1]], float)


def assert_error(path, *words, **kwargs):
    with pytest.raises(VolumeLoadError) as err:
        load_volume(path, **kwargs)
    message = str(err.value)
    assert message.startswith(str(path)), message
    for word in words:
        assert word in message, message
    return message


def assert_volume(v: Volume):
    assert isinstance(v, Volume)
    assert v.data.dtype == np.float32 and v.data.flags["C_CONTIGUOUS"] and v.data.ndim == 3
    assert v.index_to_world.shape == (4, 4) and v.index_to_world.dtype == np.float64
    np.testing.assert_allclose(v.spacing_mm, np.linalg.norm(v.index_to_world[:3, :3], axis=0))
    assert v.shape == v.data.shape
    json.dumps(v.info)  # JSON-able


# ------------------------------------------------------------------ NIfTI
@pytest.fixture(scope="module")
def mni():
    path = shared(*MNI)
    return path, load_volume(path)


def test_mni152(mni):
    path, v = mni
    img = nib.load(path)
    assert_volume(v)
    assert v.format == "nifti" and v.oriented and v.units == "value"
    assert v.shape == (197, 233, 189)
    np.testing.assert_allclose(v.spacing_mm, [1, 1, 1])
    np.testing.assert_array_equal(v.index_to_world, img.affine)
    np.testing.assert_array_equal(v.data, np.asarray(img.dataobj, dtype=np.float32))
    assert v.info["affine_source"] == "sform" and v.info["dtype_in_file"] == "uint8"
    assert nib.aff2axcodes(v.index_to_world) == ("R", "A", "S")


def write_nifti(path, raw, affine, slope=None, inter=None, sform=True, unit="mm"):
    """Write ``raw`` uncompressed, then patch scl_slope/scl_inter into the header bytes."""
    img = nib.Nifti1Image(raw, None)
    if sform:
        img.set_sform(affine, code="scanner")
        img.set_qform(None, code="unknown")
    else:
        img.set_sform(None, code="unknown")
        img.set_qform(affine, code="scanner")
    img.header.set_xyzt_units(unit)
    img.to_filename(path)
    if slope is not None:
        with open(path, "r+b") as fh:
            fh.seek(112)
            fh.write(struct.pack("<ff", slope, inter))


AFFINE = np.array([[-0.75, 0, 0, 12.5],      # axis 0 flipped (to the left)
                   [0, 0, 2.5, -30.0],       # axis 2 -> anterior, 2.5 mm
                   [0, 1.25, 0, 7.0],        # axis 1 -> superior, 1.25 mm
                   [0, 0, 0, 1]])


def test_nifti_round_trip_with_scaling(tmp_path):
    raw = (np.arange(4 * 5 * 6).reshape(4, 5, 6) * 7 - 50).astype(np.int16)
    write_nifti(tmp_path / "r.nii", raw, AFFINE, slope=0.5, inter=-3.0)
    v = load_volume(tmp_path / "r.nii")
    assert_volume(v)
    assert v.shape == (4, 5, 6) and v.oriented
    np.testing.assert_allclose(v.data, raw * 0.5 - 3.0)
    np.testing.assert_allclose(v.index_to_world, AFFINE, atol=1e-6)
    np.testing.assert_allclose(v.spacing_mm, [0.75, 1.25, 2.5], rtol=1e-6)
    assert v.info["affine_source"] == "sform"
    assert v.info["scl_slope"] == 0.5 and v.info["scl_inter"] == -3.0
    assert v.warnings == []


def test_nifti_qform_and_units(tmp_path):
    raw = np.ones((3, 3, 3), np.float32)
    write_nifti(tmp_path / "q.nii", raw, AFFINE, sform=False, unit="micron")
    v = load_volume(tmp_path / "q.nii")
    assert v.info["affine_source"] == "qform"
    np.testing.assert_allclose(v.index_to_world[:3], AFFINE[:3] * 1e-3, atol=1e-9)


def test_nifti_without_orientation_codes(tmp_path):
    img = nib.Nifti1Image(np.zeros((2, 3, 4), np.float32), None)
    img.header.set_zooms((2.0, 3.0, 4.0))
    img.header.set_xyzt_units("mm")
    img.set_sform(None, code="unknown")
    img.set_qform(None, code="unknown")
    img.to_filename(tmp_path / "plain.nii")
    v = load_volume(tmp_path / "plain.nii")
    assert not v.oriented and v.info["affine_source"] == "none"
    np.testing.assert_allclose(v.index_to_world, nib.load(tmp_path / "plain.nii").affine)
    np.testing.assert_allclose(v.spacing_mm, [2, 3, 4])
    assert any("sform_code and qform_code are 0" in w for w in v.warnings)


def test_nifti_4d(tmp_path):
    raw = np.arange(2 * 3 * 4, dtype=np.float32).reshape(2, 3, 4, 1)
    nib.save(nib.Nifti1Image(raw, np.eye(4)), tmp_path / "one.nii.gz")
    v = load_volume(tmp_path / "one.nii.gz")
    np.testing.assert_array_equal(v.data, raw[..., 0])
    nib.save(nib.Nifti1Image(np.zeros((2, 3, 4, 2), np.float32), np.eye(4)), tmp_path / "two.nii")
    assert_error(tmp_path / "two.nii", "2 volumes")


def test_nifti_truncated(tmp_path):
    data = np.random.default_rng(1).random((24, 24, 24)).astype(np.float32)
    nib.save(nib.Nifti1Image(data, np.eye(4)), tmp_path / "full.nii.gz")
    blob = (tmp_path / "full.nii.gz").read_bytes()
    (tmp_path / "cut.nii.gz").write_bytes(blob[: len(blob) // 2])
    assert_error(tmp_path / "cut.nii.gz", "truncated")
    (tmp_path / "head.nii.gz").write_bytes(blob[:100])
    assert_error(tmp_path / "head.nii.gz", "NIfTI")


def test_a_truncated_uncompressed_nifti_is_one_line(tmp_path):
    """nibabel's "Expected N bytes, got M bytes from FILE\n - could the file be damaged?" came
    out over two lines."""
    data = np.random.default_rng(2).random((16, 16, 16)).astype(np.float32)
    nib.save(nib.Nifti1Image(data, np.eye(4)), tmp_path / "full.nii")
    (tmp_path / "cut.nii").write_bytes((tmp_path / "full.nii").read_bytes()[:352 + 5000])
    message = assert_error(tmp_path / "cut.nii", "truncated", "damaged")
    assert "\n" not in message and "  " not in message


def test_non_finite_values_are_an_error(tmp_path):
    data = np.zeros((3, 4, 5), np.float32)
    data[0, 1, 2], data[2, 3, 4] = np.nan, np.inf
    nib.save(nib.Nifti1Image(data, np.eye(4)), tmp_path / "nan.nii")
    assert_error(tmp_path / "nan.nii", "2 of 60 values are not finite")


# ------------------------------------------------------------------ TIFF
def test_imagej_stack(tmp_path):
    stack = np.random.default_rng(2).integers(0, 4000, (7, 5, 6)).astype(np.uint16)
    tifffile.imwrite(tmp_path / "ij.tif", stack, imagej=True, resolution=(1 / 0.5, 1 / 0.25),
                     metadata={"spacing": 2.0, "unit": "um", "axes": "ZYX"})
    v = load_volume(tmp_path / "ij.tif")
    assert_volume(v)
    assert v.format == "tiff" and not v.oriented and v.shape == (7, 5, 6)
    np.testing.assert_array_equal(v.data, stack.astype(np.float32))
    np.testing.assert_allclose(v.index_to_world, unoriented(2e-3, 0.25e-3, 0.5e-3), rtol=1e-9)
    assert len(v.warnings) == 1 and "no orientation" in v.warnings[0]
    # slice 0 nearest a viewer on +z, upright: row 0 at the top (+y), column 0 on the left (-x)
    p = lambda s, r, c: v.index_to_world @ [s, r, c, 1]  # noqa: E731
    assert p(0, 0, 0)[2] > p(1, 0, 0)[2]  # slice 0 in front
    assert p(0, 0, 0)[1] > p(0, 1, 0)[1]  # rows go down
    assert p(0, 0, 0)[0] < p(0, 0, 1)[0]  # columns go right


def test_imagej_stack_written_without_axes(tmp_path):
    # tifffile labels a 3-D ImageJ array as channels unless told axes='ZYX'; with a slice
    # spacing in the metadata it is read as slices (and said so), without one it is refused
    stack = np.arange(4 * 3 * 2, dtype=np.uint8).reshape(4, 3, 2)
    tifffile.imwrite(tmp_path / "c.tif", stack, imagej=True, resolution=(4, 4),
                     metadata={"spacing": 0.75, "unit": "mm"})
    v = load_volume(tmp_path / "c.tif")
    np.testing.assert_array_equal(v.data, stack)
    np.testing.assert_allclose(v.spacing_mm, [0.75, 0.25, 0.25])
    assert any("read as slices" in w for w in v.warnings)
    tifffile.imwrite(tmp_path / "n.tif", stack, imagej=True)
    assert_error(tmp_path / "n.tif", "single-channel", "4 channels", "axes 'ZYX'")


def test_tiff_without_resolution_warns(tmp_path):
    stack = np.arange(5 * 4 * 3, dtype=np.float32).reshape(5, 4, 3)
    tifffile.imwrite(tmp_path / "plain.tiff", stack, photometric="minisblack")
    v = load_volume(tmp_path / "plain.tiff")
    np.testing.assert_array_equal(v.data, stack)
    np.testing.assert_allclose(v.index_to_world, unoriented(1, 1, 1))
    assert any(w.startswith("plain.tiff: no pixel size or slice spacing: assuming 1 mm")
               for w in v.warnings)


def test_tiff_centimetre_resolution(tmp_path):
    stack = np.zeros((3, 4, 5), np.uint8)
    tifffile.imwrite(tmp_path / "cm.tif", stack, photometric="minisblack",
                     resolution=(10, 20), resolutionunit="CENTIMETER")
    v = load_volume(tmp_path / "cm.tif")
    np.testing.assert_allclose(v.spacing_mm, [1.0, 0.5, 1.0])
    assert any("no slice spacing" in w for w in v.warnings)


def test_tiff_default_dpi_is_flagged(tmp_path):
    tifffile.imwrite(tmp_path / "dpi.tif", np.zeros((2, 4, 5), np.uint8), photometric="minisblack",
                     resolution=(72, 72), resolutionunit="INCH")
    v = load_volume(tmp_path / "dpi.tif")
    np.testing.assert_allclose(v.spacing_mm[1:], [25.4 / 72] * 2)
    assert any("72 x 72 dpi is a common software default" in w for w in v.warnings)


def test_tiff_colour_is_an_error(tmp_path):
    tifffile.imwrite(tmp_path / "rgb.tif", np.zeros((5, 6, 3), np.uint8), photometric="rgb")
    assert_error(tmp_path / "rgb.tif", "single-channel", "3 samples")
    tifffile.imwrite(tmp_path / "ch.tif", np.zeros((3, 2, 5, 6), np.uint8), imagej=True,
                     metadata={"axes": "ZCYX"})
    assert_error(tmp_path / "ch.tif", "single-channel", "2 channels")


def test_tiff_folder_natural_order(tmp_path):
    folder = tmp_path / "slices"
    folder.mkdir()
    for k in [1, 2, 10, 3, 11, 9]:
        tifffile.imwrite(folder / f"slice{k}.tif", np.full((4, 5), k, np.uint16),
                         imagej=True, resolution=(2, 2), metadata={"spacing": 0.3, "unit": "mm"})
    (folder / ".hidden.tif").write_bytes(b"junk")
    v = load_volume(folder)
    assert v.format == "tiff" and v.shape == (6, 4, 5)
    np.testing.assert_array_equal(v.data[:, 0, 0], [1, 2, 3, 9, 10, 11])
    np.testing.assert_allclose(v.spacing_mm, [0.3, 0.5, 0.5])
    tifffile.imwrite(folder / "slice12.tif", np.zeros((4, 6), np.uint16))
    message = assert_error(folder, "6 x 4", "uint16")
    assert message.startswith(str(folder / "slice12.tif"))
    tifffile.imwrite(folder / "slice12.tif", np.zeros((2, 4, 5), np.uint16),
                     photometric="minisblack")
    message = assert_error(folder, "2 images", "one image per file")
    assert message.startswith(str(folder / "slice12.tif"))


def test_a_single_2d_tiff_is_not_a_volume(tmp_path):
    """One image would fill every layer with the same picture, stretched to the stack's depth."""
    tifffile.imwrite(tmp_path / "page.tif", np.arange(20, dtype=np.uint16).reshape(4, 5),
                     photometric="minisblack")
    with tifffile.TiffFile(tmp_path / "page.tif") as tif:
        assert len(tif.pages) == 1                                  # the file's own count
    assert_error(tmp_path / "page.tif", "one 5 x 4 image", "not a volume", "at least 2 slices")
    tifffile.imwrite(tmp_path / "ij.tif", np.zeros((1, 4, 5), np.uint8), imagej=True)
    assert_error(tmp_path / "ij.tif", "not a volume")
    folder = tmp_path / "one"
    folder.mkdir()
    tifffile.imwrite(folder / "slice1.tif", np.zeros((4, 5), np.uint8))
    assert_error(folder, "one .tif file (slice1.tif)", "not a volume")
    tifffile.imwrite(folder / "slice2.tif", np.ones((4, 5), np.uint8))
    assert load_volume(folder).shape == (2, 4, 5)
    tifffile.imwrite(tmp_path / "two.tif", np.zeros((2, 4, 5), np.uint8), photometric="minisblack")
    assert load_volume(tmp_path / "two.tif").shape == (2, 4, 5)


# ------------------------------------------------------------------ NumPy
def test_npy(tmp_path):
    array = np.arange(2 * 3 * 4, dtype=np.int16).reshape(2, 3, 4) - 5
    np.save(tmp_path / "a.npy", np.asfortranarray(array))
    v = load_volume(tmp_path / "a.npy")
    assert_volume(v)
    assert v.format == "npy" and not v.oriented
    np.testing.assert_array_equal(v.data, array)
    np.testing.assert_array_equal(v.index_to_world, unoriented(1, 1, 1))
    assert any("a.npy: no voxel spacing: assuming 1 mm" in w for w in v.warnings)
    quiet = load_volume(tmp_path / "a.npy", spacing_mm=(3, 2, 1))
    np.testing.assert_array_equal(quiet.index_to_world, unoriented(3, 2, 1))
    assert not any("spacing" in w for w in quiet.warnings)


def test_npy_errors(tmp_path):
    np.save(tmp_path / "flat.npy", np.zeros((3, 4)))
    assert_error(tmp_path / "flat.npy", "3-D", "(3, 4)")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
    assert_error(tmp_path / "obj.npy", "object array")
    np.save(tmp_path / "c.npy", np.zeros((2, 2, 2), complex))
    assert_error(tmp_path / "c.npy", "complex")


def test_npz_variants(tmp_path):
    data = np.random.default_rng(4).random((3, 4, 5)).astype(np.float64)
    np.savez(tmp_path / "single.npz", volume=data)
    v = load_volume(tmp_path / "single.npz")
    np.testing.assert_allclose(v.data, data.astype(np.float32))
    assert v.format == "npz" and not v.oriented
    np.savez(tmp_path / "sp.npz", data=data, spacing_mm=np.array([0.5, 0.6, 0.7]))
    v = load_volume(tmp_path / "sp.npz")
    np.testing.assert_allclose(v.index_to_world, unoriented(0.5, 0.6, 0.7))
    assert not any("spacing" in w for w in v.warnings)
    np.savez_compressed(tmp_path / "aff.npz", data=data, index_to_world=AFFINE)
    v = load_volume(tmp_path / "aff.npz")
    assert v.oriented and v.warnings == []
    np.testing.assert_array_equal(v.index_to_world, AFFINE)


def test_npz_errors(tmp_path):
    np.savez(tmp_path / "two.npz", a=np.zeros((2, 2, 2)), b=np.zeros((2, 2, 2)))
    assert_error(tmp_path / "two.npz", "'data'", "'a'", "'b'")
    np.savez(tmp_path / "extra.npz", data=np.zeros((2, 2, 2)), labels=np.zeros(3))
    assert_error(tmp_path / "extra.npz", "'labels'")
    np.savez(tmp_path / "bad.npz", data=np.zeros((2, 2, 2)), spacing_mm=np.array([1, 0, 1]))
    assert_error(tmp_path / "bad.npz", "spacing_mm")
    np.savez(tmp_path / "both.npz", data=np.zeros((2, 2, 2)), spacing_mm=np.array([1, 1, 1]),
             index_to_world=AFFINE)
    assert_error(tmp_path / "both.npz", "contradicts")
    np.savez(tmp_path / "flat.npz", data=np.zeros((2, 2)))
    assert_error(tmp_path / "flat.npz", "3-D")
    np.savez(tmp_path / "obj.npz", data=np.array([None, 1], dtype=object))
    assert_error(tmp_path / "obj.npz", "object array")
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 not a zip")
    assert_error(tmp_path / "junk.npz", "npz")


# ------------------------------------------------------------------ general
def test_missing_and_unsupported(tmp_path):
    assert_error(tmp_path / "nothing.nii", "no such file or folder")
    (tmp_path / "mesh.xyz").write_text("1 2 3")
    assert_error(tmp_path / "mesh.xyz", "unsupported file type")
    (tmp_path / "empty.npy").write_bytes(b"")
    assert_error(tmp_path / "empty.npy", "empty")
    np.save(tmp_path / "ok.npy", np.zeros((2, 2, 2)))
    assert_error(tmp_path / "ok.npy", "spacing_mm", spacing_mm=(1, -1, 1))


def test_is_volume_path(tmp_path):
    for name in ["a.nii", "b.NII.GZ", "c.dcm", "d.DICOM", "e.ima", "f.tif", "g.TIFF", "h.npy",
                 "i.npz"]:
        assert is_volume_path(tmp_path / name), name
    for name in ["a.obj", "b.gz", "nii", "c.png"]:
        assert not is_volume_path(tmp_path / name), name
    assert set(VOLUME_SUFFIXES) == {".nii", ".nii.gz", ".dcm", ".dicom", ".ima", ".tif",
                                    ".tiff", ".npy", ".npz"}
    (tmp_path / "dicom").mkdir()
    (tmp_path / "dicom" / "IM0001").write_bytes(b"\0" * 128 + b"DICM" + b"\0" * 16)
    (tmp_path / "tiffs").mkdir()
    (tmp_path / "tiffs" / "s1.tif").write_bytes(b"II*\0")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "readme.txt").write_text("x")
    (tmp_path / "noext").write_bytes(b"\0" * 128 + b"DICM")
    assert is_volume_path(tmp_path / "dicom") and is_volume_path(str(tmp_path / "tiffs"))
    assert is_volume_path(tmp_path / "noext")
    assert not is_volume_path(tmp_path / "other") and not is_volume_path(tmp_path / "nowhere")


def test_gzip_of_garbage(tmp_path):
    (tmp_path / "g.nii.gz").write_bytes(gzip.compress(b"not a nifti header" * 30))
    assert_error(tmp_path / "g.nii.gz", "NIfTI")
