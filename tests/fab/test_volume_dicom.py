"""Tests for the DICOM readers of fab.exchange.volumes.load_volume.

References are computed here from the raw tags: stored values decoded with numpy from the
PixelData bytes (not pydicom's pixel handling), positions from each file's own
ImagePositionPatient, LPS -> RAS by hand. Series are synthesised in tmp_path from CT_small.dcm
with positions, names and InstanceNumbers chosen so that only sorting by position is right.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pydicom
import pytest
from pydicom.dataset import Dataset
from pydicom.sequence import Sequence
from pydicom.uid import generate_uid
from testdata import shared

from fab.exchange.volumes import VolumeLoadError, load_volume

HU_TOL = 1e-3


def dicom(name: str):
    return shared("volumes", "dicom", name)


def stored_int16(ds) -> np.ndarray:
    """Stored values of a 16-bit signed little-endian uncompressed dataset, decoded by hand."""
    return np.frombuffer(ds.PixelData, dtype="<i2").reshape(int(ds.Rows), int(ds.Columns))


def lps_to_ras(p) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    return np.array([-p[0], -p[1], p[2]])


def world(volume, s, r, c) -> np.ndarray:
    return (volume.index_to_world @ np.array([s, r, c, 1.0]))[:3]


def rotation(axis, degrees) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    t = np.radians(degrees)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


@pytest.fixture(scope="module")
def ct():
    return pydicom.dcmread(dicom("CT_small.dcm"))


def write_series(folder, base, n=6, step=2.5, orientation=None, intercepts=None, names=None,
                 positions=None):
    """Write ``n`` slices of ``base`` into ``folder``; returns a list of dicts, one per slice in
    *position* order, with the file name, its IPP, stored values and rescale."""
    folder.mkdir(parents=True, exist_ok=True)
    iop = np.asarray(base.ImageOrientationPatient if orientation is None else orientation, float)
    normal = np.cross(iop[:3], iop[3:])
    origin = np.asarray(base.ImagePositionPatient, float)
    raw = stored_int16(base)
    rng = np.random.default_rng(7)
    instance = rng.permutation(n) + 1               # InstanceNumber unrelated to position
    shuffled = np.roll(rng.permutation(n), 1)          # file names scrambled as well
    names = names or [f"im{shuffled[k]:02d}.dcm" for k in range(n)]
    slices = []
    for k in range(n):
        ds = copy.deepcopy(base)
        ipp = origin + (k * step if positions is None else positions[k]) * normal
        ds.ImagePositionPatient = [f"{v:.6f}" for v in ipp]
        ds.ImageOrientationPatient = [f"{v:.8f}" for v in iop]
        ds.SOPInstanceUID = generate_uid()
        ds.file_meta.MediaStorageSOPInstanceUID = ds.SOPInstanceUID
        ds.InstanceNumber = int(instance[k])
        values = (raw + 11 * k).astype("<i2")
        ds.PixelData = values.tobytes()
        intercept = -1024.0 if intercepts is None else intercepts[k]
        ds.RescaleIntercept = f"{intercept:g}"
        ds.save_as(folder / names[k], enforce_file_format=True)
        slices.append({"name": names[k],
                       "ipp": np.array([float(v) for v in ds.ImagePositionPatient]),
                       "stored": values, "slope": float(ds.RescaleSlope), "intercept": intercept})
    return slices


# ------------------------------------------------------------------ real files
def test_ct_small_slice(ct):
    v = load_volume(dicom("CT_small.dcm"))
    assert v.format == "dicom-slice" and v.units == "HU" and v.oriented
    assert v.shape == (1, 128, 128)
    assert v.data.dtype == np.float32 and v.data.flags["C_CONTIGUOUS"]
    np.testing.assert_allclose(v.spacing_mm, [5.0, 0.661468, 0.661468], rtol=1e-6)
    expected = stored_int16(ct) * float(ct.RescaleSlope) + float(ct.RescaleIntercept)
    np.testing.assert_array_equal(v.data[0], expected.astype(np.float32))
    iop = np.array(ct.ImageOrientationPatient, float)
    row, col = iop[:3], iop[3:]
    dr, dc = (float(x) for x in ct.PixelSpacing)
    for r, c in [(0, 0), (0, 127), (100, 3), (127, 127)]:
        lps = np.array(ct.ImagePositionPatient, float) + c * dc * row + r * dr * col
        np.testing.assert_allclose(world(v, 0, r, c), lps_to_ras(lps), atol=1e-6)
    # the slice axis points along the normal (LPS z = superior, RAS z too)
    np.testing.assert_allclose(world(v, 1, 0, 0) - world(v, 0, 0, 0), [0, 0, 5.0], atol=1e-9)
    assert v.warnings == []
    assert v.info["modality"] == "CT" and v.info["dtype_in_file"] == "int16"


def test_mr_small_slice_uses_slice_thickness():
    ds = pydicom.dcmread(dicom("MR_small.dcm"))
    v = load_volume(dicom("MR_small.dcm"))
    assert v.format == "dicom-slice" and v.units == "value" and v.shape == (1, 64, 64)
    np.testing.assert_allclose(v.spacing_mm, [0.8, 0.3125, 0.3125], rtol=1e-9)
    np.testing.assert_array_equal(v.data[0], stored_int16(ds).astype(np.float32))
    np.testing.assert_allclose(world(v, 0, 0, 0), lps_to_ras(ds.ImagePositionPatient), atol=1e-9)
    assert v.warnings == []


def test_enhanced_mr_without_geometry():
    ds = pydicom.dcmread(dicom("emri_small.dcm"))
    v = load_volume(dicom("emri_small.dcm"))
    assert v.format == "dicom-multiframe" and v.shape == (10, 64, 64) and not v.oriented
    stored = np.frombuffer(ds.PixelData, dtype="<u2").reshape(10, 64, 64)
    np.testing.assert_array_equal(v.data, stored.astype(np.float32))
    ds_mm = float(ds.SpacingBetweenSlices)  # 1.2: the only spacing tag, at the top level
    np.testing.assert_allclose(v.index_to_world, [[0, 0, 1, 0], [0, -1, 0, 0], [-ds_mm, 0, 0, 0],
                                                  [0, 0, 0, 1]])
    text = " | ".join(v.warnings)
    assert "emri_small.dcm: no pixel spacing: assuming 1 mm x 1 mm in-plane" in text
    assert "no orientation" in text and "slice 0 nearest the viewer" in text
    assert "file order" in text
    assert v.info["n_frames"] == 10 and v.units == "value"


def test_spacing_override_silences_missing_spacing():
    v = load_volume(dicom("emri_small.dcm"), spacing_mm=(2.0, 0.5, 0.25))
    np.testing.assert_allclose(v.spacing_mm, [2.0, 0.5, 0.25])
    assert not any("no pixel spacing" in w for w in v.warnings)
    assert v.info["spacing_override"]["spacing_mm"] == [2.0, 0.5, 0.25]
    # directions are kept: still z = -slice, y = -row, x = +col
    np.testing.assert_allclose(v.index_to_world[:3, :3],
                               [[0, 0, 0.25], [0, -0.5, 0], [-2.0, 0, 0]])


def test_spacing_override_contradicting_the_file_is_applied(ct):
    v = load_volume(dicom("CT_small.dcm"), spacing_mm=(1, 1, 1))
    np.testing.assert_allclose(v.spacing_mm, [1, 1, 1])
    np.testing.assert_allclose(v.index_to_world[:3, :3], [[0, 0, -1], [0, -1, 0], [1, 0, 0]],
                               atol=1e-12)
    np.testing.assert_allclose(v.info["spacing_override"]["file_spacing_mm"],
                               [5.0, 0.661468, 0.661468], rtol=1e-6)
    assert any("replaces the spacing in the file" in w for w in v.warnings)


# ------------------------------------------------------------------ synthetic series
def check_series(v, slices, base, iop):
    json.dumps(v.info)
    assert v.data.dtype == np.float32 and v.data.flags["C_CONTIGUOUS"]
    row, col = np.asarray(iop[:3], float), np.asarray(iop[3:], float)
    dr, dc = (float(x) for x in base.PixelSpacing)
    assert v.format == "dicom-series" and v.oriented and v.units == "HU"
    assert v.shape == (len(slices), int(base.Rows), int(base.Columns))
    for s, sl in enumerate(slices):  # position order, independent of names / InstanceNumber
        np.testing.assert_allclose(v.data[s], sl["stored"] * sl["slope"] + sl["intercept"],
                                   atol=HU_TOL)
        for r, c in [(0, 0), (5, 120), (127, 0), (64, 64)]:
            lps = sl["ipp"] + c * dc * row + r * dr * col
            np.testing.assert_allclose(world(v, s, r, c), lps_to_ras(lps), atol=1e-4)


def test_series_sorted_by_position(tmp_path, ct):
    intercepts = [-1024, -1024, -1000, -1024, -1024, -1024]
    slices = write_series(tmp_path / "s", ct, n=6, step=2.5, intercepts=intercepts)
    v = load_volume(tmp_path / "s")
    check_series(v, slices, ct, [float(x) for x in ct.ImageOrientationPatient])
    np.testing.assert_allclose(v.spacing_mm, [2.5, 0.661468, 0.661468], rtol=1e-5)
    assert v.info["slice_files"] == [s["name"] for s in slices]
    assert v.info["n_files"] == 6 and v.info["series_uid"] == ct.SeriesInstanceUID
    assert v.warnings == []
    assert v.path == tmp_path / "s"


def test_oblique_series_negative_step(tmp_path, ct):
    R = rotation([0.3, -0.5, 0.8], 37)
    iop = np.concatenate([R @ [1, 0, 0], R @ [0, 1, 0]])
    # positions written in descending order along the normal (step -1.25 mm)
    slices = write_series(tmp_path / "o", ct, n=5, step=-1.25, orientation=iop)
    slices = slices[::-1]  # ascending along the normal = the order the reader must produce
    v = load_volume(tmp_path / "o")
    check_series(v, slices, ct, iop)
    np.testing.assert_allclose(v.spacing_mm, [1.25, 0.661468, 0.661468], rtol=1e-5)
    normal_ras = lps_to_ras(np.cross(R @ [1, 0, 0], R @ [0, 1, 0]))
    np.testing.assert_allclose(v.index_to_world[:3, 0], 1.25 * normal_ras, atol=1e-5)


def test_series_skips_non_dicom_hidden_and_dicomdir(tmp_path, ct):
    slices = write_series(tmp_path / "s", ct, n=3)
    (tmp_path / "s" / "notes.txt").write_text("scanner notes")
    (tmp_path / "s" / ".DS_Store").write_bytes(b"\0\1\2")
    (tmp_path / "s" / "DICOMDIR").write_bytes(b"not parsed")
    v = load_volume(tmp_path / "s")
    check_series(v, slices, ct, [float(x) for x in ct.ImageOrientationPatient])
    assert any("1 file that is not DICOM skipped" in w and "notes.txt" in w for w in v.warnings)


def test_folder_with_one_file_is_a_slice(tmp_path, ct):
    write_series(tmp_path / "one", ct, n=1)
    v = load_volume(tmp_path / "one")
    assert v.format == "dicom-slice" and v.shape == (1, 128, 128)


def assert_error(path, *words):
    with pytest.raises(VolumeLoadError) as err:
        load_volume(path)
    message = str(err.value)
    for word in words:
        assert word in message, message
    return message


def test_two_series(tmp_path, ct):
    write_series(tmp_path / "s", ct, n=3)
    other = pydicom.dcmread(tmp_path / "s" / "im00.dcm")
    other.SeriesInstanceUID = "1.2.3.4.5"
    other.ImagePositionPatient = [0, 0, 100]
    other.save_as(tmp_path / "s" / "other.dcm")
    message = assert_error(tmp_path / "s", str(tmp_path / "s"), "2 series", "1.2.3.4.5",
                           ct.SeriesInstanceUID, "one series")
    assert "3 files" in message and "1 file" in message


def test_missing_slice(tmp_path, ct):
    slices = write_series(tmp_path / "s", ct, n=5, positions=[0, 2.5, 5, 10, 12.5])
    assert_error(tmp_path / "s", str(tmp_path / "s"), "non-uniform", "missing slice",
                 slices[2]["name"], slices[3]["name"])


def test_duplicate_position(tmp_path, ct):
    slices = write_series(tmp_path / "s", ct, n=4, positions=[0, 2.5, 2.5, 5])
    assert_error(tmp_path / "s", str(tmp_path / "s"), "same position", slices[1]["name"],
                 slices[2]["name"])


def test_mismatched_orientation(tmp_path, ct):
    write_series(tmp_path / "s", ct, n=4)
    odd = pydicom.dcmread(tmp_path / "s" / "im01.dcm")
    iop = np.concatenate([rotation([0, 0, 1], 5) @ [1, 0, 0], rotation([0, 0, 1], 5) @ [0, 1, 0]])
    odd.ImageOrientationPatient = [f"{x:.6f}" for x in iop]
    odd.save_as(tmp_path / "s" / "im01.dcm")
    assert_error(tmp_path / "s", str(tmp_path / "s"), "ImageOrientationPatient", "im01.dcm")


def test_mismatched_rows_columns(tmp_path, ct):
    write_series(tmp_path / "s", ct, n=4)
    odd = pydicom.dcmread(tmp_path / "s" / "im02.dcm")
    odd.PixelData = stored_int16(odd)[:64, :64].copy().tobytes()
    odd.Rows, odd.Columns = 64, 64
    odd.save_as(tmp_path / "s" / "im02.dcm")
    assert_error(tmp_path / "s", str(tmp_path / "s"), "Rows x Columns", "64 x 64", "im02.dcm")


def test_mismatched_pixel_spacing(tmp_path, ct):
    write_series(tmp_path / "s", ct, n=3)
    odd = pydicom.dcmread(tmp_path / "s" / "im00.dcm")
    odd.PixelSpacing = [0.5, 0.5]
    odd.save_as(tmp_path / "s" / "im00.dcm")
    assert_error(tmp_path / "s", "PixelSpacing", "im00.dcm")


def test_slice_without_position(tmp_path, ct):
    write_series(tmp_path / "s", ct, n=3)
    odd = pydicom.dcmread(tmp_path / "s" / "im02.dcm")
    del odd.ImagePositionPatient
    odd.save_as(tmp_path / "s" / "im02.dcm")
    assert_error(tmp_path / "s", "ImagePositionPatient", "im02.dcm")


def test_garbage_dcm_file(tmp_path, ct):
    write_series(tmp_path / "s", ct, n=3)
    (tmp_path / "s" / "x.dcm").write_bytes(b"this is not a DICOM file at all" * 10)
    assert_error(tmp_path / "s", str(tmp_path / "s" / "x.dcm"), "not a DICOM file")
    assert_error(tmp_path / "s" / "x.dcm", str(tmp_path / "s" / "x.dcm"), "not a DICOM file")


def test_empty_folder(tmp_path):
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    assert_error(tmp_path / "empty", str(tmp_path / "empty"), "no DICOM", "subfolder", "sub")


def test_undecodable_pixel_data(tmp_path, ct):
    from pydicom.encaps import encapsulate
    from pydicom.uid import JPEGLSLossless

    ds = copy.deepcopy(ct)
    ds.file_meta.TransferSyntaxUID = JPEGLSLossless
    ds.PixelData = encapsulate([b"\xff\xd8 not really JPEG-LS" * 4])
    ds["PixelData"].VR = "OB"
    ds.save_as(tmp_path / "c.dcm", enforce_file_format=True)
    message = assert_error(tmp_path / "c.dcm", str(tmp_path / "c.dcm"), "cannot be decoded",
                           "1.2.840.10008.1.2.4.80", "JPEG-LS")
    assert any(name in message for name in ("pylibjpeg", "gdcm", "pyjpegls"))


# ------------------------------------------------------------------ synthetic multi-frame
def test_enhanced_multiframe_geometry_and_rescale(tmp_path):
    ds = pydicom.dcmread(dicom("emri_small.dcm"))
    n = int(ds.NumberOfFrames)
    stored = np.frombuffer(ds.PixelData, dtype="<u2").reshape(n, 64, 64)
    R = rotation([1, 2, 0.5], 25)
    rowcos, colcos = R @ [1, 0, 0], R @ [0, 1, 0]
    normal = np.cross(rowcos, colcos)
    origin = np.array([-40.0, 12.0, 30.0])
    place = np.random.default_rng(3).permutation(n)  # frame k lies at place[k] along the normal
    shared_item = Dataset()
    measures = Dataset()
    measures.PixelSpacing = ["0.5", "0.7"]
    measures.SliceThickness = "2.0"
    orient = Dataset()
    orient.ImageOrientationPatient = [f"{v:.8f}" for v in np.concatenate([rowcos, colcos])]
    shared_item.PixelMeasuresSequence = Sequence([measures])
    shared_item.PlaneOrientationSequence = Sequence([orient])
    per = []
    for k in range(n):
        item, pos, pvt = Dataset(), Dataset(), Dataset()
        pos.ImagePositionPatient = [f"{v:.6f}" for v in origin + 1.5 * place[k] * normal]
        pvt.RescaleSlope, pvt.RescaleIntercept, pvt.RescaleType = "2", f"{k - 4}", "US"
        item.PlanePositionSequence = Sequence([pos])
        item.PixelValueTransformationSequence = Sequence([pvt])
        per.append(item)
    ds.SharedFunctionalGroupsSequence = Sequence([shared_item])
    ds.PerFrameFunctionalGroupsSequence = Sequence(per)
    ds.save_as(tmp_path / "mf.dcm")
    v = load_volume(tmp_path / "mf.dcm")
    assert v.format == "dicom-multiframe" and v.oriented and v.shape == (n, 64, 64)
    np.testing.assert_allclose(v.spacing_mm, [1.5, 0.5, 0.7], rtol=1e-6)
    for s in range(n):
        k = int(np.flatnonzero(place == s)[0])  # the frame at position s
        np.testing.assert_allclose(v.data[s], stored[k] * 2.0 + (k - 4), atol=1e-4)
        for r, c in [(0, 0), (63, 10), (7, 63)]:
            lps = origin + 1.5 * s * normal + c * 0.7 * rowcos + r * 0.5 * colcos
            np.testing.assert_allclose(world(v, s, r, c), lps_to_ras(lps), atol=1e-4)
    assert not any("spacing" in w for w in v.warnings)


def test_sheared_series_follows_positions(tmp_path, ct):
    # gantry tilt: each slice 2.5 mm along the normal and 0.6 mm along the column direction
    n = 4
    tilt = np.array([0.0, 0.6, 2.5])  # LPS offset per slice (IOP is axial: normal = +z)
    slices = write_series(tmp_path / "t", ct, n=n, step=0.0, positions=[0.0] * n)
    for k, sl in enumerate(slices):
        ds = pydicom.dcmread(tmp_path / "t" / sl["name"])
        ds.ImagePositionPatient = [f"{v:.6f}" for v in sl["ipp"] + k * tilt]
        ds.save_as(tmp_path / "t" / sl["name"])
        sl["ipp"] = sl["ipp"] + k * tilt
    v = load_volume(tmp_path / "t")
    check_series(v, slices, ct, [float(x) for x in ct.ImageOrientationPatient])
    assert any("sheared" in w and "gantry tilt" in w for w in v.warnings)


def test_slice_without_orientation_is_unoriented(tmp_path):
    ds = pydicom.dcmread(dicom("MR_small.dcm"))
    del ds.ImageOrientationPatient
    del ds.SliceThickness
    ds.save_as(tmp_path / "flat.dcm")
    v = load_volume(tmp_path / "flat.dcm")
    assert not v.oriented and v.shape == (1, 64, 64)
    np.testing.assert_allclose(v.index_to_world, [[0, 0, 0.3125, 0], [0, -0.3125, 0, 0],
                                                  [-1, 0, 0, 0], [0, 0, 0, 1]])
    text = " | ".join(v.warnings)
    assert "flat.dcm: no slice spacing" in text and "1 mm slice thickness" in text
    assert "no orientation" in text


def test_series_without_orientation(tmp_path, ct):
    write_series(tmp_path / "s", ct, n=3)
    for name in ["im00.dcm", "im01.dcm", "im02.dcm"]:
        ds = pydicom.dcmread(tmp_path / "s" / name)
        del ds.ImageOrientationPatient
        ds.save_as(tmp_path / "s" / name)
    assert_error(tmp_path / "s", str(tmp_path / "s"), "ImageOrientationPatient", "3 of 3")
