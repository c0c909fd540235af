"""Bake ambient occlusion into a mesh's per-corner colours.

Ambient occlusion (AO) at a surface point is the cosine-weighted fraction of the hemisphere above
it from which no part of the mesh blocks the view of the sky: 1 on a convex surface, 0 deep inside
a closed cavity. Multiplying the albedo by it darkens creases the way diffuse ambient light would.

Public objects
--------------
bake_ambient_occlusion
    ColoredMesh -> ColoredMesh with ``corner_colour`` multiplied by per-vertex AO.
vertex_ambient_occlusion
    The AO values themselves, per unique vertex position.
"""

from __future__ import annotations

import numpy as np

from fab.mesh import ColoredMesh

__all__ = ["bake_ambient_occlusion", "vertex_ambient_occlusion"]

ORIGIN_OFFSET = 1e-4  # ray origin offset along the normal, relative to the bounding-box diagonal
RAYS_PER_BATCH = 1 << 20  # bounds memory: about 100 MB of temporaries per batch


def _weld_positions(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique positions (P, 3) and, per vertex, its index into them (V,) (exact equality)."""
    positions, inverse = np.unique(vertices, axis=0, return_inverse=True)
    return positions, inverse.reshape(-1)


def _area_weighted_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(P, 3) unit normals: sum of the incident faces' area vectors (zero if they cancel)."""
    tri = positions[faces]
    area_vectors = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # 2 * area * normal
    normals = np.zeros_like(positions)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], area_vectors)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)


def _tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents (P, 3) each, orthonormal with ``normals`` (Duff et al. 2017)."""
    x, y, z = normals.T
    sign = np.where(z >= 0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    t1 = np.column_stack([1.0 + sign * x * x * a, sign * b, -sign * x])
    t2 = np.column_stack([b, sign + y * y * a, -y])
    return t1, t2


def _cosine_hemisphere(n_points: int, n_rays: int, rng: np.random.Generator) -> np.ndarray:
    """(n_points, n_rays, 3) local directions, pdf cos(theta)/pi about +z (Malley's method)."""
    u1 = rng.random((n_points, n_rays))
    u2 = rng.random((n_points, n_rays))
    r = np.sqrt(u1)
    phi = 2.0 * np.pi * u2
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - u1)], axis=-1)


def vertex_ambient_occlusion(
    mesh: ColoredMesh, n_rays: int = 64, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Monte-Carlo ambient occlusion per unique vertex position.

    Parameters
    ----------
    mesh : ColoredMesh
    n_rays : int
        Cosine-weighted rays per position; the standard error is sqrt(AO (1 - AO) / n_rays).
    seed : int
        Seed of the ray directions (the result is deterministic).

    Returns
    -------
    ao : (P,) float64
        Fraction of rays in [0, 1] that escape, per unique position (1 where the normal is
        undefined, e.g. a vertex of only degenerate faces).
    vertex_to_position : (V,) int64
        Index into ``ao`` for every mesh vertex (vertices split at UV seams share a position).
    """
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    if n_rays < 1:
        raise ValueError(f"n_rays must be at least 1, got {n_rays}")
    positions, vertex_to_position = _weld_positions(np.asarray(mesh.vertices, dtype=np.float64))
    faces = vertex_to_position[np.asarray(mesh.faces, dtype=np.int64)]
    normals = _area_weighted_normals(positions, faces)
    valid = np.flatnonzero(np.any(normals != 0, axis=1))
    ao = np.ones(len(positions))
    if valid.size == 0:
        return ao, vertex_to_position

    diagonal = float(np.linalg.norm(np.ptp(positions, axis=0)))
    intersector = RayMeshIntersector(trimesh.Trimesh(positions, faces, process=False))
    rng = np.random.default_rng(seed)
    per_batch = max(1, RAYS_PER_BATCH // n_rays)
    for start in range(0, valid.size, per_batch):
        idx = valid[start:start + per_batch]
        n = normals[idx]
        t1, t2 = _tangent_frames(n)
        local = _cosine_hemisphere(idx.size, n_rays, rng)
        directions = (local[..., 0:1] * t1[:, None] + local[..., 1:2] * t2[:, None]
                      + local[..., 2:3] * n[:, None])
        origins = positions[idx] + ORIGIN_OFFSET * diagonal * n
        hit = intersector.intersects_any(
            np.repeat(origins, n_rays, axis=0), directions.reshape(-1, 3))
        ao[idx] = 1.0 - hit.reshape(idx.size, n_rays).mean(axis=1)
    return ao, vertex_to_position


def bake_ambient_occlusion(mesh: ColoredMesh, n_rays: int = 64, seed: int = 0) -> ColoredMesh:
    """Return a copy of ``mesh`` whose ``corner_colour`` is multiplied by per-vertex AO.

    Parameters
    ----------
    mesh : ColoredMesh
        Not modified.
    n_rays : int
        Cosine-weighted hemisphere rays per unique vertex position (64 gives about +-0.06).
    seed : int
        Random seed of the ray directions.

    Returns
    -------
    ColoredMesh
        Same geometry, materials, UVs and warnings; ``corner_colour`` (F, 3, 3) float32 scaled by
        the AO (in [0, 1]) of each corner's position, so corners that coincide across UV seams
        get the same factor.
    """
    ao, vertex_to_position = vertex_ambient_occlusion(mesh, n_rays=n_rays, seed=seed)
    corner_ao = ao[vertex_to_position[np.asarray(mesh.faces)]].astype(np.float32)
    return ColoredMesh(
        vertices=mesh.vertices.copy(),
        faces=mesh.faces.copy(),
        materials=list(mesh.materials),
        face_material=mesh.face_material.copy(),
        corner_colour=(mesh.corner_colour * corner_ao[..., None]).astype(np.float32),
        corner_uv=None if mesh.corner_uv is None else mesh.corner_uv.copy(),
        source=mesh.source,
        warnings=list(mesh.warnings),
    )
