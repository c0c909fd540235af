"""The independent judge of a stack (DESIGN section 5): render it, ray-cast the mesh, compare.

Everything here works in stack coordinates (millimetres; x along image columns, y along rows
(down), z from the viewer into the stack; pixel (r, c) of layer k is centred at
``((c + 0.5) p, (r + 0.5) p, z_k)``). A view (theta, phi) in degrees, *inside the medium*, is the
unit direction ``d = (sin th cos ph, sin th sin ph, cos th)`` travelling into the stack. Output
pixel (r, c) of a view is the ray that crosses the front plane ``z = z_0`` at that pixel's centre
and travels along d; at layer k it is at ``(x, y) + (z_k - z_0) tan(th) (cos ph, sin ph)``.

The mesh renderer uses trimesh's Embree intersector directly and is deliberately independent of
the pipeline's own caster, so that a bug there cannot hide itself here.

Public objects
--------------
view_direction
    Unit direction of a view.
composite_stack
    Over-composite the layers along the rays of a view (nearest-pixel sampling).
render_mesh
    First-hit albedo of the mesh along the same rays.
band_px
    Width of the silhouette band left out of crack and ghost counts.
ViewScore, score_view, score_stack
    Cracks, ghosts and CIEDE2000 colour error per view.
mesh_in_stack_coordinates
    A source mesh moved into stack millimetres with the stack's ``model_to_stack``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from fab.colour import delta_e_2000, linear_to_srgb
from fab.mesh import ColoredMesh, sample_albedo
from fab.stack import Stack

__all__ = [
    "view_direction", "layer_offsets", "overlap_slices", "composite_stack", "render_mesh",
    "band_px", "silhouette_bands", "ViewScore", "score_view", "score_stack",
    "mesh_in_stack_coordinates", "DEFAULT_VIEWS",
]

#: The views :func:`score_stack` judges by default: straight on, then 30 and 40 degrees at four
#: azimuths (degrees inside the medium).
DEFAULT_VIEWS = ((0, 0), (30, 0), (30, 90), (30, 180), (30, 270),
                 (40, 0), (40, 90), (40, 180), (40, 270))


def view_direction(theta_deg: float, phi_deg: float) -> np.ndarray:
    """Unit direction of the view (theta, phi), travelling into the stack.

    Parameters
    ----------
    theta_deg : float
        Angle from the principal direction +z, degrees inside the medium (0 = straight on).
    phi_deg : float
        Azimuth from +x (image columns) towards +y (image rows, down), degrees.

    Returns
    -------
    (3,) float64
        ``(sin th cos ph, sin th sin ph, cos th)``.
    """
    th, ph = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])


def layer_offsets(z_mm, pitch_mm: float, theta_deg: float, phi_deg: float) -> np.ndarray:
    """(L, 2) int: (row, col) offset of the layer pixel each output pixel samples, per layer.

    The ray of output pixel (r, c) crosses layer k at column coordinate ``c + 0.5 + s_x`` (in
    pixels), so its nearest pixel is ``c + floor(0.5 + s_x)``: a whole-image integer shift. The
    shift is rounded to 1e-9 px first so that values a hair off a half-integer are stable.
    """
    z = np.asarray(z_mm, dtype=np.float64)
    th, ph = math.radians(theta_deg), math.radians(phi_deg)
    reach = (z - z[0]) * math.tan(th) / float(pitch_mm)
    s = np.stack([reach * math.sin(ph), reach * math.cos(ph)], axis=1)  # (rows, cols)
    return np.floor(0.5 + np.round(s, 9)).astype(np.int64)


def overlap_slices(n: int, shift: int) -> tuple[slice, slice] | None:
    """Slices (output, layer) along one axis where output index i samples layer index i + shift."""
    lo, hi = max(0, -shift), min(n, n - shift)
    if hi <= lo:
        return None
    return slice(lo, hi), slice(lo + shift, hi + shift)


def composite_stack(rgba: np.ndarray, z_mm, pitch_mm: float, theta_deg: float,
                    phi_deg: float) -> np.ndarray:
    """Render a stack as seen along the view (theta, phi).

    Each output ray is walked front to back through the layer planes; at each plane the layer is
    sampled by nearest pixel (printed pixels are squares; outside the image is transparent) and
    composited with the *over* operator in the order the ray meets the layers.

    Parameters
    ----------
    rgba : (L, H, W, 4) float in [0, 1] (uint8 is accepted and scaled)
        Layers front to back: sRGB colour and alpha (ink coverage).
    z_mm : (L,) float
        Depth of each layer plane, mm; ``z_mm[0]`` is the front plane the rays are anchored on.
    pitch_mm : float
        Pixel pitch, mm.
    theta_deg, phi_deg : float
        View direction inside the medium, degrees (see :func:`view_direction`).

    Returns
    -------
    (H, W, 4) float32
        RGB: the composited colour (accumulated premultiplied colour divided by the accumulated
        alpha; 0 where nothing was hit), sRGB. A: accumulated alpha in [0, 1].
    """
    rgba = np.asarray(rgba)
    if rgba.dtype == np.uint8:
        rgba = rgba.astype(np.float32) / 255.0
    elif rgba.dtype != np.float32:
        rgba = rgba.astype(np.float32)
    if rgba.ndim != 4 or rgba.shape[3] != 4:
        raise ValueError(f"expected (L, H, W, 4) layers, got {rgba.shape}")
    n_layers, h, w = rgba.shape[:3]
    if len(z_mm) != n_layers:
        raise ValueError(f"{n_layers} layers but {len(z_mm)} depths")
    if not 0.0 <= theta_deg < 90.0:
        raise ValueError(f"theta {theta_deg} deg: expected 0 <= theta < 90")
    colour = np.zeros((h, w, 3), dtype=np.float32)
    alpha = np.zeros((h, w), dtype=np.float32)
    for k, (dr, dc) in enumerate(layer_offsets(z_mm, pitch_mm, theta_deg, phi_deg)):
        rows, cols = overlap_slices(h, int(dr)), overlap_slices(w, int(dc))
        if rows is None or cols is None:
            continue  # the whole layer lies outside this view's rays
        layer = rgba[k, rows[1], cols[1]]
        a_k = layer[..., 3]
        weight = (1.0 - alpha[rows[0], cols[0]]) * a_k
        colour[rows[0], cols[0]] += weight[..., None] * layer[..., :3]
        alpha[rows[0], cols[0]] += weight
    out = np.empty((h, w, 4), dtype=np.float32)
    np.divide(colour, np.maximum(alpha, 1e-12)[..., None], out=out[..., :3])
    np.minimum(out[..., :3], 1.0, out=out[..., :3])  # rounding can push C / A a hair above 1
    out[..., 3] = np.minimum(alpha, 1.0)
    return out


def render_mesh(mesh_in_stack: ColoredMesh, height: int, width: int, pitch_mm: float,
                z0_mm: float, theta_deg: float, phi_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast the mesh along the rays of a view: the reference a stack is judged against.

    The ray of output pixel (r, c) passes through ``((c + 0.5) p, (r + 0.5) p, z0)`` along
    ``d = view_direction(theta, phi)``; it starts well in front of the mesh's bounding box (moved
    back along -d) so geometry in front of the front plane is seen too. The first hit counts,
    whatever way its face points: that is what a viewer sees.

    Parameters
    ----------
    mesh_in_stack : ColoredMesh
        The mesh in stack millimetres (see :func:`mesh_in_stack_coordinates`).
    height, width : int
        Image size, pixels.
    pitch_mm : float
        Pixel pitch, mm.
    z0_mm : float
        Depth of the front layer plane, mm (0 by the stack contract).
    theta_deg, phi_deg : float
        View direction inside the medium, degrees.

    Returns
    -------
    rgb : (H, W, 3) float32
        ``linear_to_srgb`` of the albedo at the first hit; 0 where the ray misses.
    covered : (H, W) bool
        Where the ray hits the mesh.
    """
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    if not 0.0 <= theta_deg < 90.0:
        raise ValueError(f"theta {theta_deg} deg: expected 0 <= theta < 90")
    d = view_direction(theta_deg, phi_deg)
    rgb = np.zeros((height, width, 3), dtype=np.float32)
    covered = np.zeros((height, width), dtype=bool)
    if len(mesh_in_stack.faces) == 0 or height * width == 0:
        return rgb, covered
    vertices = np.asarray(mesh_in_stack.vertices, dtype=np.float64)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    margin = 1.0 + 0.01 * float(np.linalg.norm(hi - lo))
    back = (max(z0_mm - lo[2], 0.0) + margin) / d[2]  # distance along -d to clear the box
    cols, rows = np.meshgrid(np.arange(width), np.arange(height))
    origins = np.empty((height * width, 3), dtype=np.float64)
    origins[:, 0] = (cols.ravel() + 0.5) * pitch_mm - back * d[0]
    origins[:, 1] = (rows.ravel() + 0.5) * pitch_mm - back * d[1]
    origins[:, 2] = z0_mm - back * d[2]
    directions = np.broadcast_to(d, origins.shape).copy()
    tm = trimesh.Trimesh(vertices, mesh_in_stack.faces, process=False)
    caster = RayMeshIntersector(tm)
    index_tri, index_ray, locations = caster.intersects_id(
        origins, directions, multiple_hits=False, return_locations=True)
    if len(index_ray) == 0:
        return rgb, covered
    bary = trimesh.triangles.points_to_barycentric(tm.triangles[index_tri], locations)
    albedo = sample_albedo(mesh_in_stack, index_tri, np.clip(bary[:, 1:3], 0.0, 1.0))
    rgb.reshape(-1, 3)[index_ray] = linear_to_srgb(albedo)
    covered.reshape(-1)[index_ray] = True
    return rgb, covered


def band_px(spacing_px: float, theta_deg: float) -> int:
    """Width of the silhouette band left out of crack and ghost counts, pixels.

    ``ceil(0.5 * D * tan(theta))`` with D the layer spacing in pixels: the shift half a layer
    spacing causes at that angle, by which any layered approximation may move a silhouette.
    """
    value = 0.5 * float(spacing_px) * math.tan(math.radians(theta_deg))
    return int(math.ceil(round(value, 9)))


def silhouette_bands(covered: np.ndarray, band: int) -> tuple[np.ndarray, np.ndarray]:
    """Erode and dilate a silhouette by a disc of radius ``band`` pixels.

    Equivalent to ``scipy.ndimage.binary_erosion`` / ``binary_dilation`` with the disc
    ``{(i, j): i^2 + j^2 <= band^2}`` as structure (erosion with ``border_value=0``: outside the
    image counts as outside the silhouette), computed with Euclidean distance transforms so the
    cost does not grow with the band.

    Parameters
    ----------
    covered : (H, W) bool
        Mesh silhouette.
    band : int
        Radius, pixels (0: no change).

    Returns
    -------
    eroded, dilated : (H, W) bool
    """
    covered = np.asarray(covered, dtype=bool)
    if band <= 0:
        return covered.copy(), covered.copy()
    if not covered.any():
        return covered.copy(), covered.copy()
    padded = np.pad(covered, 1, constant_values=False)
    eroded = ndimage.distance_transform_edt(padded)[1:-1, 1:-1] > band
    dilated = ndimage.distance_transform_edt(~covered) <= band
    return eroded, dilated


@dataclass
class ViewScore:
    """How a stack fares against its mesh from one direction.

    Attributes
    ----------
    theta_deg, phi_deg : float
        The view, degrees inside the medium.
    object_px : int
        Mesh-covered pixels inside the silhouette eroded by the band.
    cracks : int
        Of those, pixels the stack leaves see-through (alpha below the threshold).
    crack_fraction : float
        ``cracks / object_px`` (NaN when object_px is 0).
    raw_crack_fraction : float
        See-through mesh-covered pixels over all mesh-covered pixels, no band.
    ghosts : int
        Pixels the stack covers outside the silhouette dilated by the band.
    ghost_fraction : float
        ``ghosts / object_px``.
    delta_e_mean, delta_e_median, delta_e_p95 : float
        CIEDE2000 over pixels both the mesh and the stack cover (NaN when there are none).
    band_px : int
        The band used (see :func:`band_px`).
    """

    theta_deg: float
    phi_deg: float
    object_px: int
    cracks: int
    crack_fraction: float
    raw_crack_fraction: float
    ghosts: int
    ghost_fraction: float
    delta_e_mean: float
    delta_e_median: float
    delta_e_p95: float
    band_px: int = 0


def _ratio(num: int, den: int) -> float:
    return float(num) / float(den) if den else float("nan")


def score_view(stack_rgba: np.ndarray, z_mm, pitch_mm: float, mesh_in_stack: ColoredMesh,
               theta_deg: float, phi_deg: float,
               alpha_threshold: float = 0.5, min_band_px: int = 0) -> tuple[ViewScore, dict]:
    """Judge a stack from one direction against the mesh it approximates (DESIGN section 5).

    A crack is a pixel the mesh covers and the stack leaves see-through (alpha below
    ``alpha_threshold``), counted inside the silhouette eroded by :func:`band_px` (a disc, see
    :func:`silhouette_bands`); a ghost is a pixel the stack covers (alpha at or above the
    threshold) outside the silhouette dilated by the same disc. The band uses the mean layer
    spacing of ``z_mm`` in pixels.

    Parameters
    ----------
    stack_rgba : (L, H, W, 4) float in [0, 1]
        Layers front to back (sRGB colour, alpha coverage).
    z_mm : (L,) float
        Layer depths, mm.
    pitch_mm : float
        Pixel pitch, mm.
    mesh_in_stack : ColoredMesh
        The mesh in stack millimetres.
    theta_deg, phi_deg : float
        View direction inside the medium, degrees.
    alpha_threshold : float
        Stack alpha from which a pixel counts as covered.
    min_band_px : int
        Smallest band, pixels: 1 for layers area-averaged onto a coarser grid, where a silhouette
        cell cut by the edge may fall either side of the threshold.

    Returns
    -------
    score : ViewScore
    images : dict
        ``"stack"`` (H, W, 4) float32 composite; ``"mesh"`` (H, W, 3) float32 sRGB;
        ``"covered"``, ``"cracks"``, ``"ghosts"`` (H, W) bool; ``"delta_e"`` (H, W) float32
        CIEDE2000, NaN where not both cover.
    """
    stack_rgba = np.asarray(stack_rgba)
    h, w = stack_rgba.shape[1:3]
    z = np.asarray(z_mm, dtype=np.float64)
    image = composite_stack(stack_rgba, z, pitch_mm, theta_deg, phi_deg)
    mesh_rgb, covered = render_mesh(mesh_in_stack, h, w, pitch_mm, float(z[0]), theta_deg,
                                    phi_deg)
    spacing_px = float(np.mean(np.diff(z))) / pitch_mm if z.size > 1 else 0.0
    band = max(band_px(spacing_px, theta_deg), int(min_band_px))
    eroded, dilated = silhouette_bands(covered, band)
    shown = image[..., 3] >= alpha_threshold
    cracks = eroded & ~shown
    ghosts = shown & ~dilated
    both = covered & shown
    delta_e = np.full((h, w), np.nan, dtype=np.float32)
    if both.any():
        de = np.asarray(delta_e_2000(image[..., :3][both], mesh_rgb[both]), dtype=np.float32)
        delta_e[both] = de
        stats = (float(np.mean(de)), float(np.median(de)), float(np.percentile(de, 95)))
    else:
        stats = (float("nan"),) * 3
    object_px = int(eroded.sum())
    score = ViewScore(
        theta_deg=float(theta_deg), phi_deg=float(phi_deg), object_px=object_px,
        cracks=int(cracks.sum()), crack_fraction=_ratio(int(cracks.sum()), object_px),
        raw_crack_fraction=_ratio(int((covered & ~shown).sum()), int(covered.sum())),
        ghosts=int(ghosts.sum()), ghost_fraction=_ratio(int(ghosts.sum()), object_px),
        delta_e_mean=stats[0], delta_e_median=stats[1], delta_e_p95=stats[2], band_px=band)
    images = {"stack": image, "mesh": mesh_rgb, "covered": covered, "cracks": cracks,
              "ghosts": ghosts, "delta_e": delta_e}
    return score, images


def score_stack(stack: Stack, mesh_in_stack: ColoredMesh, views=DEFAULT_VIEWS,
                alpha_threshold: float = 0.5) -> list[ViewScore]:
    """:func:`score_view` for each (theta, phi) in ``views`` (degrees, used as given).

    Parameters
    ----------
    stack : Stack
    mesh_in_stack : ColoredMesh
        The mesh in stack millimetres (see :func:`mesh_in_stack_coordinates`).
    views : sequence of (theta_deg, phi_deg)
    alpha_threshold : float

    Returns
    -------
    list of ViewScore
        In the order of ``views``.
    """
    rgba = stack.rgba_float()
    return [score_view(rgba, stack.z_mm, stack.pixel_pitch_mm, mesh_in_stack, float(t), float(p),
                       alpha_threshold)[0]
            for t, p in views]


def mesh_in_stack_coordinates(stack: Stack, mesh: ColoredMesh) -> ColoredMesh:
    """The source mesh (model coordinates) moved into stack millimetres by ``model_to_stack``."""
    return mesh.transformed(np.asarray(stack.model_to_stack, dtype=np.float64))
