"""Time the flatbed paths at print resolution: planning a layer, the hot-folder TIFF (encode, read
back), the ESC/P2 halftone, encoder and independent decoder. Writes docs/benchmarks_flatbed.md.

Run: ``python benchmarks/bench_flatbed.py [--repeat 3]`` (see benchmarks/README.md). Defaults:
the busiest layer of a 9-layer Spot stack at 1024 px on acrylic-100mm, for dcs-directjet-1309
(720 dpi: 2835 x 2835 dots) and, on leadfree-glass-6in, durst-rho-uv (600 dpi, 16-bit).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from bench_encoder import spot_layer
from bench_surface import ROOT, machine, timed, write_atomic
from drivers.escp2.decoder import decode_job
from drivers.escp2.encoder import Escp2Job, encode_job
from drivers.flatbed.plan import escp2_planes, plan_flatbed_layer, print_file
from drivers.flatbed.tiff import read_print_tiff
from profiles import load_printer, load_tile


def bench(printer_id: str, tile_id: str, resolution: int, repeat: int, escp2: bool):
    printer, tile = load_printer(printer_id), load_tile(tile_id)
    with tempfile.TemporaryDirectory() as tmp:
        stack, k = spot_layer(tile_id, resolution, Path(tmp))
    image, pitch = stack.images[k], stack.pixel_pitch_mm
    rows = []
    t0, t1, plan = timed(lambda: plan_flatbed_layer(image, pitch, printer, tile, k), repeat)
    rows.append(("plan (resample colour and coverage, choke the white)", t0, t1))
    t0, t1, data = timed(lambda: print_file(plan, printer, tile), repeat)
    rows.append((f"TIFF ({printer.bits_per_sample}-bit {printer.colour_model.upper()} + white, "
                 f"{printer.compression}, {len(data) / 1e6:.1f} MB)", t0, t1))
    t0, t1, _ = timed(lambda: read_print_tiff(data), repeat)
    rows.append(("TIFF read back (the simulated RIP's check)", t0, t1))
    if escp2:
        e = printer.escp2
        t0, t1, planes = timed(lambda: escp2_planes(plan, tuple(e["inks"]), e["dot_bits"]),
                               repeat)
        rows.append(("ESC/P2 separation + multi-level halftone", t0, t1))
        h, w = plan.shape
        job = Escp2Job(plan.dpi, plan.dpi, planes, bits=e["dot_bits"],
                       white_code=e["white_channel_code"], band_lines=e["band_lines"],
                       page_width_dots=w, page_length_dots=h)
        t0, t1, raw = timed(lambda: encode_job(job), repeat)
        rows.append((f"ESC/P2 encode ({len(raw) / 1e6:.2f} MB)", t0, t1))
        t0, t1, _ = timed(lambda: decode_job(raw, white_code=e["white_channel_code"]), repeat)
        rows.append(("ESC/P2 decode (independent decoder)", t0, t1))
    head = (f"## {printer.id} on {tile.id} ({plan.shape[1]} x {plan.shape[0]} dots at "
            f"{printer.dpi} dpi)")
    lines = [head, "", f"Layer {k} of a 9-layer Spot stack at {stack.width_px} px.", "",
             "| step | min s | median s |", "|---|---:|---:|"]
    lines += [f"| {name} | {a:.3f} | {b:.3f} |" for name, a, b in rows]
    total = sum(a for name, a, _ in rows if "read back" not in name and "decode" not in name)
    lines += ["", f"Host-side time per tile: {total:.2f} s, against the paper's "
              f"{printer.estimate_seconds(tile.id):.0f} s per tile on the printer.", ""]
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--resolution", type=int, default=1024, help="layer pixels on the long side")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--out", required=True, help="markdown report to write (e.g. docs/benchmarks_flatbed.md)")
    args = p.parse_args(argv)
    lines = ["# Benchmarks: flatbed printer paths (hot-folder TIFF, ESC/P2)", "",
             f"Measured by `benchmarks/bench_flatbed.py`; min and median of {args.repeat} runs.",
             "", "## Machine", *machine(), ""]
    lines += bench("dcs-directjet-1309", "acrylic-100mm", args.resolution, args.repeat, True)
    lines += bench("durst-rho-uv", "leadfree-glass-6in", args.resolution, args.repeat, False)
    write_atomic(Path(args.out), "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
