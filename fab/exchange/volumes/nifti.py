"""NIfTI-1/NIfTI-2 volumes (.nii, .nii.gz) through nibabel.

The affine is nibabel's ``img.affine`` (the sform when sform_code > 0, else the qform when
qform_code > 0, else nibabel's voxel-size-only default), already RAS+; it maps the array index
(i, j, k) as stored. Values are ``get_fdata(dtype=float32)``, i.e. with scl_slope/scl_inter
applied. Lengths in metres or microns (xyzt_units) are converted to millimetres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fab.exchange.volumes.model import Reading, fail

__all__ = ["read_nifti"]

_TO_MM = {"mm": 1.0, "meter": 1000.0, "micron": 1e-3}


def _load(path: Path):
    import nibabel as nib

    try:
        img = nib.load(str(path))
    except Exception as exc:  # nibabel raises ImageFileError, EOFError, zlib errors, ...
        raise fail(path, f"cannot be read as NIfTI ({type(exc).__name__}: {exc})") from exc
    if not isinstance(img, (nib.Nifti1Image, nib.Nifti2Image)):
        raise fail(path, f"is not a NIfTI image (nibabel reads it as {type(img).__name__})")
    return img


def _shape3(path: Path, shape: tuple[int, ...]) -> tuple[int, int, int]:
    """The 3-D shape of a NIfTI image: extra singleton dimensions dropped, 2-D padded."""
    if len(shape) > 3 and any(n != 1 for n in shape[3:]):
        if len(shape) == 4:
            raise fail(path, f"holds {shape[3]} volumes (shape {tuple(shape)}); a single 3-D "
                             "volume is needed: extract one first (e.g. fslroi, or nibabel's "
                             "image.slicer[..., k])")
        raise fail(path, f"has {len(shape)} dimensions (shape {tuple(shape)}); only 3-D "
                         "volumes are read")
    return tuple((list(shape[:3]) + [1, 1, 1])[:3])


def read_nifti(path: Path) -> Reading:
    """Read a .nii/.nii.gz file (raises VolumeLoadError)."""
    img = _load(path)
    header = img.header
    name = path.name
    dtype = img.get_data_dtype()
    if dtype.names is not None or dtype.kind == "c":
        raise fail(path, f"volume must be single-channel real values; got data type {dtype} "
                         f"({'RGB/vector' if dtype.names else 'complex'})")
    shape = _shape3(path, img.shape)
    try:
        data = np.asarray(img.get_fdata(dtype=np.float32, caching="unchanged")).reshape(shape)
    except Exception as exc:  # truncated or corrupt data block
        raise fail(path, f"cannot read the image data ({type(exc).__name__}: {exc}); the file "
                         "is truncated or corrupt") from exc
    data = np.ascontiguousarray(data)
    sform_code = int(header["sform_code"])
    qform_code = int(header["qform_code"])
    source = "sform" if sform_code > 0 else "qform" if qform_code > 0 else "none"
    affine = np.array(img.affine, dtype=np.float64)
    warnings = []
    if source == "none":
        warnings.append(f"{name}: no orientation in the header (sform_code and qform_code are 0): "
                        "using nibabel's default affine from the voxel sizes (first axis towards "
                        "the subject's left, origin at the centre)")
    unit = header.get_xyzt_units()[0]
    if unit in _TO_MM:
        affine[:3, :] *= _TO_MM[unit]
    else:
        warnings.append(f"{name}: spatial unit not set in the header (xyzt_units '{unit}'): "
                        "taking lengths as millimetres")
    # nibabel moves scl_slope/scl_inter from the header into the data proxy on load
    slope, inter = getattr(img.dataobj, "slope", 1.0), getattr(img.dataobj, "inter", 0.0)
    info = {"affine_source": source, "sform_code": header.get_value_label("sform_code"),
            "qform_code": header.get_value_label("qform_code"), "dtype_in_file": str(dtype),
            "shape_in_file": list(img.shape), "scl_slope": float(slope), "scl_inter": float(inter),
            "spatial_unit": unit, "nifti_version": 2 if type(img).__name__ == "Nifti2Image" else 1,
            "description": header["descrip"].item().decode("latin-1", "replace").strip("\x00 ")}
    return Reading(data=data, index_to_world=affine, format="nifti", oriented=source != "none",
                   units="value", warnings=warnings, info=info)
