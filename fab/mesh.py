"""A triangle mesh with its surface colour (albedo), as the pipeline consumes it.

Every file format the loaders read (:mod:`fab.exchange.mesh_files`) is reduced to this one
structure, so the computation never sees a file format. Colour is kept in **linear RGB** so that
the corrections (shadow, absorption) can work in light units; images written out are sRGB.

Public objects
--------------
ColoredMesh
    Vertices, faces, and the albedo description: per-corner colour multipliers, materials with an
    optional texture and a colour factor.
Material
    A texture (linear RGB, float32) and/or a constant factor.
sample_albedo
    Linear RGB albedo at points given by face index and barycentric coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Material", "ColoredMesh", "sample_albedo", "bilinear_lookup"]


@dataclass(frozen=True)
class Material:
    """One surface material.

    Parameters
    ----------
    factor : (3,) float
        Constant linear-RGB colour multiplier in [0, 1] (glTF ``baseColorFactor``, OBJ ``Kd``).
    texture : (h, w, 3) float32 or None
        Linear-RGB texture in [0, 1], row 0 at the *top* of the image (as stored in the file).
        UV (0, 0) is the bottom-left corner of the image (OBJ and trimesh convention).
    name : str
        The material's name in the source file, for messages.
    """

    factor: np.ndarray
    texture: np.ndarray | None = None
    name: str = ""


@dataclass
class ColoredMesh:
    """A triangle mesh with albedo, in the source model's own coordinates.

    Parameters
    ----------
    vertices : (V, 3) float64
        Vertex positions in model units, scene-graph transforms already applied.
    faces : (F, 3) int64
        Vertex indices, counter-clockwise seen from outside (outward normals).
    materials : list of Material
        At least one.
    face_material : (F,) int32
        Index into ``materials`` per face.
    corner_uv : (F, 3, 2) float32 or None
        Texture coordinates per face corner; None when no material has a texture.
    corner_colour : (F, 3, 3) float32
        Linear-RGB multiplier per face corner (vertex or face colours; ones when the file had
        none).
    source : str
        Path or description of where the mesh came from (for messages and the manifest).
    warnings : list of str
        Things the loader had to assume (e.g. "STL has no colour: using grey").
    """

    vertices: np.ndarray
    faces: np.ndarray
    materials: list[Material]
    face_material: np.ndarray
    corner_colour: np.ndarray
    corner_uv: np.ndarray | None = None
    source: str = ""
    warnings: list[str] = field(default_factory=list)

    @property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) float64 corner positions."""
        return self.vertices[self.faces]

    @property
    def face_normals(self) -> np.ndarray:
        """(F, 3) float64 unit outward normals (zero for degenerate faces)."""
        tri = self.triangles
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, length, out=np.zeros_like(n), where=length > 0)

    def transformed(self, matrix: np.ndarray) -> "ColoredMesh":
        """Return a copy with vertices mapped by a 4x4 similarity transform.

        A transform with negative determinant (a mirror) flips the winding so normals stay
        outward.
        """
        matrix = np.asarray(matrix, dtype=np.float64)
        v = self.vertices @ matrix[:3, :3].T + matrix[:3, 3]
        faces = self.faces
        corner_colour = self.corner_colour
        corner_uv = self.corner_uv
        if np.linalg.det(matrix[:3, :3]) < 0:
            faces = faces[:, ::-1]
            corner_colour = corner_colour[:, ::-1]
            corner_uv = None if corner_uv is None else corner_uv[:, ::-1]
        return ColoredMesh(
            vertices=v,
            faces=faces.copy(),
            materials=self.materials,
            face_material=self.face_material,
            corner_colour=corner_colour.copy(),
            corner_uv=None if corner_uv is None else corner_uv.copy(),
            source=self.source,
            warnings=list(self.warnings),
        )


def bilinear_lookup(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Sample a texture bilinearly with wrap-around (glTF/OBJ ``REPEAT``).

    Parameters
    ----------
    texture : (h, w, C) float
        Row 0 is the top of the image.
    uv : (N, 2) float
        Texture coordinates; (0, 0) is the bottom-left corner, (1, 1) the top-right.

    Returns
    -------
    (N, C) float32
        Values interpolated between texel centres.
    """
    h, w = texture.shape[:2]
    uv = np.asarray(uv, dtype=np.float64)
    # texel centres sit at (i + 0.5) / w; row 0 is v = 1
    x = uv[:, 0] * w - 0.5
    y = (1.0 - uv[:, 1]) * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    x1 = np.mod(x0 + 1, w)
    y1 = np.mod(y0 + 1, h)
    x0 = np.mod(x0, w)
    y0 = np.mod(y0, h)
    top = texture[y0, x0] * (1 - fx) + texture[y0, x1] * fx
    bottom = texture[y1, x0] * (1 - fx) + texture[y1, x1] * fx
    return (top * (1 - fy) + bottom * fy).astype(np.float32)


def sample_albedo(mesh: ColoredMesh, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Linear-RGB albedo at surface points.

    Parameters
    ----------
    mesh : ColoredMesh
    face : (N,) int
        Face index per point.
    bary : (N, 2) float
        Barycentric (u, v) of the point in its face: ``p = (1-u-v) c0 + u c1 + v c2``
        (Embree's convention).

    Returns
    -------
    (N, 3) float32
        Linear RGB in [0, 1].
    """
    face = np.asarray(face, dtype=np.int64)
    u = bary[:, 0:1].astype(np.float32)
    v = bary[:, 1:2].astype(np.float32)
    w0 = 1.0 - u - v
    cc = mesh.corner_colour[face]
    colour = w0 * cc[:, 0] + u * cc[:, 1] + v * cc[:, 2]
    mat = mesh.face_material[face]
    for index, material in enumerate(mesh.materials):
        sel = np.flatnonzero(mat == index)
        if sel.size == 0:
            continue
        colour[sel] *= np.asarray(material.factor, dtype=np.float32)
        if material.texture is not None and mesh.corner_uv is not None:
            cuv = mesh.corner_uv[face[sel]]
            uv = w0[sel] * cuv[:, 0] + u[sel] * cuv[:, 1] + v[sel] * cuv[:, 2]
            colour[sel] *= bilinear_lookup(material.texture, uv)
    return np.clip(colour, 0.0, 1.0)
