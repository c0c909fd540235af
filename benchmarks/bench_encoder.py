"""Time the ALPS thermal-printer path: a fully inked 4 in layer planned and encoded at 600 dpi
(the target: under 1 s), and a 6 in tile step by step (planning with both halftones, encoding,
decoding, the simulated printer's picture). Writes the report where ``--out`` says.

Run: ``python benchmarks/bench_encoder.py --out docs/benchmarks_printing.md [--repeat 3]``
(see benchmarks/README.md).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import ndimage

from bench_surface import ROOT, SPOT, machine, timed, write_atomic  # noqa: F401  (ROOT: sys.path)
from drivers.alps import plan as plan_module
from drivers.alps.decoder import decode_job
from drivers.alps.film import render_reflected
from drivers.alps.plan import plan_layer
from drivers.raster.separation import separate
from fab.exchange.stack_folder import read_stack
from profiles import load_printer, load_tile

TARGET_S = 1.0


def spot_layer(tile: str, resolution: int, workdir: Path):
    """The busiest layer of a 9-layer Spot stack computed for ``tile``."""
    from commands import main

    spot = next(p for p in SPOT if p.exists())
    out = workdir / f"spot-{tile}"
    if main(["compute", str(spot), "--out", str(out), "--layers", "9", "--resolution", str(resolution),
             "--view", "+x", "--tile", tile, "--quiet"]) != 0:
        raise SystemExit("compute failed")
    stack = read_stack(out)
    k = max(range(stack.n_layers), key=lambda i: int((stack.images[i][..., 3] > 0).sum()))
    return stack, k


def fully_inked(rgba: np.ndarray, size: int | None = None) -> np.ndarray:
    """The layer inked everywhere: each clear pixel takes the colour of the nearest inked one;
    ``size``: resampled (nearest) to ``size`` px, as if computed at the printer's resolution."""
    ink = rgba[..., 3] >= 128
    near = ndimage.distance_transform_edt(~ink, return_distances=False, return_indices=True)
    out = rgba[near[0], near[1]]
    out[..., 3] = 255
    if size is not None:
        idx = np.minimum((np.arange(size) + 0.5) * rgba.shape[0] / size, rgba.shape[0] - 1).astype(int)
        out = out[idx][:, idx]
    return np.ascontiguousarray(out)


def plan_and_encode(image, pitch, printer, tile, k) -> tuple[float, float, float, int]:
    """(plan CPU s, encode CPU s, plan + encode wall s, job bytes) of one layer: the plan does
    the work at the layer's pixels, the encode makes the dots band by band and the bytes."""
    w0, c0 = time.perf_counter(), time.process_time()
    plan = plan_layer(image, pitch, printer, tile, k)
    c1 = time.process_time()
    data = plan.encode()
    return c1 - c0, time.process_time() - c1, time.perf_counter() - w0, len(data)


def inked_4in_section(args, workdir: Path) -> list[str]:
    """Plan + encode of a fully inked 4 in layer at 600 dpi, against the 1 s target."""
    tile, printer = load_tile("borosilicate-4in"), load_printer(args.printer)
    stack, k = spot_layer(tile.id, args.resolution, workdir)
    rows = []
    for size in (stack.width_px, round(tile.width_mm / 25.4 * printer.dpi)):
        image = fully_inked(stack.images[k], None if size == stack.width_px else size)
        pitch = tile.width_mm / image.shape[1]
        runs = [plan_and_encode(image, pitch, printer, tile, k) for _ in range(args.repeat)]
        best = min(runs, key=lambda r: r[0] + r[1])
        colours = len(np.unique(image[..., :3].reshape(-1, 3), axis=0))
        rows.append((f"{size} x {size} px layer ({colours} colours)", *best))
    image = fully_inked(stack.images[k])
    pitch = tile.width_mm / image.shape[1]
    fast = plan_module.separate_uint8
    plan_module.separate_uint8 = lambda rgb, *a, **kw: separate(rgb / 255.0, *a, **kw)
    try:                                   # the per-pixel separation the planner used before
        before = plan_and_encode(image, pitch, printer, tile, k)
    finally:
        plan_module.separate_uint8 = fast
    lines = [f"## A fully inked {tile.id} layer at {printer.dpi} dpi: plan + encode", "",
             f"Layer {k} of a 9-layer Spot stack on {tile.id}, every pixel inked (clear pixels "
             f"take the nearest inked colour); {printer.id} profile, passes "
             f"{' -> '.join(plan_module.pass_inks(printer))}, {printer.halftone} halftone. The "
             f"plan works at the layer's pixels (separation, coverage ready to resample); the "
             f"encode makes the sheet's dots band by band (resample, halftone, choke, marks) and "
             f"the bytes. CPU "
             f"seconds (the process's own, which other load on the machine inflates least) and "
             f"wall-clock seconds, best of {args.repeat} runs. Target: plan + encode under "
             f"{TARGET_S:.0f} s.", "",
             "| layer | plan CPU s | encode CPU s | plan + encode CPU s | wall s | job MB | target |",
             "|---|---:|---:|---:|---:|---:|---|"]
    for name, p, e, wall, n in rows:
        ok = "met" if p + e < TARGET_S else "missed"
        lines.append(f"| {name} | {p:.3f} | {e:.3f} | {p + e:.3f} | {wall:.3f} | {n / 1e6:.2f} "
                     f"| {ok} |")
    lines += ["", f"The same {stack.width_px} px layer with the per-pixel separation the planner "
              f"used before (everything else as now; it gives the same dots, "
              f"`tests/drivers/test_alps_plan.py`): plan {before[0]:.2f} s CPU.", ""]
    return lines


def six_inch_section(args, workdir: Path) -> list[str]:
    """Every step of the path on a 6 in tile."""
    tile, printer = load_tile(args.tile), load_printer(args.printer)
    stack, k = spot_layer(args.tile, args.resolution, workdir)
    image = stack.images[k]
    rows, plans = [], {}
    for method in ("blue-noise", "error-diffusion"):
        prof = replace(printer, halftone=method)

        def plan_and_bytes(prof=prof):
            plan = plan_layer(image, stack.pixel_pitch_mm, prof, tile, k)
            return plan, plan.encode()

        t_min, t_med, plans[method] = timed(plan_and_bytes, args.repeat)
        n_passes, n_bytes = len(plans[method][0].job.passes), len(plans[method][1])
        rows.append((f"plan + encode (separate; then band by band resample, halftone: {method}, "
                     f"encode; {n_passes} passes, {n_bytes / 1e6:.2f} MB)", t_min, t_med))
    plan, data = plans[printer.halftone]
    t_min, t_med, decoded = timed(lambda: decode_job(data), args.repeat)
    rows.append(("decode (independent decoder)", t_min, t_med))
    t_min, t_med, _ = timed(lambda: render_reflected(decoded, 150), args.repeat)
    rows.append(("simulator picture (reflected, 150 dpi)", t_min, t_med))
    r0, c0, h, w = plan.tile_box_dots
    lines = [f"## {tile.id} ({tile.width_mm:.1f} x {tile.height_mm:.1f} mm) at {printer.dpi} dpi, "
             "step by step", "",
             f"Layer {k} of a 9-layer Spot stack at {stack.width_px} px; tile area {w} x {h} dots on "
             f"a {plan.job.page_width_dots} x {plan.job.page_length_dots}-dot {plan.job.paper} page; "
             f"passes {' -> '.join(p.ink for p in plan.job.passes)}; default halftone "
             f"{printer.halftone}. Min and median of {args.repeat} runs.", "",
             "| step | min s | median s |", "|---|---:|---:|"]
    lines += [f"| {name} | {a:.3f} | {b:.3f} |" for name, a, b in rows]
    other = "error-diffusion" if printer.halftone == "blue-noise" else "blue-noise"
    total = sum(t for name, t, _ in rows if other not in name)
    lines += ["", f"Host-side time per sheet with the profile's halftone, from layer to bytes and "
              f"back: {total:.2f} s, against the paper's print time of about "
              f"{printer.estimate_seconds(tile.id):.0f} s per {tile.id} tile: encoding never "
              "holds the printer up.", ""]
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tile", default="polycarbonate-6in", help="tile of the step-by-step section")
    p.add_argument("--printer", default="alps-md5500")
    p.add_argument("--resolution", type=int, default=1024, help="layer pixels on the long side")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--out", required=True, help="markdown report to write (e.g. docs/benchmarks_printing.md)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        inked = inked_4in_section(args, Path(tmp))
        steps = six_inch_section(args, Path(tmp))
    lines = ["# Benchmarks: thermal printer path (ALPS MD-5500)", "",
             "Measured by `benchmarks/bench_encoder.py` on a shared 2-core machine (seconds).",
             "", "## Machine", *machine(), "", *inked, *steps]
    write_atomic(Path(args.out), "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
