"""Ray casting against a mesh with Embree (through embreex), as the pipeline needs it.

The pipeline asks one question per pixel (DESIGN 4.3): along the line through the pixel centre
in a given direction, which surface point *that a viewer looking along the line could see* is
nearest, and how far in front of (t > 0) or behind (t < 0) the pixel is it? A surface is seen
along the line only from its front side: its outward normal must point back at the viewer.
Back faces met on the way are skipped (DESIGN 5, trap 1).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from fab.cores import available_cores
from fab.mesh import ColoredMesh

__all__ = ["Hits", "SurfaceCaster"]

_MISS = -1
#: Fewest rays per thread when a cast is split over the cores.
_RAYS_PER_THREAD = 100_000


@dataclass
class Hits:
    """Ray hits, one entry per ray.

    Attributes
    ----------
    face : (N,) int64
        Face index, -1 where nothing was hit.
    t : (N,) float64
        Signed distance in mesh units along the line; positive towards the viewer. NaN on a miss.
    bary : (N, 2) float32
        Barycentric (u, v) in the face (Embree convention).
    """

    face: np.ndarray
    t: np.ndarray
    bary: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.face >= 0

    @classmethod
    def empty(cls, n: int) -> "Hits":
        return cls(np.full(n, _MISS, np.int64), np.full(n, np.nan), np.zeros((n, 2), np.float32))


class SurfaceCaster:
    """An Embree scene of one mesh, with the mesh's outward face normals.

    Parameters
    ----------
    mesh : ColoredMesh
        In the coordinates the rays will use (stack millimetres, for the pipeline).
    threads : int or None
        Threads one cast is split over (None: every core; 1 where the caller runs casts in
        parallel itself). An attribute, so it can be changed between casts.
    """

    def __init__(self, mesh: ColoredMesh, threads: int | None = None):
        self.threads = threads
        from embreex import mesh_construction, rtcore_scene

        self.mesh = mesh
        self._scene = rtcore_scene.EmbreeScene()
        self._geometry = mesh_construction.TriangleMesh(
            self._scene, mesh.triangles.astype(np.float32))
        self.normals = mesh.face_normals
        lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
        self.diagonal = float(np.linalg.norm(hi - lo))
        self.eps = 1e-5 * max(self.diagonal, 1e-9)

    def first_hits(self, origins: np.ndarray, directions: np.ndarray) -> Hits:
        """First surface hit along rays (t >= 0 along ``directions``, any facing).

        Parameters
        ----------
        origins, directions : (N, 3) float
            Directions must be unit vectors; ``t`` is then a distance.
        """
        n = len(origins)
        if n == 0:
            return Hits.empty(0)
        origins = np.ascontiguousarray(origins, np.float32)
        directions = np.ascontiguousarray(directions, np.float32)
        threads = min(self.threads or available_cores(), n // _RAYS_PER_THREAD)
        if threads > 1:  # Embree releases the GIL: the rays in slices on every core
            cuts = np.linspace(0, n, threads + 1).astype(int)
            with ThreadPoolExecutor(max_workers=threads) as pool:
                parts = list(pool.map(lambda ab: self._scene.run(origins[ab[0]:ab[1]], directions[ab[0]:ab[1]],
                                                                 output=1), zip(cuts[:-1], cuts[1:])))
            out = {key: np.concatenate([part[key] for part in parts]) for key in ("primID", "tfar", "u", "v")}
        else:
            out = self._scene.run(origins, directions, output=1)
        face = out["primID"].astype(np.int64)
        t = np.where(face >= 0, out["tfar"].astype(np.float64), np.nan)
        bary = np.stack([out["u"], out["v"]], axis=1).astype(np.float32)
        return Hits(face, t, bary)

    def first_facing(self, origins: np.ndarray, directions: np.ndarray, viewing: np.ndarray,
                     max_skips: int = 6) -> Hits:
        """First hit along each ray whose face is seen from the front by a viewer looking along
        ``viewing`` (outward normal . viewing < 0); other faces are passed through.

        ``t`` is measured from ``origins`` along ``directions`` (always >= 0).
        """
        n = len(origins)
        result = Hits.empty(n)
        todo = np.arange(n)
        org = np.asarray(origins, np.float64)
        dirs = np.asarray(directions, np.float64)
        travelled = np.zeros(n)
        for _ in range(max_skips + 1):
            if todo.size == 0:
                break
            hits = self.first_hits(org[todo], dirs[todo])
            found = hits.hit
            idx = todo[found]
            face = hits.face[found]
            facing = np.einsum("ij,ij->i", self.normals[face], viewing[idx]) < 0
            take = idx[facing]
            result.face[take] = face[facing]
            result.t[take] = travelled[take] + hits.t[found][facing]
            result.bary[take] = hits.bary[found][facing]
            # continue past the faces that were not facing
            again = idx[~facing]
            step = hits.t[found][~facing] + self.eps
            travelled[again] += step
            org[again] = org[again] + dirs[again] * step[:, None]
            todo = again
        return result

    def nearest_facing(self, points: np.ndarray, toward_viewer: np.ndarray,
                       max_skips: int = 6) -> Hits:
        """Nearest front-facing surface point on the line through each point, both ways.

        Parameters
        ----------
        points : (N, 3) float
            Pixel centres.
        toward_viewer : (N, 3) float
            Unit vectors from the pixel towards the viewer (the mean view direction).

        Returns
        -------
        Hits
            ``t > 0``: the surface point lies towards the viewer (in front of the layer).
        """
        toward_viewer = np.asarray(toward_viewer, np.float64)
        viewing = -toward_viewer
        front = self.first_facing(points, toward_viewer, viewing, max_skips)
        back = self.first_facing(points, viewing, viewing, max_skips)
        use_back = back.hit & (~front.hit | (back.t < front.t))
        face = np.where(use_back, back.face, front.face)
        t = np.where(use_back, -back.t, front.t)
        bary = np.where(use_back[:, None], back.bary, front.bary)
        return Hits(face, t, bary)

    def all_facing_along(self, origins: np.ndarray, direction: np.ndarray,
                         max_hits: int = 8) -> list[Hits]:
        """Every front-facing hit along rays that travel along ``direction`` (the viewing
        direction), in order: a depth peel. Returns up to ``max_hits`` layers of hits, each
        with ``t`` measured from ``origins``.
        """
        n = len(origins)
        dirs = np.broadcast_to(np.asarray(direction, np.float64), (n, 3))
        org = np.asarray(origins, np.float64).copy()
        travelled = np.zeros(n)
        todo = np.arange(n)
        peel: list[Hits] = []
        for _ in range(max_hits * 2):
            if todo.size == 0 or len(peel) >= max_hits:
                break
            hits = self.first_hits(org[todo], dirs[todo])
            found = hits.hit
            idx = todo[found]
            face = hits.face[found]
            facing = np.einsum("ij,ij->i", self.normals[face], dirs[idx]) < 0
            layer = Hits.empty(n)
            take = idx[facing]
            layer.face[take] = face[facing]
            layer.t[take] = travelled[take] + hits.t[found][facing]
            layer.bary[take] = hits.bary[found][facing]
            if take.size:
                peel.append(layer)
            step = hits.t[found] + self.eps
            travelled[idx] += step
            org[idx] += dirs[idx] * step[:, None]
            todo = idx
        return peel
