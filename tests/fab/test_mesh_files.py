"""Tests for fab.exchange.mesh_files.load_mesh.

References are independent of the loader: trimesh's own colour lookup (Spot), a hand-written GLB
decoder (BoxTextured UVs, tree factors), PIL's palette table plus colour-science's sRGB decoding
(truck texture), and tiny files written here with known content.
"""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from fab.colour import linear_to_srgb
from fab.exchange.mesh_files import MeshLoadError, load_mesh
from fab.mesh import sample_albedo

MESHES = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "meshes"
SPOT = MESHES / "spot" / "spot_triangulated.obj"
BOX = MESHES / "khronos" / "BoxTextured.glb"
TRUCK = MESHES / "khronos" / "CesiumMilkTruck.glb"
needs_data = pytest.mark.skipif(not MESHES.is_dir(), reason="shared mesh data not available")

TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"


# ------------------------------------------------------------------ helpers (independent)
def read_glb(path: Path) -> tuple[dict, bytes]:
    """JSON document and BIN chunk of a GLB file, decoded by hand."""
    data = path.read_bytes()
    assert data[:4] == b"glTF"
    chunks, offset = {}, 12
    while offset < len(data):
        length, kind = struct.unpack("<I4s", data[offset:offset + 8])
        chunks[kind] = data[offset + 8:offset + 8 + length]
        offset += 8 + length
    return json.loads(chunks[b"JSON"]), chunks.get(b"BIN\x00", b"")


def glb_accessor(doc: dict, binary: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}[
        acc["componentType"]]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc["type"]]
    item = width * np.dtype(dtype).itemsize
    assert view.get("byteStride", item) == item  # tightly packed (true for these files)
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return np.frombuffer(binary, dtype, acc["count"] * width, start).reshape(acc["count"], width)


def srgb_decode(c):
    import colour

    return colour.cctf_decoding(np.asarray(c, dtype=np.float64), function="sRGB")


def centre_srgb8(mesh) -> np.ndarray:
    """sRGB 0..255 albedo at every face centre, through fab.mesh.sample_albedo."""
    n = len(mesh.faces)
    return linear_to_srgb(sample_albedo(mesh, np.arange(n), np.full((n, 2), 1 / 3))) * 255.0


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def four_colour_png(path: Path, mode: str = "RGB") -> Path:
    """2x2 image: top row red, green; bottom row blue, white (in file order, row 0 on top)."""
    px = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    img = Image.fromarray(px, "RGB")
    if mode == "RGBA":
        img = Image.fromarray(np.dstack([px, np.full((2, 2), 7, np.uint8)]), "RGBA")
    elif mode == "P":
        img = img.quantize(colors=4)
    img.save(path)
    return path


def quad_obj(tmp_path: Path, mtl_body: str) -> Path:
    """Four triangles, each with all three UVs at one texel centre of a 2x2 texture."""
    write(tmp_path / "m.mtl", mtl_body)
    lines = ["mtllib m.mtl", "usemtl a"]
    for k, (u, v) in enumerate([(0.25, 0.75), (0.75, 0.75), (0.25, 0.25), (0.75, 0.25)]):
        lines += [f"v {k} 0 0", f"v {k + 1} 0 0", f"v {k} 1 0", f"vt {u} {v}"]
    lines += [f"f {3 * k + 1}/{k + 1} {3 * k + 2}/{k + 1} {3 * k + 3}/{k + 1}" for k in range(4)]
    return write(tmp_path / "quad.obj", "\n".join(lines) + "\n")


# ------------------------------------------------------------------ real data
@needs_data
@pytest.mark.parametrize("rel, faces, n_materials", [
    ("spot/spot_triangulated.obj", 5856, 1), ("bob/bob_tri.obj", 10688, 1),
    ("fuze/fuze.obj", 1000, 1), ("fuze/fuze.ply", 1000, 1), ("khronos/BoxTextured.glb", 12, 1),
    ("khronos/CesiumMilkTruck.glb", 3624, 4), ("quaternius_trees/BirchTree_1.glb", 1704, 4),
    ("quaternius_trees/BirchTree_Dead_1.glb", 820, 2)])
def test_real_meshes_load(rel, faces, n_materials):
    mesh = load_mesh(MESHES / rel)
    assert mesh.faces.shape == (faces, 3) and mesh.faces.dtype == np.int64
    assert mesh.vertices.dtype == np.float64 and np.all(np.isfinite(mesh.vertices))
    assert len(mesh.materials) == n_materials
    assert mesh.face_material.shape == (faces,) and mesh.face_material.dtype == np.int32
    assert mesh.corner_colour.shape == (faces, 3, 3) and mesh.corner_colour.dtype == np.float32
    assert mesh.source == str(MESHES / rel)
    for m in mesh.materials:
        assert m.factor.shape == (3,) and np.all((m.factor >= 0) & (m.factor <= 1))
        if m.texture is not None:
            assert m.texture.dtype == np.float32 and m.texture.ndim == 3
            assert m.texture.shape[2] == 3 and 0 <= m.texture.min() and m.texture.max() <= 1


@needs_data
def test_spot_face_colours_match_trimesh_uv_to_color():
    mesh = load_mesh(SPOT)
    ref_mesh = trimesh.load(SPOT, force="mesh", process=False)
    uv_centres = ref_mesh.visual.uv[ref_mesh.faces].mean(axis=1)
    reference = trimesh.visual.uv_to_color(uv_centres, ref_mesh.visual.material.image)[:, :3]
    diff = np.abs(centre_srgb8(mesh) - reference).max(axis=1)
    # nearest-texel reference vs our bilinear lookup: identical away from colour edges
    assert np.median(diff) <= 1.0 and np.percentile(diff, 90) <= 3.0
    flipped = load_mesh(SPOT)
    flipped.corner_uv[..., 1] = 1.0 - flipped.corner_uv[..., 1]
    assert np.percentile(np.abs(centre_srgb8(flipped) - reference).max(axis=1), 90) > 50


@needs_data
def test_box_textured_gltf_uv_convention_against_raw_glb():
    doc, binary = read_glb(BOX)
    prim = doc["meshes"][0]["primitives"][0]
    uv = glb_accessor(doc, binary, prim["attributes"]["TEXCOORD_0"]).astype(np.float64)
    index = glb_accessor(doc, binary, prim["indices"]).reshape(-1, 3).astype(np.int64)
    view = doc["bufferViews"][doc["images"][0]["bufferView"]]
    start = view.get("byteOffset", 0)
    image = np.asarray(Image.open(io.BytesIO(binary[start:start + view["byteLength"]]))
                       .convert("RGB"), dtype=np.float64)
    mesh = load_mesh(BOX)
    assert np.array_equal(mesh.faces, index)  # single primitive: face order kept
    # trimesh flips glTF's v (origin top-left) to the OBJ convention (origin bottom-left)
    assert np.allclose(mesh.corner_uv[..., 1], 1.0 - uv[index][..., 1], atol=1e-6)
    rng = np.random.default_rng(0)
    face = rng.integers(0, len(index), 4000)
    bary = rng.random((4000, 2))
    bary[bary.sum(1) > 1] = 1 - bary[bary.sum(1) > 1]
    weights = np.column_stack([1 - bary.sum(1), bary])
    guv = np.einsum("nk,nkd->nd", weights, uv[index[face]])  # glTF: row = v * height
    h, w = image.shape[:2]
    rows = np.floor(guv[:, 1] * h).astype(int) % h  # REPEAT wrap: BoxTextured has u up to 6
    reference = image[rows, np.floor(guv[:, 0] * w).astype(int) % w]
    got = linear_to_srgb(sample_albedo(mesh, face, bary)) * 255.0
    diff = np.abs(got - reference).max(axis=1)
    assert np.median(diff) <= 1.0 and np.percentile(diff, 90) <= 3.0


@needs_data
def test_fuze_obj_and_ply_agree():
    from scipy.spatial import cKDTree

    obj, ply = load_mesh(MESHES / "fuze" / "fuze.obj"), load_mesh(MESHES / "fuze" / "fuze.ply")
    assert len(obj.faces) == len(ply.faces) == 1000
    assert np.allclose(obj.vertices.min(0), ply.vertices.min(0), atol=1e-6)
    assert np.allclose(obj.vertices.max(0), ply.vertices.max(0), atol=1e-6)
    dist, match = cKDTree(ply.triangles.mean(1)).query(obj.triangles.mean(1))
    assert dist.max() < 1e-6
    third = np.full((1000, 2), 1 / 3)
    a = sample_albedo(obj, np.arange(1000), third)
    b = sample_albedo(ply, match, third)
    assert np.abs(a - b).max() < 2 / 255 and a.std() > 0.05  # textured, not flat
    assert any("PLY vertex/face colours ignored" in w for w in ply.warnings)


@needs_data
def test_truck_scene_graph_palette_and_untextured_parts():
    mesh = load_mesh(TRUCK)
    scene = trimesh.load(TRUCK, force="scene", process=False)
    bounds = np.array([mesh.vertices.min(0), mesh.vertices.max(0)])
    assert np.allclose(bounds, scene.bounds, atol=1e-9)
    raw = np.concatenate([g.vertices for g in scene.geometry.values()])
    assert not np.allclose(raw.min(0), scene.bounds[0], atol=1e-3)  # transforms matter here
    assert len(scene.graph.nodes_geometry) == 5  # wheels instanced twice
    expected_faces = sum(len(scene.geometry[scene.graph[n][1]].faces)
                         for n in scene.graph.nodes_geometry)
    assert len(mesh.faces) == expected_faces
    doc, _ = read_glb(TRUCK)
    names = [m.name for m in mesh.materials]
    assert sorted(names) == sorted(m["name"] for m in doc["materials"])
    # palette texture: compare with PIL's palette table decoded by colour-science
    truck = mesh.materials[names.index("truck")]
    img = scene.geometry["Cesium_Milk_Truck"].visual.material.baseColorTexture
    assert img.mode == "P"
    palette = np.array(img.getpalette()[:768], np.float64).reshape(-1, 3)
    idx = np.asarray(img)[::37, ::41]
    expected = srgb_decode(palette[idx] / 255.0)
    assert np.abs(truck.texture[::37, ::41] - expected).max() < 1e-4
    # untextured parts: factor only, zero UVs
    for m in doc["materials"]:
        pbr = m["pbrMetallicRoughness"]
        ours = mesh.materials[names.index(m["name"])]
        if "baseColorTexture" not in pbr:
            assert ours.texture is None
            assert np.allclose(ours.factor, pbr["baseColorFactor"][:3], atol=1e-6)
            sel = mesh.face_material == names.index(m["name"])
            assert np.all(mesh.corner_uv[sel] == 0)
            albedo = sample_albedo(mesh, np.flatnonzero(sel), np.full((sel.sum(), 2), 1 / 3))
            assert np.allclose(albedo, pbr["baseColorFactor"][:3], atol=1e-6)


@needs_data
@pytest.mark.parametrize("name", ["BirchTree_1.glb", "BirchTree_Dead_1.glb"])
def test_tree_factors_are_gltf_base_color_factors(name):
    path = MESHES / "quaternius_trees" / name
    doc, _ = read_glb(path)
    expected = {m["name"]: m["pbrMetallicRoughness"]["baseColorFactor"][:3]
                for m in doc["materials"]}
    mesh = load_mesh(path)
    assert mesh.corner_uv is None and mesh.warnings == []
    for index, material in enumerate(mesh.materials):
        # full precision (trimesh alone keeps 8 bits: errors up to 0.002)
        assert np.allclose(material.factor, expected[material.name], atol=1e-7, rtol=1e-6)
        sel = np.flatnonzero(mesh.face_material == index)
        albedo = sample_albedo(mesh, sel, np.full((len(sel), 2), 1 / 3))
        assert np.allclose(albedo, expected[material.name], atol=1e-6)
    # per-primitive face counts from the JSON's index accessors
    counts = {doc["materials"][p["material"]]["name"]: doc["accessors"][p["indices"]]["count"] // 3
              for m in doc["meshes"] for p in m["primitives"]}
    assert {m.name: int(np.sum(mesh.face_material == i)) for i, m in
            enumerate(mesh.materials)} == counts


# ------------------------------------------------------------------ small synthetic files
@pytest.mark.parametrize("mode", ["RGB", "RGBA", "P"])
def test_obj_texture_orientation_modes_and_kd(tmp_path, mode):
    four_colour_png(tmp_path / "t.png", mode)
    mesh = load_mesh(quad_obj(tmp_path, "newmtl a\nKd 0.5 0.5 0.5\nmap_Kd t.png\n"))
    got = sample_albedo(mesh, np.arange(4), np.full((4, 2), 1 / 3))
    # uv (0.25, 0.75) is the top-left texel (file row 0); Kd is a linear multiplier
    expected = 0.5 * np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], np.float32)
    assert np.allclose(got, expected, atol=2e-3)
    assert mesh.materials[0].factor.tolist() == [0.5, 0.5, 0.5]


def test_obj_greyscale_texture_is_srgb_decoded(tmp_path):
    Image.fromarray(np.full((2, 2), 128, np.uint8), "L").save(tmp_path / "t.png")
    mesh = load_mesh(quad_obj(tmp_path, "newmtl a\nmap_Kd t.png\n"))  # no Kd: factor 1
    assert mesh.materials[0].texture.shape == (2, 2, 3)
    assert np.allclose(mesh.materials[0].texture, srgb_decode(128 / 255), atol=1e-5)
    assert mesh.materials[0].factor.tolist() == [1.0, 1.0, 1.0]


def test_obj_mixed_textured_and_untextured_materials(tmp_path):
    four_colour_png(tmp_path / "t.png")
    write(tmp_path / "m.mtl", "newmtl tex\nmap_Kd t.png\nnewmtl plain\nKd 0.2 0.4 0.6\n")
    obj = write(tmp_path / "mix.obj", "mtllib m.mtl\n" + TRIANGLE + "v 0 0 1\nv 1 0 1\nv 0 1 1\n"
                "vt 0.75 0.25\nusemtl tex\nf 1/1 2/1 3/1\nusemtl plain\nf 4 5 6\n")
    mesh = load_mesh(obj)
    names = [m.name for m in mesh.materials]
    assert sorted(names) == ["plain", "tex"] and mesh.corner_uv.shape == (2, 3, 2)
    plain = mesh.face_material == names.index("plain")
    assert np.all(mesh.corner_uv[plain] == 0)
    albedo = sample_albedo(mesh, np.arange(2), np.full((2, 2), 1 / 3))
    assert np.allclose(albedo[plain][0], [0.2, 0.4, 0.6], atol=1e-6)  # Kd taken as linear
    assert np.allclose(albedo[~plain][0], [1, 1, 1], atol=1e-3)  # bottom-right texel: white


def test_obj_and_ply_vertex_colours_are_srgb(tmp_path):
    obj = write(tmp_path / "vc.obj", "v 0 0 0 1 0.5 0\nv 1 0 0 1 0.5 0\nv 0 1 0 1 0.5 0\nf 1 2 3\n")
    header = ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
              "property float z\n")
    ply_v = write(tmp_path / "v.ply", header + "property uchar red\nproperty uchar green\n"
                  "property uchar blue\nelement face 2\nproperty list uchar int vertex_indices\n"
                  "end_header\n0 0 0 255 128 0\n1 0 0 255 128 0\n0 1 0 255 128 0\n3 0 1 2\n"
                  "3 0 2 1\n")
    ply_f = write(tmp_path / "f.ply", header + "element face 2\nproperty list uchar int "
                  "vertex_indices\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
                  "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2 255 128 0\n3 0 2 1 255 128 0\n")
    # trimesh keeps vertex colours as 8 bits: OBJ's 0.5 arrives as 128/255
    for path, level in [(obj, 128 / 255), (ply_v, 128 / 255), (ply_f, 128 / 255)]:
        mesh = load_mesh(path)
        expected = [1.0, srgb_decode(level), 0.0]
        assert np.allclose(mesh.corner_colour, expected, atol=1e-5), path.name
        assert mesh.warnings == []


def test_gltf_color_0_is_linear(tmp_path):
    box = trimesh.creation.box()
    box.visual.vertex_colors = np.tile([255, 128, 0, 255], (len(box.vertices), 1))
    box.export(tmp_path / "vc.glb")
    mesh = load_mesh(tmp_path / "vc.glb")
    assert np.allclose(mesh.corner_colour, [1.0, 128 / 255, 0.0], atol=1e-6)


def test_mirrored_node_keeps_normals_outward(tmp_path):
    scene = trimesh.Scene()
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0]) @ trimesh.transformations.translation_matrix([3, 0, 0])
    scene.add_geometry(trimesh.creation.box(), transform=mirror)
    scene.export(tmp_path / "mirror.glb")
    mesh = load_mesh(tmp_path / "mirror.glb", default_colour=(0.5, 0.5, 0.5))
    assert np.allclose(mesh.vertices.mean(0), [-3, 0, 0])
    outward = mesh.triangles.mean(1) - mesh.vertices.mean(0)
    assert np.all(np.einsum("ij,ij->i", mesh.face_normals, outward) > 0)


def test_stl_gets_grey_and_a_warning(tmp_path):
    path = tmp_path / "box.stl"
    trimesh.creation.box().export(path)
    mesh = load_mesh(path)
    assert len(mesh.faces) == 12
    assert np.allclose(sample_albedo(mesh, np.arange(12), np.full((12, 2), 1 / 3)), 0.5)
    assert len(mesh.warnings) == 1 and mesh.warnings[0].startswith("STL has no colour")
    red = load_mesh(path, default_colour=(0.8, 0.1, 0.1))
    assert np.allclose(sample_albedo(red, np.arange(12), np.full((12, 2), 1 / 3)), [0.8, 0.1, 0.1])


@pytest.mark.parametrize("kind", ["ply", "obj"])
def test_colourless_files_are_refused_unless_given_a_colour(tmp_path, kind):
    path = tmp_path / f"box.{kind}"
    trimesh.creation.box().export(path)
    with pytest.raises(MeshLoadError, match="no colour") as err:
        load_mesh(path)
    assert str(path) in str(err.value) and "--default-colour" in str(err.value)
    mesh = load_mesh(path, default_colour=(0.5, 0.5, 0.5))
    assert np.allclose(sample_albedo(mesh, np.arange(12), np.full((12, 2), 1 / 3)), 0.5)
    assert len(mesh.warnings) == 1 and "default colour" in mesh.warnings[0]


# ------------------------------------------------------------------ errors
def _bad_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """name -> (path, phrase the message must contain)."""
    rng = np.random.default_rng(1)
    garbage = bytes(rng.integers(0, 256, 600, dtype=np.uint8))
    cases = {}
    for ext in ("obj", "stl", "ply", "glb"):
        (tmp_path / f"garbage.{ext}").write_bytes(garbage)
        cases[f"garbage_{ext}"] = (tmp_path / f"garbage.{ext}", ext.upper())
    (tmp_path / "empty.obj").write_bytes(b"")
    cases["empty"] = (tmp_path / "empty.obj", "empty")
    cases["no_faces"] = (write(tmp_path / "pts.obj", TRIANGLE), "no triangles")
    cases["nan"] = (write(tmp_path / "nan.obj", "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n"),
                    "non-finite")
    cases["index_obj"] = (write(tmp_path / "oor.obj", TRIANGLE + "f 1 2 7\n"), "out of range")
    cases["index_ply"] = (write(tmp_path / "oor.ply", "ply\nformat ascii 1.0\nelement vertex 3\n"
                                "property float x\nproperty float y\nproperty float z\n"
                                "element face 2\nproperty list uchar int vertex_indices\n"
                                "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 5\n"),
                          "out of range")
    cases["degenerate"] = (write(tmp_path / "flat.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"),
                           "degenerate")
    write(tmp_path / "missing_tex.mtl", "newmtl a\nmap_Kd nowhere.png\n")
    cases["missing_texture"] = (write(tmp_path / "missing_tex.obj", "mtllib missing_tex.mtl\n"
                                      + TRIANGLE + "vt 0 0\nusemtl a\nf 1/1 2/1 3/1\n"),
                                "nowhere.png")
    (tmp_path / "broken.png").write_bytes(garbage)
    write(tmp_path / "broken_tex.mtl", "newmtl a\nmap_Kd broken.png\n")
    cases["broken_texture"] = (write(tmp_path / "broken_tex.obj", "mtllib broken_tex.mtl\n"
                                     + TRIANGLE + "vt 0 0\nusemtl a\nf 1/1 2/1 3/1\n"),
                               "broken.png")
    cases["missing_mtl"] = (write(tmp_path / "no_mtl.obj", "mtllib gone.mtl\n" + TRIANGLE +
                                  "f 1 2 3\n"), "gone.mtl")
    write(tmp_path / "ply_tex.ply", "ply\nformat ascii 1.0\ncomment TextureFile absent.jpg\n"
          "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
          "element face 0\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n")
    cases["missing_ply_texture"] = (tmp_path / "ply_tex.ply", "absent.jpg")
    cases["extension"] = (write(tmp_path / "model.fbx", "whatever"), "unsupported extension")
    cases["missing_file"] = (tmp_path / "not_there.obj", "not found")
    return cases


ERROR_CASES = ["garbage_obj", "garbage_stl", "garbage_ply", "garbage_glb", "empty", "no_faces",
               "nan", "index_obj", "index_ply", "degenerate", "missing_texture",
               "broken_texture", "missing_mtl", "missing_ply_texture", "extension",
               "missing_file"]


@pytest.mark.parametrize("case", ERROR_CASES)
def test_bad_inputs_raise_mesh_load_error(tmp_path, case):
    path, phrase = _bad_files(tmp_path)[case]
    with pytest.raises(MeshLoadError) as info:
        load_mesh(path)
    message = str(info.value)
    assert message.startswith(str(path) + ": ")
    assert phrase in message
    assert isinstance(info.value, ValueError)


# ------------------------------------------------------------------ damaged textures, library logs
def _truncated(data: bytes) -> bytes:
    """An image file cut after its header: PIL opens it, decoding fails."""
    return data[:max(64, len(data) // 3)]


def _glb_with_image_bytes(path: Path, change) -> bytes:
    """A GLB rebuilt by hand with its first image's bytes replaced by ``change(bytes)``."""
    doc, binary = read_glb(path)
    view = doc["bufferViews"][doc["images"][0]["bufferView"]]
    start, length = view.get("byteOffset", 0), view["byteLength"]
    image = change(binary[start:start + length])
    image += b"\0" * (length - len(image))          # same length: every other view stays put
    binary = binary[:start] + image + binary[start + length:]
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text + \
        struct.pack("<I4s", len(binary), b"BIN\x00") + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


@needs_data
@pytest.mark.parametrize("kind", ["obj-truncated", "obj-garbage", "glb-truncated",
                                  "gltf-truncated", "ply-garbage", "ply-truncated"])
def test_an_undecodable_texture_is_an_error_naming_it(tmp_path, kind, capfd):
    """OSError/SyntaxError escaped from OBJ and glTF textures; a PLY's texture that could not be
    decoded was replaced by trimesh's 2x2 placeholder (after a logged traceback)."""
    fmt, damage = kind.split("-")
    spoil = _truncated if damage == "truncated" else (lambda d: b"not an image" + d[200:400])
    if fmt == "obj":
        for name in ("spot_triangulated.obj", "spot.mtl"):
            (tmp_path / name).write_bytes((SPOT.parent / name).read_bytes())
        (tmp_path / "spot_texture.png").write_bytes(spoil((SPOT.parent / "spot_texture.png")
                                                          .read_bytes()))
        path, label = tmp_path / "spot_triangulated.obj", "spot_texture.png"
    elif fmt == "ply":
        fuze = MESHES / "fuze"
        path, label = tmp_path / "fuze.ply", "fuze uv.jpg"
        path.write_bytes((fuze / "fuze.ply").read_bytes())
        (tmp_path / label).write_bytes(spoil((fuze / label).read_bytes()))
    elif fmt == "glb":
        path, label = tmp_path / "box.glb", "embedded image 0"
        path.write_bytes(_glb_with_image_bytes(BOX, spoil))
    else:                                   # .gltf with its texture in a file of its own
        doc, binary = read_glb(BOX)
        view = doc["bufferViews"][doc["images"][0]["bufferView"]]
        png = binary[view.get("byteOffset", 0):view.get("byteOffset", 0) + view["byteLength"]]
        (tmp_path / "tex.png").write_bytes(spoil(png))
        (tmp_path / "box.bin").write_bytes(binary)
        doc["buffers"] = [{"uri": "box.bin", "byteLength": len(binary)}]
        doc["images"][0] = {"uri": "tex.png"}
        path, label = tmp_path / "box.gltf", "tex.png"
        path.write_text(json.dumps(doc))
    with pytest.raises(MeshLoadError) as err:
        load_mesh(path)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert f"texture '{label}" in message and "cannot be decoded" in message
    out, log = capfd.readouterr()
    assert out == "" and log == ""               # nothing from trimesh or PIL on the terminal


def test_a_malformed_stl_facet_normal_is_one_warning_not_a_logged_traceback(tmp_path, capfd):
    facet = ("facet normal {n}\n outer loop\n  vertex 0 0 0\n  vertex 1 0 0\n  vertex {x} 1 0\n"
             " endloop\nendfacet\n")
    path = write(tmp_path / "bad_normal.stl", "solid t\n" + facet.format(n="0 0 x", x=0)
                 + facet.format(n="0 0 1", x=1) + "endsolid t\n")
    mesh = load_mesh(path)
    assert len(mesh.faces) == 2 and np.allclose(mesh.vertices[mesh.faces[1, 2]], [1, 1, 0])
    out, log = capfd.readouterr()
    assert out == "" and log == ""
    notes = [w for w in mesh.warnings if "facet normals" in w]
    assert len(notes) == 1 and "cannot be read" in notes[0] and "\n" not in notes[0]


def test_an_unsupported_extension_lists_the_mesh_and_the_volume_formats(tmp_path):
    Image.new("RGB", (4, 4)).save(tmp_path / "image.png")
    with pytest.raises(MeshLoadError) as err:
        load_mesh(tmp_path / "image.png")
    message = str(err.value)
    for suffix in (".obj", ".ply", ".glb", ".gltf", ".stl", ".nii.gz", ".dcm", ".tif", ".npz"):
        assert suffix in message
    assert "DICOM" in message and "folder" in message
