"""Path-traced ground truth for three ways of assembling a stack, and a path tracer for a printed
stack as built (Mitsuba 3; DESIGN 4.8).

Assemblies (pathtrace_check's layouts; all faces Fresnel dielectrics):

``air-gap-loose-film``
    the ALPS stack as shipped: each layer's ink on the front of its own loose acetate sheet
    (n 1.48) with thin air gaps on both sides, then the tile slab, then air to the next ink
    (pathtrace_check ``film``: the sheet is the film's thickness less three 0.02 mm gaps, so the
    spacing stays tile + film): 4 air/glass faces per spacing.
``air-gap``
    ink on the tile's front face in a thin air gap, the slab behind it (``slabs``): 2 faces per
    spacing.
``laminated``
    one solid block of the tile's glass from just behind ink 0 to the back face; inks 1..L-1
    embedded in the glass, ink 0 on the block's front face in air (``block``).

Every scene is pathtrace_check's open-front black box (black walls at the tile edges, a black
backdrop 2 mm behind the last tile) in a uniform room: a ``constant`` environment emitter of
radiance 1 (surround 1), integrator ``path`` with a large max_depth. Units are mm, the tile centred
on the z axis, z into the stack, the viewer at z < 0.

Two modes:

``bare``
    for each assembly, view angle theta (inside the glass) and layer k, a uniform grey ink of
    reflectance K on layer k alone; the radiance reaching a camera in air along rays that cross
    the central square of layer k; also the stack with no ink, and the ink alone in the room
    (no glass: its radiance must be K). Writes ``bare.json`` (means, standard errors, veil =
    radiance at K = 0, the least-squares slope against K, (radiance - veil) / K per K, a
    recycling fit of those gains, the Stokes pile-of-plates veil, the faces of each assembly)
    and ``bare.md``.
``stack``
    render a stack folder (``multilayer compute``) as built, on a grid, from views (theta, phi),
    with the ray convention of :func:`fab.appearance.look.render_look`: output pixel (r, c) is the
    ray crossing the front ink plane at ((c + u) p, (r + v) p), u, v uniform in [0, 1), travelling
    in air at the angle that refracts to theta inside the glass. ``--validate`` replaces every
    face with pathtrace_check's ``clear`` BSDF and the ink backs with black, and compares with the
    first-order model (``render_look`` with ``lit_fraction``, clear medium). Writes
    ``look_t{theta}_p{phi}.npy`` ((H, W, 3) float32 linear radiance, room radiance 1),
    ``look_..._se.npy`` (standard error), PNGs of both (sRGB; the se times ``--se-png-scale``),
    ``stack_render.json``; with ``--validate`` also the model's looks, difference pictures and
    the comparison figures in ``stack_render.json``.

Transport: the ``path`` integrator with max_depth 1024 and no Russian roulette (see
:data:`MAX_DEPTH`). The rgb and mono variants carry no polarisation: each face then reflects the
average of its s and p reflectances every time, so light piled through many faces at an angle
is not the pile-of-plates light, which keeps s and p apart (at 30 degrees in the glass, the loose
film stack's veil at layer 4 is 0.457 without polarisation and 0.351 with it). ``--variant
llvm_ad_mono_polarized`` keeps them apart (the stack mode then renders each colour channel on its
own); the two agree at normal incidence for the veil, not for the light that reaches the ink
(diffuse, so oblique).

``coated``
    the reference the laminated block needs: a printed ink has a surface of its own (resin, n of
    the glass), so its colour K in air is its body's reflectance R seen through that surface
    (Mitsuba ``plastic``: smooth coating, internal scattering on, the gloss left out). Measures
    K_air(R) alone in the room for each R; inside the laminated block the coating meets glass of
    its own index and vanishes, so there the ink is ``bare``'s diffuse ink of reflectance R.
    Writes ``coated.json``.
``compare``
    the nominal airlight of each assembly (:mod:`profiles.nominal_medium`, for the tile) against
    ``bare.json`` (and ``coated.json`` for the laminated block): per layer and view angle the veil
    and the transmittance (the least-squares slope of the radiance against the ink's colour in
    air through the veil), and the profile's fitted model at the deepest layer. Writes
    ``compare.json`` and ``compare.md``.

``judge``
    judge path-traced renders of stacks (``stack`` mode) against the mesh the way the preview
    judges the model's look: per view, the adapted CIEDE2000 less the geometry floor (the
    uncorrected stack's printed colours in clear air, ``--floor-stack``), the contrast kept and
    the SSIM of lightness; beside it the same for the model's look of the same stack
    (:mod:`fab.appearance`, the tile's medium). Writes ``judge.json`` and ``judge.md``.

Run ``python benchmarks/pathtrace_assembly.py bare --out DIR`` or ``python
benchmarks/pathtrace_assembly.py stack STACK_DIR --assembly air-gap-loose-film --views "0,0;30,0"
--grid 128 --spp 1024 --out DIR [--validate]``. Writes only into ``--out`` (default: a new
temporary folder). Needs mitsuba (``pip install -e '.[pathtrace]'``) and, for the llvm variant, a
libLLVM >= 16 (``pathtrace_check.load_mitsuba`` finds it).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from pathtrace_check import (BACKDROP_MM, FILM_IOR, GAP_MM, ROOT, StackCase, Variant, check_registration,
                             diffuse, enclosure, glass_spans, interface_bsdf, load_mitsuba, rectangle, texture)

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: assembly name -> pathtrace_check layout
ASSEMBLIES = {"air-gap-loose-film": "film", "air-gap": "slabs", "laminated": "block"}
CAMERA_BACK_MM = 1.0      # camera rays start this far in front of the front ink plane (z_0), in air
INK_BACK_BARE = 0.9       # bare mode: the (irrelevant, opaque) back of the ink
REGION_MM = 20.0          # bare mode: side of the central square the camera rays cross on layer k
#: Path depth. Russian roulette is off by default (rr_depth = max_depth): with pathtrace_check's
#: rr_depth 128 the loose-film stack's paths (32 faces each way to layer 8, bouncing between the ink
#: and the faces) throw fireflies of radiance up to ~900 (se 0.003 from 2^19 rays where 0.0004 is
#: the noise without them; same mean), and no path here gets anywhere near 1024 bounces (max_depth
#: 512 and 4096 give the same means).
MAX_DEPTH = 1024


# --------------------------------------------------------------------------------------- geometry

def tile_case(alpha: np.ndarray, pitch_mm: float, z_mm, tile_mm: float, film_mm: float, ior: float) -> StackCase:
    """A :class:`pathtrace_check.StackCase` holding only what the scene builders need.

    Parameters
    ----------
    alpha : (L, H, W) float
        Coverage per layer; its shape times ``pitch_mm`` sets the extent of the glass and the box.
    pitch_mm : float
    z_mm : (L,) float
        Ink plane depths, mm (z_0 = 0).
    tile_mm, film_mm, ior : float
        Tile thickness, film thickness, refractive index of the tile.
    """
    return StackCase(np.asarray(alpha, np.float32), None, None, None, np.asarray(z_mm, np.float64),
                     float(pitch_mm), float(tile_mm), float(film_mm), float(ior), None)


def spans_of(assembly: str, case: StackCase) -> list[tuple[float, float, float]]:
    """Glass spans (z_front, z_back, n) of an assembly, from pathtrace_check's layouts."""
    return glass_spans(Variant(assembly, ASSEMBLIES[assembly], "fresnel", "white", assembly), case)


def faces_of(spans) -> list[dict]:
    """Every air/glass face of the spans, front to back: depth and the indices on either side."""
    out = []
    for z0, z1, n in spans:
        out.append({"z_mm": round(float(z0), 4), "n_front": 1.0, "n_back": float(n)})
        out.append({"z_mm": round(float(z1), 4), "n_front": float(n), "n_back": 1.0})
    return out


def lateral_mm(spans, z_from: float, z_to: float, s: float) -> float:
    """How far (mm, along the tilt) a ray with Snell invariant ``s`` (the sine of its angle in
    air) moves sideways between depths ``z_from`` and ``z_to``: air everywhere except the spans."""
    def tan_in(n):
        sin = s / n
        return sin / math.sqrt(1.0 - sin * sin)

    total = tan_in(1.0) * (z_to - z_from)
    for z0, z1, n in spans:
        overlap = max(0.0, min(z1, z_to) - max(z0, z_from))
        total += overlap * (tan_in(n) - tan_in(1.0))
    return total


def air_sine(theta_deg: float, ior: float) -> float:
    """Sine of the angle in air of the ray that refracts to ``theta_deg`` inside glass of ``ior``."""
    s = ior * math.sin(math.radians(theta_deg))
    if not 0.0 <= s < 1.0:
        raise ValueError(f"theta {theta_deg} deg is outside the cone a viewer in air can see (n {ior})")
    return s


def fresnel_sp(cos_i: float, n: float) -> tuple[float, float]:
    """(r_s, r_p) of an air/glass face of index ``n`` at incidence cosine ``cos_i`` from air."""
    sin_t = math.sqrt(max(0.0, 1.0 - cos_i * cos_i)) / n
    cos_t = math.sqrt(1.0 - sin_t * sin_t)
    rs = ((cos_i - n * cos_t) / (cos_i + n * cos_t)) ** 2
    rp = ((n * cos_i - cos_t) / (n * cos_i + cos_t)) ** 2
    return rs, rp


def pile(rs) -> float:
    """Reflectance of a pile of non-absorbing faces of reflectances ``rs`` (Stokes: each face
    added in turn, R <- R + (1 - R)^2 r / (1 - R r); m r / (1 + (m - 1) r) when all are equal)."""
    R = 0.0
    for r in rs:
        R = R + (1.0 - R) ** 2 * r / (1.0 - R * r)
    return R


def stokes_pile(face_iors, theta_deg: float, ior: float, polarised: bool = True) -> float:
    """Stokes reflectance of the air/glass faces ``face_iors`` (the glass index of each) seen at
    ``theta_deg`` inside glass of ``ior``.

    ``polarised``: s and p piled separately and averaged (what light does: plane-parallel faces
    keep the two apart). Otherwise the pile of the per-face averages (r_s + r_p) / 2: what a path
    tracer that carries no polarisation (the rgb and mono variants) computes. The two agree at
    normal incidence."""
    cos_i = math.sqrt(1.0 - air_sine(theta_deg, ior) ** 2)
    rsp = [fresnel_sp(cos_i, n) for n in face_iors]
    if polarised:
        return float(np.mean([pile([r[0] for r in rsp]), pile([r[1] for r in rsp])]))
    return pile([(a + b) / 2 for a, b in rsp])


# --------------------------------------------------------------------------------------- scenes

def scene_dict(mi, assembly: str, case: StackCase, inks: dict, interface: str = "fresnel", glass: bool = True,
               max_depth: int = MAX_DEPTH, rr_depth: int = MAX_DEPTH) -> dict:
    """Mitsuba scene of an assembly: room, black box, glass faces and the given ink rectangles.

    Parameters
    ----------
    inks : dict
        Layer index -> BSDF dict of that layer's ink rectangle (layers not listed carry none).
    interface : str
        ``"fresnel"`` (dielectric) or ``"clear"`` (refract only, pathtrace_check's clear BSDF).
    glass : bool
        False leaves the glass out (ink alone in the room, in the box).
    """
    hw, hh = case.width_mm / 2, case.height_mm / 2
    scene = {"type": "scene",
             "integrator": {"type": "path", "max_depth": int(max_depth), "rr_depth": int(rr_depth)},
             "room": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}}}
    scene.update(enclosure(mi, case))
    for k, bsdf in inks.items():  # normal -z (towards the room): u = +x, v = -y
        scene[f"ink{k}"] = rectangle(mi, (0, 0, float(case.z_mm[k])), (hw, 0, 0), (0, -hh, 0), bsdf)
    if glass:
        for i, (z0, z1, n) in enumerate(spans_of(assembly, case)):
            face = interface_bsdf(interface, n)
            scene[f"glass{i}_front"] = rectangle(mi, (0, 0, z0), (hw, 0, 0), (0, -hh, 0), face)
            scene[f"glass{i}_back"] = rectangle(mi, (0, 0, z1), (hw, 0, 0), (0, hh, 0), face)
    return scene


def grey_ink(K: float, back: float = INK_BACK_BARE) -> dict:
    """Uniform opaque Lambertian ink: reflectance K in front, ``back`` behind."""
    return {"type": "twosided", "bsdf": diffuse(K), "bsdf2": diffuse(back)}


def printed_ink(mi, alpha_k: np.ndarray, colour_k: np.ndarray, back: float) -> dict:
    """Ink of one printed layer: mask of opacity = coverage (nearest: a square per cell) over a
    two-sided diffuse, front = the printed linear colour, back = grey ``back`` (the underbase)."""
    front = {"type": "diffuse", "reflectance": texture(mi, np.clip(colour_k, 0.0, 1.0))}
    return {"type": "mask", "opacity": texture(mi, alpha_k),
            "bsdf": {"type": "twosided", "bsdf": front, "bsdf2": diffuse(back)}}


# --------------------------------------------------------------------------------------- tracing

def trace(mi, scene, origin: np.ndarray, direction, seed: int) -> np.ndarray:
    """(3, N) float64: radiance along N parallel camera rays (room radiance 1).

    ``origin`` is (3, N) in scene millimetres; ``direction`` the (3,) unit direction of all rays.
    Mono variants give one channel (repeated three times); polarised variants are reduced to
    the radiance an unpolarised detector measures (the Mueller matrix's first element).
    """
    n = origin.shape[1]
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(int(seed), int(n))
    o = mi.Point3f(*(mi.Float(np.ascontiguousarray(origin[i], np.float32)) for i in range(3)))
    ray = mi.Ray3f(o, mi.Vector3f(*(float(c) for c in direction)))
    spec, _, _ = scene.integrator().sample(scene, sampler, ray)
    if mi.is_polarized:  # a Mueller matrix: what an unpolarised detector sees of an unpolarised room
        spec = mi.unpolarized_spectrum(spec)
    v = np.asarray(np.array(spec), np.float64).reshape(-1, n)
    return np.repeat(v, 3, axis=0) if v.shape[0] == 1 else v


def air_direction(theta_deg: float, phi_deg: float, ior: float) -> np.ndarray:
    """Unit direction in air (into the stack) of the view (theta, phi) inside glass of ``ior``."""
    s = air_sine(theta_deg, ior)
    ph = math.radians(phi_deg)
    return np.array([s * math.cos(ph), s * math.sin(ph), math.sqrt(1.0 - s * s)])


@dataclass
class Estimate:
    """Mean radiance (RGB mean) and its standard error from ``n`` camera rays."""

    mean: float
    se: float
    n: int

    def as_dict(self) -> dict:
        return {"mean": self.mean, "se": self.se, "n": self.n}


def measure_region(mi, scene, spans, z_target: float, theta_deg: float, ior: float, seed: int,
                   target_se: float, chunk: int, max_chunks: int, min_chunks: int = 2,
                   region_mm: float = REGION_MM) -> Estimate:
    """Radiance reaching a camera in air along rays that cross the central ``region_mm`` square of
    the plane ``z_target`` (jittered uniformly), at view angle ``theta_deg`` inside the glass
    (phi 0: tilted towards +x). Chunks of ``chunk`` rays are traced until the standard error of
    the mean is below ``target_se`` (at least ``min_chunks``, at most ``max_chunks``)."""
    d = air_direction(theta_deg, 0.0, ior)
    z0 = -CAMERA_BACK_MM
    shift = lateral_mm(spans, z0, z_target, d[0])  # sideways travel from the origin to the target
    rng = np.random.default_rng(seed)
    total, total_sq, n = 0.0, 0.0, 0
    for i in range(max_chunks):
        xy = (rng.random((2, chunk)) - 0.5) * region_mm
        origin = np.stack([xy[0] - shift, xy[1], np.full(chunk, z0)])
        v = trace(mi, scene, origin, d, seed * 1000 + i).mean(axis=0)
        total += float(v.sum())
        total_sq += float(np.square(v).sum())
        n += chunk
        mean = total / n
        se = math.sqrt(max(0.0, total_sq / n - mean * mean) / (n - 1))
        if i + 1 >= min_chunks and se < target_se:
            break
    return Estimate(mean, se, n)


# --------------------------------------------------------------------------------------- bare mode

def fit_response(Ks, values) -> dict:
    """How the radiance L(K) of a layer responds to its ink's reflectance K.

    Returns
    -------
    dict
        ``veil`` (L at K = 0), ``slope`` and ``intercept`` of the least-squares line against K and
        the largest residual of that line, ``gain_at_K`` ((L(K) - veil) / K for K > 0), and a
        recycling fit of those gains, ``gain = g0 / (1 - rho K)`` (light the ink reflects that the
        faces or total internal reflection send back onto it, a share ``rho`` each time):
        ``recycling_g0``, ``recycling_rho``, ``recycling_max_residual`` (NaN with fewer than two
        K > 0).
    """
    Ks, values = np.asarray(Ks, np.float64), np.asarray(values, np.float64)
    slope, intercept = np.polyfit(Ks, values, 1)
    veil = float(values[np.argmin(np.abs(Ks))]) if np.any(Ks == 0) else float("nan")
    gain = {f"{K:g}": float((v - veil) / K) for K, v in zip(Ks, values) if K > 0}
    resid = values - (slope * Ks + intercept)
    out = {"veil": veil, "slope": float(slope), "intercept": float(intercept), "gain_at_K": gain,
           "max_abs_residual_of_line": float(np.max(np.abs(resid))),
           "recycling_g0": float("nan"), "recycling_rho": float("nan"), "recycling_max_residual": float("nan")}
    pos = Ks > 0
    if pos.sum() >= 2 and math.isfinite(veil):
        g = (values[pos] - veil) / Ks[pos]
        b, a = np.polyfit(Ks[pos], 1.0 / g, 1)  # 1 / gain = 1 / g0 - (rho / g0) K
        g0, rho = 1.0 / a, -b / a
        out.update(recycling_g0=float(g0), recycling_rho=float(rho),
                   recycling_max_residual=float(np.max(np.abs(g0 / (1 - rho * Ks[pos]) - g))))
    return out


def rederive(result: dict) -> dict:
    """Recompute every derived figure of a ``bare.json`` (:func:`fit_response`) from its raw
    radiances, in place; returns it."""
    Ks = result["K"]
    for entry in result["assemblies"].values():
        for t in entry["theta"].values():
            for r in t["layers"].values():
                r.update(fit_response(Ks, [r["radiance"][f"{K:g}"]["mean"] for K in Ks]))
    return result


def run_bare(args) -> int:
    """Part 1: bare-stack response of every assembly (see the module docstring)."""
    from profiles import load_tile

    t_all = time.perf_counter()
    out = make_out(args.out, "pt_bare_")
    if args.from_json:
        result = rederive(json.loads(Path(args.from_json).read_text()))
        result["rederived_by"] = command_line()
        (out / "bare.json").write_text(json.dumps(result, indent=1))
        (out / "bare.md").write_text(bare_markdown(result))
        log(f"rewrote {out / 'bare.json'} and bare.md from {args.from_json} (nothing traced)")
        return 0
    mi, dr = load_mitsuba(args.variant, args.threads)
    tile = load_tile(args.tile)
    z = np.arange(args.layers) * tile.layer_spacing_mm
    if abs(tile.width_mm - tile.height_mm) > 1e-9:
        raise SystemExit("bare mode assumes a square tile")
    case = tile_case(np.zeros((args.layers, 1, 1)), tile.width_mm, z, tile.thickness_mm, tile.film_thickness_mm,
                     tile.refractive_index)
    n = case.ior
    Ks, thetas = [float(k) for k in args.K.split(",")], [float(t) for t in args.thetas.split(",")]
    layers = [int(k) for k in args.measure_layers.split(",")] if args.measure_layers else list(range(1, args.layers))
    measure = dict(target_se=args.target_se, chunk=args.chunk, max_chunks=args.max_chunks, region_mm=args.region_mm)
    r0 = ((n - 1) / (n + 1)) ** 2
    result = {"command": command_line(), "tile": tile.id, "ior": n, "film_ior": FILM_IOR,
              "tile_mm": case.tile_mm, "film_mm": case.film_mm,
              "z_mm": z.tolist(), "gap_mm": GAP_MM, "backdrop_mm": BACKDROP_MM, "region_mm": args.region_mm,
              "K": Ks, "thetas_deg": thetas, "target_se": args.target_se, "ink_back": INK_BACK_BARE,
              "normal_face_reflectance": r0, "mitsuba": mi.__version__, "variant": args.variant,
              "threads": args.threads, "max_depth": args.max_depth, "rr_depth": args.rr_depth,
              "llvm": os.path.basename(os.environ.get("DRJIT_LIBLLVM_PATH", "default libLLVM")),
              "assemblies": {}, "no_glass": {}}
    seed = args.seed
    # sanity reference: the ink alone in the room (no glass; at the front plane of the open box)
    t0 = time.perf_counter()
    for th in thetas:
        row = {}
        for K in Ks:
            scene = mi.load_dict(scene_dict(mi, "air-gap", case, {0: grey_ink(K)}, glass=False,
                                            max_depth=args.max_depth, rr_depth=args.rr_depth))
            seed += 1
            e = measure_region(mi, scene, [], 0.0, th, n, seed, **measure)
            row[f"{K:g}"] = {**e.as_dict(), "error_vs_K": e.mean - K}
            log(f"no glass theta {th:g} K {K:g}: {e.mean:.4f} +- {e.se:.4f} (expected {K:g})")
        result["no_glass"][f"{th:g}"] = row
    result["no_glass_seconds"] = time.perf_counter() - t0
    for assembly in args.assemblies:
        t0 = time.perf_counter()
        spans = spans_of(assembly, case)
        faces = faces_of(spans)
        entry = {"layout": ASSEMBLIES[assembly], "faces": faces, "theta": {}}
        log(f"{assembly}: {len(faces)} faces at z = {[f['z_mm'] for f in faces]}")
        for th in thetas:
            per_k = {}
            for k in layers:
                zk = float(z[k])
                front = [max(f["n_front"], f["n_back"]) for f in faces if f["z_mm"] < zk]
                m = len(front)
                values = {}
                for K in Ks:
                    scene = mi.load_dict(scene_dict(mi, assembly, case, {k: grey_ink(K)},
                                                    max_depth=args.max_depth, rr_depth=args.rr_depth))
                    seed += 1
                    values[f"{K:g}"] = measure_region(mi, scene, spans, zk, th, n, seed, **measure).as_dict()
                fit = fit_response(Ks, [values[f"{K:g}"]["mean"] for K in Ks])
                stokes = stokes_pile(front, th, n, True), stokes_pile(front, th, n, False)
                per_k[str(k)] = {"z_mm": zk, "faces_in_front": m, "stokes_veil": stokes[0],
                                 "stokes_veil_unpolarised": stokes[1], "radiance": values, **fit}
                log(f"  {assembly} theta {th:g} k {k}: faces in front {m}, veil {fit['veil']:.4f} "
                    f"(Stokes {stokes[0]:.4f}, unpolarised faces {stokes[1]:.4f}), slope {fit['slope']:.4f}, gains "
                    + ", ".join(f"{g:.3f}" for g in fit["gain_at_K"].values())
                    + f" ({time.perf_counter() - t0:.0f} s)")
            scene = mi.load_dict(scene_dict(mi, assembly, case, {}, max_depth=args.max_depth, rr_depth=args.rr_depth))
            seed += 1
            e = measure_region(mi, scene, spans, float(z[-1]), th, n, seed, **measure)
            every = [max(f["n_front"], f["n_back"]) for f in faces]
            entry["theta"][f"{th:g}"] = {"layers": per_k,
                                         "no_ink": {**e.as_dict(), "plane_z_mm": float(z[-1]), "faces": len(faces),
                                                    "stokes": stokes_pile(every, th, n, True),
                                                    "stokes_unpolarised": stokes_pile(every, th, n, False)}}
            log(f"  {assembly} theta {th:g} no ink: {e.mean:.4f} +- {e.se:.4f}")
        entry["seconds"] = time.perf_counter() - t0
        result["assemblies"][assembly] = entry
    result["seconds"] = time.perf_counter() - t_all
    (out / "bare.json").write_text(json.dumps(result, indent=1))
    (out / "bare.md").write_text(bare_markdown(result))
    print((out / "bare.md").read_text())
    log(f"wrote {out / 'bare.json'} and bare.md in {result['seconds']:.0f} s")
    return 0


def bare_markdown(res: dict) -> str:
    """The tables of ``bare.json`` as markdown."""
    Ks = [f"{K:g}" for K in res["K"]]
    lines = ["# Bare-stack response, path traced", "",
             f"Command: `{res.get('command', '?')}`" +
             (f" (derived figures recomputed by `{res['rederived_by']}`)" if res.get("rederived_by") else ""), "",
             f"Tile {res['tile']}: n {res['ior']}, tile {res['tile_mm']} mm, film {res['film_mm']} mm (n "
             f"{res['film_ior']}), ink planes at z_k = {res['z_mm'][1]:.3f} k mm. Room: constant radiance 1 "
             f"(surround 1), black open-front box, backdrop {res['backdrop_mm']} mm behind the last tile. One "
             f"uniform grey ink of reflectance K on layer k only (back white {res['ink_back']}); camera in air, "
             f"rays crossing the central {res['region_mm']:g} mm square of layer k; radiance is the RGB mean. "
             f"Mitsuba {res['mitsuba']} `{res['variant']}`, {res['threads']} threads, path max_depth "
             f"{res['max_depth']}, rr_depth {res['rr_depth']}. Run time {res['seconds']:.0f} s.", "",
             "- veil: radiance at K = 0. Stokes: the pile-of-plates reflectance of the faces in front "
             "(each face's Fresnel reflectance at the view angle; m r / (1 + (m - 1) r) for m equal faces; "
             f"r = {res['normal_face_reflectance']:.4f} at normal incidence), s and p piled separately and averaged "
             "(real light). \"Stokes, unpol. faces\": the pile of the per-face averages (r_s + r_p) / 2, which is what "
             f"a path tracer without polarisation computes; this run's variant is `{res['variant']}`.",
             "- slope: least-squares line of radiance against the K. gain@K: (radiance(K) - veil) / K. "
             "lin.res: the largest residual of that line.",
             "- g0, rho: the gains fitted as g0 / (1 - rho K): g0 is the gain of a black ink (light in and out "
             "through what is in front), rho the share of the light the ink sends back that returns to it (faces "
             "in front, total internal reflection).", "",
             "## Sanity reference: the ink alone in the room (no glass)", "",
             "| theta | " + " | ".join(f"K {K}" for K in Ks) + " |", "|---:|" + "---:|" * len(Ks)]
    for th, row in res["no_glass"].items():
        lines.append(f"| {th} | " + " | ".join(f"{row[K]['mean']:.4f} ± {row[K]['se']:.4f}" for K in Ks) + " |")
    for name, a in res["assemblies"].items():
        lines += ["", f"## {name} (layout `{a['layout']}`, {len(a['faces'])} faces, {a['seconds']:.0f} s)", "",
                  "Faces (z mm): " + ", ".join(f"{f['z_mm']:g}" for f in a["faces"]), ""]
        for th, t in a["theta"].items():
            lines += [f"### theta {th} deg", "",
                      "| k | faces in front | " + " | ".join(f"L(K={K})" for K in Ks) +
                      " | veil | Stokes | Stokes, unpol. faces | slope | " +
                      " | ".join(f"gain@{K}" for K in Ks if float(K) > 0) + " | lin.res | g0 | rho |",
                      "|---:|---:|" + "---:|" * (len(Ks) + 4 + sum(float(K) > 0 for K in Ks) + 3)]
            for k, r in t["layers"].items():
                cells = [f"{r['radiance'][K]['mean']:.4f} ± {r['radiance'][K]['se']:.4f}" for K in Ks]
                gains = [f"{r['gain_at_K'][K]:.3f}" for K in Ks if float(K) > 0]
                lines.append(f"| {k} | {r['faces_in_front']} | " + " | ".join(cells) +
                             f" | {r['veil']:.4f} | {r['stokes_veil']:.4f} | {r['stokes_veil_unpolarised']:.4f} | "
                             f"{r['slope']:.4f} | " + " | ".join(gains) +
                             f" | {r['max_abs_residual_of_line']:.4f} | {r['recycling_g0']:.3f} | "
                             f"{r['recycling_rho']:.3f} |")
            ni = t["no_ink"]
            lines += ["", f"No ink at all (rays aimed at the plane z = {ni['plane_z_mm']:.3f} mm): "
                      f"{ni['mean']:.4f} ± {ni['se']:.4f} (Stokes, all {ni['faces']} faces: {ni['stokes']:.4f}; with "
                      f"unpolarised faces {ni['stokes_unpolarised']:.4f}).", ""]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------- stack mode

@dataclass
class PrintedStack:
    """A stack folder on the render grid.

    Attributes
    ----------
    colour : (L, h, w, 3) float32 linear; alpha : (L, h, w) float32
    z_mm : (L,) float64; pitch_mm : float (grid cell); tile_mm, film_mm, ior : float
    """

    colour: np.ndarray
    alpha: np.ndarray
    z_mm: np.ndarray
    pitch_mm: float
    tile_mm: float
    film_mm: float
    ior: float


def read_printed(folder: Path, grid: int | None) -> PrintedStack:
    """Read a surface stack folder onto a grid of at most ``grid`` px (area average)."""
    from fab.appearance.stack_look import look_layers
    from fab.exchange.stack_folder import read_stack

    stack = read_stack(folder)
    if stack.kind != "surface":
        raise SystemExit(f"{folder}: a {stack.kind} stack; only surface stacks are rendered")
    layers = look_layers(stack.images, stack.pixel_pitch_mm, grid)
    tile = stack.tile
    try:
        tile_mm, film_mm = float(tile["thickness_mm"]), float(tile["film_thickness_mm"])
        ior = float(tile["refractive_index"])
    except (KeyError, TypeError, ValueError):
        raise SystemExit(f"{folder}: stack.json's tile lacks thickness_mm, film_thickness_mm or refractive_index")
    return PrintedStack(layers.colour, layers.alpha, np.asarray(stack.z_mm, np.float64), float(layers.pitch_mm),
                        tile_mm, film_mm, ior)


def parse_views(text: str) -> list[tuple[float, float]]:
    """``"0,0;30,0"`` -> [(0, 0), (30, 0)] (theta, phi in degrees inside the medium)."""
    views = []
    for part in text.split(";"):
        if part.strip():
            th, ph = (float(v) for v in part.split(","))
            views.append((th, ph))
    return views


def view_name(theta: float, phi: float) -> str:
    return f"t{theta:g}_p{phi:g}"


def render_view(mi, scene, h: int, w: int, pitch_mm: float, z0_mm: float, theta_deg: float, phi_deg: float,
                ior: float, spp: int, seed: int, max_lanes: int, log_fn=None) -> tuple[np.ndarray, np.ndarray]:
    """Path-trace one view of the stack on its grid.

    Output pixel (r, c) averages ``spp`` rays that cross the front ink plane ``z0_mm`` at
    ((c + u) p, (r + v) p) in stack coordinates (u, v uniform in [0, 1)), travelling in air at
    the angle that refracts to (theta, phi) inside the glass; each starts in air
    ``CAMERA_BACK_MM`` in front of that plane, moved back along the ray. Scene coordinates are
    stack coordinates minus the grid's centre in x and y.

    Returns
    -------
    mean, se : (h, w, 3) float32
        Radiance per channel (room radiance 1) and its standard error from the samples.
    """
    d = air_direction(theta_deg, phi_deg, ior)
    back = CAMERA_BACK_MM / d[2]
    per_chunk = max(1, int(max_lanes) // int(spp))
    mean = np.empty((h * w, 3), np.float32)
    se = np.empty((h * w, 3), np.float32)
    t0 = time.perf_counter()
    for i, start in enumerate(range(0, h * w, per_chunk)):
        pix = np.arange(start, min(h * w, start + per_chunk))
        rng = np.random.default_rng([seed, i])
        r, c = np.repeat(pix // w, spp), np.repeat(pix % w, spp)
        x = (c + rng.random(r.size)) * pitch_mm - w * pitch_mm / 2
        y = (r + rng.random(r.size)) * pitch_mm - h * pitch_mm / 2
        origin = np.stack([x - d[0] * back, y - d[1] * back, np.full(r.size, z0_mm - d[2] * back)])
        v = trace(mi, scene, origin, d, seed * 7919 + i).reshape(3, pix.size, spp)
        mean[pix] = v.mean(axis=2).T
        se[pix] = (v.std(axis=2, ddof=1) / math.sqrt(spp)).T
        if log_fn:
            log_fn(f"    {view_name(theta_deg, phi_deg)}: {pix[-1] + 1}/{h * w} px, {time.perf_counter() - t0:.0f} s")
    return mean.reshape(h, w, 3), se.reshape(h, w, 3)


def save_png(path: Path, linear: np.ndarray) -> None:
    """(H, W, 3) linear values in [0, 1] (clipped) as an sRGB PNG."""
    from fab.colour import linear_to_srgb, to_uint8

    Image.fromarray(to_uint8(linear_to_srgb(np.clip(linear, 0.0, 1.0)))).save(path)


def model_look(ps: PrintedStack, theta: float, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """The first-order model's look (clear medium, fill 0) and coverage on the grid."""
    from fab.appearance.lit import lit_fraction
    from fab.appearance.look import render_look

    lit = lit_fraction(ps.alpha, ps.z_mm, ps.pitch_mm, math.asin(1.0 / ps.ior)).resampled()
    return render_look(ps.colour, ps.alpha, lit, ps.z_mm, ps.pitch_mm, theta, phi, model=None)


def ray_depths(spans, z_mm, theta_deg: float, ior: float) -> np.ndarray:
    """(L,) depths at which a ray at ``theta_deg`` straight through glass from z_0 would be as far
    sideways as the real ray (air in the gaps, film of its own index) is at each ink plane: the
    model's geometry with the thin air gaps put back (z itself at theta 0)."""
    z = np.asarray(z_mm, np.float64)
    if theta_deg == 0:
        return z.copy()
    s = air_sine(theta_deg, ior)
    tan_t = math.tan(math.radians(theta_deg))
    return np.array([z[0] + lateral_mm(spans, float(z[0]), float(zk), s) / tan_t for zk in z])


def model_look_supersampled(ps: PrintedStack, theta: float, phi: float, factor: int = 4,
                            z_view=None) -> tuple[np.ndarray, np.ndarray]:
    """The same model on a grid ``factor`` times finer (each cell split into factor^2 copies of
    itself), area-averaged back: the model's nearest-cell sampling of each layer then rounds
    the ray's crossing to 1 / factor of a cell instead of a whole cell, so edges can be compared
    too. ``z_view`` (L,), when given, replaces the layer depths along the viewing ray only (the
    light still reaches the layers at their own depths): see :func:`ray_depths`."""
    from fab.appearance.lit import lit_fraction
    from fab.appearance.look import render_look

    f = int(factor)
    colour, alpha = ps.colour.repeat(f, axis=1).repeat(f, axis=2), ps.alpha.repeat(f, axis=1).repeat(f, axis=2)
    pitch = ps.pitch_mm / f
    lit = lit_fraction(alpha, ps.z_mm, pitch, math.asin(1.0 / ps.ior)).resampled()
    z = ps.z_mm if z_view is None else np.asarray(z_view, np.float64)
    look, cover = render_look(colour, alpha, lit, z, pitch, theta, phi, model=None)
    h, w = ps.alpha.shape[1:]
    return (look.reshape(h, f, w, f, 3).mean(axis=(1, 3)), cover.reshape(h, f, w, f).mean(axis=(1, 3)))


def edge_mask(ps: PrintedStack, theta: float, phi: float, radius: int = 1) -> np.ndarray:
    """(h, w) bool: output pixels near an edge of ink the ray can see, on any layer.

    Layer k is taken where the model's ray samples it (:func:`fab.evaluate.layer_offsets`); a
    pixel is near an edge of layer k when that layer's coverage varies within ``radius`` cells and
    some light from that layer can reach the viewer there (the layers in front leave any
    transmittance within the same window)."""
    from scipy.ndimage import maximum_filter, minimum_filter

    from fab.evaluate import layer_offsets

    L, h, w = ps.alpha.shape
    size = 2 * radius + 1
    edge = np.zeros((h, w), bool)
    clear = np.ones((h, w), np.float32)
    for k, (dr, dc) in enumerate(layer_offsets(ps.z_mm, ps.pitch_mm, theta, phi)):
        shifted = np.zeros((h, w), np.float32)
        rr = slice(max(0, -dr), min(h, h - dr))
        cc = slice(max(0, -dc), min(w, w - dc))
        shifted[rr, cc] = ps.alpha[k, rr.start + dr:rr.stop + dr, cc.start + dc:cc.stop + dc]
        varies = maximum_filter(shifted, size) - minimum_filter(shifted, size) > 0.01
        edge |= varies & (maximum_filter(clear, size) > 0.01)
        clear *= 1.0 - shifted
    return edge


def compare_alignment(pt: np.ndarray, se: np.ndarray, model: np.ndarray, cover: np.ndarray,
                      interior: np.ndarray) -> dict:
    """Path traced against the model over ``interior`` pixels (the stack's ink, away from edges):
    mean absolute and signed difference, correlation, the MAD noise alone would give, and the MAD
    after shifting the path-traced image by one pixel or mirroring it (alignment errors)."""
    sel = interior & (cover > 0.5)
    sel[:2] = sel[-2:] = False
    sel[:, :2] = sel[:, -2:] = False
    a, b, s = pt[sel], model[sel], se[sel]
    out = {"pixels": int(sel.sum()), "mad": float(np.mean(np.abs(a - b))), "mean_diff": float(np.mean(a - b)),
           "corr": float(np.corrcoef(a.ravel(), b.ravel())[0, 1]),
           "mad_noise_only": float(np.mean(s) * math.sqrt(2 / math.pi)), "mean_se": float(np.mean(s)),
           "p95_abs_diff": float(np.percentile(np.abs(a - b), 95)),
           "model_mean": float(np.mean(b)), "pt_mean": float(np.mean(a))}
    shifts = {}
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            moved = np.roll(pt, (-dr, -dc), axis=(0, 1))  # moved[r, c] = pt[r + dr, c + dc]
            shifts[f"{dr:+d},{dc:+d}"] = float(np.mean(np.abs(moved[sel] - b)))
    out["mad_shifted_rows_cols"] = shifts
    out["mad_mirrored"] = {"columns": float(np.mean(np.abs(pt[:, ::-1][sel] - b))),
                           "rows": float(np.mean(np.abs(pt[::-1][sel] - b)))}
    return out


def diff_png(path: Path, diff: np.ndarray, scale: float) -> None:
    """(H, W) signed values in [-scale, scale] as blue-white-red."""
    t = np.clip(diff / scale, -1, 1)
    white = 1 - np.abs(t)
    rgb = np.stack([np.where(t > 0, 1.0, white), white, np.where(t < 0, 1.0, white)], axis=-1)
    Image.fromarray(np.rint(rgb * 255).astype(np.uint8)).save(path)


def run_stack(args) -> int:
    """Part 2: render a printed stack as built (and with ``--validate`` check it against the model)."""
    t_all = time.perf_counter()
    out = make_out(args.out, "pt_stack_")
    ps = read_printed(Path(args.stack), args.grid)
    L, h, w = ps.alpha.shape
    views = parse_views(args.views)
    for th, _ in views:
        air_sine(th, ps.ior)
    # rgb variants carry the three channels along each path; a mono variant (mono_polarized: the
    # faces' s and p kept apart) renders each channel on its own, with the same seeds
    per_channel = "_mono" in args.variant
    if not (args.variant.endswith("_rgb") or per_channel):
        raise SystemExit("stack mode renders printed colours: use an rgb variant (llvm_ad_rgb) or a mono one "
                         "(llvm_ad_mono_polarized: one channel at a time)")
    if per_channel and args.validate:
        raise SystemExit("--validate uses pathtrace_check's clear BSDF: use an rgb variant")
    mi, dr = load_mitsuba(args.variant, args.threads)
    case = tile_case(ps.alpha, ps.pitch_mm, ps.z_mm, ps.tile_mm, ps.film_mm, ps.ior)
    interface = "clear" if args.validate else "fresnel"
    back = 0.0 if args.validate else args.back
    t0 = time.perf_counter()
    channels = [0, 1, 2] if per_channel else [None]
    scenes = []
    for ch in channels:
        colour = ps.colour if ch is None else ps.colour[..., ch]
        inks = {k: printed_ink(mi, ps.alpha[k], colour[k], back) for k in range(L)}
        scenes.append(mi.load_dict(scene_dict(mi, args.assembly, case, inks, interface,
                                              max_depth=args.max_depth, rr_depth=args.rr_depth)))
    # the ink bitmaps' registration: opacity at every cell centre of every layer against coverage
    registration = None if mi.is_polarized else check_registration(mi, dr, scenes[0], case)
    log(f"stack {L} x {h} x {w} px, pitch {ps.pitch_mm:.4f} mm; {args.assembly}, {interface} faces, ink back {back}; "
        f"registration mismatches {registration}; scene {time.perf_counter() - t0:.1f} s")
    info = {"command": command_line(), "stack": str(Path(args.stack).resolve()), "assembly": args.assembly,
            "layout": ASSEMBLIES[args.assembly],
            "interface": interface, "ink_back": back, "validate": bool(args.validate),
            "views": [list(v) for v in views], "grid": [h, w], "pitch_mm": ps.pitch_mm, "spp": args.spp,
            "z_mm": ps.z_mm.tolist(), "ior": ps.ior, "tile_mm": ps.tile_mm, "film_mm": ps.film_mm,
            "faces": faces_of(spans_of(args.assembly, case)), "registration_mismatches": registration,
            "channels_rendered_separately": per_channel,
            "camera_back_mm": CAMERA_BACK_MM, "se_png_scale": args.se_png_scale,
            "mitsuba": mi.__version__, "variant": args.variant, "threads": args.threads,
            "max_depth": args.max_depth, "rr_depth": args.rr_depth, "seconds": {}, "mean_se": {}}
    if args.validate:
        info["validation"] = {}
    for i, (th, ph) in enumerate(views):
        name = view_name(th, ph)
        t0 = time.perf_counter()
        look, se = np.empty((h, w, 3), np.float32), np.empty((h, w, 3), np.float32)
        for scene, ch in zip(scenes, channels):
            got, got_se = render_view(mi, scene, h, w, ps.pitch_mm, float(ps.z_mm[0]), th, ph, ps.ior, args.spp,
                                      args.seed + 101 * i, args.max_lanes, log)
            sel = slice(None) if ch is None else slice(ch, ch + 1)
            look[..., sel], se[..., sel] = got[..., sel], got_se[..., sel]
        info["seconds"][name] = time.perf_counter() - t0
        info["mean_se"][name] = float(se.mean())
        np.save(out / f"look_{name}.npy", look.astype(np.float32))
        np.save(out / f"look_{name}_se.npy", se.astype(np.float32))
        save_png(out / f"look_{name}.png", look)
        save_png(out / f"look_{name}_se.png", se * args.se_png_scale)
        log(f"  {name}: {info['seconds'][name]:.0f} s, mean radiance {look.mean():.4f}, mean se {se.mean():.4f}")
        if args.validate:
            model, cover = model_look(ps, th, ph)
            np.save(out / f"model_{name}.npy", model.astype(np.float32))
            save_png(out / f"model_{name}.png", model)
            diff_png(out / f"diff_{name}.png", (look - model).mean(axis=2), 0.1)
            edges = edge_mask(ps, th, ph)
            stats = compare_alignment(look, se, model, cover, ~edges)
            stats["all_covered"] = compare_alignment(look, se, model, cover, np.ones_like(edges))
            fine, fine_cover = model_look_supersampled(ps, th, ph, args.supersample)
            np.save(out / f"model_x{args.supersample}_{name}.npy", fine.astype(np.float32))
            diff_png(out / f"diff_x{args.supersample}_{name}.png", (look - fine).mean(axis=2), 0.1)
            stats[f"supersampled_x{args.supersample}_all_covered"] = compare_alignment(
                look, se, fine, np.maximum(cover, fine_cover), np.ones_like(edges))
            z_view = ray_depths(spans_of(args.assembly, case), ps.z_mm, th, ps.ior)
            exact, exact_cover = model_look_supersampled(ps, th, ph, args.supersample, z_view)
            diff_png(out / f"diff_x{args.supersample}_raypath_{name}.png", (look - exact).mean(axis=2), 0.1)
            stats[f"supersampled_x{args.supersample}_raypath_all_covered"] = {
                "z_view_mm": z_view.tolist(),
                **compare_alignment(look, se, exact, np.maximum(cover, exact_cover), np.ones_like(edges))}
            info["validation"][name] = stats
            ex = stats[f"supersampled_x{args.supersample}_raypath_all_covered"]
            log(f"  {name} vs the model x{args.supersample} along the real ray path (air gaps), every covered px: "
                f"MAD {ex['mad']:.4f} (noise alone {ex['mad_noise_only']:.4f}), corr {ex['corr']:.4f}")
            sup = stats[f"supersampled_x{args.supersample}_all_covered"]
            log(f"  {name} vs the model x{args.supersample}, every covered px: MAD {sup['mad']:.4f} "
                f"(noise alone {sup['mad_noise_only']:.4f}), corr {sup['corr']:.4f} over {sup['pixels']} px")
            log(f"  {name} vs model: MAD {stats['mad']:.4f} (noise alone {stats['mad_noise_only']:.4f}), "
                f"corr {stats['corr']:.4f}, mean diff {stats['mean_diff']:+.4f} over {stats['pixels']} px; "
                f"shifted/mirrored MAD " + ", ".join(f"{k} {v:.3f}" for k, v in stats["mad_shifted_rows_cols"].items())
                + f"; mirror cols {stats['mad_mirrored']['columns']:.3f}, rows {stats['mad_mirrored']['rows']:.3f}")
    info["total_seconds"] = time.perf_counter() - t_all
    (out / "stack_render.json").write_text(json.dumps(info, indent=1))
    log(f"wrote {out} in {info['total_seconds']:.0f} s")
    return 0


# --------------------------------------------------------------------------------------- main

def command_line() -> str:
    """This run's command line, as typed from the repository root."""
    return shlex.join(["python", os.path.relpath(sys.argv[0], ROOT) if os.path.isabs(sys.argv[0]) else sys.argv[0],
                       *sys.argv[1:]])


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def make_out(path: Path | None, prefix: str) -> Path:
    out = Path(path) if path else Path(tempfile.mkdtemp(prefix=prefix))
    out.mkdir(parents=True, exist_ok=True)
    return out


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="See the module docstring (benchmarks/pathtrace_assembly.py) for the scenes.")
    sub = p.add_subparsers(dest="mode", required=True)

    def common(q):
        q.add_argument("--out", type=Path, default=None, help="output folder (default: a new temporary folder)")
        q.add_argument("--variant", default="llvm_ad_rgb", help="Mitsuba variant (default llvm_ad_rgb)")
        q.add_argument("--threads", type=int, default=2)
        q.add_argument("--max-depth", type=int, default=MAX_DEPTH, help=f"path integrator max_depth ({MAX_DEPTH})")
        q.add_argument("--rr-depth", type=int, default=MAX_DEPTH,
                       help="path integrator rr_depth (default max_depth: no Russian roulette, see MAX_DEPTH)")
        q.add_argument("--seed", type=int, default=1)

    b = sub.add_parser("bare", help="bare-stack response of the three assemblies (bare.json, bare.md)")
    common(b)
    b.add_argument("--tile", default="borosilicate-4in", help="tile profile")
    b.add_argument("--layers", type=int, default=9, help="layers in the stack")
    b.add_argument("--assemblies", nargs="+", default=list(ASSEMBLIES), choices=list(ASSEMBLIES))
    b.add_argument("--K", default="0,0.2,0.5,0.9", help="ink reflectances, comma separated (include 0: the veil)")
    b.add_argument("--thetas", default="0,30", help="view angles inside the glass, degrees")
    b.add_argument("--measure-layers", default=None, help="layers to ink, comma separated (default 1..L-1)")
    b.add_argument("--region-mm", type=float, default=REGION_MM, help="side of the central square measured")
    b.add_argument("--target-se", type=float, default=0.0015, help="trace until the mean's standard error is below")
    b.add_argument("--chunk", type=int, default=1 << 18, help="rays per chunk")
    b.add_argument("--max-chunks", type=int, default=32)
    b.add_argument("--from-json", type=Path, default=None,
                   help="trace nothing: recompute the derived figures and bare.md from a bare.json written earlier")

    s = sub.add_parser("stack", help="render a printed stack folder as built")
    common(s)
    s.add_argument("stack", help="stack folder (stack.json + layer_NN.png)")
    s.add_argument("--assembly", default="air-gap-loose-film", choices=list(ASSEMBLIES))
    s.add_argument("--views", default="0,0;30,0", help='views "theta,phi;..." in degrees inside the medium')
    s.add_argument("--grid", type=int, default=128, help="longer side of the render grid, px (area average)")
    s.add_argument("--spp", type=int, default=1024, help="rays per pixel")
    s.add_argument("--back", type=float, default=0.85, help="albedo of the ink's back (the white underbase)")
    s.add_argument("--validate", action="store_true",
                   help="clear faces, black ink backs, and compare with the first-order model")
    s.add_argument("--supersample", type=int, default=4,
                   help="--validate also compares with the model on a grid this many times finer, averaged back")
    s.add_argument("--max-lanes", type=int, default=1 << 22, help="rays traced at once")
    s.add_argument("--se-png-scale", type=float, default=10.0, help="the se PNG shows se times this")

    c = sub.add_parser("coated", help="a coated ink (its own resin surface) alone in the room: K_air(R)")
    common(c)
    c.add_argument("--tile", default="borosilicate-4in", help="tile profile")
    c.add_argument("--K", default="0,0.2,0.5,0.9", help="body reflectances R, comma separated (as bare's K)")
    c.add_argument("--thetas", default="0,30", help="view angles inside the glass, degrees")
    c.add_argument("--target-se", type=float, default=0.0005)

    m = sub.add_parser("compare", help="the nominal airlight of each assembly against bare.json")
    m.add_argument("--bare", type=Path, required=True, help="bare.json (the polarised run: the ground truth)")
    m.add_argument("--coated", type=Path, default=None, help="coated.json (needed for the laminated block)")
    m.add_argument("--tile", default="borosilicate-4in", help="the air-gap tile profile")
    m.add_argument("--laminated-tile", default="borosilicate-4in-laminated", help="the laminated tile profile")
    m.add_argument("--out", type=Path, default=None, help="output folder (default: a new temporary folder)")

    j = sub.add_parser("judge", help="path-traced renders of stacks judged against the mesh, beside the model")
    j.add_argument("--stacks", nargs="+", type=Path, required=True, help="stack folders")
    j.add_argument("--renders", nargs="+", type=Path, required=True, help="their stack-mode output folders")
    j.add_argument("--floor-stack", type=Path, required=True, help="the uncorrected stack (the geometry floor)")
    j.add_argument("--mesh", type=Path, default=ROOT / "examples" / "spot" / "spot_triangulated.obj")
    j.add_argument("--grid", type=int, default=128, help="the renders' grid (stack mode's --grid)")
    j.add_argument("--out", type=Path, default=None, help="output folder (default: a new temporary folder)")
    return p.parse_args(argv)


def coated_ink(R: float) -> dict:
    """An ink with a surface of its own: body reflectance R under a smooth resin coating of the
    glass's index (Mitsuba ``plastic``, internal scattering on), its gloss left out (a printed
    colour is the diffuse light)."""
    return {"type": "plastic", "diffuse_reflectance": {"type": "rgb", "value": float(R)},
            "int_ior": float(COATING_IOR), "ext_ior": 1.0, "nonlinear": True, "specular_reflectance": 0.0}


#: Index of a printed ink's resin surface: the tile's (index-matched by the lamination).
COATING_IOR = 1.473


def run_coated(args) -> int:
    """The coated ink alone in the room: K_air(R) per view angle."""
    from profiles import load_tile

    out = make_out(args.out, "pt_coated_")
    mi, dr = load_mitsuba(args.variant, args.threads)
    tile = load_tile(args.tile)
    z = np.arange(2) * tile.layer_spacing_mm
    case = tile_case(np.zeros((2, 1, 1)), tile.width_mm, z, tile.thickness_mm, tile.film_thickness_mm,
                     tile.refractive_index)
    Rs, thetas = [float(k) for k in args.K.split(",")], [float(t) for t in args.thetas.split(",")]
    result = {"command": command_line(), "tile": tile.id, "coating_ior": COATING_IOR, "R": Rs, "thetas_deg": thetas,
              "variant": args.variant, "K_air": {}}
    seed = args.seed
    for th in thetas:
        row = {}
        for R in Rs:
            scene = mi.load_dict(scene_dict(mi, "air-gap", case, {0: coated_ink(R)}, glass=False,
                                            max_depth=args.max_depth, rr_depth=args.rr_depth))
            seed += 1
            e = measure_region(mi, scene, [], 0.0, th, case.ior, seed, target_se=args.target_se, chunk=1 << 18,
                               max_chunks=16)
            row[f"{R:g}"] = e.as_dict()
            log(f"coated ink R {R:g}, theta {th:g}: K_air {e.mean:.4f} +- {e.se:.4f}")
        result["K_air"][f"{th:g}"] = row
    (out / "coated.json").write_text(json.dumps(result, indent=1))
    log(f"wrote {out / 'coated.json'}")
    return 0


def run_compare(args) -> int:
    """The nominal airlight of each assembly against the path-traced bare stacks."""
    from profiles import load_tile
    from fab.absorption import AirlightModel, ObliqueLaw
    from fab.appearance.look import medium_terms
    from profiles.nominal_medium import Assembly, linear_terms, oblique_law

    out = make_out(args.out, "pt_compare_")
    bare = json.loads(Path(args.bare).read_text())
    coated = json.loads(Path(args.coated).read_text()) if args.coated else None
    Ks = bare["K"]
    tiles = {"air-gap-loose-film": args.tile, "air-gap": None, "laminated": args.laminated_tile}
    base = load_tile(args.tile)
    rows, result = [], {"bare": str(args.bare), "coated": str(args.coated) if args.coated else None, "assemblies": {}}
    for name, entry in bare["assemblies"].items():
        kind, film = {"air-gap-loose-film": ("air-gap", "loose"), "air-gap": ("air-gap", "bonded"),
                      "laminated": ("laminated", "bonded")}[name]
        asm = Assembly(kind, base.refractive_index, base.layer_spacing_mm, film, FILM_IOR,
                       0.5 * min(base.width_mm, base.height_mm))
        profile = load_tile(tiles[name]).airlight if tiles[name] else None
        from profiles.nominal_medium import nominal_airlight
        fitted = nominal_airlight(asm)
        profile_model = AirlightModel(np.full(3, fitted.A), np.full(3, fitted.sigma_per_mm),
                                      np.full(3, fitted.beta_per_mm), ObliqueLaw.from_record(oblique_law(asm)))
        result["assemblies"][name] = {}
        for th, t in entry["theta"].items():
            for k, r in t["layers"].items():
                values = np.array([r["radiance"][f"{K:g}"]["mean"] for K in Ks])
                if kind == "laminated":
                    if coated is None:
                        continue
                    colour = np.array([coated["K_air"][th][f"{K:g}"]["mean"] for K in Ks])
                else:
                    colour = np.asarray(Ks, np.float64)
                veil = float(values[0])
                pos = colour > 0
                slope = float(np.dot(colour[pos], values[pos] - veil) / np.dot(colour[pos], colour[pos]))
                m_veil, m_slope = linear_terms(asm, int(k), float(th))
                terms = medium_terms(profile_model, int(k) * base.layer_spacing_mm, float(th))
                p_t, p_veil = float(terms[0][0]), float(terms[1][0])
                rec = {"path_traced": {"veil": veil, "transmittance": slope},
                       "layer_model": {"veil": m_veil, "transmittance": m_slope},
                       "profile_model": {"veil": p_veil, "transmittance": p_t}}
                result["assemblies"][name].setdefault(th, {})[k] = rec
                rows.append((name, th, int(k), rec))
    lines = ["# The nominal airlight against the path tracer", "",
             f"Path tracing: `{args.bare}`" + (f" and `{args.coated}`" if args.coated else "") + ".",
             "Transmittance: the least-squares slope through the veil of the radiance against the ink's",
             "colour in air (the laminated block's inks have their own resin surface: `coated` mode).",
             "*Layer*: the nominal model of that layer before the profile's fit; *profile*: the tile",
             "profile's fitted `A (1 - exp(-beta d))` and `exp(-sigma d)`, scaled at an angle by its oblique law (the faces' Fresnel at that angle).", "",
             "| assembly | theta | layer | veil PT | veil layer | veil profile | t PT | t layer | t profile | "
             "profile / PT: veil, t |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for name, th, k, rec in rows:
        pt, lm, pm = rec["path_traced"], rec["layer_model"], rec["profile_model"]
        lines.append(f"| {name} | {th} | {k} | {pt['veil']:.3f} | {lm['veil']:.3f} | {pm['veil']:.3f} | "
                     f"{pt['transmittance']:.3f} | {lm['transmittance']:.3f} | {pm['transmittance']:.3f} | "
                     f"{pm['veil'] / pt['veil']:.2f}, {pm['transmittance'] / pt['transmittance']:.2f} |")
    (out / "compare.json").write_text(json.dumps(result, indent=1))
    (out / "compare.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def run_judge(args) -> int:
    """Path-traced looks of stacks against the mesh, beside the model's (module docstring)."""
    from fab import evaluate
    from fab.appearance.judge import look_errors
    from fab.appearance.lit import INTER_REFLECTION_FILL, lit_fraction
    from fab.appearance.look import render_look
    from fab.appearance.stack_look import look_layers, tile_airlight
    from fab.absorption import ObliqueLaw
    from profiles.loader import oblique_law_of_record
    from fab.colour import srgb_to_linear
    from fab.exchange.mesh_files import load_mesh
    from fab.exchange.stack_folder import read_stack

    out = make_out(args.out, "pt_judge_")
    floor_stack = read_stack(args.floor_stack)
    floor_layers = look_layers(floor_stack.images, floor_stack.pixel_pitch_mm, args.grid)
    z = np.asarray(floor_stack.z_mm, np.float64)
    mesh = evaluate.mesh_in_stack_coordinates(floor_stack, load_mesh(args.mesh))
    h, w = floor_layers.shape
    result, lines = {"mesh": str(args.mesh), "floor_stack": str(args.floor_stack), "stacks": {}}, []
    lines += ["| stack | view | added PT | added model | contrast kept PT | model | SSIM PT | model | "
              "adapted PT | floor |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for stack_dir, render_dir in zip(args.stacks, args.renders):
        stack = read_stack(stack_dir)
        layers = look_layers(stack.images, stack.pixel_pitch_mm, args.grid)
        model = tile_airlight(stack.tile)
        surround = (stack.steps or {}).get("surround", 1.0)
        if model is not None:
            model = model.with_surround(surround).with_oblique(ObliqueLaw.of(oblique_law_of_record(stack.tile)))
        cone = math.asin(1.0 / float(stack.tile["refractive_index"]))
        lit = lit_fraction(layers.alpha, z, layers.pitch_mm, cone).with_fill(INTER_REFLECTION_FILL).resampled()
        info = json.loads((Path(render_dir) / "stack_render.json").read_text())
        rows = {}
        for theta, phi in info["views"]:
            name = view_name(theta, phi)
            pt = np.load(Path(render_dir) / f"look_{name}.npy").astype(np.float32)
            rgb, covered = evaluate.render_mesh(mesh, h, w, layers.pitch_mm, float(z[0]), theta, phi)
            albedo = srgb_to_linear(rgb)
            plain, cover = render_look(floor_layers.colour, floor_layers.alpha, np.ones_like(floor_layers.alpha), z,
                                       floor_layers.pitch_mm, theta, phi, None)
            _, coverage = render_look(layers.colour, layers.alpha, np.ones_like(layers.alpha), z, layers.pitch_mm,
                                      theta, phi, None)
            mask = covered & (coverage >= 0.5)
            floor = look_errors(plain, albedo, covered & (cover >= 0.5), hue=False)[0].raw_mean
            got = look_errors(pt, albedo, mask, hue=False)[0]
            modelled, _ = render_look(layers.colour, layers.alpha, lit, z, layers.pitch_mm, theta, phi, model)
            mod = look_errors(modelled, albedo, mask, hue=False)[0]
            rows[name] = {"theta_deg": theta, "phi_deg": phi, "floor": floor,
                          "path_traced": {"adapted": got.adapted_mean, "added": got.adapted_mean - floor,
                                          "contrast_kept": got.contrast_kept, "ssim_lightness": got.ssim_lightness,
                                          "von_kries": got.von_kries_mean},
                          "model": {"adapted": mod.adapted_mean, "added": mod.adapted_mean - floor,
                                    "contrast_kept": mod.contrast_kept, "ssim_lightness": mod.ssim_lightness}}
            r = rows[name]
            lines.append(f"| {Path(stack_dir).name} | {name} | {r['path_traced']['added']:.2f} | {r['model']['added']:.2f} | "
                         f"{got.contrast_kept:.2f} | {mod.contrast_kept:.2f} | {got.ssim_lightness:.2f} | "
                         f"{mod.ssim_lightness:.2f} | {got.adapted_mean:.2f} | {floor:.2f} |")
        result["stacks"][str(stack_dir)] = {"renders": str(render_dir), "variant": info.get("variant"),
                                            "spp": info.get("spp"), "views": rows}
    (out / "judge.json").write_text(json.dumps(result, indent=1))
    (out / "judge.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def main(argv=None) -> int:
    args = parse_args(argv)
    return {"bare": run_bare, "stack": run_stack, "coated": run_coated, "compare": run_compare,
            "judge": run_judge}[args.mode](args)


if __name__ == "__main__":
    sys.exit(main())
