"""``multilayer calibrate``: measure the medium's airlight model for a printer and tile (issue 5).

Sub-commands::

    multilayer calibrate chart --printer ID --tile ID --out DIR [--seed N]
    multilayer calibrate fit DIR SCAN=N ... [--out DIR] [--accept-inconsistent]
    multilayer calibrate apply calibration.toml --tile ID
    multilayer calibrate run --printer ID --tile ID --out DIR [--watch DIR] [--depths 0,1,2,4,8]
    multilayer calibrate colorchecker PHOTO [--corners "x,y;x,y;x,y;x,y"] [--json]
    multilayer calibrate inks chart|print|fit|apply ...   (the printer's inks: commands.calibrate_inks)

``SCAN=N``: N is the number of tiles laid over the printed chart in that scan; the depth is
``N x tile.layer_spacing_mm`` (tile plus film). Exit codes: 0 done; 1 I/O or device failure;
2 bad input (arguments, scans, a fit that fails): nothing written or applied.

Uneven light: before fitting, each scan is divided by a plane fitted, per channel, to the
unprinted white gutters between the patches (normalised to its mean over the patches), and all
scans by the depth-0 scan's mean white, so the printed white is 1 (:mod:`calibration.flatfield`;
``--no-flat-field`` turns it off). Scans that do not belong together (another chart, a wrong N)
are named and nothing is written unless ``--accept-inconsistent`` (:mod:`calibration.consistency`).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["add_parser", "run", "parse_scan_args", "measure_scans"]

PROG = "multilayer calibrate"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp")


class UsageError(ValueError):
    """Bad command-line input (exit 2)."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "calibrate", help="measure a tile's airlight model from scans of a printed chart",
        description="Print a chart, scan it under 0, 1, 2, ... tiles, fit the medium's airlight "
                    "model K' = K exp(-sigma d) + A (1 - exp(-beta d)) and store it with the tile.")
    sub = p.add_subparsers(dest="calibrate_command", metavar="STEP")

    c = sub.add_parser("chart", help="write chart.png (to print) and chart.json (its layout)")
    c.add_argument("--printer", required=True, help="printer profile id (sets the dpi)")
    c.add_argument("--tile", required=True, help="tile profile id (sets the size)")
    c.add_argument("--out", required=True, help="folder for chart.png and chart.json")
    c.add_argument("--seed", type=int, default=0, help="patch shuffle seed (default 0)")
    c.set_defaults(func=run_chart)

    f = sub.add_parser("fit", help="fit the airlight model to scans of the chart",
                       description="SCAN=N: a scan or photo of the printed chart with N tiles "
                                   "laid over it. Scans at 3 or more N, including N = 0.")
    f.add_argument("dir", help="the chart folder (holds chart.json)")
    f.add_argument("scans", nargs="+", metavar="SCAN=N")
    f.add_argument("--out", help="folder for calibration.toml, fit.png, overlays (default: DIR)")
    f.add_argument("--seed", type=int, default=0, help="seed choosing the held-out patches")
    f.add_argument("--no-flat-field", action="store_true", help="do not correct uneven light")
    f.add_argument("--accept-problems", action="store_true",
                   help="fit even if a scan check (exposure, focus, coverage) complains")
    f.add_argument("--accept-inconsistent", action="store_true",
                   help="write the fit even if a scan disagrees with the others or with the fitted "
                        "model (another chart, a wrong N); the problems are kept in calibration.toml")
    f.set_defaults(func=run_fit)

    a = sub.add_parser("apply", help="store a calibration with its tile profile (user folder)")
    a.add_argument("calibration", help="calibration.toml written by 'calibrate fit'")
    a.add_argument("--tile", required=True, help="tile profile id")
    a.set_defaults(func=run_apply)

    r = sub.add_parser("run", help="the guided routine: chart, scans one by one, fit, apply")
    r.add_argument("--printer", required=True)
    r.add_argument("--tile", required=True)
    r.add_argument("--out", required=True, help="folder for the chart, the scans and the results")
    r.add_argument("--watch", help="wait for each scan to appear in this folder instead of asking")
    r.add_argument("--depths", default="0,1,2,4,8", help="tile counts to scan (default 0,1,2,4,8)")
    r.add_argument("--device", help="print the chart on this device URI (one-tile job)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--yes", action="store_true", help="apply the fit without asking")
    r.add_argument("--timeout", type=float, default=3600.0,
                   help="--watch: seconds to wait for each scan (default 3600)")
    r.set_defaults(func=run_guided)
    k = sub.add_parser("colorchecker", help="read a physical ColorChecker Classic from a photo",
                       description="Find a ColorChecker Classic in a photo or scan (or take its "
                                   "corners from --corners), sample its 24 patches and compare "
                                   "them with colour-science's reference values.")
    k.add_argument("photo", help="photo or scan of the chart (flat, evenly lit)")
    k.add_argument("--corners",
                   help="outer corners of the patch grid in pixels, 'x,y;x,y;x,y;x,y': top-left "
                        "(dark skin), top-right, bottom-right (black), bottom-left (white); "
                        "default: found in the photo")
    k.add_argument("--json", action="store_true", help="machine-readable output")
    k.set_defaults(func=run_colorchecker)
    from commands.calibrate_inks import add_parser as add_inks_parser

    add_inks_parser(sub)
    p.set_defaults(func=lambda args: (p.print_help(sys.stderr), 2)[1])
    return p


def run(args: argparse.Namespace) -> int:
    return int(args.func(args) or 0)


def _err(step: str, text: str) -> int:
    print(f"{PROG} {step}: error: {text}", file=sys.stderr)
    return 2


# --- pure helpers --------------------------------------------------------------------------------

def parse_scan_args(items: list[str]) -> list[tuple[str, int]]:
    """``["a.png=0", "b.png=1"]`` -> ``[("a.png", 0), ("b.png", 1)]``; :class:`UsageError`."""
    out = []
    for item in items:
        path, sep, n = item.rpartition("=")
        if not sep or not path:
            raise UsageError(f"{item!r}: expected SCAN=N (N = number of tiles over the chart in "
                             "that scan), the depth is missing")
        try:
            count = int(n)
        except ValueError:
            raise UsageError(f"{item!r}: N must be a whole number of tiles, got {n!r}") from None
        if count < 0:
            raise UsageError(f"{item!r}: N must be >= 0, got {count}")
        out.append((path, count))
    counts = [n for _, n in out]
    dup = sorted({n for n in counts if counts.count(n) > 1})
    if dup:
        raise UsageError(f"more than one scan for N = {', '.join(map(str, dup))}")
    if len(out) < 3:
        raise UsageError(f"need scans at 3 or more depths, got {len(out)} "
                         f"(N = {', '.join(map(str, counts))}); e.g. scan_0.png=0 scan_1.png=1 "
                         "scan_2.png=2 scan_4.png=4 scan_8.png=8")
    if 0 not in counts:
        raise UsageError("need a scan with N = 0 (the chart with no tile over it): it pins the "
                         "printed colours")
    return out


def _load_layout_with_ids(folder: Path) -> dict:
    from calibration.chart import load_layout

    return load_layout(folder / "chart.json")


def measure_scans(folder: Path, scans: list[tuple[str, int]], layout: dict, spacing_mm: float, *,
                  flat: bool = True, accept_problems: bool = False, say=print):
    """Read, locate, check and sample every scan.

    With ``flat``, each scan's light field is divided out (:func:`calibration.flatfield.flat_field`)
    and all scans are scaled by the depth-0 scan's mean white, so the printed white is 1.

    Returns
    -------
    measurements : {depth mm: (N, 3) linear}
    overlays : {scan stem: (scan path, Located)}, to draw the overlays once the fit is known
    labels : {depth mm: (scan path, N)}

    Raises ScanError / UsageError with a clear message.
    """
    from calibration.detect import locate_chart
    from calibration.flatfield import flat_field, white_samples
    from calibration.sample import sample_patches
    from calibration.scans import ScanError, check_scan, read_scan

    measurements, overlays, labels, whites = {}, {}, {}, {}
    for path_text, n in scans:
        path = Path(path_text)
        if not path.exists() and (folder / path_text).exists():
            path = folder / path_text
        scan = read_scan(path)
        located = locate_chart(scan, layout, source=str(path))
        problems = check_scan(scan, located, layout)
        if problems:
            text = f"{path}: " + "; ".join(problems)
            if not accept_problems:
                raise ScanError(text + " (rescan, or pass --accept-problems)")
            say(f"warning: {text}")
        means, _spread = sample_patches(scan, located, layout)
        depth = round(n * spacing_mm, 9)
        if flat:
            means, _, whites[depth] = flat_field(means, layout, white_samples(scan, located, layout))
        measurements[depth] = means
        labels[depth] = (str(path), n)
        overlays[path.stem] = (path, located)
        say(f"  {path.name}: N = {n} ({n * spacing_mm:.3f} mm), chart found "
            f"(residual {located.residual_px:.2f} px)")
    if flat and 0.0 in whites:
        unit = whites[0.0]
        if not (np.isfinite(unit).all() and (unit > 0).all()):
            raise ScanError(f"{labels[0.0][0]}: the white between the patches cannot be measured, "
                            "so the light cannot be evened out (or pass --no-flat-field)")
        measurements = {d: m / unit for d, m in measurements.items()}
    return measurements, overlays, labels


# --- chart ---------------------------------------------------------------------------------------

def _make_chart(printer_id: str, tile_id: str, seed: int):
    from calibration.chart import make_chart
    from profiles import load_printer, load_tile

    printer, tile = load_printer(printer_id), load_tile(tile_id)
    chart = make_chart(printer, tile, seed=seed)
    chart.layout["printer"] = printer.id
    chart.layout["tile"] = tile.id
    return chart, printer, tile


def run_chart(args: argparse.Namespace) -> int:
    from profiles import ProfileError

    try:
        chart, printer, tile = _make_chart(args.printer, args.tile, args.seed)
    except (ProfileError, ValueError) as exc:
        return _err("chart", str(exc))
    try:
        chart.write(args.out)
    except OSError as exc:
        print(f"{PROG} chart: error: cannot write {args.out}: {exc}", file=sys.stderr)
        return 1
    h, w = chart.image.shape[:2]
    print(f"wrote {Path(args.out) / 'chart.png'} ({w} x {h} px at {chart.dpi} dpi, "
          f"{len(chart.layout['patches'])} patches) and chart.json for {printer.id} on {tile.id}")
    print(f"print it, scan it under 0, 1, 2, 4, 8 tiles, then: multilayer calibrate fit {args.out} "
          "scan_0.png=0 scan_1.png=1 ...")
    return 0


# --- fit -----------------------------------------------------------------------------------------

def _records(meas: dict, labels: dict) -> list:
    from calibration.consistency import ScanValues

    return [ScanValues(Path(labels[d][0]).name, labels[d][1], d, m) for d, m in sorted(meas.items())]


def _inconsistent(problems: list[str]) -> Exception:
    from calibration.fit import CalibrationError

    return CalibrationError("inconsistent scans: " + "; ".join(problems) + "; check the scans and "
                            "their N (or pass --accept-inconsistent to write the fit anyway)")


def fit_folder(folder: Path, scans: list[tuple[str, int]], out: Path, *, seed: int = 0,
               flat: bool = True, accept_problems: bool = False,
               accept_inconsistent: bool = False, say=print):
    """Everything ``calibrate fit`` does; raises on bad input before writing anything.

    Every scan is checked against the others and against the fitted model
    (:mod:`calibration.consistency`); one that does not fit is named and nothing is written,
    unless ``accept_inconsistent`` (then the problems are warnings, kept in calibration.toml).
    The images are rendered before anything is written, calibration.toml last.
    """
    from calibration.consistency import fit_problems, same_chart_problems, tile_count_problems
    from calibration.fit import fit_airlight
    from calibration.report import png_bytes, render_fit
    from calibration.sample import overlay
    from calibration.scans import read_scan
    from calibration.store import write_calibration
    from fab.colour import srgb_to_linear
    from fab.exchange.atomic import atomic_write_bytes
    from profiles import load_tile

    layout = _load_layout_with_ids(folder)
    tile_id, printer_id = layout.get("tile"), layout.get("printer")
    if not tile_id or not printer_id:
        raise UsageError(f"{folder / 'chart.json'}: does not record the printer and tile it was "
                         "made for; write it with 'multilayer calibrate chart'")
    tile = load_tile(tile_id)
    spacing = tile.layer_spacing_mm
    measurements, overlays, labels = measure_scans(folder, scans, layout, spacing, flat=flat,
                                                   accept_problems=accept_problems, say=say)
    ok = np.all([np.isfinite(m).all(1) for m in measurements.values()], axis=0)
    if not ok.all():
        say(f"warning: {int((~ok).sum())} patches fall outside some scan and are left out")
    nominal = srgb_to_linear(np.array([p["srgb"] for p in layout["patches"]], float)).astype(float)
    names = [p["name"] for p in layout["patches"]]
    meas = {d: m[ok] for d, m in measurements.items()}
    records = _records(meas, labels)
    problems = same_chart_problems(records, nominal[ok], str(folder / "chart.json"))
    if not problems:
        problems = tile_count_problems(records)
    if problems and not accept_inconsistent:
        raise _inconsistent(problems)
    fit = fit_airlight(nominal[ok], meas, seed=seed, names=[n for n, k in zip(names, ok) if k])
    if not problems:
        problems = fit_problems(fit, records, nominal[ok], seed=seed)
        if problems and not accept_inconsistent:
            raise _inconsistent(problems)
    for text in problems:
        say(f"warning: {text} (written anyway: --accept-inconsistent)")

    images = {"fit.png": png_bytes(render_fit(fit, meas, layer_spacing_mm=spacing))}
    holdout = np.zeros(len(ok), bool)
    holdout[np.flatnonzero(ok)[fit.holdout]] = True
    for name, (path, located) in overlays.items():
        images[f"overlay_{name}.png"] = png_bytes(overlay(read_scan(path), located, layout,
                                                          holdout=holdout))
    out.mkdir(parents=True, exist_ok=True)
    for name, data in images.items():
        atomic_write_bytes(out / name, data)
    cal_path = write_calibration(out / "calibration.toml", fit, printer_id=printer_id,
                                 tile_id=tile_id, chart_version=layout["version"],
                                 depths=sorted(meas), scans=[s for s, _ in sorted(scans, key=lambda t: t[1])],
                                 layers=sorted(n for _, n in scans), problems=problems)
    return fit, cal_path, tile


def _fit_errors():
    from calibration.chart import LayoutError
    from calibration.fit import CalibrationError
    from calibration.scans import ScanError
    from profiles import ProfileError

    return (LayoutError, CalibrationError, ScanError, ProfileError, UsageError)


def run_fit(args: argparse.Namespace) -> int:
    folder = Path(args.dir)
    out = Path(args.out) if args.out else folder
    try:
        scans = parse_scan_args(args.scans)
        fit, cal_path, tile = fit_folder(folder, scans, out, seed=args.seed,
                                         flat=not args.no_flat_field,
                                         accept_problems=args.accept_problems,
                                         accept_inconsistent=args.accept_inconsistent,
                                         say=lambda t: print(t, file=sys.stderr))
    except _fit_errors() as exc:
        return _err("fit", f"{exc}; nothing written")
    except OSError as exc:
        print(f"{PROG} fit: error: cannot write {out}: {exc}", file=sys.stderr)
        return 1
    print(f"airlight fit for {tile.id} (K' = K exp(-sigma d) + A (1 - exp(-beta d)), linear RGB, "
          f"± one standard deviation):")
    print(fit.summary())
    print(f"wrote {cal_path}, {out / 'fit.png'} and the overlays; apply with: "
          f"multilayer calibrate apply {cal_path} --tile {tile.id}")
    return 0


# --- apply ---------------------------------------------------------------------------------------

def _show_change(old, new) -> str:
    rows = [f"{'':14}{'old':>30}   {'new':>30}"]
    for key in ("A", "sigma_per_mm", "beta_per_mm"):
        o = ", ".join(f"{v:.5f}" for v in getattr(old, key))
        n = ", ".join(f"{v:.5f}" for v in getattr(new, key))
        rows.append(f"{key:14}{o:>30}   {n:>30}")
    rows.append(f"{'calibrated':14}{str(old.calibrated):>30}   {str(new.calibrated):>30}")
    return "\n".join(rows)


def run_apply(args: argparse.Namespace) -> int:
    from calibration.fit import CalibrationError
    from calibration.store import apply_calibration

    try:
        old, new, path = apply_calibration(args.calibration, args.tile)
    except CalibrationError as exc:
        return _err("apply", f"{exc}")
    except OSError as exc:
        print(f"{PROG} apply: error: cannot write the user profile: {exc}", file=sys.stderr)
        return 1
    print(f"tile {args.tile}: airlight now from {args.calibration} (written {path})")
    print(_show_change(old, new))
    return 0


# --- run (guided) --------------------------------------------------------------------------------

def _parse_depths(text: str) -> list[int]:
    try:
        counts = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise UsageError(f"--depths must be whole numbers of tiles separated by commas, got {text!r}") from None
    parse_scan_args([f"scan_{n}.png={n}" for n in counts])  # same checks as 'fit'
    return counts


def _print_chart(chart, printer, tile, device: str) -> None:
    from drivers.alps.plan import plan_layer
    from drivers.alps.send import print_deadline_s, send_job

    pitch = 25.4 / chart.dpi
    m = int(round(tile.margin_mm / pitch))  # the chart covers the printable area: pad to the tile
    rgba = np.zeros((chart.image.shape[0] + 2 * m, chart.image.shape[1] + 2 * m, 4), np.uint8)
    rgba[m:m + chart.image.shape[0], m:m + chart.image.shape[1]] = chart.image
    plan = plan_layer(rgba, pitch, printer, tile, 0)
    data = plan.encode()
    inks = [p.ink for p in plan.job.passes]
    outcome = send_job(device, data, printer, inks=inks, tile_id=tile.id,
                       print_timeout_s=print_deadline_s(printer, tile.id))
    print(f"chart sent to {outcome.device}: {outcome.bytes_sent} bytes", file=sys.stderr)


def _wait_for_file(folder: Path, seen: set[Path], timeout_s: float, poll_s: float = 0.5) -> Path:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if folder.is_dir():
            fresh = sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES
                            and not p.name.startswith(".") and p.resolve() not in seen),
                           key=lambda p: p.stat().st_mtime)
            if fresh:
                p = fresh[0]
                size = -1
                while size != p.stat().st_size:  # wait until the scanner has finished writing
                    size = p.stat().st_size
                    time.sleep(poll_s)
                seen.add(p.resolve())
                return p
        time.sleep(poll_s)
    raise UsageError(f"no new scan appeared in {folder} within {timeout_s:.0f} s")


def run_guided(args: argparse.Namespace) -> int:
    from calibration.detect import locate_chart
    from calibration.fit import CalibrationError
    from calibration.scans import ScanError, check_scan, read_scan
    from calibration.store import apply_calibration
    from drivers.transports.errors import TransportError
    from profiles import ProfileError

    out = Path(args.out)
    try:
        counts = _parse_depths(args.depths)
        chart, printer, tile = _make_chart(args.printer, args.tile, args.seed)
    except (UsageError, ProfileError, ValueError) as exc:
        return _err("run", str(exc))
    watch = Path(args.watch) if args.watch else None
    seen: set[Path] = set()  # files already in the watched folder are not scans of this chart
    if watch and watch.is_dir():
        seen = {p.resolve() for p in watch.iterdir()}
    try:
        chart.write(out)
    except OSError as exc:
        print(f"{PROG} run: error: cannot write {out}: {exc}", file=sys.stderr)
        return 1
    if args.device:
        try:
            _print_chart(chart, printer, tile, args.device)
        except (TransportError, ValueError) as exc:
            print(f"{PROG} run: printing the chart failed: {exc}", file=sys.stderr)
            return 1
    else:
        print(f"chart written to {out / 'chart.png'} ({chart.dpi} dpi): print it on {tile.id} "
              f"with {printer.id}")
    scans: list[tuple[str, int]] = []
    for n in counts:
        target = out / f"scan_{n}.png"
        while True:
            what = "nothing" if n == 0 else f"{n} tile{'s' if n != 1 else ''}"
            try:
                if watch:
                    print(f"lay {what} on the chart and scan it into {watch} ...", file=sys.stderr)
                    path = _wait_for_file(watch, seen, args.timeout)
                else:
                    input(f"lay {what} on the chart, scan it, save as {target}, then press Enter ")
                    path = target
            except EOFError:
                return _err("run", f"no answer (end of input) while waiting for {target}; "
                                   "nothing applied")
            except UsageError as exc:
                return _err("run", f"{exc}; nothing applied")
            try:
                scan = read_scan(path)
                problems = check_scan(scan, locate_chart(scan, chart.layout, source=str(path)),
                                      chart.layout)
            except ScanError as exc:
                problems = [str(exc)]
            if not problems:
                print(f"  {path.name}: chart found, scan usable", file=sys.stderr)
                scans.append((str(path), n))
                break
            print(f"  {path.name}: cannot use this scan: {'; '.join(problems)}; please rescan",
                  file=sys.stderr)
    try:
        fit, cal_path, tile = fit_folder(out, scans, out, seed=args.seed,
                                         say=lambda t: print(t, file=sys.stderr))
    except _fit_errors() as exc:
        return _err("run", f"{exc}; nothing written")
    print(fit.summary())
    print(f"wrote {cal_path}")
    if not args.yes:
        try:
            answer = input(f"apply this calibration to tile {tile.id}? [y/N] ").strip().lower()
        except EOFError:
            answer = ""
        if answer not in ("y", "yes"):
            print(f"not applied; later: multilayer calibrate apply {cal_path} --tile {tile.id}")
            return 0
    try:
        old, new, path = apply_calibration(cal_path, tile.id)
    except CalibrationError as exc:
        return _err("run", str(exc))
    print(f"applied to {tile.id} ({path}):")
    print(_show_change(old, new))
    return 0


def parse_corners(text: str) -> list[tuple[float, float]]:
    """``"x,y;x,y;x,y;x,y"`` -> four (x, y) points; :class:`UsageError` otherwise (the values are
    checked further by :func:`calibration.colorchecker.check_corners`)."""
    try:
        points = [tuple(float(v) for v in item.split(",")) for item in text.replace(" ", "").split(";") if item]
    except ValueError:
        points = []
    if len(points) != 4 or any(len(p) != 2 for p in points):
        raise UsageError(f"--corners {text!r}: expected four corners 'x,y;x,y;x,y;x,y' in pixels")
    return points


def run_colorchecker(args: argparse.Namespace) -> int:
    """Find (or take) the chart's corners, sample the 24 patches, compare with the reference."""
    import json

    from calibration.colorchecker import check_corners, read_colorchecker, reference_srgb
    from calibration.colorchecker_find import find_colorchecker
    from calibration.scans import ScanError, read_scan
    from fab.colour import delta_e_2000

    try:
        image = read_scan(args.photo)
        if args.corners is None:
            found = find_colorchecker(image, source=str(args.photo))
            corners = found.corners_px
            how = f"found in the photo ({found.swatches} of 24 swatches)"
        else:
            try:
                corners = check_corners(parse_corners(args.corners), image.shape[1], image.shape[0])
            except ValueError as exc:
                raise UsageError(f"{args.photo}: --corners: {exc}") from None
            how = "given"
        srgb, names = read_colorchecker(image, corners)
    except (ScanError, UsageError, ValueError) as exc:
        return _err("colorchecker", str(exc))
    reference = reference_srgb()
    de = np.asarray(delta_e_2000(np.clip(srgb, 0, 1), np.clip(reference, 0, 1)))
    rows = [{"patch": i + 1, "name": n, "srgb": [round(float(v), 4) for v in c],
             "reference_srgb": [round(float(v), 4) for v in r], "delta_e_2000": round(float(d), 2)}
            for i, (n, c, r, d) in enumerate(zip(names, srgb, reference, de))]
    corner_list = [[round(float(x), 1), round(float(y), 1)] for x, y in corners]
    if args.json:
        print(json.dumps({"photo": str(args.photo), "corners_px": corner_list,
                          "corners": "found" if args.corners is None else "given",
                          "patches": rows}, indent=2))
        return 0
    print(f"{args.photo}: chart corners {how}: "
          + ";".join(f"{x:g},{y:g}" for x, y in corner_list))
    print("24 patches (sRGB 0-255 as photographed; reference: colour-science)")
    for r in rows:
        got = " ".join(f"{round(255 * v):3d}" for v in r["srgb"])
        ref = " ".join(f"{round(255 * v):3d}" for v in r["reference_srgb"])
        print(f"  {r['patch']:2d} {r['name']:<16} {got}   ref {ref}   dE00 {r['delta_e_2000']:5.1f}")
    print(f"mean dE00 {float(np.mean(de)):.1f} (photographs are not measured: exposure and white "
          "balance shift every patch)")
    return 0
