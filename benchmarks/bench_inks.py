"""Time each stage of the ink calibration (``multilayer calibrate inks``) on a simulated printer
with ribbons of its own, and the separation it then drives, on real layers.

Stages: the chart (layout and picture), planning and encoding its sheet, the simulated printer's
physical picture of the film (the scan), reading the scan (fiducials, patches, flat field), the
fit, ArgyllCMS's ``colprof`` (when installed), and the separation of every layer of a 9 x 2400^2
Spot stack by the measured inks against the nominal ones. Nothing is asserted; the report goes to
``--out`` when given, else to standard output.

    python benchmarks/bench_inks.py [--out REPORT.md] [--stack DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RIBBONS = ROOT / "examples" / "simulated-ribbons" / "realistic.toml"


def timed(label: str, rows: list, fn):
    t0 = time.perf_counter()
    out = fn()
    rows.append((label, time.perf_counter() - t0))
    print(f"  {label}: {rows[-1][1]:.2f} s", file=sys.stderr)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, help="markdown report to write (default: print it)")
    p.add_argument("--stack", type=Path, help="a 2400^2 ALPS stack to separate (default: computed from Spot)")
    args = p.parse_args(argv)

    from calibration.ink_chart import chart_tile_layer, make_ink_chart
    from calibration.ink_fit import fit_inks
    from calibration.ink_measure import measure_ink_scan
    from calibration.ink_report import make_icc_profile, ti3_text
    from drivers.alps.decoder import decode_job
    from drivers.alps.film_physics import read_simulated_ribbons, render_reflected_physical
    from drivers.alps.plan import _separation, plan_layer
    from drivers.raster.inks import nominal_inks
    from profiles import load_printer, load_tile

    printer, tile = load_printer("alps-md5500"), load_tile("borosilicate-4in")
    inks = tuple(printer.colour_inks)
    rows: list = []
    with tempfile.TemporaryDirectory(prefix="bench_inks_") as work:
        ribbons = read_simulated_ribbons(RIBBONS)
        chart = timed("chart: layout and picture (281 patches, 2258^2 px)", rows,
                      lambda: make_ink_chart(printer, tile, inks, nominal_inks(inks)))
        rgba, cov, pitch = chart_tile_layer(chart.layout, tile)
        data = timed("print: plan and encode the sheet (exact coverages)", rows,
                     lambda: plan_layer(rgba, pitch, printer, tile, 0,
                                        coverage={ink: cov[..., k] for k, ink in enumerate(inks)}).encode())
        decoded = decode_job(data)
        sheet = timed("simulated printer: the film's physical picture at 150 dpi (A4)", rows,
                      lambda: render_reflected_physical(decoded, ribbons, 150))
        scan = timed("fit: read the scan (fiducials, 281 patches, flat field)", rows,
                     lambda: measure_ink_scan(sheet, chart.layout, source="scan"))
        fit = timed("fit: the model (primaries, gain, n, correction)", rows, lambda: fit_inks(chart.layout, scan.means))
        ti3 = ti3_text(chart.layout, scan.means, printer.id)
        _, note = timed("ICC: ArgyllCMS colprof -ql", rows, lambda: make_icc_profile(ti3, "bench"))

        if args.stack is None:
            import subprocess

            stack_dir = Path(work) / "stack"
            subprocess.run([sys.executable, "-m", "commands", "compute", str(ROOT / "examples/spot/spot_triangulated.obj"),
                            "--view", "+x", "--layers", "9", "--printer", "alps-md5500", "--out", str(stack_dir),
                            "--quiet"], check=True, cwd=ROOT, capture_output=True)
        else:
            stack_dir = args.stack
        from fab.exchange.stack_folder import read_stack

        stack = read_stack(stack_dir, lazy=True)
        layers = [stack.images[k] for k in range(stack.n_layers)]
        model = fit.model
        timed("separation of 9 x 2400^2 layers: nominal ribbons", rows,
              lambda: [_separation(im, inks, None, None) for im in layers])
        timed("separation of 9 x 2400^2 layers: measured inks (per distinct colour)", rows,
              lambda: [_separation(im, inks, model, None) for im in layers])
        distinct = len(np.unique(np.concatenate([im[..., :3].reshape(-1, 3) for im in layers]), axis=0))

    st = fit.stats
    lines = ["# Ink calibration: time per stage", "",
             "Measured by `benchmarks/bench_inks.py` on x86_64, 2 cores: the simulated ALPS printer with ribbons "
             "of its own (`drivers/alps/film_physics.py`), borosilicate-4in, 600 dpi.", "",
             "| stage | s |", "|---|---:|"]
    lines += [f"| {label} | {seconds:.2f} |" for label, seconds in rows]
    lines += ["", f"Held-out CIEDE2000 of the fit: mean {st['dE00_mean']:.2f}, p95 {st['dE00_p95']:.2f} "
                  f"({st['n_holdout']} patches); ICC: {note}. The stack's layers hold {distinct} distinct colours "
                  "in all (the measured separation solves each once).", ""]
    text = "\n".join(lines)
    if args.out is None:
        print(text)
    else:
        from fab.exchange.atomic import atomic_write_text

        atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
