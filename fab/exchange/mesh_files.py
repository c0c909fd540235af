"""Read textured meshes (OBJ+MTL, PLY, GLB/glTF, STL) into a :class:`fab.mesh.ColoredMesh`.

trimesh parses the files (``process=False``: nothing merged, UV seams keep split vertices); this
module walks the scene graph, applies node transforms, concatenates every part into one mesh with
one :class:`~fab.mesh.Material` per source material, converts colour to linear RGB and validates
the result.

Colour conventions
------------------
* Image textures are sRGB-encoded 8/16-bit: converted to linear float32. Palette, greyscale and
  RGBA images become RGB; **alpha is ignored**.
* glTF ``baseColorFactor`` is linear (glTF spec); it is read from the file's JSON at full
  precision (trimesh keeps it only as 8-bit). glTF ``COLOR_0`` is linear.
* OBJ ``Kd`` is used as a *linear* multiplier as written (clipped to [0, 1]); a material with a
  ``map_Kd`` but no ``Kd`` gets factor 1.
* PLY and OBJ vertex/face colours are sRGB by convention: converted to linear. A PLY that has a
  texture uses the texture; its vertex/face colours are then ignored (with a warning).
* UVs follow the OBJ convention, (0, 0) = bottom-left of the image; trimesh already flips glTF's
  top-left-origin UVs on load.
* Parts with no colour at all (STL, bare OBJ/PLY, glTF primitive without material) get linear
  grey 0.5 and a warning in ``ColoredMesh.warnings``.

Damaged input
-------------
Textures an OBJ or PLY names are decoded here, from their own files (trimesh puts a 2x2
placeholder where it could not decode one); glTF images as trimesh found them. A texture that
cannot be decoded (truncated, corrupt, not an image, a header claiming more pixels than PIL
reads) is an error naming it. What trimesh and PIL log or warn while a file is read never
reaches the terminal (:mod:`fab.exchange.library_output`): it comes back as one-line warnings
(an STL facet normal that cannot be read, say: the normals are not used anyway).

Public objects
--------------
load_mesh
    Path -> ColoredMesh.
MeshLoadError
    Raised for anything unusable; the message starts with the file path.
"""

from __future__ import annotations

import json
import os
import re
import struct
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from fab.colour import srgb_to_linear
from fab.exchange.library_output import describe, held_library_output, one_line
from fab.exchange.volumes.detect import VOLUME_SUFFIXES
from fab.mesh import ColoredMesh, Material

__all__ = ["load_mesh", "MeshLoadError", "SUPPORTED_EXTENSIONS"]

SUPPORTED_EXTENSIONS = (".obj", ".ply", ".glb", ".gltf", ".stl")
NO_COLOUR_GREY = 0.5  # linear grey for colourless parts


class MeshLoadError(ValueError):
    """A mesh file that cannot be used; the message starts with the path and says why."""


class _TextureError(ValueError):
    """A texture the file names that cannot be decoded (the message names it)."""


def _fail(path: str, problem: str) -> MeshLoadError:
    return MeshLoadError(f"{path}: {one_line(problem)}")


# ---------------------------------------------------------------- references to other files
def _obj_texture_refs(path: Path) -> dict[str, tuple[str, Path]]:
    """Material name -> (map_Kd as written, the file it names) for the OBJ's MTL libraries
    (raises if any is missing)."""
    text = path.read_text(errors="replace")
    refs: dict[str, tuple[str, Path]] = {}
    for lib in re.findall(r"^[ \t]*mtllib[ \t]+(.+?)[ \t]*$", text, flags=re.M):
        mtl = path.parent / lib
        if not mtl.is_file():
            raise _fail(str(path), f"material library {lib!r} not found")
        name = None
        for line in mtl.read_text(errors="replace").splitlines():
            parts = line.split()
            if len(parts) >= 2 and parts[0].lower() == "newmtl":
                name = " ".join(parts[1:])
            elif len(parts) >= 2 and parts[0].lower() == "map_kd" and name is not None:
                tex = line.strip()[6:].strip()
                found = [d / t for d in (path.parent, mtl.parent) for t in (tex, parts[-1])
                         if (d / t).is_file()]
                if not found:
                    raise _fail(str(path), f"texture {tex!r} (map_Kd of material {name!r} "
                                           f"in {lib}) not found")
                refs[name] = (tex, found[0])
    return refs


def _ply_header(path: Path) -> tuple[str | None, bool]:
    """(``comment TextureFile`` checked to exist or None, whether vertices/faces have colours)."""
    with open(path, "rb") as fh:
        header = fh.read(65536).split(b"end_header")[0].decode("latin-1")
    has_colours = re.search(r"^property\s+\w+\s+(red|r)\s*$", header, flags=re.M) is not None
    match = re.search(r"^comment\s+TextureFile\s+(.+?)\s*$", header, flags=re.M)
    if match is None:
        return None, has_colours
    if not (path.parent / match.group(1)).is_file():
        raise _fail(str(path), f"texture {match.group(1)!r} (PLY TextureFile) not found")
    return match.group(1), has_colours


def _gltf_json(path: Path) -> dict:
    """The JSON document of a .gltf or .glb file ({} if it cannot be read; trimesh will say)."""
    try:
        data = path.read_bytes()
        if data[:4] == b"glTF":
            length, kind = struct.unpack("<I4s", data[12:20])
            return json.loads(data[20:20 + length]) if kind == b"JSON" else {}
        return json.loads(data)
    except (ValueError, struct.error, UnicodeDecodeError):
        return {}


def _gltf_image_label(doc: dict, texture: dict) -> str:
    """How to name a material's base colour image: its URI, or which embedded image it is."""
    try:
        source = doc["textures"][texture["index"]]["source"]
        image = doc["images"][source]
        return image.get("uri") or f"embedded image {source}" + (
            f" ({image['name']})" if image.get("name") else "")
    except (KeyError, IndexError, TypeError, AttributeError):
        return "baseColorTexture"


def _gltf_materials(path: Path, doc: dict, notes: list[str]) -> dict[str, dict]:
    """Material name -> {"factor": (3,) linear, "textured": bool, "image": label} for uniquely
    named materials."""
    for image in doc.get("images", []):
        uri = image.get("uri", "")
        if uri and not uri.startswith("data:") and not (path.parent / uri).is_file():
            raise _fail(str(path), f"texture {uri!r} (glTF image) not found")
    names = [m.get("name") for m in doc.get("materials", [])]
    out = {}
    for mat in doc.get("materials", []):
        name = mat.get("name")
        if name is None or names.count(name) != 1:
            continue
        pbr = mat.get("pbrMetallicRoughness", {})
        tex = pbr.get("baseColorTexture", {})
        if tex.get("texCoord", 0) != 0 or "KHR_texture_transform" in tex.get("extensions", {}):
            notes.append(f"material {name!r}: texCoord/KHR_texture_transform ignored (TEXCOORD_0 "
                         "used as is)")
        out[name] = {"factor": np.asarray(pbr.get("baseColorFactor", [1, 1, 1, 1])[:3], float),
                     "textured": "baseColorTexture" in pbr, "image": _gltf_image_label(doc, tex)}
    return out


# ---------------------------------------------------------------- colour conversion
def _texture_to_linear(image) -> np.ndarray:
    """PIL image (any mode) -> (h, w, 3) float32 linear RGB, row 0 at the top; alpha dropped.
    Decoding happens here: a corrupt or truncated image raises whatever PIL raises."""
    if image.mode.startswith("I;16") or image.mode in ("I", "F"):
        grey = np.asarray(image, dtype=np.float32)
        grey = grey / (65535.0 if image.mode != "F" else 1.0)
        rgb = np.repeat(np.clip(grey, 0, 1)[..., None], 3, axis=2)
    else:
        rgb = np.asarray(image.convert("RGB"), dtype=np.float32) / 255.0
    return srgb_to_linear(rgb)


def _colour_to_float(colours: np.ndarray) -> np.ndarray:
    """(n, 3|4) uint8/uint16/float colours -> (n, 3) float64 in [0, 1] (encoding unchanged)."""
    colours = np.asarray(colours)
    if colours.ndim != 2 or colours.shape[1] < 3:
        raise ValueError(f"colour array has shape {colours.shape}")
    rgb = colours[:, :3]
    if rgb.dtype.kind in "ui":
        rgb = rgb / float(np.iinfo(rgb.dtype).max)
    rgb = rgb.astype(np.float64)
    if not np.all(np.isfinite(rgb)):
        raise ValueError("colours contain NaN or infinity")
    return np.clip(rgb, 0.0, 1.0)


# ---------------------------------------------------------------- one scene part
def _corner_colours(geometry, faces: np.ndarray, srgb: bool) -> np.ndarray | None:
    """(F, 3, 3) linear per-corner colours from vertex/face colours, or None if there are none."""
    visual = geometry.visual
    if visual.kind == "texture":
        raw = visual.vertex_attributes.get("color")  # glTF COLOR_0 next to a material
        corner = None if raw is None else _colour_to_float(raw)[faces]
    elif visual.kind == "vertex":
        corner = _colour_to_float(visual.vertex_colors)[faces]
    elif visual.kind == "face":
        corner = np.repeat(_colour_to_float(visual.face_colors)[:, None], 3, axis=1)
    else:
        return None
    if corner is None:
        return None
    return srgb_to_linear(corner) if srgb else corner.astype(np.float32)


def _ply_raw_colours(raw: dict, n_faces: int) -> np.ndarray | None:
    """(F, 3, 3) colours from trimesh's raw PLY elements, for a PLY with UVs but no texture
    (trimesh then drops its colours); vertex colours before face colours; None if unusable."""
    def rgb(element):
        if not all(k in element.get("properties", {}) for k in ("red", "green", "blue")):
            return None
        return np.column_stack([np.asarray(element["data"][k]).reshape(-1)
                                for k in ("red", "green", "blue")])

    vertex, face = rgb(raw.get("vertex", {})), rgb(raw.get("face", {}))
    if vertex is not None:
        index = raw["face"]["data"]["vertex_indices"]
        index = np.asarray(index["f1"] if getattr(index, "dtype", np.float64).names else index)
        return vertex[index] if index.shape == (n_faces, 3) else None
    return None if face is None or len(face) != n_faces else np.repeat(face[:, None], 3, axis=1)


class _MaterialTable:
    """Converts trimesh materials to :class:`Material` once each (textures cached by image)."""

    def __init__(self, path: Path, ext: str):
        self.path, self.ext = path, ext
        self.materials: list[Material] = []
        self._index: dict[int | str, int] = {}
        self._textures: dict[int, np.ndarray] = {}
        self.obj_refs = _obj_texture_refs(path) if ext == ".obj" else {}
        self.ply_ref, self.ply_colours = _ply_header(path) if ext == ".ply" else (None, False)
        self.notes: list[str] = []  # warnings found while reading the file's own tables
        gltf = ext in (".glb", ".gltf")
        self.gltf = _gltf_materials(path, _gltf_json(path), self.notes) if gltf else {}

    def add(self, material: Material) -> int:
        self.materials.append(material)
        return len(self.materials) - 1

    def synthetic(self, name: str, value) -> int:
        """Index of a material made up by the loader (shared by all parts that need it);
        ``value`` is a linear grey level or an RGB triple."""
        if name not in self._index:
            factor = np.broadcast_to(np.asarray(value, np.float32), (3,)).copy()
            self._index[name] = self.add(Material(factor, None, name))
        return self._index[name]

    def _texture(self, source, label: str, material: str) -> np.ndarray:
        """(h, w, 3) linear texture from a file (Path) or an image trimesh opened, decoded once
        per source; raises _TextureError naming the texture for anything PIL cannot decode."""
        key = str(source) if isinstance(source, Path) else id(source)
        if key not in self._textures:
            try:
                if isinstance(source, Path):
                    with Image.open(source) as image:   # header only: PIL refuses bomb sizes
                        tex = _texture_to_linear(image)
                else:
                    tex = _texture_to_linear(source)
            except Exception as exc:  # PIL raises OSError, SyntaxError, zlib and struct errors
                raise _TextureError(f"texture {label!r} of material {material!r} cannot be "
                                    f"decoded ({describe(exc)})") from exc
            if tex.size == 0:
                raise _TextureError(f"texture {label!r} of material {material!r} is empty")
            self._textures[key] = tex
        return self._textures[key]

    def index_of(self, tm_material) -> int | None:
        """Index into ``materials`` for a trimesh material; None if it carries no colour."""
        if id(tm_material) in self._index:
            return self._index[id(tm_material)]
        name = getattr(tm_material, "name", None) or ""
        texture, factor = self._texture_and_factor(tm_material, name)
        if texture is None and factor is None:
            return None
        factor = np.clip(np.broadcast_to(np.asarray(1.0 if factor is None else factor,
                                                    dtype=np.float64).ravel()[:3], 3), 0, 1)
        index = self.add(Material(factor=factor.astype(np.float32), texture=texture, name=name))
        self._index[id(tm_material)] = index
        return index

    def _texture_and_factor(self, mat, name: str):
        """((h, w, 3) linear texture or None, factor or None) of a trimesh material; raises on
        lost or undecodable textures."""
        if hasattr(mat, "baseColorTexture"):  # glTF PBRMaterial
            image = mat.baseColorTexture
            info = self.gltf.get(name)
            label = "baseColorTexture" if info is None else info["image"]
            if info is not None and info["textured"] and image is None:
                raise _TextureError(f"texture {label!r} (baseColorTexture of material "
                                    f"{name!r}) cannot be decoded")
            texture = None if image is None else self._texture(image, label, name)
            if info is not None:
                return texture, info["factor"]
            raw = mat.baseColorFactor
            return texture, (np.ones(3) if raw is None else np.asarray(raw[:3]) / 255.0)
        # OBJ/PLY: only a texture the file names counts (trimesh adds a 2x2 placeholder to UVs,
        # also in place of a texture it could not decode), and it is decoded from that file
        if self.ext == ".obj":
            label, file = self.obj_refs.get(name, (None, None))
        else:
            label = self.ply_ref
            file = None if label is None else self.path.parent / label
        texture = None if file is None else self._texture(file, label, name)
        kd = getattr(mat, "kwargs", {}).get("kd")
        return texture, (kd if kd is not None else (1.0 if texture is not None else None))


def _check_geometry(path: str, part: str, vertices: np.ndarray, faces: np.ndarray) -> None:
    if vertices.size and not np.all(np.isfinite(vertices)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(vertices), axis=1)))
        raise _fail(path, f"part {part!r} has {bad} vertices with non-finite coordinates")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise _fail(path, f"part {part!r} has face indices out of range "
                          f"[{faces.min()}, {faces.max()}] for {len(vertices)} vertices")


def _convert_part(path: str, name: str, geometry, matrix, table: _MaterialTable, warnings):
    """Arrays of one scene part: vertices, faces, face material, corner UV, corner colour."""
    vertices = np.asarray(geometry.vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(geometry.faces, dtype=np.int64).reshape(-1, 3)
    _check_geometry(path, name, vertices, faces)
    vertices = vertices @ matrix[:3, :3].T + matrix[:3, 3]
    if np.linalg.det(matrix[:3, :3]) < 0:  # mirrored instance: keep normals outward
        faces = faces[:, ::-1]
    srgb_colours = table.ext in (".obj", ".ply")
    visual = geometry.visual
    try:
        colour = _corner_colours(geometry, faces, srgb=srgb_colours)
        if visual.kind == "texture" and table.ply_colours and table.ply_ref is None:
            raw = _ply_raw_colours(geometry.metadata.get("_ply_raw", {}), len(faces))
            if raw is None:
                raise ValueError("its vertex/face colours do not match its faces")
            colour = srgb_to_linear(_colour_to_float(raw.reshape(-1, 3)).reshape(-1, 3, 3))
        material = table.index_of(visual.material) if visual.kind == "texture" else None
    except _TextureError as exc:
        raise _fail(path, f"part {name!r}: {exc}") from exc
    except ValueError as exc:
        raise _fail(path, f"part {name!r}: broken colour data: {exc}") from exc
    uv = None
    if material is not None and table.materials[material].texture is not None:
        uv = getattr(visual, "uv", None)
        if uv is None or len(uv) != len(vertices) or not np.all(np.isfinite(uv)):
            raise _fail(path, f"part {name!r}: material {table.materials[material].name!r} "
                              "has a texture but the part has no valid UV coordinates")
        uv = np.asarray(uv, dtype=np.float32)[faces]
        if table.ply_colours:  # trimesh drops them too when there is a texture
            warnings.append(f"part {name!r}: PLY vertex/face colours ignored, texture used")
            colour = None
    if material is None and colour is None:
        if table.ext != ".stl" and table.default_colour is None:
            table.colourless.append(name)  # refused once the geometry has been checked
        grey = table.default_colour is None
        value = np.full(3, NO_COLOUR_GREY) if grey else np.asarray(table.default_colour, np.float64)
        material = table.synthetic("no colour in file", value)
        what = "STL has no colour" if table.ext == ".stl" else f"part {name!r} has no colour"
        warnings.append(f"{what}: using grey (linear {NO_COLOUR_GREY})" if grey else
                        f"{what}: using the default colour (linear {', '.join(f'{v:.3g}' for v in value)})")
    if material is None:  # colours only (glTF COLOR_0, PLY/OBJ vertex colours)
        material = table.synthetic("vertex/face colours", 1.0)
    if colour is None:
        colour = np.ones((len(faces), 3, 3), dtype=np.float32)
    return vertices, faces, material, uv, colour


# ---------------------------------------------------------------- entry point
def _read_scene(path: Path, ext: str):
    try:
        return trimesh.load(str(path), force="scene", process=False)
    except (UnicodeDecodeError, ImportError) as exc:  # trimesh's text-decoding fallback
        raise _fail(str(path), f"is not a valid {ext[1:].upper()} file (undecodable "
                               "binary data where text was expected)") from exc
    except IndexError as exc:  # OBJ faces beyond the vertex list fail inside trimesh
        raise _fail(str(path), f"cannot be read as {ext[1:].upper()}: face indices out of "
                               f"range ({exc})") from exc
    except Exception as exc:  # trimesh raises anything from ValueError to KeyError
        raise _fail(str(path), f"cannot be read as {ext[1:].upper()} "
                               f"({type(exc).__name__}: {exc})") from exc


def load_mesh(path: str | os.PathLike, default_colour=None) -> ColoredMesh:
    """Load a mesh file into one :class:`~fab.mesh.ColoredMesh` (linear-RGB albedo).

    Parameters
    ----------
    path : str or os.PathLike
        ``.obj`` (with its MTL and textures), ``.ply``, ``.glb``/``.gltf`` or ``.stl``.
    default_colour : (3,) float, optional
        Linear RGB in [0, 1] for parts without any colour. STL never has colour and gets this
        (or linear grey 0.5) with a warning; in other formats a colourless part is an error
        unless this is given, since it usually means a lost material file.

    Returns
    -------
    ColoredMesh
        All scene-graph instances with their transforms applied and concatenated: vertices
        (V, 3) float64 in model units, faces (F, 3) int64, one Material per source material,
        ``corner_uv`` (F, 3, 2) float32 (zeros on untextured faces) or None, ``corner_colour``
        (F, 3, 3) float32 linear, ``source`` = ``str(path)``, ``warnings`` for assumptions made.

    Raises
    ------
    MeshLoadError
        Missing file, unsupported extension, unreadable file, no triangles, non-finite vertices,
        a part without colour (outside STL, unless ``default_colour`` is given),
        face indices out of range, a referenced texture missing or unreadable, broken colour
        data, or only zero-area triangles.
    """
    source = str(path)
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in SUPPORTED_EXTENSIONS:
        raise _fail(source, f"unsupported extension {ext or '(none)'!r}: neither a mesh "
                            f"({', '.join(SUPPORTED_EXTENSIONS)}) nor a volume "
                            f"({', '.join(VOLUME_SUFFIXES)}, a DICOM file, or a folder of DICOM "
                            "or TIFF slices)")
    if not path.is_file():
        raise _fail(source, "file not found")
    if path.stat().st_size == 0:
        raise _fail(source, "file is empty")
    with held_library_output() as notes:      # trimesh logs some failures with a traceback
        mesh = _load(source, path, ext, default_colour)
    mesh.warnings.extend(note for note in map(_library_note, notes) if note)
    return mesh


#: What trimesh logs while it carries on, and what it means for the mesh (None: said otherwise).
_TRIMESH_NOTES = {
    "failed to extract face_normals": "its facet normals cannot be read ({error}); they are not "
                                      "used: faces keep their vertex order",
    "unable to load image!": None,  # a PLY texture: decoded again here, and refused if broken
}


def _library_note(note: str) -> str | None:
    """A held library message as a warning about the mesh (None when it says nothing new)."""
    for message, meaning in _TRIMESH_NOTES.items():
        prefix = f"trimesh: {message}"
        if note.startswith(prefix):
            if meaning is None:
                return None
            rest = note[len(prefix):]
            reason = rest[2:-1] if rest.startswith(" (") and rest.endswith(")") else "no reason given"
            return meaning.format(error=reason)
    return f"the reading library reported: {note}"


def _load(source: str, path: Path, ext: str, default_colour) -> ColoredMesh:
    """:func:`load_mesh` past the checks on the path."""
    try:
        table = _MaterialTable(path, ext)
    except OSError as exc:
        raise _fail(source, f"cannot be read ({exc})") from exc
    table.default_colour = None if default_colour is None else tuple(float(v) for v in default_colour)
    table.colourless = []
    scene = _read_scene(path, ext)
    warnings: list[str] = list(table.notes)
    parts = []
    for node in scene.graph.nodes_geometry:
        matrix, name = scene.graph[node]  # node transform composed down the scene graph
        geometry = scene.geometry[name]
        if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
            matrix = np.asarray(matrix, dtype=np.float64)
            parts.append(_convert_part(source, name, geometry, matrix, table, warnings))
    if not parts:
        raise _fail(source, f"contains no triangles (not a valid {ext[1:].upper()} file, or an empty one)")
    offsets = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    vertices = np.concatenate([p[0] for p in parts])
    faces = np.concatenate([p[1] + off for p, off in zip(parts, offsets)])
    face_material = np.concatenate([np.full(len(p[1]), p[2], np.int32) for p in parts])
    textured = any(p[3] is not None for p in parts)
    corner_uv = None if not textured else np.concatenate(
        [p[3] if p[3] is not None else np.zeros((len(p[1]), 3, 2), np.float32) for p in parts])
    tri = vertices[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not np.any(area2 > 1e-12 * max(np.ptp(vertices, axis=0).max(), 1e-300) ** 2):
        raise _fail(source, f"all {len(faces)} triangles are degenerate (zero area)")
    if table.colourless:
        names = ", ".join(repr(n) for n in table.colourless[:3]) + (" ..." if len(table.colourless) > 3 else "")
        raise _fail(source, f"part {names} has no colour (no material, texture or vertex colours; "
                            "a lost .mtl file?); give a default colour (--default-colour R,G,B) to "
                            "print it in one colour")
    return ColoredMesh(vertices=vertices, faces=faces, materials=table.materials,
                       face_material=face_material,
                       corner_colour=np.concatenate([p[4] for p in parts]).astype(np.float32),
                       corner_uv=corner_uv, source=source, warnings=warnings)
