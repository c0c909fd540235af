"""``multilayer calibrate inks``: measure the printer's inks and colour-manage by them (issue 19).

Sub-commands::

    multilayer calibrate inks chart --printer ID --tile ID --out DIR [--seed N]
    multilayer calibrate inks print DIR [--device URI] [--timeout S]
    multilayer calibrate inks fit DIR SCAN [--out OUT] [--seed N] [--accept-problems]
    multilayer calibrate inks apply OUT/inks.toml --printer ID

``chart`` lays out patches of known coverage (:mod:`calibration.ink_chart`); ``print`` prints
them with exactly those coverages, bypassing the separation; ``fit`` reads a reflection scan of
the printed film on a white backing (:mod:`calibration.ink_measure`), fits a Yule-Nielsen
Neugebauer model with dot gain (:mod:`calibration.ink_fit`) and writes ``OUT/inks.toml``,
``OUT/fit.png``, ``OUT/inks.ti3`` and, where ArgyllCMS is installed, ``OUT/inks.icc``;
``apply`` stores the inks with the printer (:mod:`drivers.raster.inks_file`), and from then on
the separation, the simulated film's pictures and the dry runs use them.

Exit codes: 0 done; 1 the printer or a write failed; 2 bad input (arguments, chart folder, a
scan that is unreadable, of another chart, partial, saturated or too dark): one line, nothing
written.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["add_parser"]

PROG = "multilayer calibrate inks"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "inks", help="measure the printer's inks from a scan of a printed ink chart",
        description="Print an ink chart, scan the printed film on a white backing, fit the "
                    "printer's inks (Yule-Nielsen Neugebauer with dot gain) and store them with "
                    "the printer: the separation then inverts the measured inks.")
    sub = p.add_subparsers(dest="inks_command", metavar="STEP")
    c = sub.add_parser("chart", help="write chart.png (what it should look like) and chart.json")
    c.add_argument("--printer", required=True, help="printer profile id")
    c.add_argument("--tile", required=True, help="tile profile id (sets the chart's size)")
    c.add_argument("--out", required=True, help="folder for chart.png and chart.json")
    c.add_argument("--seed", type=int, default=0, help="patch shuffle seed (default 0)")
    c.set_defaults(func=run_chart)
    pr = sub.add_parser("print", help="print the chart with exactly its coverages")
    pr.add_argument("dir", help="the chart folder (holds chart.json)")
    pr.add_argument("--device", help="device URI (default: the printer profile's default_uri)")
    pr.add_argument("--timeout", type=float, default=10.0, help="deadline per transfer, seconds (default 10)")
    pr.set_defaults(func=run_print)
    f = sub.add_parser("fit", help="fit the inks to a scan of the printed chart")
    f.add_argument("dir", help="the chart folder (holds chart.json)")
    f.add_argument("scan", help="reflection scan of the printed film on a white backing (PNG or TIFF, sRGB, "
                                ">= 150 dpi)")
    f.add_argument("--out", help="folder for inks.toml, fit.png, inks.ti3, inks.icc (default: DIR)")
    f.add_argument("--seed", type=int, default=0, help="seed choosing the held-out patches")
    f.add_argument("--accept-problems", action="store_true",
                   help="fit even if a scan check (coverage, exposure, focus) complains")
    f.set_defaults(func=run_fit)
    a = sub.add_parser("apply", help="store measured inks with the printer (user profile folder)")
    a.add_argument("inks", help="inks.toml written by 'calibrate inks fit'")
    a.add_argument("--printer", required=True, help="printer profile id")
    a.set_defaults(func=run_apply)
    p.set_defaults(func=lambda args: (p.print_help(sys.stderr), 2)[1])
    return p


def _err(step: str, text: str, code: int = 2) -> int:
    print(f"{PROG} {step}: error: {text}", file=sys.stderr)
    return code


def _thermal(printer_id: str, tile_id: str, where: str = ""):
    """(printer, tile) profiles; ValueError for a printer whose colour is its RIP's."""
    from profiles import load_printer, load_tile

    printer, tile = load_printer(printer_id), load_tile(tile_id)
    if printer.driver != "alps-rgl":
        raise ValueError(f"{where}printer {printer.id} is a {printer.driver} printer: its RIP owns colour "
                         "(docs/flatbed.md, 'Colour on flatbeds', says how to hand it an ICC profile)")
    return printer, tile


def run_chart(args: argparse.Namespace) -> int:
    from calibration.ink_chart import make_ink_chart
    from drivers.raster.inks_file import ink_model_for
    from profiles import ProfileError

    try:
        printer, tile = _thermal(args.printer, args.tile)
        model, _ = ink_model_for(printer)
        chart = make_ink_chart(printer, tile, tuple(printer.colour_inks), model, seed=args.seed)
    except (ProfileError, ValueError) as exc:
        return _err("chart", str(exc))
    try:
        chart.write(args.out)
    except OSError as exc:
        return _err("chart", f"cannot write {args.out}: {exc.strerror or exc}", 1)
    h, w = chart.image.shape[:2]
    print(f"wrote {Path(args.out) / 'chart.png'} ({w} x {h} px at {chart.dpi} dpi, "
          f"{len(chart.layout['patches'])} patches) and chart.json for {printer.id} on {tile.id}")
    print(f"print it: multilayer calibrate inks print {args.out} --device URI; scan the film on a white "
          f"backing, then: multilayer calibrate inks fit {args.out} SCAN")
    return 0


def _load_chart(folder: str) -> dict:
    from calibration.ink_chart import load_ink_layout

    return load_ink_layout(Path(folder) / "chart.json")


def run_print(args: argparse.Namespace) -> int:
    from calibration.chart import LayoutError
    from calibration.ink_chart import chart_tile_layer
    from drivers.alps.plan import plan_layer
    from drivers.alps.send import print_deadline_s, send_job
    from drivers.transports import check_device
    from drivers.transports.errors import TransportError
    from profiles import ProfileError

    try:
        layout = _load_chart(args.dir)
        printer, tile = _thermal(layout["printer"], layout["tile"], f"{args.dir}: ")
        device = args.device or printer.default_uri
        check_device(device)
        rgba, coverage, pitch = chart_tile_layer(layout, tile)
        plan = plan_layer(rgba, pitch, printer, tile, 0,
                          coverage={ink: coverage[..., k] for k, ink in enumerate(layout["inks"])})
        data = plan.encode()
    except (LayoutError, ProfileError, ValueError) as exc:
        return _err("print", str(exc))
    inks = [p.ink for p in plan.job.passes]
    print(f"ink chart on {tile.id}: {len(inks)} passes ({' -> '.join(inks)}), {len(data) / 1e6:.2f} MB, "
          "coverages exactly as chart.json gives them (no separation)", file=sys.stderr)
    try:
        outcome = send_job(device, data, printer, inks=inks, tile_id=tile.id, timeout_s=args.timeout,
                           print_timeout_s=print_deadline_s(printer, tile.id))
    except ValueError as exc:
        return _err("print", str(exc))
    except TransportError as exc:
        print(f"{PROG} print: {exc}", file=sys.stderr)
        return 1
    print(f"printed: ink chart -> {outcome.device}: {outcome.bytes_sent} bytes; scan the film on a white "
          f"backing, then: multilayer calibrate inks fit {args.dir} SCAN")
    return 0


def run_fit(args: argparse.Namespace) -> int:
    from calibration.chart import LayoutError
    from calibration.errors import ScanError
    from calibration.ink_fit import InkFitError, fit_inks
    from calibration.ink_measure import measure_ink_scan
    from calibration.ink_report import make_icc_profile, render_ink_fit, ti3_text
    from drivers.raster.inks_file import inks_toml_text
    from fab.exchange.atomic import atomic_write_bytes, atomic_write_text

    out = Path(args.out or args.dir)
    started = time.perf_counter()
    try:
        layout = _load_chart(args.dir)
        measured = measure_ink_scan(args.scan, layout)
        for note in measured.notes:
            print(f"warning: {note}", file=sys.stderr)
        if measured.problems:
            text = f"{args.scan}: " + "; ".join(measured.problems)
            if not args.accept_problems:
                raise ScanError(text + " (rescan, or pass --accept-problems)")
            print(f"warning: {text}", file=sys.stderr)
        fit = fit_inks(layout, measured.means, seed=args.seed, source=f"measured from {args.scan}")
        fit_s = time.perf_counter() - started
        toml = inks_toml_text(fit.model, layout["printer"], fit.stats, chart=layout["version"], scan=args.scan)
        plot = render_ink_fit(fit, layout, measured.means)
        ti3 = ti3_text(layout, measured.means, layout["printer"])
    except (LayoutError, ScanError, InkFitError, ValueError) as exc:
        return _err("fit", f"{exc}; nothing written")
    icc, icc_note = make_icc_profile(ti3, f"multilayer {layout['printer']} inks")
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out / "fit.png", plot)
        atomic_write_text(out / "inks.ti3", ti3)
        if icc is not None:
            atomic_write_bytes(out / "inks.icc", icc)
        atomic_write_text(out / "inks.toml", toml)     # last: its presence means the rest is there
    except OSError as exc:
        return _err("fit", f"cannot write {out}: {exc.strerror or exc}", 1)
    st, m = fit.stats, fit.model
    print(f"inks of {layout['printer']}: Yule-Nielsen n {m.yule_nielsen_n:.2f}, dot gain at 50% "
          + ", ".join(f"{ink} {100 * (np.interp(0.5, m.gain_knots, m.gain[k]) - 0.5):+.0f}%"
                      for k, ink in enumerate(m.inks))
          + f"; fitted in {fit_s:.1f} s")
    print(f"held-out patches ({st['n_holdout']}): CIEDE2000 mean {st['dE00_mean']:.2f}, median "
          f"{st['dE00_median']:.2f}, p95 {st['dE00_p95']:.2f}, max {st['dE00_max']:.2f} "
          f"(training {st['train_dE00_mean']:.2f} over {st['n_train']})")
    print(f"wrote {out / 'inks.toml'}, {out / 'fit.png'}, {out / 'inks.ti3'}"
          + (f", {out / 'inks.icc'} ({icc_note})" if icc is not None else f"; {icc_note}"))
    print(f"apply with: multilayer calibrate inks apply {out / 'inks.toml'} --printer {layout['printer']}")
    return 0


def run_apply(args: argparse.Namespace) -> int:
    from drivers.raster.inks_file import apply_inks, read_inks_toml
    from profiles import ProfileError, load_printer

    try:
        printer = load_printer(args.printer)
        wanted = read_inks_toml(args.inks)
        if wanted.model.inks != tuple(printer.colour_inks):
            raise ValueError(f"{args.inks}: measured for inks {', '.join(wanted.model.inks)}, printer "
                             f"{printer.id} uses {', '.join(printer.colour_inks)}; nothing applied")
        cal, path, replaced = apply_inks(args.inks, printer.id)
    except (ProfileError, ValueError) as exc:
        return _err("apply", str(exc))
    except OSError as exc:
        return _err("apply", f"cannot write the user profile: {exc.strerror or exc}", 1)
    print(f"printer {printer.id}: inks now measured ({args.inks}; stored as {path}"
          + (", the earlier calibration kept as .bak" if replaced else "") + ")")
    print(f"held-out CIEDE2000 of the fit: mean {cal.fit.get('dE00_mean', float('nan')):.2f}, "
          f"p95 {cal.fit.get('dE00_p95', float('nan')):.2f}")
    return 0
