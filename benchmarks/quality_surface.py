"""Measure the quality of surface stacks (cracks, ghosts, colour error, salient seams), not their speed.

Spot (+x) and Bob (-z), every projection method with corrections off, judged by the independent
renderer of :mod:`fab.evaluate` straight on and at 30 / 40 deg; then the min-cut's effect on salient
seams; with ``--sweep`` the cut weight and max reach, one at a time. Writes docs/quality.md.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench_surface import BOB, BOB_VIEW, SPOT, machine, write_atomic
from fab.evaluate import render_mesh, score_view
from fab.exchange.mesh_files import load_mesh
from fab.surface.pipeline import SurfaceOptions, compute_surface_layers, place_surface
from fab.placement import parse_view
from fab.surface.projection import PROJECTIONS, ProjectionOptions
from fab.surface.seams import salient_seams
from profiles import load_tile

ROOT = Path(__file__).resolve().parents[1]
OBLIQUE = [(t, p) for t in (30, 40) for p in (0, 90, 180, 270)]
VIEWS = [(0, 0)] + OBLIQUE
CUT_WEIGHTS = [0, 0.03125, 0.0625, 0.125, 0.25, 0.5]
MAX_REACHES = [None, 3, 2, 1.5]
PAPER_NEAREST = {30: 27.0, 40: 31.0}  # % of Spot's interior cracked by nearest-plane, 9 layers
TARGET = {"crack_pct": 1.0, "ratio": 10.0, "de_straight": 2.0, "ghost_pct": 1.0}


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def placed(mesh_path: Path, view: str, resolution: int, layers: int, tile_name: str):
    """(mesh in stack mm, Geometry) for a mesh file, theta_max = the tile's critical angle."""
    p = place_surface(load_mesh(mesh_path), parse_view(view), load_tile(tile_name), layers, resolution)
    return p.mesh, p.geometry


def build(mesh, geometry, method: str, projection: ProjectionOptions | None = None):
    """Stack (L, H, W, 4) uint8 and the projection's alpha, corrections off."""
    options = SurfaceOptions(method=method, projection=projection or ProjectionOptions(),
                             shadow_correction=False, absorption=False)
    result = compute_surface_layers(mesh, geometry, options)
    return np.stack(result.images), result.projection.alpha


def score(stack, mesh, geometry, views) -> list:
    return [score_view(stack, geometry.z_mm, geometry.pixel_pitch_mm, mesh, t, p)[0] for t, p in views]


def summary(scores) -> dict:
    """Mean / max over the oblique views of a method's scores (scores[0] is straight on)."""
    ob = scores[1:]
    f = {"crack": [s.crack_fraction for s in ob], "ghost": [s.ghost_fraction for s in ob],
         "de": [s.delta_e_mean for s in ob]}
    return {"crack_mean": 100 * np.mean(f["crack"]), "crack_max": 100 * np.max(f["crack"]),
            "ghost_mean": 100 * np.mean(f["ghost"]), "ghost_max": 100 * np.max(f["ghost"]),
            "de_mean": float(np.mean(f["de"])), "cracks": sum(s.cracks for s in ob)}


def straight_render(mesh, geometry):
    rgb, _ = render_mesh(mesh, geometry.height_px, geometry.width_px, geometry.pixel_pitch_mm,
                         float(geometry.z_mm[0]), 0.0, 0.0)
    return rgb


def view_table(per_method: dict) -> list[str]:
    rows = ["| method | view (theta, phi) | object px | band px | cracks | crack % | raw crack % | ghosts | "
            "ghost % | dE00 mean | median | p95 |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for method, scores in per_method.items():
        for s in scores:
            rows.append(f"| {method} | ({s.theta_deg:.0f}, {s.phi_deg:.0f}) | {s.object_px} | {s.band_px} | {s.cracks} "
                        f"| {100 * s.crack_fraction:.2f} | {100 * s.raw_crack_fraction:.2f} | {s.ghosts} | "
                        f"{100 * s.ghost_fraction:.2f} | {s.delta_e_mean:.2f} | {s.delta_e_median:.2f} | "
                        f"{s.delta_e_p95:.2f} |")
        ob = scores[1:]
        for name, fn in (("oblique mean", np.mean), ("oblique max", np.max)):
            g = lambda a: fn([getattr(s, a) for s in ob])  # noqa: E731
            rows.append(f"| {method} | **{name}** | | | {g('cracks'):.0f} | **{100 * g('crack_fraction'):.2f}** | "
                        f"{100 * g('raw_crack_fraction'):.2f} | {g('ghosts'):.0f} | **{100 * g('ghost_fraction'):.2f}** "
                        f"| {g('delta_e_mean'):.2f} | {g('delta_e_median'):.2f} | {g('delta_e_p95'):.2f} |")
    return rows


def run_sweep(meshes, args) -> list[str]:
    """cut_weight and max_reach one at a time at args.sweep_resolution; returns markdown."""
    settings = [("cut_weight", w) for w in CUT_WEIGHTS] + [("max_reach", r) for r in MAX_REACHES]
    default = ProjectionOptions()
    rows = ["| mesh | setting | salient seam px | seam px | oblique crack % mean / max | "
            "oblique ghost % mean / max | oblique dE00 mean |", "|---|---|---:|---:|---:|---:|---:|"]
    results = {}  # setting -> list over meshes of (salient seams, summary)
    for name, path, view in meshes:
        mesh, geometry = placed(path, view, args.sweep_resolution, args.layers, args.tile)
        rgb = straight_render(mesh, geometry)
        _, alpha = build(mesh, geometry, "mean-view")
        threshold = salient_seams(alpha, rgb).threshold  # defaults' threshold, shared by every setting
        cache = {}  # the defaults appear twice (cut_weight=0.125, max_reach=2): measure them once
        for key, value in settings:
            opts = replace(default, **{key: value})
            t0 = time.perf_counter()
            if repr(opts) not in cache:
                stack, alpha = build(mesh, geometry, "mean-view", opts)
                cache[repr(opts)] = (salient_seams(alpha, rgb, threshold=threshold),
                                     summary(score(stack, mesh, geometry, VIEWS)))
            seam, sm = cache[repr(opts)]
            label = f"{key}={value}" + (" (default)" if getattr(default, key) == value else "")
            results.setdefault(label, []).append((seam.salient_seam_px, sm))
            rows.append(f"| {name} | {label} | {seam.salient_seam_px} | {seam.seam_px} | {sm['crack_mean']:.2f} / "
                        f"{sm['crack_max']:.2f} | {sm['ghost_mean']:.2f} / {sm['ghost_max']:.2f} | {sm['de_mean']:.2f} |")
            log(f"  sweep {name} {label}: {rows[-1]} ({time.perf_counter() - t0:.1f} s)")
    out = [f"## Sweep: cut weight and max reach (mean-view, {args.sweep_resolution} px)", "",
           "One parameter at a time, the others at their defaults "
           f"({', '.join(f'{k}={getattr(default, k)}' for k in ('cut_weight', 'max_reach', 'cut_bias'))}). "
           "Salient seams use, per mesh, the saliency threshold of the default stack. Oblique: the 8 views "
           "at 30 and 40 deg.", "", *rows, ""]
    for scope, idx in [(n, [i]) for i, (n, _, _) in enumerate(meshes)] + [("both meshes", list(range(len(meshes))))]:
        ok = {lab: r for lab, r in results.items()
              if all(r[i][1]["crack_max"] < TARGET["crack_pct"] and r[i][1]["ghost_max"] < TARGET["ghost_pct"]
                     for i in idx)}
        if ok:
            best = min(ok, key=lambda lab: sum(ok[lab][i][0] for i in idx))
            msg = (f"- {scope}: fewest salient seam px ({sum(ok[best][i][0] for i in idx)}) with max oblique cracks "
                   f"and ghosts under 1%: **{best}** ({len(ok)} of {len(results)} settings qualify).")
        else:
            msg = f"- {scope}: no setting keeps max oblique cracks and ghosts under 1%."
        out.append(msg)
        print(msg, flush=True)
    return out + [""]



def verdict_lines(ratios, straight, per_view) -> list[str]:
    """Markdown: the paper's reference points and the targets, each stated as held or not."""
    held = lambda ok: "**holds**" if ok else "**does not hold**"  # noqa: E731
    out = ["## Against the paper and the targets", ""]
    if "Spot" in per_view:
        nearest = per_view["Spot"][0]["nearest"]
        got = {t: 100 * np.mean([s.crack_fraction for s in nearest if s.theta_deg == t]) for t in (30, 40)}
        out.append("- Paper / DESIGN 5 reference: nearest-plane on Spot, 9 layers, cracks about "
                   f"{PAPER_NEAREST[30]:.0f}% of interior pixels at 30 deg and {PAPER_NEAREST[40]:.0f}% at 40 deg. "
                   f"Here (mean over 4 azimuths): {got[30]:.1f}% at 30 deg, {got[40]:.1f}% at 40 deg.")
    for name, (per_method, sums) in per_view.items():
        mv, (nn_c, mv_c, ratio) = sums["mean-view"], ratios[name]
        out.append(f"- {name}, mean-view oblique cracks under {TARGET['crack_pct']:.0f}% (max over the 8 views): "
                   f"{mv['crack_max']:.2f}% (mean {mv['crack_mean']:.2f}%): {held(mv['crack_max'] < TARGET['crack_pct'])}.")
        out.append(f"- {name}, at least {TARGET['ratio']:.0f}x fewer oblique cracks than nearest: {nn_c} vs {mv_c} "
                   + (f"= {ratio:.1f}x" if mv_c else "(mean-view none)") + f": {held(ratio >= TARGET['ratio'])}.")
        de = straight[name]
        worst = max(de, key=lambda m: de[m][0])
        out.append(f"- {name}, straight on every method mean dE00 under {TARGET['de_straight']:.0f}: "
                   + ", ".join(f"{m} {v[0]:.2f}" for m, v in de.items())
                   + f" (worst {worst}): {held(all(v[0] < TARGET['de_straight'] for v in de.values()))}.")
        out.append(f"- {name}, nothing see-through straight on (DESIGN 5): cracks at (0, 0) "
                   + ", ".join(f"{m} {v[1]} ({v[2]:.3f}%)" for m, v in de.items())
                   + f": {held(all(v[1] == 0 for v in de.values()))}.")
        out.append(f"- {name}, mean-view oblique ghosts (not a stated target; sweep criterion < 1%): max "
                   f"{mv['ghost_max']:.2f}%, mean {mv['ghost_mean']:.2f}%.")
    return out + [""]

def appearance_section(resolutions) -> list[str]:
    """The appearance figures: how the stacks look through their glass under each correction."""
    from quality_appearance import MESHES, appearance_lines, verdict_lines

    tables, results = appearance_lines(resolutions)
    meshes = ", ".join(f"{n} ({v})" for n, p, v in MESHES if p.is_file())
    return [
        "## Appearance: how the stack looks through its glass", "",
        f"Measured by `benchmarks/quality_appearance.py` on every mesh found ({meshes}), 9 layers on "
        "borosilicate-4in with its nominal airlight (derived from Fresnel for air gaps and a loose film: "
        "A 0.711, sigma 0.0378/mm, beta 0.0580/mm, surround 1), mean-view projection at its defaults. The "
        "look is the first-order model of DESIGN 4.8 (`fab.appearance`): each layer lit by the room light "
        "inside the critical cone that gets past every layer in front at its own distance, seen through "
        "the medium along the slanted path, black behind. Every correction is applied to the same projected "
        "layers and rounded to 8 bits as a stack folder holds them. Each cell is straight on / 30 / 40 deg "
        "(mean over phi 0/90/180/270 at 30 and 40 deg).", "",
        "- **contrast kept**: the look's L* spread (95th less 5th percentile) over the mesh albedo's, on the "
        "pixels both cover (n/a for a flat albedo).",
        "- **added**: the adapted CIEDE2000 less the floor: what the medium and the light add.",
        "- **SSIM**: structural similarity of the look's L* against the albedo's.",
        "- **adapted**: CIEDE2000 after the per-channel gain and offset (linear RGB, least squares) that "
        "bring the look closest to the albedo over the view; **von Kries**: after a gain alone; **raw**: "
        "as it is.",
        "- **floor**: raw CIEDE2000 of the *uncorrected* stack's printed colours in clear air: misregistration "
        "alone, which no colour correction removes.",
        "- **hue p99**: 99th percentile of the adapted look's hue error (CIE LCh) against the colour each "
        "stack pixel was meant to show, over pixels whose chroma is above 10.",
        "- corrections: **none**; **paper** (divide by the flattened-occluder ambient occlusion, compress into "
        "the fourth layer's range, clip); **look one target** (the earlier default: one target for every "
        "layer, shadow level and reference depth chosen per stack by the adapted error alone); **look** (the "
        "default: depth-graded targets chosen per stack by the judge, the contrast level and grading chosen "
        "in brackets). Their cost is in docs/benchmarks.md; the contrast/uniformity trade-off of every "
        "setting is in docs/appearance.md. The optimisation over views (`--optimise views`) against "
        "`--optimise none` is in docs/quality_optimise.md (`benchmarks/quality_optimise.py`).", "",
        *tables, "### Against the contrast issue's targets (512 px, default corrections)", "",
        *verdict_lines(results, resolutions[0]), ""]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--resolution", type=int, default=1024)
    p.add_argument("--layers", type=int, default=9)
    p.add_argument("--tile", default="borosilicate-4in")
    p.add_argument("--out", type=Path, required=True, help="markdown report to write (e.g. docs/quality.md)")
    p.add_argument("--sweep", action="store_true", help="also sweep cut_weight and max_reach")
    p.add_argument("--sweep-resolution", type=int, default=512)
    p.add_argument("--appearance", type=int, nargs="*", metavar="PX",
                   help="also the appearance figures (benchmarks/quality_appearance.py) at these resolutions")
    args = p.parse_args(argv)
    spot = next((m for m in SPOT if m.is_file()), SPOT[-1])
    meshes = [("Spot", spot, "+x")] + ([("Bob", BOB, BOB_VIEW)] if BOB.is_file() else [])
    t_start = time.perf_counter()
    lines = ["# Quality of surface stacks", "", "Measured by `benchmarks/quality_surface.py` (nothing here is "
             "asserted: every figure comes from the run below).", "", "## Machine", *machine(), "", "## Command",
             "```", " ".join([sys.executable, *sys.argv]), "```", "",
             "## What is measured, and how", "",
             f"Spot (`{spot.name}`, view +x) and Bob (`{BOB.name}`, view {BOB_VIEW}), {args.layers} layers at "
             f"{args.resolution} px on the long side, tile {args.tile}, theta_max = the tile's critical angle. "
             "Every method (mean-view, nearest, alpha, overdraw) with **corrections off** (no shadow correction, "
             "no absorption compensation), so colour error measures the projection alone. Projection options at "
             f"their defaults: `{ProjectionOptions()}`.", "",
             "The judge is `fab.evaluate.score_view`: the stack is rendered along parallel rays (theta, phi), "
             "angles inside the medium, by walking each ray front to back through the layer planes and "
             "over-compositing the nearest pixel of each; the mesh is ray-cast along the same rays with Embree, "
             "independently of the pipeline's own caster (first hit, any facing). A pixel counts as covered by "
             "the stack where the composite alpha is at least 0.5.", "",
             "- **crack**: the mesh covers the pixel, the stack leaves it see-through. Counted inside the mesh "
             "silhouette eroded by a band of ceil(0.5 D tan theta) px (D = layer spacing in px; DESIGN 5: the "
             "silhouette shift of half a spacing is misregistration, not a seam). crack % = cracks / pixels in the "
             "eroded silhouette (object px). raw crack % = see-through mesh pixels / all mesh pixels, no band.",
             "- **ghost**: the stack covers the pixel outside the silhouette dilated by the same band; ghost % is "
             "relative to object px.",
             "- **dE00**: CIEDE2000 between composite and mesh colour where both cover (sRGB, D65).",
             "- **salient seams** (`fab.surface.seams.salient_seams`): straight on, a seam pixel is a covered pixel whose "
             "4-neighbour shows another layer; salient where the DoG saliency (sigmas 5, 1 px) of the straight-on "
             "mesh render is in the object's top 10%.", ""]
    ratios, straight, per_view, tables, seams = {}, {}, {}, [], []
    for name, path, view in meshes:
        mesh, geometry = placed(path, view, args.resolution, args.layers, args.tile)
        per_method, alphas = {}, {}
        for method in PROJECTIONS:
            t0 = time.perf_counter()
            stack, alphas[method] = build(mesh, geometry, method)
            per_method[method] = score(stack, mesh, geometry, VIEWS)
            log(f"{name} {method}: {time.perf_counter() - t0:.1f} s")
        sums = {m: summary(s) for m, s in per_method.items()}
        per_view[name] = (per_method, sums)
        mv, nn = sums["mean-view"]["cracks"], sums["nearest"]["cracks"]
        ratios[name] = (nn, mv, nn / mv if mv else math.inf)
        straight[name] = {m: (s[0].delta_e_mean, s[0].cracks, 100 * s[0].crack_fraction) for m, s in per_method.items()}
        tables += [f"## {name}: cracks, ghosts, colour error ({geometry.width_px} x {geometry.height_px} px, "
                   f"spacing {geometry.spacing_px:.2f} px, theta_max {math.degrees(geometry.theta_max_rad):.2f} deg)",
                   "", *view_table(per_method), "",
                   f"Total oblique cracks: nearest {nn}, mean-view {mv}; nearest / mean-view = " +
                   (f"**{ratios[name][2]:.1f}x**." if mv else "infinite (mean-view none)."), ""]
        for m, sm in sums.items():
            print(f"{name} {m}: oblique crack % mean {sm['crack_mean']:.2f} max {sm['crack_max']:.2f}, ghost % "
                  f"max {sm['ghost_max']:.2f}, straight dE00 {per_method[m][0].delta_e_mean:.2f}", flush=True)
        print(tables[-2], flush=True)
        rgb = straight_render(mesh, geometry)
        cut = salient_seams(alphas["mean-view"], rgb)
        _, plain = build(mesh, geometry, "mean-view", ProjectionOptions(graphcut=False))
        nocut = salient_seams(plain, rgb, threshold=cut.threshold)
        seams.append(f"| {name} | {cut.object_px} | {cut.threshold:.4f} | {cut.seam_px} / {nocut.seam_px} | "
                     f"{cut.salient_seam_px} / {nocut.salient_seam_px} | "
                     f"{cut.salient_seam_px / max(nocut.salient_seam_px, 1):.2f} |")
        print(seams[-1], flush=True)
    seam_section = ["## Salient seams: min-cut against plain threshold (mean-view)", "",
              f"Graph cut at the default weight ({ProjectionOptions().cut_weight}) against "
              "`ProjectionOptions(graphcut=False)` (each pixel to its nearest layer along the mean view); same "
              "saliency threshold for both (the first call's).", "",
              "| mesh | object px (cut) | saliency threshold | seam px cut / no cut | salient seam px cut / no cut "
              "| salient ratio cut / no cut |", "|---|---:|---:|---:|---:|---:|", *seams, ""]
    lines += verdict_lines(ratios, straight, per_view) + tables + seam_section
    if args.sweep:
        lines += run_sweep(meshes, args)
    if args.appearance:
        lines += appearance_section(args.appearance)
    lines.append(f"\nRun time: {time.perf_counter() - t_start:.0f} s.")
    write_atomic(args.out, "\n".join(lines) + "\n")
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
