"""Measure how surface stacks *look* through their glass: the appearance figures of docs/quality.md.

For each mesh the projection is computed once (mean-view, default options); every correction is
then applied to the same layers, encoded to 8-bit as a stack folder holds them, and judged by the
appearance model (DESIGN 4.8: lit fraction inside the critical cone, airlight along the slanted
path, black background) against the mesh from straight on and from 30 and 40 degrees at four
azimuths. Reported per angle (mean over the azimuths): raw and adapted CIEDE2000 of the look, the
geometry floor (the uncorrected stack's printed colours in clear air: misregistration alone) and
the error the medium and the light add (adapted look less the floor), and the hue error.

``--sweep`` measures the look correction's parameters one grid at a time (the choice of the
defaults); the report goes to ``--out`` only.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from fab.absorption import AirlightModel
from fab.appearance.lit import INTER_REFLECTION_FILL, lit_fraction
from fab.appearance.look import Room
from fab.appearance.refine import RefineOptions
from fab.appearance.refine import ViewTarget
from fab.appearance.score import ViewLook, mesh_views, score_looks
from fab.colour import from_uint8, linear_to_srgb, srgb_to_linear, to_uint8
from fab.exchange.mesh_files import load_mesh
from fab.pipeline import SurfaceOptions, correct_layers, place_surface
from fab.placement import parse_view
from fab.projection import project
from profiles import load_tile

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "meshes"
#: (name, path, view) of the meshes judged: every mesh of ../shared/data/meshes.
MESHES = [
    ("Spot", ROOT / "examples/spot/spot_triangulated.obj", "+x"),
    ("Bob", SHARED / "bob/bob_tri.obj", "-z"),
    ("Fuze", SHARED / "fuze/fuze.obj", "+x"),
    ("BoxTextured", SHARED / "khronos/BoxTextured.glb", "+z:30,30,0"),
    ("CesiumMilkTruck", SHARED / "khronos/CesiumMilkTruck.glb", "+z"),
    ("Birch", SHARED / "quaternius_trees/BirchTree_1.glb", "+z"),
    ("BirchDead", SHARED / "quaternius_trees/BirchTree_Dead_1.glb", "+z"),
]
VIEWS = [(0.0, 0.0)] + [(t, p) for t in (30.0, 40.0) for p in (0.0, 90.0, 180.0, 270.0)]
THETAS = (0.0, 30.0, 40.0)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@dataclass
class Case:
    """One mesh, projected once, with everything the judge reuses."""

    name: str
    geometry: object
    alpha: np.ndarray
    albedo: np.ndarray
    lit: np.ndarray
    meshes: list[ViewTarget]
    model: AirlightModel
    cone_rad: float
    floor: list[ViewLook]
    seconds: dict
    placed: object = None


def encode_decode(colour: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Printed linear colour as an 8-bit stack folder holds it (sRGB), decoded back."""
    return srgb_to_linear(from_uint8(to_uint8(linear_to_srgb(colour)))) * (alpha[..., None] > 0)


def prepare(name: str, path: Path, view: str, resolution: int, layers: int = 9,
            tile_name: str = "borosilicate-4in") -> Case:
    """Place and project a mesh; ray-cast it for every view; the floor."""
    tile = load_tile(tile_name)
    placed = place_surface(load_mesh(path), parse_view(view), tile, layers, resolution)
    g = placed.geometry
    t0 = time.perf_counter()
    proj = project("mean-view", placed.mesh, g, SurfaceOptions().projection)
    seconds = {"projection": time.perf_counter() - t0}
    cone = math.radians(tile.critical_angle_deg)
    t0 = time.perf_counter()
    lit = lit_fraction(proj.alpha, g.z_mm, g.pixel_pitch_mm, cone).with_fill(INTER_REFLECTION_FILL).resampled()
    seconds["lit fraction"] = time.perf_counter() - t0
    meshes = mesh_views(placed.mesh, (g.height_px, g.width_px), g.pixel_pitch_mm, float(g.z_mm[0]), VIEWS)
    plain = encode_decode(proj.albedo, proj.alpha)
    floor = score_looks(plain, proj.alpha, np.ones_like(proj.alpha), g.z_mm, g.pixel_pitch_mm, meshes, None)
    return Case(name, g, proj.alpha, proj.albedo, lit, meshes, AirlightModel.from_profile(tile.airlight),
                cone, floor, seconds, placed)


def refined(case: Case, options: SurfaceOptions, refine: RefineOptions = RefineOptions()) -> tuple[np.ndarray, float]:
    """Printed colours refined over the views of ``refine`` (as ``compute --refine``), and seconds."""
    from fab.raycast import SurfaceCaster

    t0 = time.perf_counter()
    colour = correct_layers(case.alpha, case.albedo, case.geometry, replace(options, refine=refine),
                            caster=SurfaceCaster(case.placed.mesh))
    return colour, time.perf_counter() - t0


def options_for(case: Case, corrections: str, **look) -> SurfaceOptions:
    """SurfaceOptions for a named correction: 'none', 'paper', 'look' (the default: compression
    measured per stack) or 'look' with fixed look parameters given as keywords."""
    base = SurfaceOptions(airlight=case.model, light_cone_rad=case.cone_rad)
    if corrections == "none":
        return replace(base, shadow_correction=False, absorption=False)
    if corrections == "paper":
        return replace(base, corrections="paper")
    if not look:
        return base
    compress = look.pop("reference_layers", base.compress_layers)
    return replace(base, compress_layers=compress, look=replace(base.look, **look), measured=())


def judge(case: Case, colour: np.ndarray, room: Room | None = None) -> list[ViewLook]:
    """The look of printed colours ``colour`` (linear, before encoding) from every view."""
    g = case.geometry
    printed = encode_decode(colour, case.alpha)
    intended = encode_decode(case.albedo, case.alpha)
    return score_looks(printed, case.alpha, case.lit, g.z_mm, g.pixel_pitch_mm, case.meshes, case.model,
                       room, intended=intended)


def corrected(case: Case, options: SurfaceOptions, notes: dict | None = None) -> tuple[np.ndarray, float]:
    """Printed colours under ``options`` and the seconds the corrections took."""
    t0 = time.perf_counter()
    colour = correct_layers(case.alpha, case.albedo, case.geometry, options, notes=notes)
    return colour, time.perf_counter() - t0


def by_theta(looks: list[ViewLook], value) -> list[float]:
    """Mean over azimuths of ``value(view)`` at each angle of :data:`THETAS`."""
    return [float(np.mean([value(v) for v in looks if v.theta_deg == t])) for t in THETAS]


def summary(case: Case, looks: list[ViewLook]) -> dict:
    """Per angle: raw, adapted, floor, added (adapted less the raw floor) and hue p99."""
    floor = by_theta(case.floor, lambda v: v.errors.raw_mean)
    adapted = by_theta(looks, lambda v: v.errors.adapted_mean)
    return {"raw": by_theta(looks, lambda v: v.errors.raw_mean), "adapted": adapted, "floor": floor,
            "added": [a - f for a, f in zip(adapted, floor)],
            "hue": by_theta(looks, lambda v: v.hue_p99_deg)}


def fmt(values, digits: int = 2) -> str:
    return " / ".join(f"{v:.{digits}f}" for v in values)


SWEEP = {"shadow_level": [1.0, 0.7, 0.5, 0.35, 0.25], "reference_layers": [0, 2, 3, 5, 8],
         "design_theta_deg": [0.0, 20.0]}


def run_sweep(cases: list[Case]) -> list[str]:
    """Every combination of :data:`SWEEP`; markdown rows sorted by the mean added error."""
    rows = []
    keys = list(SWEEP)
    for values in itertools.product(*(SWEEP[k] for k in keys)):
        params = dict(zip(keys, values))
        per_case = []
        for case in cases:
            colour, _ = corrected(case, options_for(case, "look", **params))
            per_case.append(summary(case, judge(case, colour)))
        added = np.mean([s["added"] for s in per_case], axis=0)
        raw = np.mean([s["raw"] for s in per_case], axis=0)
        rows.append((float(np.mean(added)), params, added, raw, per_case))
        log(f"  {params}: added {fmt(added)}, raw {fmt(raw)}")
    rows.sort(key=lambda r: r[0])
    out = ["| shadow level | reference layers | design angle | added 0 / 30 / 40 (mean of meshes) | raw 0 / 30 / 40 | "
           + " | ".join(f"{c.name} added" for c in cases) + " |",
           "|---:|---:|---:|---|---|" + "---|" * len(cases)]
    for _, p, added, raw, per_case in rows:
        out.append(f"| {p['shadow_level']:g} | {p['reference_layers']:g} | {p['design_theta_deg']:g} | {fmt(added)} | "
                   f"{fmt(raw, 1)} | " + " | ".join(fmt(s["added"]) for s in per_case) + " |")
    return out


CONFIGS = ("none", "paper", "look 0.5/3", "look", "look+refine")


def appearance_lines(resolutions, names=None) -> tuple[list[str], dict]:
    """Markdown tables: every mesh found, at each resolution, under every correction of CONFIGS;
    and the summaries, ``results[res][mesh][config]``."""
    chosen = [m for m in MESHES if m[1].is_file() and (names is None or m[0] in names)]
    lines, results = [], {}
    for res in resolutions:
        lines += [f"### {res} px", "", "| mesh | corrections | raw 0 / 30 / 40 | adapted | floor | added | "
                  "added / uncorrected | hue p99 |", "|---|---|---|---|---|---|---|---|"]
        for name, path, view in chosen:
            t0 = time.perf_counter()
            case = prepare(name, path, view, res)
            log(f"{name} {res} px prepared in {time.perf_counter() - t0:.1f} s")
            plain = None
            for label in CONFIGS:
                notes: dict = {}
                if label == "look+refine":
                    colour, seconds = refined(case, options_for(case, "look"))
                elif label == "look 0.5/3":
                    colour, seconds = corrected(case, options_for(case, "look", shadow_level=0.5, reference_layers=3))
                else:
                    colour, seconds = corrected(case, options_for(case, label), notes)
                s = summary(case, judge(case, colour))
                s["seconds"] = seconds
                results.setdefault(res, {}).setdefault(name, {})[label] = s
                plain = s if plain is None else plain
                ratio = [a / u if u > 0 else float("nan") for a, u in zip(s["added"], plain["added"])]
                shown = label if "look" not in notes else (
                    f"look (measured: {notes['look']['shadow_level']:g} / {notes['look']['reference_layers']:g})")
                lines.append(f"| {case.name} ({view}) | {shown} | {fmt(s['raw'])} | {fmt(s['adapted'])} | "
                             f"{fmt(s['floor'])} | {fmt(s['added'])} | {fmt(ratio)} | {fmt(s['hue'], 1)} |")
                log(lines[-1])
        lines.append("")
    return lines, results


def verdict_lines(results: dict, res: int, config: str = "look") -> list[str]:
    """The issue's targets at ``res`` px for ``config``, each stated as held or not, per mesh and
    angle: the added error at most a third of the uncorrected one (or under 0.3) and at most 1.0;
    hue p99 under 10 deg."""
    out = []
    for name, per in results.get(res, {}).items():
        got, plain = per[config], per["none"]
        cells = []
        for i, theta in enumerate(THETAS):
            a, u = got["added"][i], plain["added"][i]
            ok = (a <= max(u / 3.0, 0.3)) and a <= 1.0
            hue_ok = not (got["hue"][i] > 10.0)
            cells.append(f"{theta:g} deg: added {a:.2f} vs uncorrected {u:.2f} "
                         f"{'**holds**' if ok else '**does not hold**'}, hue p99 {got['hue'][i]:.1f} "
                         f"{'(holds)' if hue_ok else '(does not hold)'}")
        out.append(f"- {name}: " + "; ".join(cells) + ".")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", type=Path, required=True, help="markdown report to write")
    p.add_argument("--resolution", type=int, nargs="+", default=[512])
    p.add_argument("--meshes", nargs="+", default=None, help="names of MESHES to judge (default: all found)")
    p.add_argument("--sweep", action="store_true", help="sweep the look correction's parameters")
    args = p.parse_args(argv)
    lines = ["# Appearance of surface stacks", ""]
    if args.sweep:
        chosen = [m for m in MESHES if m[1].is_file() and (args.meshes is None or m[0] in args.meshes)]
        for res in args.resolution:
            cases = [prepare(name, path, view, res) for name, path, view in chosen]
            lines += [f"## Sweep of the look correction at {res} px", "", *run_sweep(cases), ""]
    else:
        tables, results = appearance_lines(args.resolution, args.meshes)
        lines += tables + ["## Against the targets", ""] + verdict_lines(results, args.resolution[0]) + [""]
    from fab.exchange.atomic import atomic_write_text

    atomic_write_text(args.out, "\n".join(lines) + "\n")
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
