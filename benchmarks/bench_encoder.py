"""Time the ALPS thermal-printer path on a 6 in tile at 600 dpi: planning (resampling, separation,
halftone), encoding, decoding and the simulated printer's rendering. Writes docs/benchmarks_printing.md.

Run: ``python benchmarks/bench_encoder.py [--repeat 3]`` (see benchmarks/README.md).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

from bench_surface import ROOT, SPOT, machine, timed, write_atomic
from drivers.alps.decoder import decode_job
from drivers.alps.film import render_reflected
from drivers.alps.plan import plan_layer
from fab.exchange.stack_folder import read_stack
from profiles import load_printer, load_tile


def spot_layer(tile: str, resolution: int, workdir: Path):
    """The busiest layer of a 9-layer Spot stack computed for ``tile``."""
    from fab.cli import main

    spot = next(p for p in SPOT if p.exists())
    out = workdir / "spot"
    if main(["compute", str(spot), "--out", str(out), "--layers", "9", "--resolution", str(resolution),
             "--view", "+x", "--tile", tile, "--quiet"]) != 0:
        raise SystemExit("compute failed")
    stack = read_stack(out)
    k = max(range(stack.n_layers), key=lambda i: int((stack.images[i][..., 3] > 0).sum()))
    return stack, k


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tile", default="polycarbonate-6in")
    p.add_argument("--printer", default="alps-md5500")
    p.add_argument("--resolution", type=int, default=1024, help="layer pixels on the long side")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--out", required=True, help="markdown report to write (e.g. docs/benchmarks_printing.md)")
    args = p.parse_args(argv)
    tile, printer = load_tile(args.tile), load_printer(args.printer)
    with tempfile.TemporaryDirectory() as tmp:
        stack, k = spot_layer(args.tile, args.resolution, Path(tmp))
    image = stack.images[k]
    rows = []
    plans = {}
    for method in ("blue-noise", "error-diffusion"):
        prof = replace(printer, halftone=method)
        t_min, t_med, plan = timed(lambda: plan_layer(image, stack.pixel_pitch_mm, prof, tile, k), args.repeat)
        plans[method] = plan
        rows.append((f"plan (resample, separate, halftone: {method})", t_min, t_med))
    plan = plans[printer.halftone]
    t_min, t_med, data = timed(plan.encode, args.repeat)
    rows.append((f"encode ({len(plan.job.passes)} passes, {len(data) / 1e6:.2f} MB)", t_min, t_med))
    t_min, t_med, decoded = timed(lambda: decode_job(data), args.repeat)
    rows.append(("decode (independent decoder)", t_min, t_med))
    t_min, t_med, _ = timed(lambda: render_reflected(decoded, 150), args.repeat)
    rows.append(("simulator picture (reflected, 150 dpi)", t_min, t_med))
    r0, c0, h, w = plan.tile_box_dots
    lines = ["# Benchmarks: thermal printer path (ALPS MD-5500)", "",
             "Measured by `benchmarks/bench_encoder.py`; min and median of "
             f"{args.repeat} runs.", "", "## Machine", *machine(), "",
             f"## {tile.id} ({tile.width_mm:.1f} x {tile.height_mm:.1f} mm) at {printer.dpi} dpi", "",
             f"Layer {k} of a 9-layer Spot stack at {stack.width_px} px; tile area {w} x {h} dots on "
             f"a {plan.job.page_width_dots} x {plan.job.page_length_dots}-dot {plan.job.paper} page; "
             f"passes {' -> '.join(p.ink for p in plan.job.passes)}; default halftone "
             f"{printer.halftone}.", "",
             "| step | min s | median s |", "|---|---:|---:|"]
    lines += [f"| {name} | {a:.3f} | {b:.3f} |" for name, a, b in rows]
    other = "error-diffusion" if printer.halftone == "blue-noise" else "blue-noise"
    total = sum(t for name, t, _ in rows if other not in name)
    lines += ["", f"Host-side time per sheet with the profile's halftone, from layer to bytes and "
              f"back: {total:.2f} s, against the paper's print time of about "
              f"{printer.estimate_seconds(tile.id):.0f} s per {tile.id} tile: encoding never "
              "holds the printer up.", ""]
    write_atomic(Path(args.out), "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
