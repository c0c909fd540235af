"""A mutation fuzzer over the real inputs: every damaged file ends in a clean exit.

Inputs are real: the shared meshes and their textures (``../shared/data/meshes``), the volumes
(``../shared/data/volumes``, ``examples/emri``) and TIFF / NumPy / NIfTI files made from them,
and stack folders made by ``multilayer compute`` (a surface stack of Spot, a volume stack of the
MR example). Each case copies one input, damages one of its files with a fixed seed (bytes cut,
flipped, overwritten, deleted, repeated; numbers in text replaced by ``nan``, ``inf``, ``x``...;
JSON fields replaced by values of the wrong type or out of range, or removed), runs the commands
that read it in-process and checks what the user would see:

* the exit code is 0 or 2 (``print`` without ``--yes`` and without a terminal: 3, "an operator
  decision is needed", for a stack it accepts);
* no traceback, on stdout or stderr, whether raised or logged by a library;
* a refusal (exit 2) is one line on stderr naming a file of the case;
* nothing is left half-written: a refused ``compute`` writes no output folder and leaves no
  temporary one, an accepted one writes a stack that reads back; a refused stack creates no
  job folder and no preview.

The default run (190 cases, about 15 s) takes well under a minute. A larger one:
``MULTILAYER_FUZZ_SCALE=20 pytest tests/fab/test_fuzz_inputs.py`` (20 times as many cases,
with the MNI template among the volumes); ``MULTILAYER_FUZZ_REPORT=PATH`` appends every case's
outcome to a JSON-lines file.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import shutil
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from testdata import EXAMPLE_SPOT, MESHES, ROOT, SHARED_DATA

from commands import main
from fab.exchange.stack_folder import StackFormatError, read_stack

SEED = 20111212
SCALE = max(1, int(os.environ.get("MULTILAYER_FUZZ_SCALE", "1")))
COUNTS = {"mesh": 60 * SCALE, "volume": 50 * SCALE, "stack": 80 * SCALE}
#: A JSON-lines file to append every case's outcome to (``MULTILAYER_FUZZ_REPORT=PATH``).
REPORT = os.environ.get("MULTILAYER_FUZZ_REPORT")
VOLUMES = SHARED_DATA / "volumes"
EMRI = ROOT / "examples" / "emri" / "emri_small.dcm"
MNI = VOLUMES / "mni152" / "mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz"
COMPUTE_MESH = ["--layers", "2", "--resolution", "16", "--quiet", "--compress-layers", "3",
                "--shadow-level", "0.6"]
COMPUTE_VOLUME = ["--layers", "3", "--resolution", "24", "--quiet"]


# ----------------------------------------------------------------------------- mutations
def _span(rng, n: int) -> tuple[int, int]:
    a = int(rng.integers(0, max(n, 1)))
    return a, min(n, a + int(rng.integers(1, max(2, n // 8))))


def mutate_bytes(data: bytes, rng, keep_head: int = 0) -> tuple[bytes, str]:
    """One random damage to a file's bytes (after its first ``keep_head`` bytes, when given:
    the header then still says what the file is, and the damage meets the decoder)."""
    head, body = data[:keep_head], bytearray(data[keep_head:])
    n = len(body)
    kind = ["truncate", "flip", "zeros", "random", "delete", "repeat", "insert"][
        int(rng.integers(0, 7))]
    a, b = _span(rng, n)
    if kind == "truncate":
        body = body[:a]
    elif kind == "flip":
        for i in rng.integers(0, max(n, 1), int(rng.integers(1, 9))):
            if n:
                body[i] ^= int(rng.integers(1, 256))
    elif kind == "zeros":
        body[a:b] = bytes(b - a)
    elif kind == "random":
        body[a:b] = rng.integers(0, 256, b - a, dtype=np.uint8).tobytes()
    elif kind == "delete":
        del body[a:b]
    elif kind == "repeat":
        body[a:a] = body[a:b]
    else:
        body[a:a] = rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8).tobytes()
    return head + bytes(body), f"{kind} at {keep_head + a}"


_NUMBER = re.compile(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?")
_ODD_NUMBERS = [b"nan", b"inf", b"-inf", b"1e400", b"-1e400", b"x", b"", b"-1", b"0",
                b"99999999999", b"1e-320", b"3.0.0"]


def mutate_text(data: bytes, rng) -> tuple[bytes, str]:
    """One random damage to a text file: a number made odd, a line deleted or repeated."""
    lines = data.split(b"\n")
    k = int(rng.integers(0, len(lines)))
    kind = ["number", "number", "delete", "repeat"][int(rng.integers(0, 4))]
    if kind == "number":
        numbers = list(_NUMBER.finditer(lines[k]))
        if not numbers:
            return mutate_bytes(data, rng)
        m = numbers[int(rng.integers(0, len(numbers)))]
        odd = _ODD_NUMBERS[int(rng.integers(0, len(_ODD_NUMBERS)))]
        lines[k] = lines[k][:m.start()] + odd + lines[k][m.end():]
        return b"\n".join(lines), f"line {k + 1}: a number made {odd.decode() or 'empty'}"
    if kind == "delete":
        del lines[k]
    else:
        lines.insert(k, lines[k])
    return b"\n".join(lines), f"line {k + 1} {kind}d"


_ODD_VALUES = [None, "abc", "", [], {}, -1, 0, 1.5, -1e308, 1e308, math.inf, -math.inf, math.nan,
               True, 2 ** 63, [1, 2], {"id": 3}, [[[[]]]], "../../etc/passwd"]


def _paths(value, prefix=()):
    yield prefix
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, prefix + (key,))
    elif isinstance(value, list):
        for i, item in enumerate(value[:6]):
            yield from _paths(item, prefix + (i,))


def mutate_json(data: bytes, rng) -> tuple[bytes, str]:
    """One field of a JSON document replaced by an odd value, or removed."""
    doc = json.loads(data)
    paths = [p for p in _paths(doc) if p]
    path = paths[int(rng.integers(0, len(paths)))]
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    if rng.random() < 0.15:
        del parent[path[-1]]
        what = "removed"
    else:
        value = _ODD_VALUES[int(rng.integers(0, len(_ODD_VALUES)))]
        parent[path[-1]] = value
        what = f"= {value!r}"
    return json.dumps(doc).encode(), ".".join(map(str, path)) + " " + what


# ----------------------------------------------------------------------------- inputs
@dataclass
class Source:
    """A real input: its files (name -> path), the one to give the command, and how each file
    may be damaged (name -> mutation)."""

    name: str
    files: dict[str, Path]
    main: str
    damage: dict[str, object] = field(default_factory=dict)


def _png_damage(data, rng):
    return mutate_bytes(data, rng, keep_head=33 if rng.random() < 0.7 else 0)


def _jpeg_damage(data, rng):
    return mutate_bytes(data, rng, keep_head=20 if rng.random() < 0.7 else 0)


def _header_damage(size: int):
    """Damage within the first ``size`` bytes (a header) most of the time."""
    def damage(data, rng):
        if rng.random() < 0.6:
            cut, rest = mutate_bytes(data[:size], rng)
            return cut + data[size:], "header: " + rest
        return mutate_bytes(data, rng)
    return damage


@pytest.fixture(scope="module")
def derived(tmp_path_factory) -> Path:
    """Files made once from the real inputs: an ASCII STL of Fuze, a TIFF stack, an .npy and an
    .npz of the MR example, a small NIfTI cut from the MNI template."""
    import nibabel as nib
    import tifffile
    import trimesh

    from fab.exchange.volumes import load_volume

    folder = tmp_path_factory.mktemp("derived")
    if MESHES.is_dir():
        fuze = trimesh.load(MESHES / "fuze" / "fuze.obj", force="mesh", process=False)
        (folder / "fuze.stl").write_bytes(trimesh.exchange.stl.export_stl_ascii(fuze).encode())
    emri = load_volume(EMRI)
    tifffile.imwrite(folder / "emri.tif", emri.data.astype(np.uint16), imagej=True,
                     metadata={"axes": "ZYX", "spacing": 1.2, "unit": "mm"})
    np.save(folder / "emri.npy", emri.data)
    np.savez(folder / "emri.npz", data=emri.data, spacing_mm=np.array([1.2, 1.0, 1.0]))
    if MNI.exists():
        image = nib.load(MNI)
        small = np.asarray(image.dataobj)[::6, ::6, ::6]
        nib.save(nib.Nifti1Image(small, image.affine @ np.diag([6, 6, 6, 1])), folder / "mni.nii")
    return folder


def mesh_sources(derived: Path) -> list[Source]:
    spot, fuze, khronos = EXAMPLE_SPOT.parent, MESHES / "fuze", MESHES / "khronos"
    out = [Source("spot-obj", {"spot_triangulated.obj": spot / "spot_triangulated.obj",
                               "spot.mtl": spot / "spot.mtl",
                               "spot_texture.png": spot / "spot_texture.png"},
                  "spot_triangulated.obj",
                  {"spot_triangulated.obj": mutate_text, "spot.mtl": mutate_text,
                   "spot_texture.png": _png_damage})]
    if MESHES.is_dir():
        jpg = fuze / "fuze uv.jpg"
        out += [Source("fuze-stl", {"fuze.stl": derived / "fuze.stl"}, "fuze.stl",
                       {"fuze.stl": mutate_text}),
                Source("fuze-ply", {"fuze.ply": fuze / "fuze.ply", jpg.name: jpg}, "fuze.ply",
                       {"fuze.ply": _header_damage(400), jpg.name: _jpeg_damage}),
                Source("fuze-obj", {"fuze.obj": fuze / "fuze.obj",
                                    "fuze.obj.mtl": fuze / "fuze.obj.mtl", jpg.name: jpg},
                       "fuze.obj", {"fuze.obj": mutate_text, jpg.name: _jpeg_damage}),
                Source("box-glb", {"box.glb": khronos / "BoxTextured.glb"}, "box.glb",
                       {"box.glb": mutate_bytes}),
                Source("truck-glb", {"truck.glb": khronos / "CesiumMilkTruck.glb"}, "truck.glb",
                       {"truck.glb": _header_damage(4000)})]
    return out


def volume_sources(derived: Path) -> list[Source]:
    dicom = VOLUMES / "dicom"
    out = [Source("emri-dcm", {"emri_small.dcm": EMRI}, "emri_small.dcm",
                  {"emri_small.dcm": _header_damage(3000)}),
           Source("emri-tif", {"emri.tif": derived / "emri.tif"}, "emri.tif",
                  {"emri.tif": _header_damage(400)}),
           Source("emri-npy", {"emri.npy": derived / "emri.npy"}, "emri.npy",
                  {"emri.npy": _header_damage(128)}),
           Source("emri-npz", {"emri.npz": derived / "emri.npz"}, "emri.npz",
                  {"emri.npz": mutate_bytes})]
    if dicom.is_dir():
        out += [Source("ct-dcm", {"CT_small.dcm": dicom / "CT_small.dcm"}, "CT_small.dcm",
                       {"CT_small.dcm": _header_damage(2000)}),
                Source("mr-dcm", {"MR_small.dcm": dicom / "MR_small.dcm"}, "MR_small.dcm",
                       {"MR_small.dcm": _header_damage(2000)})]
    if (derived / "mni.nii").exists():
        out.append(Source("mni-nii", {"mni.nii": derived / "mni.nii"}, "mni.nii",
                          {"mni.nii": _header_damage(352)}))
    if SCALE > 1 and MNI.exists():
        out.append(Source("mni-nii-gz", {"mni.nii.gz": MNI}, "mni.nii.gz",
                          {"mni.nii.gz": mutate_bytes}))
    return out


@pytest.fixture(scope="module")
def stacks(tmp_path_factory) -> dict[str, Path]:
    """Stack folders made by compute from real inputs: Spot (surface) and the MR example."""
    folder = tmp_path_factory.mktemp("stacks")
    made = {"surface": folder / "spot", "volume": folder / "emri"}
    assert main(["compute", str(EXAMPLE_SPOT), "--out", str(made["surface"]), "--layers", "9",
                 "--resolution", "32", *COMPUTE_MESH[4:]]) == 0
    assert sum(read_stack(made["surface"]).extra["coverage_px"]) > 100      # some ink to see
    assert main(["compute", str(EMRI), "--out", str(made["volume"]), *COMPUTE_VOLUME]) == 0
    return made


# ----------------------------------------------------------------------------- running
def _rng(kind: str, index: int):
    return np.random.default_rng([SEED, sum(map(ord, kind)), index])


def _copy_damaged(source: Source, case_dir: Path, rng) -> str:
    """Copy the source into ``case_dir`` with one file damaged; returns what was done."""
    case_dir.mkdir(parents=True)
    for name, path in source.files.items():
        shutil.copyfile(path, case_dir / name)
    names = sorted(source.damage)
    name = names[int(rng.integers(0, len(names)))]
    damaged, what = source.damage[name]((case_dir / name).read_bytes(), rng)
    (case_dir / name).write_bytes(damaged)
    return f"{source.name}: {name}: {what}"


def run_command(argv: list[str], capfd, monkeypatch) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of ``multilayer ARGV`` run in-process, with no terminal."""
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as caught:   # pytest would hide them
        warnings.simplefilter("always")
        try:
            code = main(argv)
        except SystemExit as exc:             # argparse
            code = exc.code
        except BaseException as exc:          # a traceback in a real run
            out, err = capfd.readouterr()
            pytest.fail(f"multilayer {' '.join(argv)} raised {type(exc).__name__}: {exc}\n{err}")
    out, err = capfd.readouterr()
    shown = [f"{w.category.__name__}: {w.message} ({w.filename}:{w.lineno})" for w in caught
             if not issubclass(w.category, (DeprecationWarning, PendingDeprecationWarning,
                                            ResourceWarning))]   # hidden unless asked for
    assert not shown, f"multilayer {' '.join(argv)}: Python warnings reached the terminal: {shown}"
    return code, out, err


def check_outcome(what: str, code: int, out: str, err: str, case_dir: Path,
                  allowed=(0, 2)) -> None:
    """The rules every case obeys (see the module docstring)."""
    if REPORT:
        with open(REPORT, "a", encoding="utf-8") as fh:
            fh.write(json.dumps({"case": what, "exit": code, "stderr": err[-300:]}) + "\n")
    assert code in allowed, f"{what}: exit {code}\n{err}"
    for text in (out, err):
        assert "Traceback" not in text, f"{what}: a traceback reached the user\n{text}"
    if code == 2:
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1, f"{what}: a refusal must be one line\n{err}"
        assert str(case_dir) in lines[0], f"{what}: the line names no file of the case\n{err}"


def _leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.endswith((".partial", ".tmp"))
            or ".old-" in p.name]


def _compute_case(kind: str, index: int, sources, tmp_path, capfd, monkeypatch, extra):
    source = sources[index % len(sources)]
    case_dir = tmp_path / "case"
    what = _copy_damaged(source, case_dir, _rng(kind, index))
    out = tmp_path / "out"
    code, stdout, err = run_command(["compute", str(case_dir / source.main), "--out", str(out),
                                     *extra], capfd, monkeypatch)
    check_outcome(what, code, stdout, err, case_dir)
    assert not _leftovers(tmp_path), f"{what}: temporary files left: {_leftovers(tmp_path)}"
    if code == 0:
        read_stack(out)                           # complete and readable
    else:
        assert not out.exists(), f"{what}: refused, yet {out} was written"


@pytest.mark.parametrize("index", range(COUNTS["mesh"]), ids=lambda i: f"mesh{i:03d}")
def test_damaged_meshes_and_textures(index, derived, tmp_path, capfd, monkeypatch):
    _compute_case("mesh", index, mesh_sources(derived), tmp_path, capfd, monkeypatch,
                  COMPUTE_MESH)


@pytest.mark.parametrize("index", range(COUNTS["volume"]), ids=lambda i: f"volume{i:03d}")
def test_damaged_volumes(index, derived, tmp_path, capfd, monkeypatch):
    _compute_case("volume", index, volume_sources(derived), tmp_path, capfd, monkeypatch,
                  COMPUTE_VOLUME)


def _damage_stack(folder: Path, rng) -> str:
    """One damage to a stack folder: a manifest field (mostly), its bytes, or a layer PNG."""
    roll = rng.random()
    layers = sorted(folder.glob("layer_*.png"))
    if roll < 0.65:
        target = folder / "stack.json"
        data, what = mutate_json(target.read_bytes(), rng)
    elif roll < 0.75:
        target = folder / "stack.json"
        data, what = mutate_bytes(target.read_bytes(), rng)
    elif roll < 0.95:
        target = layers[int(rng.integers(0, len(layers)))]
        data, what = _png_damage(target.read_bytes(), rng)
    else:
        target = layers[int(rng.integers(0, len(layers)))]
        target.unlink()
        return f"{target.name} deleted"
    target.write_bytes(data)
    return f"{target.name}: {what}"


@pytest.mark.parametrize("index", range(COUNTS["stack"]), ids=lambda i: f"stack{i:03d}")
def test_damaged_stack_folders(index, stacks, tmp_path, capfd, monkeypatch):
    """preview, print (dry run and not), print-layer on a damaged copy of a real stack."""
    kind = ("surface", "volume")[index % 2]
    folder = tmp_path / "case"
    shutil.copytree(stacks[kind], folder)
    what = f"{kind} stack: " + _damage_stack(folder, _rng("stack", index))
    try:
        read_stack(folder)
        accepted = True
    except StackFormatError as exc:
        accepted = False
        message = str(exc)
        assert "\n" not in message and str(folder) in message, f"{what}: {message}"
    printer = "alps-md5500" if kind == "surface" else "dcs-directjet-1309"
    jobs = tmp_path / "jobs"
    runs = [(["preview", str(folder), "--views", "0,0;30,90", "--preview-px", "16", "--quiet"],
             (0, 2)),
            (["print", str(folder), "--printer", printer, "--dry-run", "--jobs-dir", str(jobs)],
             (2, 3) if accepted else (2,))]
    if kind == "surface":                     # on the thermal printer's own device
        runs.append((["print", str(folder), "--printer", printer, "--jobs-dir", str(jobs)],
                     (2, 3) if accepted else (2,)))
    if not accepted:                          # an accepted layer would be printed: slow
        runs.append((["print-layer", str(folder), "--layer", "1", "--device",
                      "sim://alps-md5500", "--quiet"], (2,)))
    for argv, allowed in runs:
        code, out, err = run_command(argv, capfd, monkeypatch)
        check_outcome(f"{what}: {argv[0]}", code, out, err, folder, allowed)
        if not accepted:
            assert code == 2
    assert not jobs.exists() or not any(jobs.iterdir()), f"{what}: a job folder was created"
    if not accepted:
        assert not (folder / "preview").exists(), f"{what}: a refused stack got a preview"


# ----------------------------------------------------------------------------- the review's cases
def _claiming(png: Path, width: int, height: int) -> None:
    """Patch a real PNG's IHDR (and its CRC) to claim width x height; the data stay as they are."""
    import struct
    import zlib

    data = bytearray(png.read_bytes())
    ihdr = struct.pack(">II", width, height) + bytes(data[24:29])
    data[16:29] = ihdr
    data[29:33] = struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    png.write_bytes(bytes(data))


REVIEW_CASES = {   # what the field review found, and what each did before
    "tile.id a number (TypeError)": lambda d, f: d["tile"].update(id=7),
    "tile a list (AttributeError)": lambda d, f: d.update(tile=[]),
    "pixel_pitch_mm null (TypeError)": lambda d, f: d.update(pixel_pitch_mm=None),
    "layers a string (TypeError)": lambda d, f: d.update(layers="abc"),
    "a layer without index (KeyError)": lambda d, f: d["layers"][1].pop("index"),
    "z_mm inf (raised in fab/evaluate.py)": lambda d, f: d["layers"][2].update(z_mm=math.inf),
    "z_mm -inf (printed)": lambda d, f: d["layers"][0].update(z_mm=-math.inf),
    "a PNG claiming 2^31 px (DecompressionBombError)":
        lambda d, f: _claiming(f / "layer_01.png", (1 << 31) - 1, (1 << 31) - 1),
}


@pytest.mark.parametrize("case", list(REVIEW_CASES))
def test_the_reviews_damaged_stacks_are_refused_by_every_command(case, stacks, tmp_path, capfd,
                                                                 monkeypatch):
    folder = tmp_path / "case"
    shutil.copytree(stacks["surface"], folder)
    manifest = json.loads((folder / "stack.json").read_text())
    REVIEW_CASES[case](manifest, folder)
    (folder / "stack.json").write_text(json.dumps(manifest))
    jobs = tmp_path / "jobs"
    for argv in (["preview", str(folder), "--views", "0,0", "--quiet"],
                 ["print", str(folder), "--printer", "alps-md5500", "--yes", "--jobs-dir",
                  str(jobs)],
                 ["print", str(folder), "--printer", "alps-md5500", "--dry-run", "--yes",
                  "--jobs-dir", str(jobs)],
                 ["print-layer", str(folder), "--layer", "1", "--device", "sim://alps-md5500"]):
        code, out, err = run_command(argv, capfd, monkeypatch)
        check_outcome(f"{case}: {argv[0]}", code, out, err, folder, allowed=(2,))
    assert not jobs.exists() and not (folder / "preview").exists()


def test_a_stack_whose_tile_is_unknown_here_is_refused_naming_its_manifest(stacks, tmp_path, capfd,
                                                                         monkeypatch):
    """A stack made with a tile this machine does not have: print and print-layer refuse it in one
    line that names the stack's stack.json (not only the id), and write nothing."""
    folder = tmp_path / "case"
    shutil.copytree(stacks["surface"], folder)
    manifest = json.loads((folder / "stack.json").read_text())
    manifest["tile"]["id"] = "tile-from-another-machine"
    (folder / "stack.json").write_text(json.dumps(manifest))
    jobs = tmp_path / "jobs"
    for argv in (["print", str(folder), "--printer", "alps-md5500", "--dry-run", "--yes", "--jobs-dir", str(jobs)],
                 ["print-layer", str(folder), "--layer", "1", "--device", "sim://alps-md5500"]):
        code, out, err = run_command(argv, capfd, monkeypatch)
        check_outcome(f"unknown tile: {argv[0]}", code, out, err, folder, allowed=(2,))
        assert str(folder / "stack.json") in err and "tile-from-another-machine" in err
    assert not jobs.exists()
