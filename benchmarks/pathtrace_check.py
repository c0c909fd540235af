"""Size the second-order optics of a real stack against a path tracer (Mitsuba 3), DESIGN 4.8.

The first-order model (:func:`fab.appearance.lit.lit_fraction`) says the room light reaching ink
pixel x of layer k is the fraction E_k(x) of the cosine-weighted critical cone that gets past
every layer in front. This script path-traces the same stack as it is built, measures E per ink
pixel, compares it with the model, and sizes what the model leaves out, each as a change in mean E
and in the look (:func:`fab.appearance.look.render_look`, CIEDE2000):

a. inter-reflections between layers: two-sided white ink against ink whose back is black;
b. Fresnel at the slab faces: dielectric against faces that refract but never reflect (split
   into the light the faces reflect back and the angle-dependent loss of the light they pass);
c. light trapped by total internal reflection: ink planes embedded in one solid block;
d. the acetate film as its own thin dielectric sheet instead of ink straight on the tile.

Scene (millimetres, x along columns, y along rows, z into the stack; tile centred on the z axis):
the stack in a black open-front box (black walls at the tile edges, black behind), lit by a
constant environment emitter of radiance 1, so the room is a uniform diffuse front hemisphere in
air. Layer k's ink is a rectangle at z_k = k * spacing facing the room, with a `mask` BSDF whose
opacity is the layer's alpha (nearest filter: one square per print pixel) over a white diffuse
BSDF of albedo ``--albedo``. Its tile is a dielectric slab just behind it.

Measurement: for every fully inked pixel of layer k, rays start in the air gap 0.01 mm in front of
the ink, at jittered points inside the pixel, looking straight at it; the path integrator's
radiance along them is the ink's outgoing radiance, albedo / pi times its irradiance. E_pt is that
divided by the same measurement with no ink on the layers in front (same scene otherwise), so the
light the slabs lose on the way in, common to both, cancels, as it does in the model. Each
pixel's standard error comes from its own samples.

Run: ``python benchmarks/pathtrace_check.py --out DIR [--resolution 128] [--spp 2048]``. Needs
``pip install -e '.[pathtrace]'``; the llvm variant needs a libLLVM >= 16 (Debian 12:
``apt-get install libllvm19``; the script points drjit at the newest one it finds). Writes only
into ``--out`` (default: a new temporary folder): ``pathtrace_report.md``, PNGs and the raw arrays.
"""

from __future__ import annotations

import argparse
import glob
import math
import os
import re
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from bench_surface import machine, write_atomic

ROOT = Path(__file__).resolve().parents[1]
SPOT = ROOT / "examples" / "spot" / "spot_triangulated.obj"
GAP_MM = 0.02          # thin air gap between ink and glass or between two sheets (ray offsets ~5e-3 mm)
CAMERA_MM = 0.01       # measuring rays start this far in front of the ink plane
FILM_IOR = 1.48        # acetate (the tile profile's note)
BACKDROP_MM = 2.0      # black backdrop this far behind the last tile
LLVM_MIN_MAJOR = 16    # drjit's llvm backend hits "Cannot select: fmaximum" with LLVM 14 and 15


# --------------------------------------------------------------------------------------- variants

@dataclass(frozen=True)
class Variant:
    """One way of building (or idealising) the stack in the path tracer.

    Attributes
    ----------
    name : str
    layout : str
        ``"slabs"``: separate tiles, ink in the air gap on each tile's front face; ``"film"``: the
        same with the acetate film as its own dielectric sheet between ink and tile; ``"block"``:
        one solid block with the ink planes embedded.
    interface : str
        ``"fresnel"``: dielectric faces; ``"no-reflection"``: dielectric whose reflected part is
        discarded (the loss stays); ``"clear"``: faces that refract and never reflect (TIR kept).
    ink_back : str
        ``"white"``: the underbase is white seen from behind too; ``"black"``: the back absorbs.
    description : str
    front : str
        ``"white"``: the ink's front is white (albedo ``--albedo``); ``"printed"``: the printed
        colour over the white (albedo times the layer's linear colour, floored at 0.02).
    """

    name: str
    layout: str
    interface: str
    ink_back: str
    description: str
    front: str = "white"


VARIANTS = {v.name: v for v in [
    Variant("slabs", "slabs", "fresnel", "white",
            "the real stack: separate slabs, Fresnel faces, ink white on both sides (full path tracing)"),
    Variant("one-sided", "slabs", "fresnel", "black", "as slabs, ink back black: no diffuse inter-reflection"),
    Variant("no-reflection", "slabs", "no-reflection", "white",
            "as slabs, the light the faces reflect is discarded (their loss stays)"),
    Variant("clear", "slabs", "clear", "white", "as slabs, faces refract without reflecting or losing light"),
    Variant("first-order", "slabs", "clear", "black",
            "clear faces and black ink backs: what the first-order model assumes, path traced"),
    Variant("film", "film", "fresnel", "white", "as slabs, the acetate film (n 1.48) a sheet of its own behind the ink"),
    Variant("block", "block", "fresnel", "white", "one solid block, ink planes embedded in the glass"),
    Variant("coloured", "slabs", "fresnel", "white",
            "as slabs, the ink fronts carry the printed colours (white underbase behind)", "printed"),
]}

#: (label, variant with the effect, variant without it, what it measures); "model" is the first-order model
EFFECTS = [
    ("a", "slabs", "one-sided", "inter-reflections (white ink backs), Fresnel faces"),
    ("a'", "clear", "first-order", "inter-reflections, clear faces"),
    ("a col", "coloured", "one-sided", "inter-reflections, printed colours on the ink fronts"),
    ("b", "slabs", "clear", "Fresnel at the faces, with inter-reflections"),
    ("b'", "one-sided", "first-order", "Fresnel at the faces, no inter-reflections"),
    ("b1", "slabs", "no-reflection", "the light the faces reflect"),
    ("b2", "no-reflection", "clear", "the loss of the light the faces pass"),
    ("c", "block", "slabs", "one solid block (TIR-trapped light) instead of slabs"),
    ("d", "film", "slabs", "film as its own sheet instead of ink on the tile"),
    ("all", "slabs", "first-order", "everything the model leaves out"),
    ("geom", "first-order", "model", "the model's own approximations (air gaps, sampling)"),
    ("total", "slabs", "model", "path traced stack against the model"),
]


@dataclass
class StackCase:
    """A real stack and the tile it is built on.

    Attributes
    ----------
    alpha : (L, H, W) float32
        Coverage per layer (the pipeline's projection; binary here).
    colour : (L, H, W, 3) float32
        Linear RGB printed per layer (corrections off: the mesh albedo).
    albedo_view : (H, W, 3) float32
        Linear RGB of the mesh seen straight on; ``covered`` (H, W) bool where it is hit.
    z_mm : (L,) float64
    pitch_mm, tile_mm, film_mm, ior : float
        Pixel pitch, tile thickness, film thickness, refractive index of the tile.
    airlight : fab.absorption.AirlightModel
    """

    alpha: np.ndarray
    colour: np.ndarray
    albedo_view: np.ndarray
    covered: np.ndarray
    z_mm: np.ndarray
    pitch_mm: float
    tile_mm: float
    film_mm: float
    ior: float
    airlight: object
    seconds: float = 0.0

    @property
    def width_mm(self) -> float:
        return self.alpha.shape[2] * self.pitch_mm

    @property
    def height_mm(self) -> float:
        return self.alpha.shape[1] * self.pitch_mm

    @property
    def back_mm(self) -> float:
        """Depth of the last tile's back face, mm."""
        return float(self.z_mm[-1]) + GAP_MM + self.tile_mm


def make_stack(mesh_path: Path, view: str, resolution: int, layers: int, tile_name: str) -> StackCase:
    """Run the project's surface pipeline (corrections off) and keep what the study needs."""
    from fab.absorption import AirlightModel
    from fab.colour import srgb_to_linear
    from fab.evaluate import render_mesh
    from fab.exchange.mesh_files import load_mesh
    from fab.surface.pipeline import SurfaceOptions, compute_surface_layers, place_surface
    from fab.placement import parse_view
    from profiles import load_tile

    t0 = time.perf_counter()
    tile = load_tile(tile_name)
    placed = place_surface(load_mesh(mesh_path), parse_view(view), tile, layers, resolution)
    g = placed.geometry
    result = compute_surface_layers(placed.mesh, g, SurfaceOptions(shadow_correction=False, absorption=False))
    srgb, covered = render_mesh(placed.mesh, g.height_px, g.width_px, g.pixel_pitch_mm, 0.0, 0.0, 0.0)
    return StackCase(np.asarray(result.projection.alpha, np.float32),
                     np.asarray(result.projection.albedo, np.float32), srgb_to_linear(srgb), covered,
                     np.asarray(g.z_mm, np.float64), float(g.pixel_pitch_mm), float(tile.thickness_mm),
                     float(tile.film_thickness_mm), float(tile.refractive_index),
                     AirlightModel.from_profile(tile.airlight), time.perf_counter() - t0)


# --------------------------------------------------------------------------------------- mitsuba

def newest_llvm(minimum: int = LLVM_MIN_MAJOR) -> str | None:
    """Path of the system libLLVM with the highest major version >= ``minimum``, or None."""
    best, best_major = None, minimum - 1
    for path in glob.glob("/usr/lib/*/libLLVM*.so*") + glob.glob("/usr/lib/llvm-*/lib/libLLVM*.so*"):
        m = re.search(r"libLLVM(?:-(\d+)|\.so\.(\d+))", os.path.basename(path))
        major = int(next(g for g in m.groups() if g)) if m else -1
        if major > best_major:
            best, best_major = path, major
    return best


def load_mitsuba(variant: str, threads: int):
    """Import mitsuba with ``variant`` and ``threads`` worker threads; register the clear BSDF.

    Returns
    -------
    mi, dr : modules
    """
    if variant.startswith("llvm") and "DRJIT_LIBLLVM_PATH" not in os.environ:
        path = newest_llvm()
        if path:
            os.environ["DRJIT_LIBLLVM_PATH"] = path
    import drjit as dr
    import mitsuba as mi

    mi.set_variant(variant)
    dr.set_thread_count(int(threads))
    register_clear_bsdf(mi, dr)
    return mi, dr


def register_clear_bsdf(mi, dr) -> None:
    """Register ``clear``: a smooth interface that refracts with transmittance 1 (no Fresnel
    reflection, no loss) and reflects only under total internal reflection."""

    class ClearInterface(mi.BSDF):
        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            self.eta = float(props.get("int_ior", 1.5)) / float(props.get("ext_ior", 1.0))
            both = mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide
            self.m_components = [mi.BSDFFlags.DeltaReflection | both, mi.BSDFFlags.DeltaTransmission | both]
            self.m_flags = self.m_components[0] | self.m_components[1]

        def sample(self, ctx, si, sample1, sample2, active=True):
            _, cos_t, eta_it, eta_ti = mi.fresnel(mi.Frame3f.cos_theta(si.wi), mi.Float(self.eta))
            tir = cos_t == 0.0
            bs = mi.BSDFSample3f()
            bs.pdf = mi.Float(1.0)
            bs.eta = dr.select(tir, 1.0, eta_it)
            bs.wo = dr.select(tir, mi.reflect(si.wi), mi.refract(si.wi, cos_t, eta_ti))
            bs.sampled_component = dr.select(tir, mi.UInt32(0), mi.UInt32(1))
            bs.sampled_type = dr.select(tir, mi.UInt32(+mi.BSDFFlags.DeltaReflection),
                                        mi.UInt32(+mi.BSDFFlags.DeltaTransmission))
            radiance = ctx.mode == mi.TransportMode.Radiance  # solid-angle compression, as `dielectric`
            scale = dr.select(tir, 1.0, dr.square(eta_ti)) if radiance else mi.Float(1.0)
            return bs, mi.Spectrum(scale)

        def eval(self, ctx, si, wo, active=True):
            return mi.Spectrum(0.0)

        def pdf(self, ctx, si, wo, active=True):
            return mi.Float(0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            return mi.Spectrum(0.0), mi.Float(0.0)

        def to_string(self):
            return f"ClearInterface[eta={self.eta}]"

    mi.register_bsdf("clear", lambda props: ClearInterface(props))


def rectangle(mi, centre, u, v, bsdf: dict) -> dict:
    """A Mitsuba rectangle centred at ``centre`` (mm) spanning +-u and +-v (half-extent vectors,
    orthogonal), normal along u x v; texture u runs along +u, texture v along +v."""
    u, v = np.asarray(u, np.float64), np.asarray(v, np.float64)
    n = np.cross(u, v)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = u, v, n / np.linalg.norm(n), centre
    return {"type": "rectangle", "to_world": mi.ScalarTransform4f(m.tolist()), "bsdf": bsdf}


def diffuse(value: float) -> dict:
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": float(value)}}


def interface_bsdf(interface: str, ior: float) -> dict:
    """BSDF of a glass face (normal pointing out of the glass) for a variant's ``interface``."""
    if interface == "clear":
        return {"type": "clear", "int_ior": ior, "ext_ior": 1.0}
    bsdf = {"type": "dielectric", "int_ior": ior, "ext_ior": 1.0}
    if interface == "no-reflection":
        bsdf["specular_reflectance"] = 0.0
    elif interface != "fresnel":
        raise ValueError(f"unknown interface {interface!r}")
    return bsdf


def texture(mi, image: np.ndarray) -> dict:
    """Bitmap texture of an (H, W) or (H, W, 3) print-grid image on an ink rectangle.

    Nearest filter, so each print pixel is a square. The bitmap is stored bottom row first
    because the ink rectangle's texture v runs towards -y (towards row 0), which keeps its
    normal facing the room."""
    image = np.asarray(image, np.float32)
    image = image[..., None] if image.ndim == 2 else image
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(image[::-1])), "filter_type": "nearest",
            "wrap_mode": "clamp", "raw": True}


def ink_bsdf(mi, alpha_k: np.ndarray, albedo: float, back: str, colour_k: np.ndarray | None = None) -> dict:
    """Mask BSDF of one layer's ink: opacity = alpha, diffuse in front (white of ``albedo``, or
    ``albedo`` times ``colour_k`` (H, W, 3) linear when given); behind white or black (``back``)."""
    if colour_k is None:
        front = diffuse(albedo)
    else:
        front = {"type": "diffuse", "reflectance": texture(mi, albedo * np.clip(colour_k, 0.02, 1.0))}
    behind = diffuse(albedo if back == "white" else 0.0)
    return {"type": "mask", "bsdf": {"type": "twosided", "bsdf": front, "bsdf2": behind},
            "opacity": texture(mi, alpha_k)}


def glass_spans(variant: Variant, case: StackCase) -> list[tuple[float, float, float]]:
    """(z_front, z_back, index) of every piece of glass or film, mm, front to back."""
    z, t = case.z_mm, case.tile_mm
    if variant.layout == "slabs":
        return [(zk + GAP_MM, zk + GAP_MM + t, case.ior) for zk in z]
    if variant.layout == "block":
        return [(float(z[0]) + GAP_MM, case.back_mm, case.ior)]
    if variant.layout == "film":
        film = case.film_mm - 3 * GAP_MM  # film + three thin air gaps fill the film's share of the spacing
        if film <= 0:
            raise ValueError("the film variant needs a film thicker than three gaps")
        out = []
        for zk in z:
            out.append((zk + GAP_MM, zk + GAP_MM + film, FILM_IOR))
            out.append((zk + 2 * GAP_MM + film, zk + 2 * GAP_MM + film + t, case.ior))
        return out
    raise ValueError(f"unknown layout {variant.layout!r}")


def enclosure(mi, case: StackCase) -> dict:
    """Black walls at the tile edges from the front ink plane to a black backdrop behind."""
    hw, hh = case.width_mm / 2, case.height_mm / 2
    zb = case.back_mm + BACKDROP_MM
    half_d, zc = zb / 2, zb / 2
    black = {"type": "twosided", "bsdf": diffuse(0.0)}
    walls = {"wall_px": ((hw, 0, zc), (0, hh, 0), (0, 0, half_d)),
             "wall_nx": ((-hw, 0, zc), (0, -hh, 0), (0, 0, half_d)),
             "wall_py": ((0, hh, zc), (0, 0, half_d), (hw, 0, 0)),
             "wall_ny": ((0, -hh, zc), (0, 0, half_d), (-hw, 0, 0)),
             "backdrop": ((0, 0, zb), (hw, 0, 0), (0, -hh, 0))}
    return {name: rectangle(mi, c, u, v, black) for name, (c, u, v) in walls.items()}


def scene_dict(mi, variant: Variant, case: StackCase, albedo: float, max_depth: int, rr_depth: int) -> dict:
    """The whole Mitsuba scene of one variant (no sensor: rays are made by :func:`measure`)."""
    hw, hh = case.width_mm / 2, case.height_mm / 2
    scene = {"type": "scene",
             "integrator": {"type": "path", "max_depth": int(max_depth), "rr_depth": int(rr_depth)},
             "room": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}}}
    scene.update(enclosure(mi, case))
    for k, zk in enumerate(case.z_mm):  # normal -z (towards the room): u = +x, v = -y
        colour = case.colour[k] if variant.front == "printed" else None
        scene[f"ink{k}"] = rectangle(mi, (0, 0, zk), (hw, 0, 0), (0, -hh, 0),
                                     ink_bsdf(mi, case.alpha[k], albedo, variant.ink_back, colour))
    for i, (z0, z1, n) in enumerate(glass_spans(variant, case)):
        face = interface_bsdf(variant.interface, n)
        scene[f"glass{i}_front"] = rectangle(mi, (0, 0, z0), (hw, 0, 0), (0, -hh, 0), face)
        scene[f"glass{i}_back"] = rectangle(mi, (0, 0, z1), (hw, 0, 0), (0, hh, 0), face)
    return scene


# --------------------------------------------------------------------------------------- measuring

def check_registration(mi, dr, scene, case: StackCase) -> int:
    """Number of (layer, pixel) whose ink opacity in the scene differs from alpha at the pixel
    centre (0 when every ink bitmap is placed and oriented right)."""
    h, w = case.alpha.shape[1:]
    rows, cols = np.mgrid[0:h, 0:w]
    x = mi.Float(((cols.ravel() + 0.5) * case.pitch_mm - case.width_mm / 2).astype(np.float32))
    y = mi.Float(((rows.ravel() + 0.5) * case.pitch_mm - case.height_mm / 2).astype(np.float32))
    bad = 0
    for k, zk in enumerate(case.z_mm):
        ray = mi.Ray3f(mi.Point3f(x, y, float(zk - CAMERA_MM)), mi.Vector3f(0, 0, 1))
        si = scene.ray_intersect(ray)
        opacity = 1.0 - si.bsdf().eval_null_transmission(si)[0]
        hit_ink = dr.abs(si.t - CAMERA_MM) < 1e-4
        seen = np.where(np.array(hit_ink), np.array(opacity), -1.0).reshape(h, w)
        bad += int(np.count_nonzero(np.abs(seen - case.alpha[k]) > 1e-3))
    return bad


def measure(mi, scene, case: StackCase, k: int, rows: np.ndarray, cols: np.ndarray, spp: int,
            seed: int, max_lanes: int = 1 << 22) -> tuple[np.ndarray, np.ndarray]:
    """Outgoing radiance of layer k's ink towards the room at the given pixels.

    Parameters
    ----------
    rows, cols : (P,) int
        Print pixels (fully inked on layer k).
    spp : int
        Paths per pixel, each from a uniformly jittered point of the pixel, straight at the ink.
    seed : int
        Seed of the first chunk (the next chunks use the next seeds).
    max_lanes : int
        Paths traced at once.

    Returns
    -------
    mean, se : (P, 3) float64
        Radiance per RGB channel (room radiance = 1) and its standard error from the samples.
    """
    integrator = scene.integrator()
    per_chunk = max(1, max_lanes // spp)
    mean, se = np.empty((rows.size, 3)), np.empty((rows.size, 3))
    for i, start in enumerate(range(0, rows.size, per_chunk)):
        r, c = rows[start:start + per_chunk], cols[start:start + per_chunk]
        n = r.size * spp
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed + i, n)
        jitter = sampler.next_2d()
        x = mi.Float((np.repeat(c, spp) * case.pitch_mm - case.width_mm / 2).astype(np.float32))
        y = mi.Float((np.repeat(r, spp) * case.pitch_mm - case.height_mm / 2).astype(np.float32))
        origin = mi.Point3f(x + jitter.x * case.pitch_mm, y + jitter.y * case.pitch_mm,
                            float(case.z_mm[k] - CAMERA_MM))
        spec, _, _ = integrator.sample(scene, sampler, mi.Ray3f(origin, mi.Vector3f(0, 0, 1)))
        v = np.asarray(np.array(spec), np.float64).reshape(3, r.size, spp).transpose(1, 2, 0)  # one kernel
        mean[start:start + r.size] = v.mean(axis=1)
        se[start:start + r.size] = v.std(axis=1, ddof=1) / math.sqrt(spp)
    return mean, se


@dataclass
class PathTraced:
    """Path-traced lit fraction of one variant.

    Attributes
    ----------
    lit_rgb : (L, H, W, 3) float64
        E_pt per RGB channel at fully inked pixels (NaN elsewhere); layer 0 is 1 by construction.
        The channels differ only where the ink fronts are coloured.
    se : (L, H, W) float64
        Standard error of ``lit`` (bound for independent estimates; NaN off the ink).
    clear : (L, H, W) float64
        The reference (nothing in front) over the ink's front albedo, channel mean: the light a
        bare ink of layer k gets, relative to the room (NaN off the ink).
    seconds : float
    """

    lit_rgb: np.ndarray
    se: np.ndarray
    clear: np.ndarray
    seconds: float = 0.0

    @property
    def lit(self) -> np.ndarray:
        """(L, H, W) float64: E_pt, mean over the channels."""
        return self.lit_rgb.mean(axis=-1)

    @classmethod
    def from_model(cls, lit: np.ndarray, mask: np.ndarray) -> "PathTraced":
        """The model's lit fraction (L, H, W) in the same form (NaN off ``mask``, no noise)."""
        lit = np.where(mask, np.asarray(lit, np.float64), np.nan)
        return cls(np.repeat(lit[..., None], 3, axis=-1), np.where(mask, 0.0, np.nan), np.full(lit.shape, np.nan))


def set_opacity(mi, params, k: int, alpha_k: np.ndarray) -> None:
    """Replace layer k's ink opacity in a traversed scene (same layout as :func:`ink_bsdf`)."""
    key = f"ink{k}.bsdf.opacity.data"
    params[key] = mi.TensorXf(np.ascontiguousarray(np.asarray(alpha_k, np.float32)[::-1, :, None]))
    params.update()


def path_trace(mi, variant: Variant, case: StackCase, spp: int, albedo: float, max_depth: int,
               rr_depth: int, seed: int = 1, log=None) -> PathTraced:
    """E_pt for every fully inked pixel of every layer of one variant.

    For layer k the ink is measured twice with the same seeds: in the stack as it is, and with
    the inks of layers 0..k-1 made fully transparent (nothing in front); E_pt is their ratio.
    """
    t0 = time.perf_counter()
    mi_scene = mi.load_dict(scene_dict(mi, variant, case, albedo, max_depth, rr_depth))
    params = mi.traverse(mi_scene)
    shape = case.alpha.shape
    lit, se, clear = np.full(shape + (3,), np.nan), np.full(shape, np.nan), np.full(shape, np.nan)
    for k in range(shape[0]):
        rows, cols = np.nonzero(case.alpha[k] >= 0.999)
        if rows.size == 0:
            continue
        full, full_se = measure(mi, mi_scene, case, k, rows, cols, spp, seed + 1000 * k)
        for j in range(k):
            set_opacity(mi, params, j, np.zeros_like(case.alpha[j]))
        ref, ref_se = measure(mi, mi_scene, case, k, rows, cols, spp, seed + 1000 * k) if k else (full, full_se)
        for j in range(k):
            set_opacity(mi, params, j, case.alpha[j])
        ratio = full / ref
        se_rgb = np.hypot(full_se, ratio * ref_se) / ref  # first order in the two errors
        lit[k, rows, cols] = 1.0 if k == 0 else ratio
        se[k, rows, cols] = 0.0 if k == 0 else np.sqrt(np.mean(se_rgb ** 2, axis=1))
        front = albedo * (np.clip(case.colour[k, rows, cols], 0.02, 1.0) if variant.front == "printed" else 1.0)
        clear[k, rows, cols] = np.mean(ref / front, axis=1)
        if log:
            log(f"  {variant.name} layer {k}: {rows.size} px, E_pt {np.mean(lit[k, rows, cols]):.3f}, "
                f"{time.perf_counter() - t0:.0f} s")
    return PathTraced(lit, se, clear, time.perf_counter() - t0)


# --------------------------------------------------------------------------------------- comparing

def model_lit(case: StackCase) -> np.ndarray:
    """(L, H, W) float32: the first-order lit fraction of the stack (the project's fast model)."""
    from fab.appearance.cone import critical_angle_rad
    from fab.appearance.lit import lit_fraction

    return lit_fraction(case.alpha, case.z_mm, case.pitch_mm, critical_angle_rad(case.ior)).resampled()


def brute_lit(case: StackCase, per_side: int = 64) -> np.ndarray:
    """(L, H, W) float64: the same integral by brute force at the fully inked pixels (NaN elsewhere)."""
    from fab.appearance.cone import critical_angle_rad
    from fab.appearance.lit_reference import lit_fraction_reference

    out = np.full(case.alpha.shape, np.nan)
    for k in range(case.alpha.shape[0]):
        rows, cols = np.nonzero(case.alpha[k] >= 0.999)
        out[k, rows, cols] = lit_fraction_reference(case.alpha, case.z_mm, case.pitch_mm,
                                                    critical_angle_rad(case.ior), k, rows, cols, per_side)
    return out


def corr(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of two (N,) arrays (NaN when either is constant or N < 3)."""
    if a.size < 3 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def compare(pt: np.ndarray, se: np.ndarray, model: np.ndarray, mask: np.ndarray) -> dict:
    """Path traced against model over ``mask``.

    Parameters
    ----------
    pt, se, model : (N,) or any shape like ``mask``
    mask : bool, same shape

    Returns
    -------
    dict
        ``n``, ``model``, ``pt`` (means), ``se_mean`` (standard error of the pt mean), ``se_px``
        (median per-pixel se), ``diff`` (mean pt - model), ``ratio`` (mean pt / mean model),
        ``ratio_px`` (median per-pixel ratio where model > 0.02), ``corr``, ``corr_ceiling``
        (the correlation noise alone would allow), ``rms``, ``p95`` (of |pt - model|).
    """
    p, s, m = pt[mask], se[mask], model[mask]
    n = int(p.size)
    if n == 0:
        return {"n": 0}
    d = p - m
    var = float(np.var(p))
    ceiling = math.sqrt(max(0.0, 1.0 - float(np.mean(s ** 2)) / var)) if var > 0 else float("nan")
    ok = m > 0.02
    return {"n": n, "model": float(m.mean()), "pt": float(p.mean()),
            "se_mean": float(math.sqrt(np.sum(s ** 2)) / n), "se_px": float(np.median(s)),
            "diff": float(d.mean()), "ratio": float(p.mean() / m.mean()) if m.mean() > 0 else float("nan"),
            "ratio_px": float(np.median(p[ok] / m[ok])) if ok.any() else float("nan"),
            "corr": corr(p, m), "corr_ceiling": ceiling, "rms": float(np.sqrt(np.mean(d ** 2))),
            "p95": float(np.percentile(np.abs(d), 95))}


def fill_fit(pt: np.ndarray, model: np.ndarray, mask: np.ndarray) -> dict:
    """Least-squares fit of a uniform fill, ``E_pt ~ E + beta (1 - E)``, over ``mask``.

    The simplest way the first-order model could grow inter-reflections: a fixed share ``beta``
    of the light a pixel misses comes back from the ink around it.

    Returns
    -------
    dict
        ``beta``, ``rms_before`` (of E_pt - E), ``rms_after`` (of the fit's residual).
    """
    p, e = pt[mask], model[mask]
    gap = 1.0 - e
    beta = float(np.sum((p - e) * gap) / np.sum(gap ** 2))
    return {"beta": beta, "rms_before": float(np.sqrt(np.mean((p - e) ** 2))),
            "rms_after": float(np.sqrt(np.mean((e + beta * gap - p) ** 2)))}


def ink_masks(case: StackCase) -> np.ndarray:
    """(L, H, W) bool: fully inked pixels of each layer."""
    return case.alpha >= 0.999


def by_model_bins(pt: np.ndarray, model: np.ndarray, mask: np.ndarray,
                  edges=(0.0, 0.1, 0.2, 0.4, 0.7, 1.0001)) -> list[dict]:
    """Mean pt and model E of layers >= 1 in bins of model E (where do they differ)."""
    m, p = model[1:][mask[1:]], pt[1:][mask[1:]]
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (m >= lo) & (m < hi)
        if sel.any():
            out.append({"bin": f"{lo:.1f}-{min(hi, 1.0):.1f}", "n": int(sel.sum()), "model": float(m[sel].mean()),
                        "pt": float(p[sel].mean()), "diff": float((p[sel] - m[sel]).mean())})
    return out


def worst_pixels(pt: np.ndarray, model: np.ndarray, mask: np.ndarray, n: int = 8) -> list[tuple]:
    """(layer, row, col, model, pt) of the ``n`` ink pixels with the largest |pt - model|."""
    d = np.where(mask, np.abs(np.nan_to_num(pt) - model), -1.0)
    flat = np.argsort(d, axis=None)[::-1][:n]
    return [(int(k), int(r), int(c), float(model[k, r, c]), float(pt[k, r, c]))
            for k, r, c in zip(*np.unravel_index(flat, d.shape))]


def neighbourhood_coverage(case: StackCase) -> np.ndarray:
    """(L, H, W) float: mean coverage of the layers in front within one spacing of each pixel
    (0 for layer 0), a simple handle on how shadowed a pixel is by ink near it."""
    from scipy.ndimage import uniform_filter

    size = max(1, int(round((case.z_mm[1] - case.z_mm[0]) / case.pitch_mm)) * 2 + 1)
    out = np.zeros(case.alpha.shape)
    for k in range(1, case.alpha.shape[0]):
        out[k] = uniform_filter(case.alpha[:k].max(axis=0).astype(np.float64), size, mode="constant")
    return out


# --------------------------------------------------------------------------------------- the look

def look_of(case: StackCase, lit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Straight-on look (linear RGB (H, W, 3)) and coverage (H, W) of the stack through the tile's
    nominal medium.

    ``lit`` is (L, H, W) or per channel (L, H, W, 3); NaN (off the ink, where it does not matter)
    counts as 1. ``render_look`` multiplies colour by lit fraction, so a per-channel lit fraction
    goes in folded into the colour."""
    from fab.appearance.look import render_look

    lit = np.where(np.isfinite(lit), lit, 1.0).astype(np.float32)
    lit = lit if lit.ndim == 4 else lit[..., None]
    colour = case.colour * lit
    ones = np.ones(case.alpha.shape, np.float32)
    return render_look(colour, case.alpha, ones, case.z_mm, case.pitch_mm, 0.0, 0.0, case.airlight)


def look_delta(case: StackCase, lit_a: np.ndarray, lit_b: np.ndarray) -> dict:
    """CIEDE2000 between the straight-on looks with two lit fractions, over the pixels the stack
    covers: ``mean``, ``p95``, ``max``, and the (H, W) ``map`` (NaN elsewhere)."""
    from fab.colour import delta_e_2000, linear_to_srgb

    a, cov = look_of(case, lit_a)
    b, _ = look_of(case, lit_b)
    mask = cov > 0.5
    de = np.asarray(delta_e_2000(linear_to_srgb(a[mask]), linear_to_srgb(b[mask])), np.float64)
    full = np.full(mask.shape, np.nan)
    full[mask] = de
    return {"mean": float(de.mean()), "p95": float(np.percentile(de, 95)), "max": float(de.max()), "map": full}


def noise_floor(case: StackCase, lit_rgb: np.ndarray, se: np.ndarray, seed: int = 0) -> float:
    """Mean CIEDE2000 that path-tracing noise alone would put between two looks: the look with
    ``lit_rgb`` (L, H, W, 3) against the same with Gaussian noise of standard deviation ``se``
    (L, H, W; the same draw in every channel, as the channels share their paths) added."""
    noise = np.random.default_rng(seed).standard_normal(se.shape) * np.nan_to_num(se)
    return look_delta(case, lit_rgb, lit_rgb + noise[..., None])["mean"]


def judged(case: StackCase, lit: np.ndarray) -> dict:
    """Raw and adapted CIEDE2000 of the straight-on look against the mesh albedo (DESIGN 4.8)."""
    from fab.appearance.judge import look_errors

    look, cov = look_of(case, lit)
    errors, _ = look_errors(look, case.albedo_view, case.covered & (cov > 0.5))
    return {"raw": errors.raw_mean, "adapted": errors.adapted_mean, "adapted_p95": errors.adapted_p95}


# --------------------------------------------------------------------------------------- pictures

def _grey(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: values in [0, 1] as grey on the mask, dark blue elsewhere."""
    out = np.zeros(values.shape + (3,), np.uint8)
    out[...] = (20, 24, 48)
    g = np.clip(np.nan_to_num(values), 0, 1)[mask]
    out[mask] = (np.rint(g * 255)[:, None]).astype(np.uint8)
    return out


def _diverging(values: np.ndarray, mask: np.ndarray, scale: float) -> np.ndarray:
    """(H, W, 3) uint8: values in [-scale, scale] blue-white-red on the mask, dark elsewhere."""
    out = np.zeros(values.shape + (3,), np.uint8)
    out[...] = (20, 24, 48)
    t = np.clip(np.nan_to_num(values) / scale, -1, 1)[mask]
    white = 1 - np.abs(t)
    r = np.where(t > 0, 1.0, white)
    b = np.where(t < 0, 1.0, white)
    out[mask] = np.rint(np.stack([r, white, b], axis=1) * 255).astype(np.uint8)
    return out


def _heat(values: np.ndarray, mask: np.ndarray, scale: float) -> np.ndarray:
    """(H, W, 3) uint8: values in [0, scale] white to red on the mask, dark elsewhere."""
    out = np.zeros(values.shape + (3,), np.uint8)
    out[...] = (20, 24, 48)
    t = np.clip(np.nan_to_num(values) / scale, 0, 1)[mask]
    out[mask] = np.rint(np.stack([np.ones_like(t), 1 - t, 1 - t], axis=1) * 255).astype(np.uint8)
    return out


def _panel(images: list[list[np.ndarray]], labels: list[str], zoom: int, crop) -> Image.Image:
    """Grid of images (rows of columns), each cropped, enlarged ``zoom`` times, under column labels."""
    r0, r1, c0, c1 = crop
    h, w = (r1 - r0) * zoom, (c1 - c0) * zoom
    top, pad = 14, 2
    sheet = Image.new("RGB", (len(labels) * (w + pad), top + len(images) * (h + pad)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for j, label in enumerate(labels):
        draw.text((j * (w + pad) + 2, 1), label, fill=(0, 0, 0))
    for i, row in enumerate(images):
        for j, img in enumerate(row):
            tile = Image.fromarray(img[r0:r1, c0:c1]).resize((w, h), Image.NEAREST)
            sheet.paste(tile, (j * (w + pad), top + i * (h + pad)))
    return sheet


def ink_crop(case: StackCase, margin: int = 3) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1): bounding box of all ink plus a margin, pixels."""
    rows, cols = np.nonzero(case.alpha.max(axis=0) > 0)
    h, w = case.alpha.shape[1:]
    return (max(0, rows.min() - margin), min(h, rows.max() + 1 + margin),
            max(0, cols.min() - margin), min(w, cols.max() + 1 + margin))


def write_lit_png(path: Path, case: StackCase, model: np.ndarray, results: dict, zoom: int = 2) -> None:
    """Per layer (rows 1..L-1): model E, path-traced E (slabs), difference, and the difference of
    the first-order path tracing, as pictures."""
    masks = ink_masks(case)
    rows = []
    for k in range(1, case.alpha.shape[0]):
        m = masks[k]
        rows.append([_grey(model[k], m), _grey(results["slabs"].lit[k], m),
                     _diverging(results["slabs"].lit[k] - model[k], m, 0.3),
                     _grey(results["first-order"].lit[k], m),
                     _diverging(results["first-order"].lit[k] - model[k], m, 0.3)])
    labels = ["model E", "path traced (slabs)", "slabs - model (+-0.3)", "path traced (first-order)",
              "first-order - model"]
    _panel(rows, labels, zoom, ink_crop(case)).save(path)


def write_look_png(path: Path, case: StackCase, model: np.ndarray, results: dict, zoom: int = 2) -> None:
    """The straight-on look: mesh albedo, look with model E, with path-traced E of each variant,
    and the CIEDE2000 maps (model vs slabs, scale 0-10)."""
    from fab.colour import linear_to_srgb, to_uint8

    def srgb(linear):
        return to_uint8(linear_to_srgb(np.clip(linear, 0, 1)))

    looks = [srgb(case.albedo_view), srgb(look_of(case, model)[0])]
    labels = ["mesh albedo", "look, model E"]
    for name in ("slabs", "coloured", "first-order", "block"):
        if name in results:
            looks.append(srgb(look_of(case, results[name].lit_rgb)[0]))
            labels.append(f"look, {name}")
    de = look_delta(case, model, results["slabs"].lit)["map"]
    looks.append(_heat(de, np.isfinite(de), 10.0))
    labels.append("dE00 model vs slabs (0-10)")
    _panel([looks], labels, zoom, ink_crop(case)).save(path)


# --------------------------------------------------------------------------------------- report

def fmt(x: float, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def comparison_rows(results: dict, model: np.ndarray, brute: np.ndarray, masks: np.ndarray) -> list[str]:
    """Markdown table: per layer and pooled (layers >= 1), slabs path traced against the model."""
    pt = results["slabs"]
    head = ["| layer | ink px | E model | E brute | E path traced (+- se) | pt - model | ratio of means | "
            "median px ratio | corr | noise ceiling | rms diff | p95 abs diff | px se (median) |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    rows = []
    for k in range(model.shape[0]):
        s = compare(pt.lit[k], pt.se[k], model[k], masks[k])
        if s["n"] == 0:
            continue
        rows.append(_comparison_line(str(k), s, brute[k][masks[k]].mean()))
    pooled = masks.copy()
    pooled[0] = False
    s = compare(pt.lit, pt.se, model, pooled)
    rows.append(_comparison_line("1-8 pooled", s, brute[pooled].mean()))
    return head + rows


def _comparison_line(label: str, s: dict, brute_mean: float) -> str:
    return (f"| {label} | {s['n']} | {fmt(s['model'])} | {fmt(brute_mean)} | {fmt(s['pt'])} +- {fmt(s['se_mean'], 4)} | "
            f"{s['diff']:+.3f} | {fmt(s['ratio'])} | {fmt(s['ratio_px'])} | {fmt(s['corr'])} | "
            f"{fmt(s['corr_ceiling'])} | {fmt(s['rms'])} | {fmt(s['p95'])} | {fmt(s['se_px'], 4)} |")


def variant_rows(results: dict, model: np.ndarray, masks: np.ndarray) -> list[str]:
    """Markdown table: mean E per layer for the model and every variant, and pooled correlations."""
    names = list(results)
    head = ["| layer | model | " + " | ".join(names) + " |", "|---:|---:|" + "---:|" * len(names)]
    rows = []
    for k in range(1, model.shape[0]):
        if not masks[k].any():
            continue
        cells = [fmt(float(np.mean(results[n].lit[k][masks[k]]))) for n in names]
        rows.append(f"| {k} | {fmt(float(model[k][masks[k]].mean()))} | " + " | ".join(cells) + " |")
    pooled = masks.copy()
    pooled[0] = False
    cells = [fmt(float(np.mean(results[n].lit[pooled]))) for n in names]
    rows.append(f"| 1-8 pooled | {fmt(float(model[pooled].mean()))} | " + " | ".join(cells) + " |")
    cells = [fmt(corr(results[n].lit[pooled], model[pooled])) for n in names]
    rows.append("| corr with model, pooled | 1 | " + " | ".join(cells) + " |")
    cells = [fmt(float(np.median(results[n].se[pooled])), 4) for n in names]
    rows.append("| median px se | 0 | " + " | ".join(cells) + " |")
    return head + rows


def clear_rows(results: dict, case: StackCase, masks: np.ndarray) -> list[str]:
    """Markdown table: light a bare ink of layer k gets (the reference), relative to the room."""
    names = list(results)
    sigma = float(np.mean(case.airlight.sigma_per_mm))
    head = ["| layer | nominal exp(-sigma z) | " + " | ".join(names) + " |", "|---:|---:|" + "---:|" * len(names)]
    rows = []
    for k in range(model_layers(case)):
        if not masks[k].any():
            continue
        cells = [fmt(float(np.mean(results[n].clear[k][masks[k]]))) for n in names]
        rows.append(f"| {k} | {fmt(math.exp(-sigma * case.z_mm[k]))} | " + " | ".join(cells) + " |")
    return head + rows


def model_layers(case: StackCase) -> int:
    return int(case.alpha.shape[0])


def effect_rows(results: dict, case: StackCase, masks: np.ndarray) -> list[str]:
    """Markdown table: each second-order effect as a change in mean E (per layer, pooled) and in
    the straight-on look (CIEDE2000 between the looks with and without it). ``results`` may hold
    the model as ``"model"``."""
    layers = [k for k in range(1, model_layers(case)) if masks[k].any()]
    pooled = masks.copy()
    pooled[0] = False
    head = ["| effect | with - without | " + " | ".join(f"dE L{k}" for k in layers) +
            " | dE pooled | rel. change | look dE00 mean | p95 | max | noise floor |",
            "|---|---|" + "---:|" * (len(layers) + 6)]
    rows = []
    for label, with_, without, what in EFFECTS:
        if with_ not in results or without not in results:
            continue
        a, b = results[with_].lit, results[without].lit
        per = [f"{float(np.mean(a[k][masks[k]] - b[k][masks[k]])):+.3f}" for k in layers]
        d = float(np.mean(a[pooled] - b[pooled]))
        se_d = math.sqrt(float(np.sum(results[with_].se[pooled] ** 2 + results[without].se[pooled] ** 2))) / pooled.sum()
        rel = d / float(np.mean(b[pooled]))
        look = look_delta(case, results[with_].lit_rgb, results[without].lit_rgb)
        floor = noise_floor(case, results[without].lit_rgb, np.hypot(results[with_].se, results[without].se))
        rows.append(f"| {label}: {what} | {with_} - {without} | " + " | ".join(per) +
                    f" | {d:+.3f} +- {se_d:.4f} | {rel:+.1%} | {look['mean']:.2f} | {look['p95']:.2f} | {look['max']:.2f} | "
                    f"{floor:.2f} |")
    return head + rows


def look_rows(results: dict, case: StackCase, model: np.ndarray) -> list[str]:
    """Markdown table: looks with each E against the look with the model E and against the albedo."""
    head = ["| lit fraction | look dE00 vs model look: mean | p95 | max | noise floor | vs albedo raw | adapted | "
            "adapted p95 |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    ones = np.ones_like(model)
    rows = []
    zero = np.zeros_like(model, np.float64)
    entries = [("none (E = 1)", ones, zero), ("model", model, zero)] + [(n, r.lit_rgb, r.se) for n, r in results.items()]
    for name, lit, se in entries:
        d = look_delta(case, model, lit)
        j = judged(case, lit)
        floor = noise_floor(case, lit if lit.ndim == 4 else lit[..., None].repeat(3, -1), se)
        rows.append(f"| {name} | {d['mean']:.2f} | {d['p95']:.2f} | {d['max']:.2f} | {floor:.2f} | {j['raw']:.2f} | "
                    f"{j['adapted']:.2f} | {j['adapted_p95']:.2f} |")
    return head + rows


def fill_rows(results: dict, model: np.ndarray, masks: np.ndarray) -> list[str]:
    """Markdown table: the uniform-fill fit (:func:`fill_fit`) of every variant against the model."""
    pooled = masks.copy()
    pooled[0] = False
    head = ["| variant | beta | rms(E_pt - E) | rms after the fill |", "|---|---:|---:|---:|"]
    rows = []
    for name, r in results.items():
        f = fill_fit(r.lit, model, pooled)
        rows.append(f"| {name} | {f['beta']:+.3f} | {f['rms_before']:.3f} | {f['rms_after']:.3f} |")
    return head + rows


def bins_rows(results: dict, model: np.ndarray, masks: np.ndarray) -> list[str]:
    """Markdown table: slabs and first-order against the model in bins of model E."""
    slabs = by_model_bins(results["slabs"].lit, model, masks)
    first = {b["bin"]: b for b in by_model_bins(results["first-order"].lit, model, masks)}
    head = ["| model E bin | px | E model | E slabs | slabs - model | E first-order | first-order - model |",
            "|---|---:|---:|---:|---:|---:|---:|"]
    rows = [f"| {b['bin']} | {b['n']} | {fmt(b['model'])} | {fmt(b['pt'])} | {b['diff']:+.3f} | "
            f"{fmt(first[b['bin']]['pt'])} | {first[b['bin']]['diff']:+.3f} |" for b in slabs]
    return head + rows


def shadow_rows(results: dict, model: np.ndarray, case: StackCase, masks: np.ndarray) -> list[str]:
    """Markdown table: slabs - model against how much ink is near in front (open vs crowded)."""
    near = neighbourhood_coverage(case)
    d = results["slabs"].lit - model
    head = ["| ink in front within one spacing | px | slabs - model | first-order - model |", "|---|---:|---:|---:|"]
    rows = []
    for lo, hi in [(0, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 0.99), (0.99, 1.01)]:
        sel = masks.copy()
        sel[0] = False
        sel &= (near >= lo) & (near < hi)
        if sel.any():
            f = results["first-order"].lit - model
            rows.append(f"| {lo:.2f}-{min(hi, 1):.2f} | {int(sel.sum())} | {float(d[sel].mean()):+.3f} | "
                        f"{float(f[sel].mean()):+.3f} |")
    return head + rows


def write_report(out: Path, args, case: StackCase, model: np.ndarray, brute: np.ndarray, results: dict,
                 info: dict) -> Path:
    """Markdown report in ``out``; returns its path."""
    masks = ink_masks(case)
    h, w = case.alpha.shape[1:]
    worst = worst_pixels(results["slabs"].lit, model, masks & (np.arange(case.alpha.shape[0]) > 0)[:, None, None])
    lines = ["# Path-traced check of the first-order lit fraction", "",
             f"Command: `{' '.join([os.path.basename(sys.executable), *sys.argv])}`", "",
             "## Setup", "",
             f"- Stack: {args.mesh.name}, view {args.view}, {case.alpha.shape[0]} layers on {args.tile}, "
             f"{w} x {h} px, pitch {case.pitch_mm:.4f} mm, layer spacing {case.z_mm[1] - case.z_mm[0]:.3f} mm "
             f"({(case.z_mm[1] - case.z_mm[0]) / case.pitch_mm:.2f} px), tile {case.tile_mm} mm, n {case.ior}, "
             f"film {case.film_mm} mm; ink px per layer {[int(m.sum()) for m in masks]}; pipeline "
             f"{case.seconds:.1f} s.",
             f"- Mitsuba {info['mitsuba']} `{args.variant}` ({info['llvm']}), {args.threads} threads; path "
             f"integrator max_depth {args.max_depth}, rr_depth {args.rr_depth}; {args.spp} paths per ink pixel "
             f"for the stack and {args.spp} for the reference; ink albedo {args.albedo}.",
             "- Room: constant environment emitter (radiance 1); black walls at the tile edges and a black "
             f"backdrop {BACKDROP_MM} mm behind the last tile, so light comes only from the front hemisphere.",
             f"- Ink {GAP_MM} mm in front of its tile (slabs); measuring rays start {CAMERA_MM} mm in front "
             "of the ink. Ink bitmap registration check: "
             f"{info['registration']} mismatched (layer, pixel) of {case.alpha.size}.",
             f"- Run time: {info['total']:.0f} s in all; path tracing per variant: " +
             ", ".join(f"{n} {r.seconds:.0f} s" for n, r in results.items()) + ".", *machine(), "",
             "Variants:", ""]
    lines += [f"- `{v.name}`: {v.description}." for v in VARIANTS.values() if v.name in results]
    lines += ["", "## Lit fraction: slabs path traced vs the model", "",
              "E brute: the model's integral by brute force (`lit_fraction_reference`, 4096 directions). "
              "Noise ceiling: the correlation the path tracer's noise alone would allow.", ""]
    lines += comparison_rows(results, model, brute, masks)
    lines += ["", "Against model E (layers 1-8):", ""] + bins_rows(results, model, masks)
    lines += ["", ""] + shadow_rows(results, model, case, masks)
    lines += ["", "Largest differences (layer, row, col, model, slabs):", ""]
    lines += [f"- L{k} ({r}, {c}): model {m:.3f}, path traced {p:.3f}" for k, r, c, m, p in worst]
    lines += ["", "## Mean E per layer, every variant", ""] + variant_rows(results, model, masks)
    lines += ["", "## Second-order effects", "",
              "Change in mean E (with - without) per layer and pooled over layers 1-8, and the CIEDE2000 between "
              "the straight-on looks (`render_look`, nominal airlight model of the tile) with and without.", ""]
    lines += effect_rows({"model": PathTraced.from_model(model, masks), **results}, case, masks)
    lines += ["", "A uniform fill, E_pt ~ E + beta (1 - E), fitted per variant over layers 1-8:", ""]
    lines += fill_rows(results, model, masks)
    lines += ["", "## The look", ""] + look_rows(results, case, model)
    lines += ["", "## What normalisation hides: light a bare ink of layer k gets, relative to the room", "",
              "The reference measurement (nothing in front) over the albedo. Not part of E; the look takes the "
              "medium from the tile's airlight model. Nominal exp(-sigma z) is that model's one-way "
              "transmittance.", ""]
    lines += clear_rows(results, case, masks)
    lines += ["", "Pictures: `lit_layers.png` (per layer), `looks.png`.", ""]
    path = out / "pathtrace_report.md"
    write_atomic(path, "\n".join(lines))
    return path


# --------------------------------------------------------------------------------------- main

def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=None, help="folder for the report (default: a new temp folder)")
    p.add_argument("--mesh", type=Path, default=SPOT)
    p.add_argument("--view", default="+x")
    p.add_argument("--layers", type=int, default=9)
    p.add_argument("--tile", default="borosilicate-4in")
    p.add_argument("--resolution", type=int, default=128)
    p.add_argument("--spp", type=int, default=2048, help="paths per ink pixel (stack and reference each)")
    p.add_argument("--albedo", type=float, default=0.9, help="white ink albedo")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--variant", default="llvm_ad_rgb", help="Mitsuba variant")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--max-depth", type=int, default=512)
    p.add_argument("--rr-depth", type=int, default=128)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    for needed in ("slabs", "first-order"):
        if needed not in args.variants:
            args.variants.insert(0, needed)
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    out = args.out or Path(tempfile.mkdtemp(prefix="pathtrace_"))
    out.mkdir(parents=True, exist_ok=True)
    mi, dr = load_mitsuba(args.variant, args.threads)
    case = make_stack(args.mesh, args.view, args.resolution, args.layers, args.tile)
    log(f"stack {case.alpha.shape}, ink px {[int(m.sum()) for m in ink_masks(case)]}")
    model = model_lit(case)
    brute = brute_lit(case)
    probe = mi.load_dict(scene_dict(mi, VARIANTS["slabs"], case, args.albedo, args.max_depth, args.rr_depth))
    info = {"registration": check_registration(mi, dr, probe, case), "mitsuba": mi.__version__,
            "llvm": os.path.basename(os.environ.get("DRJIT_LIBLLVM_PATH", "default libLLVM"))}
    if info["registration"]:
        log(f"WARNING: {info['registration']} ink pixels misregistered")
    results = {}
    for name in args.variants:
        results[name] = path_trace(mi, VARIANTS[name], case, args.spp, args.albedo, args.max_depth,
                                   args.rr_depth, args.seed, log)
    info["total"] = time.perf_counter() - t0
    np.savez_compressed(out / "pathtrace_data.npz", alpha=case.alpha, model=model, brute=brute,
                        **{f"{n}_lit": r.lit_rgb for n, r in results.items()},
                        **{f"{n}_se": r.se for n, r in results.items()},
                        **{f"{n}_clear": r.clear for n, r in results.items()})
    write_lit_png(out / "lit_layers.png", case, model, results)
    write_look_png(out / "looks.png", case, model, results)
    report = write_report(out, args, case, model, brute, results, info)
    print(report.read_text())
    log(f"wrote {report} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
