"""Measure the optimisation over views (``compute --optimise views``) against ``--optimise none``
in the same run: per mesh and angle, the added error (the judge's adapted CIEDE2000 less the
geometry floor), its p95, the contrast kept, cracks, ghosts and salient seams, and what it costs.

Both stacks come from the same projection and the same depth-graded colours; the optimised one
is solved at the stack's own resolution. Each is judged as :mod:`quality_appearance` judges
(8-bit colour, the lit fraction of its own coverage at the judge's 1024 directions, straight on
and at 30 and 40 deg at four azimuths: views the optimiser's rings do not all share), and cracks
and ghosts as :mod:`quality_surface` counts them. The hue p99 is the adapted look's hue error
against the mesh (misregistration included), so a tint the adaptation forgives still shows.
``--figure DIR`` writes Spot's look at 40 deg before and after. Reports go to ``--out`` only.

    python benchmarks/quality_optimise.py --resolution 512 --meshes Spot Bob --out report.md --figure DIR
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import quality_appearance as qa  # noqa: E402
from quality_surface import straight_render  # noqa: E402

from fab.appearance.lit import INTER_REFLECTION_FILL, lit_fraction  # noqa: E402
from fab.appearance.look import render_look  # noqa: E402
from fab.appearance.optimise import OptimiseOptions, optimise_stack  # noqa: E402
from fab.appearance.score import score_looks  # noqa: E402
from fab.colour import linear_to_srgb, to_uint8  # noqa: E402
from fab.evaluate import score_view  # noqa: E402
from fab.surface.seams import salient_seams  # noqa: E402


def judged(case: qa.Case, alpha: np.ndarray, colour: np.ndarray, seam_threshold: float | None) -> dict:
    """The judge's figures for one stack (lit fraction of its own coverage)."""
    g = case.geometry
    lit = lit_fraction(alpha, g.z_mm, g.pixel_pitch_mm, case.cone_rad).with_fill(INTER_REFLECTION_FILL).resampled()
    printed = qa.encode_decode(colour, alpha)
    looks = score_looks(printed, alpha, lit, g.z_mm, g.pixel_pitch_mm, case.meshes, case.model)
    s = qa.summary(case, looks)
    s["p95"] = qa.by_theta(looks, lambda v: v.errors.adapted_p95)
    rgba = np.concatenate([linear_to_srgb(printed), alpha[..., None]], axis=-1)
    scores = [score_view(rgba, g.z_mm, g.pixel_pitch_mm, case.placed.mesh, t, p)[0] for t, p in qa.VIEWS]
    s["cracks"] = [100 * float(np.mean([v.crack_fraction for v in scores if v.theta_deg == t])) for t in qa.THETAS]
    s["ghosts"] = [100 * float(np.mean([v.ghost_fraction for v in scores if v.theta_deg == t])) for t in qa.THETAS]
    seams = salient_seams(alpha, straight_render(case.placed.mesh, g), threshold=seam_threshold)
    s["salient_seams"], s["seam_threshold"] = seams.salient_seam_px, seams.threshold
    s["lit"] = lit
    return s


def verdicts(base: dict, opt: dict, cost: float) -> list[str]:
    """The optimisation issue's done-when, one phrase each."""
    out = []
    for i, t in ((1, 30), (2, 40)):
        b, o = base["added"][i], opt["added"][i]
        ok = o <= 0.6 * b if b > 1.5 else o <= b + 0.2
        out.append(f"added {t} deg {o:.2f} vs {b:.2f} ({o / b:.2f}x; {'holds' if ok else 'does not hold'})")
    p_ok = opt["p95"][2] <= 0.7 * base["p95"][2]
    out.append(f"p95 40 deg {opt['p95'][2]:.1f} vs {base['p95'][2]:.1f} ({'holds' if p_ok else 'does not hold'})")
    s_ok = opt["added"][0] <= base["added"][0] + 0.3 and opt["kept"][0] >= base["kept"][0] - 0.05
    out.append(f"straight on {opt['added'][0]:.2f} vs {base['added'][0]:.2f}, kept {opt['kept'][0]:.2f} vs "
               f"{base['kept'][0]:.2f} ({'holds' if s_ok else 'does not hold'})")
    c_ok = all(opt["cracks"][i] <= max(0.2, 1.2 * base["cracks"][i]) for i in (1, 2))
    out.append(f"cracks 30/40 {opt['cracks'][1]:.2f}/{opt['cracks'][2]:.2f}% vs {base['cracks'][1]:.2f}/"
               f"{base['cracks'][2]:.2f}% ({'holds' if c_ok else 'does not hold'})")
    out.append(f"ghosts 40 deg {opt['ghosts'][2]:.2f}% ({'holds' if opt['ghosts'][2] < 1.0 else 'does not hold'})")
    out.append(f"salient seams {opt['salient_seams']} vs {base['salient_seams']} "
               f"({'holds' if opt['salient_seams'] <= base['salient_seams'] else 'does not hold'})")
    out.append(f"cost {cost:.1f} s per 1024^2 layer ({'holds' if cost <= 5.0 else 'does not hold'})")
    return out


def write_figure(path: Path, case: qa.Case, stacks, theta: float = 40.0, phi: float = 0.0) -> None:
    """The mesh, then each (label, alpha, colour, lit) stack's look from (theta, phi), side by side."""
    from PIL import Image, ImageDraw

    g = case.geometry
    view = next(m for m in case.meshes if m.theta_deg == theta and m.phi_deg == phi)
    tiles = [("mesh", view.albedo)]
    for label, alpha, colour, lit in stacks:
        look, _ = render_look(qa.encode_decode(colour, alpha), alpha, lit, g.z_mm, g.pixel_pitch_mm, theta, phi,
                              case.model)
        tiles.append((label, look))
    h, w = view.albedo.shape[:2]
    canvas = Image.new("RGB", (w * len(tiles), h + 20), "white")
    draw = ImageDraw.Draw(canvas)
    for i, (label, image) in enumerate(tiles):
        canvas.paste(Image.fromarray(to_uint8(linear_to_srgb(np.clip(image, 0.0, 1.0)))), (i * w, 20))
        draw.text((i * w + 4, 4), f"{label} ({theta:g} deg)", fill="black")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    canvas.save(tmp)
    tmp.replace(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolution", type=int, default=512)
    ap.add_argument("--meshes", nargs="*", default=["Spot", "Bob"])
    ap.add_argument("--iterations", type=int, default=OptimiseOptions().iterations)
    ap.add_argument("--coverage", choices=["binary", "continuous"], default="binary")
    ap.add_argument("--straight-on-weight", type=float, default=OptimiseOptions().straight_on_weight)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--figure", type=Path, help="folder for Spot's 40 deg picture")
    ap.add_argument("--tile", default="borosilicate-4in", help="tile profile (default borosilicate-4in; "
                                                               "e.g. borosilicate-4in-laminated)")
    args = ap.parse_args(argv)
    options = OptimiseOptions(iterations=args.iterations, coverage=args.coverage,
                              straight_on_weight=args.straight_on_weight)
    lines = [f"### Optimisation over views ({args.resolution} px, 9 layers, {args.tile}, "
             f"coverage {args.coverage}, {args.iterations} iterations)", "",
             "| mesh | stack | added 0 / 30 / 40 | p95 0 / 30 / 40 | contrast kept 0 / 30 / 40 | "
             "hue p99 0 / 30 / 40 | cracks % 0 / 30 / 40 | ghosts % 0 / 30 / 40 | salient seams | s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    notes = []
    for name, path, view in qa.MESHES:
        if name not in args.meshes or not path.is_file():
            continue
        case = qa.prepare(name, path, view, args.resolution, tile_name=args.tile)
        g = case.geometry
        colour0, _ = qa.corrected(case, qa.options_for(case, "look"))
        base = judged(case, case.alpha, colour0, None)
        t0 = time.perf_counter()
        alpha1, colour1, record = optimise_stack(case.alpha, colour0, case.placed.mesh, g.z_mm, g.pixel_pitch_mm,
                                                 case.model, case.cone_rad, INTER_REFLECTION_FILL,
                                                 math.degrees(g.theta_max_rad), options, max_px=args.resolution,
                                                 intended=case.albedo)
        seconds = time.perf_counter() - t0
        opt = judged(case, alpha1, colour1, base["seam_threshold"])
        per_layer = seconds / (alpha1.shape[0] * alpha1.shape[1] * alpha1.shape[2] / 1024 ** 2)
        for label, s, sec in (("none", base, 0.0), ("views", opt, seconds)):
            lines.append(f"| {name} ({view}) | {label} | {qa.fmt(s['added'])} | {qa.fmt(s['p95'], 1)} | "
                         f"{qa.fmt(s['kept'])} | {qa.fmt(s['hue'], 1)} | {qa.fmt(s['cracks'])} | "
                         f"{qa.fmt(s['ghosts'])} | "
                         f"{s['salient_seams']} | {sec:.0f} |")
            qa.log(lines[-1])
        notes.append(f"- {name}: " + "; ".join(verdicts(base, opt, per_layer)) + ".")
        qa.log(notes[-1])
        if args.figure is not None and name == "Spot":
            write_figure(args.figure / f"optimise_spot_40deg_{args.resolution}.png", case,
                         [("--optimise none", case.alpha, colour0, base["lit"]),
                          ("--optimise views", alpha1, colour1, opt["lit"])])
    lines += ["", "Against the optimisation issue's targets:", "", *notes, ""]
    text = "\n".join(lines) + "\n"
    if args.out is None:
        print(text)
    else:
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
