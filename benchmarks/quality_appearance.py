"""Measure how surface stacks *look* through their glass: the appearance figures of docs/quality.md.

For each mesh the projection is computed once (mean-view, default options); every correction is
then applied to the same layers, encoded to 8-bit as a stack folder holds them, and judged by the
appearance model (DESIGN 4.8: lit fraction inside the critical cone, airlight along the slanted
path, black background) against the mesh from straight on and from 30 and 40 degrees at four
azimuths. Reported per angle (mean over the azimuths): raw and adapted CIEDE2000 of the look, the
geometry floor (the uncorrected stack's printed colours in clear air: misregistration alone) and
the error the medium and the light add (adapted look less the floor), the contrast kept (L*
p95-p5 of the look over the albedo's), the SSIM of lightness, the von Kries (gain-only) error and
the hue error.

``--medium today`` computes and judges every stack under the nominal medium the project shipped
before the assembly was modelled (A 0.5 grey, sigma = beta = 0.0457/mm), ``--tile`` on another
tile (e.g. ``borosilicate-4in-laminated``). ``--tradeoff`` measures the depth-graded targets'
settings one at a time (every contrast level, with and without aerial perspective): contrast
kept against added error, one point per setting and mesh, as a table and as a figure
(``--figure PNG``). ``--sweep`` measures the one-target correction's parameters. Reports go to
``--out`` only.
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
from fab.surface.pipeline import SurfaceOptions, correct_layers, place_surface
from fab.placement import parse_view
from fab.surface.projection import project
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


#: The nominal medium shipped before the assembly was modelled (borosilicate-4in): A 0.5 grey,
#: sigma = beta = 0.0457/mm, one way.
TODAY = AirlightModel(np.full(3, 0.5), np.full(3, 0.0457), np.full(3, 0.0457))


def prepare(name: str, path: Path, view: str, resolution: int, layers: int = 9,
            tile_name: str = "borosilicate-4in", model: AirlightModel | None = None) -> Case:
    """Place and project a mesh; ray-cast it for every view; the floor. ``model`` replaces the
    tile's medium."""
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
    return Case(name, g, proj.alpha, proj.albedo, lit, meshes,
                model if model is not None else AirlightModel.from_profile(tile.airlight), cone, floor, seconds, placed)


def refined(case: Case, options: SurfaceOptions, refine: RefineOptions = RefineOptions()) -> tuple[np.ndarray, float]:
    """Printed colours refined over the views of ``refine`` (as ``compute --refine``), and seconds."""
    from fab.surface.raycast import SurfaceCaster

    t0 = time.perf_counter()
    colour = correct_layers(case.alpha, case.albedo, case.geometry, replace(options, refine=refine),
                            caster=SurfaceCaster(case.placed.mesh))
    return colour, time.perf_counter() - t0


def options_for(case: Case, corrections: str, **look) -> SurfaceOptions:
    """SurfaceOptions for a named correction: 'none', 'paper', 'look' (the default: depth-graded
    targets chosen per stack), 'look one target' (the earlier default: one target, its compression
    measured per stack), 'look' with ``contrast`` / ``grading`` fixed, or 'look' with fixed
    one-target parameters given as keywords."""
    base = SurfaceOptions(airlight=case.model, light_cone_rad=case.cone_rad)
    if corrections == "none":
        return replace(base, shadow_correction=False, absorption=False)
    if corrections == "paper":
        return replace(base, corrections="paper")
    if corrections == "look one target":
        return replace(base, targets="uniform")
    if set(look) <= {"contrast", "grading"}:
        return replace(base, **look)
    compress = look.pop("reference_layers", base.compress_layers)
    return replace(base, compress_layers=compress, look=replace(base.look, **look), measured=(), targets="uniform")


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
    """Per angle: raw, adapted, floor, added (adapted less the raw floor), contrast kept, SSIM of
    lightness, von Kries error and hue p99 (means over the azimuths; NaN-aware where a flat
    object keeps no contrast)."""
    floor = by_theta(case.floor, lambda v: v.errors.raw_mean)
    adapted = by_theta(looks, lambda v: v.errors.adapted_mean)

    def nan_mean(value):
        return [float(np.nanmean([value(v) for v in looks if v.theta_deg == t]))
                if np.isfinite([value(v) for v in looks if v.theta_deg == t]).any() else float("nan")
                for t in THETAS]

    return {"raw": by_theta(looks, lambda v: v.errors.raw_mean), "adapted": adapted, "floor": floor,
            "added": [a - f for a, f in zip(adapted, floor)],
            "kept": nan_mean(lambda v: v.errors.contrast_kept),
            "ssim": by_theta(looks, lambda v: v.errors.ssim_lightness),
            "von_kries": by_theta(looks, lambda v: v.errors.von_kries_mean),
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


CONFIGS = ("none", "paper", "look one target", "look")


def appearance_lines(resolutions, names=None, tile_name: str = "borosilicate-4in", model=None,
                     configs=CONFIGS) -> tuple[list[str], dict]:
    """Markdown tables: every mesh found, at each resolution, under every correction of
    ``configs``; and the summaries, ``results[res][mesh][config]``."""
    chosen = [m for m in MESHES if m[1].is_file() and (names is None or m[0] in names)]
    lines, results = [], {}
    for res in resolutions:
        lines += [f"### {res} px", "", "| mesh | corrections | contrast kept 0 / 30 / 40 | added | SSIM | "
                  "adapted | von Kries | raw | floor | hue p99 |", "|---|---|---|---|---|---|---|---|---|---|"]
        for name, path, view in chosen:
            t0 = time.perf_counter()
            case = prepare(name, path, view, res, tile_name=tile_name, model=model)
            log(f"{name} {res} px prepared in {time.perf_counter() - t0:.1f} s")
            for label in configs:
                notes: dict = {}
                if label == "look+refine":
                    colour, seconds = refined(case, options_for(case, "look"))
                else:
                    colour, seconds = corrected(case, options_for(case, label), notes)
                s = summary(case, judge(case, colour))
                s["seconds"] = seconds
                s["notes"] = notes.get("look", {})
                results.setdefault(res, {}).setdefault(name, {})[label] = s
                lines.append(f"| {case.name} ({view}) | {describe_choice(label, notes)} | {fmt(s['kept'])} | "
                             f"{fmt(s['added'])} | {fmt(s['ssim'])} | {fmt(s['adapted'])} | {fmt(s['von_kries'])} | "
                             f"{fmt(s['raw'])} | {fmt(s['floor'])} | {fmt(s['hue'], 1)} |")
                log(lines[-1])
        lines.append("")
    return lines, results


def describe_choice(label: str, notes: dict) -> str:
    """A correction's label with what it chose."""
    look = notes.get("look", {})
    if "kappa" in look:
        return f"{label} (contrast level {look['kappa']:g}, grading {look['grading']:g})"
    if "shadow_level" in look:
        return f"{label} (shadow level {look['shadow_level']:g} / reference {look['reference_layers']:g})"
    return label


def verdict_lines(results: dict, res: int, config: str = "look", baseline: str = "look one target",
                  kept_floor=(0.6, 0.5), added_max: float = 2.0, oblique_slack: float = 0.5) -> list[str]:
    """The contrast issue's targets at ``res`` px for ``config``, each stated as held or not, per
    mesh: contrast kept at least ``kept_floor`` straight on / at 40 deg; added error at most
    ``added_max`` straight on and at 40 deg no more than ``oblique_slack`` above ``baseline``."""
    out = []
    for name, per in results.get(res, {}).items():
        got, base = per[config], per.get(baseline)
        kept0, kept40 = got["kept"][0], got["kept"][2]
        cells = []
        for label, value, floor in (("contrast kept 0 deg", kept0, kept_floor[0]),
                                    ("contrast kept 40 deg", kept40, kept_floor[1])):
            verdict = "n/a (flat albedo)" if not np.isfinite(value) else ("holds" if value >= floor else "does not hold")
            cells.append(f"{label} {value:.2f} (>= {floor:g}: {verdict})")
        a0 = got["added"][0]
        cells.append(f"added 0 deg {a0:.2f} (<= {added_max:g}: {'holds' if a0 <= added_max else 'does not hold'})")
        if base is not None:
            a40, b40 = got["added"][2], base["added"][2]
            cells.append(f"added 40 deg {a40:.2f} vs {baseline} {b40:.2f} "
                         f"({'holds' if a40 <= b40 + oblique_slack else 'does not hold'})")
        out.append(f"- {name}: " + "; ".join(cells) + ".")
    return out


#: Settings of the trade-off: every contrast level of the path, with and without aerial perspective.
TRADEOFF_GRADINGS = (0.0, 1.0)


def tradeoff_lines(cases: list[Case], figure: Path | None = None) -> list[str]:
    """Contrast kept against added error, one point per setting (contrast level x grading) and
    mesh, straight on and at 40 deg; the default's choice marked. Optionally a PNG scatter."""
    from fab.appearance.reference import DEFAULT_KAPPAS

    out = ["| mesh | contrast level | grading | kept 0 | added 0 | kept 40 | added 40 | SSIM 0 | chosen |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    points = []
    for case in cases:
        notes: dict = {}
        colour, _ = corrected(case, options_for(case, "look"), notes)
        chosen = (notes["look"]["kappa"], notes["look"]["grading"])
        for kappa in DEFAULT_KAPPAS:
            for grading in TRADEOFF_GRADINGS:
                colour, _ = corrected(case, options_for(case, "look", contrast=kappa, grading=grading))
                s = summary(case, judge(case, colour))
                mark = "**default**" if (kappa, grading) == chosen else ""
                out.append(f"| {case.name} | {kappa:g} | {grading:g} | {s['kept'][0]:.2f} | {s['added'][0]:.2f} | "
                           f"{s['kept'][2]:.2f} | {s['added'][2]:.2f} | {s['ssim'][0]:.2f} | {mark} |")
                points.append((case.name, kappa, grading, s, bool(mark)))
                log(out[-1])
    if figure is not None:
        write_tradeoff_figure(figure, points)
    return out


def write_tradeoff_figure(path: Path, points) -> None:
    """Two panels (straight on, 40 deg): added error (x) against contrast kept (y), a colour per
    mesh, a filled dot per setting, a ring on the default's choice; PIL only."""
    from PIL import Image, ImageDraw

    from fab.exchange.atomic import atomic_write_bytes
    import io

    names = sorted({p[0] for p in points})
    palette = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
               (227, 119, 194), (127, 127, 127)]
    W, H, m = 520, 420, 56
    img = Image.new("RGB", (2 * W, H + 40), "white")
    d = ImageDraw.Draw(img)
    for panel, (theta_i, title) in enumerate(((0, "straight on"), (2, "40 deg"))):
        ox = panel * W
        xmax = max(10.0, max(p[3]["added"][theta_i] for p in points) * 1.05)
        def X(v): return ox + m + (W - 1.5 * m) * max(0.0, v) / xmax
        def Y(v): return H - m - (H - 1.6 * m) * min(max(v, 0.0), 1.2) / 1.2
        d.rectangle([X(0), Y(1.2), X(xmax), Y(0)], outline=(0, 0, 0))
        for t in range(0, int(xmax) + 1, 2):
            d.line([X(t), Y(0), X(t), Y(0) + 4], fill=(0, 0, 0)); d.text((X(t) - 4, Y(0) + 6), f"{t}", fill=(0, 0, 0))
        for k in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2):
            d.line([X(0) - 4, Y(k), X(0), Y(k)], fill=(0, 0, 0)); d.text((ox + 14, Y(k) - 6), f"{k:.1f}", fill=(0, 0, 0))
        target = (0.6, 2.0) if theta_i == 0 else (0.5, None)
        d.line([X(0), Y(target[0]), X(xmax), Y(target[0])], fill=(200, 200, 200))
        if target[1] is not None:
            d.line([X(target[1]), Y(0), X(target[1]), Y(1.2)], fill=(200, 200, 200))
        d.text((ox + m, 8), f"{title}: contrast kept (y) against added CIEDE2000 (x)", fill=(0, 0, 0))
        for name, kappa, grading, s, chosen in points:
            x, y = s["added"][theta_i], s["kept"][theta_i]
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            c = palette[names.index(name) % len(palette)]
            r = 3 if grading == 0 else 2
            d.ellipse([X(x) - r, Y(y) - r, X(x) + r, Y(y) + r], fill=c)
            if chosen:
                d.ellipse([X(x) - 7, Y(y) - 7, X(x) + 7, Y(y) + 7], outline=c, width=2)
    for i, name in enumerate(names):
        c = palette[i % len(palette)]
        d.rectangle([20 + 120 * i, H + 14, 30 + 120 * i, H + 24], fill=c)
        d.text((34 + 120 * i, H + 12), name, fill=(0, 0, 0))
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", type=Path, required=True, help="markdown report to write")
    p.add_argument("--resolution", type=int, nargs="+", default=[512])
    p.add_argument("--meshes", nargs="+", default=None, help="names of MESHES to judge (default: all found)")
    p.add_argument("--tile", default="borosilicate-4in", help="tile profile (default borosilicate-4in)")
    p.add_argument("--medium", choices=["tile", "today"], default="tile",
                   help="the tile's medium (default) or the nominal one shipped before the assembly was modelled")
    p.add_argument("--sweep", action="store_true", help="sweep the one-target correction's parameters")
    p.add_argument("--tradeoff", action="store_true", help="contrast kept against added error per setting")
    p.add_argument("--figure", type=Path, help="with --tradeoff: the PNG figure to write")
    args = p.parse_args(argv)
    model = TODAY if args.medium == "today" else None
    medium = "the nominal medium shipped before (A 0.5, sigma = beta = 0.0457/mm)" if model is not None \
        else f"{args.tile}'s own medium"
    lines = ["# Appearance of surface stacks", "", f"Tile {args.tile}, {medium}.", ""]
    chosen = [m for m in MESHES if m[1].is_file() and (args.meshes is None or m[0] in args.meshes)]
    if args.sweep:
        for res in args.resolution:
            cases = [prepare(name, path, view, res, tile_name=args.tile, model=model) for name, path, view in chosen]
            lines += [f"## Sweep of the one-target correction at {res} px", "", *run_sweep(cases), ""]
    elif args.tradeoff:
        for res in args.resolution:
            cases = [prepare(name, path, view, res, tile_name=args.tile, model=model) for name, path, view in chosen]
            lines += [f"## Contrast against uniformity at {res} px", "", *tradeoff_lines(cases, args.figure), ""]
    else:
        tables, results = appearance_lines(args.resolution, args.meshes, args.tile, model)
        lines += tables + ["## Against the targets", ""] + verdict_lines(results, args.resolution[0]) + [""]
    from fab.exchange.atomic import atomic_write_text

    atomic_write_text(args.out, "\n".join(lines) + "\n")
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
