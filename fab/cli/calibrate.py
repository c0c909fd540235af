"""``multilayer calibrate``: measure the medium's airlight model for a printer and tile (issue 5).

Sub-commands::

    multilayer calibrate chart --printer ID --tile ID --out DIR [--seed N]
    multilayer calibrate fit DIR SCAN=N ... [--out DIR]
    multilayer calibrate apply calibration.toml --tile ID
    multilayer calibrate run --printer ID --tile ID --out DIR [--watch DIR] [--depths 0,1,2,4,8]

``SCAN=N``: N is the number of tiles laid over the printed chart in that scan; the depth is
``N x tile.layer_spacing_mm`` (tile plus film). Exit codes: 0 done; 1 I/O or device failure;
2 bad input (arguments, scans, a fit that fails): nothing written or applied.

Uneven light: before fitting, each scan is flat-fielded with a plane fitted, per channel, to the
unprinted white gutters between the patches (they span the whole chart), whose brightest point
on the chart is taken as the nominal exposure, so a smooth light fall-off is removed (``--no-flat-field`` turns it off).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["add_parser", "run", "parse_scan_args", "flat_field", "white_samples", "measure_scans"]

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
    k = sub.add_parser("colorchecker", help="read a physical ColorChecker Classic from a photo, given its corners")
    k.add_argument("photo", help="photo or scan of the chart (flat, evenly lit)")
    k.add_argument("--corners", required=True, type=_corners_arg,
                   help="outer corners of the patch grid in pixels, 'x,y;x,y;x,y;x,y': top-left "
                        "(dark skin), top-right, bottom-right (black), bottom-left (white)")
    k.add_argument("--json", action="store_true", help="machine-readable output")
    k.set_defaults(func=run_colorchecker)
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


def patch_centres(layout: dict) -> np.ndarray:
    r = np.array([p["rect_mm"] for p in layout["patches"]], float)
    return np.c_[(r[:, 0] + r[:, 2]) / 2, (r[:, 1] + r[:, 3]) / 2]


def white_samples(scan: np.ndarray, located, layout: dict, step_mm: float = 0.5
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Points of unprinted (white) chart between the patches, and their linear scan values.

    Sampled along the middle of the white gutters right of and below every patch, every
    ``step_mm``, away from the fiducial discs and the chart edge; points that fall outside the
    scan are dropped. Returns chart positions (k, 2) mm and linear values (k, 3). The gutters
    span the whole chart (the white patches do not: a few, clustered), so the light field fitted
    to them is not extrapolated.
    """
    from scipy import ndimage

    from calibration.detect import apply_homography
    from fab.colour import srgb_to_linear

    g = float(layout.get("gutter_mm", 0.0))
    w, h = layout["size_mm"]
    rects = np.array([p["rect_mm"] for p in layout["patches"]], float)
    if g <= 0:
        return np.zeros((0, 2)), np.zeros((0, 3))
    pts = []
    for x0, y0, x1, y1 in rects:
        t = np.arange(x0 + 0.25 * g, x1 - 0.25 * g, step_mm)
        pts.append(np.c_[t, np.full_like(t, y1 + g / 2)])
        t = np.arange(y0 + 0.25 * g, y1 - 0.25 * g, step_mm)
        pts.append(np.c_[np.full_like(t, x1 + g / 2), t])
    xy = np.concatenate(pts)
    keep = (xy[:, 0] > g / 2) & (xy[:, 0] < w - g / 2) & (xy[:, 1] > g / 2) & (xy[:, 1] < h - g / 2)
    for f in layout["fiducials"]:
        keep &= np.hypot(*(xy - f["centre_mm"]).T) > 1.6 * f["radius_mm"] + g
    for x0, y0, x1, y1 in rects:  # never inside a patch (guards against odd layouts)
        keep &= ~((xy[:, 0] > x0 - g / 4) & (xy[:, 0] < x1 + g / 4) & (xy[:, 1] > y0 - g / 4) & (xy[:, 1] < y1 + g / 4))
    xy = xy[keep]
    scan = np.asarray(scan, np.float32)
    H, W = scan.shape[:2]
    px = apply_homography(located.homography, xy)
    inside = (px[:, 0] >= 0) & (px[:, 0] <= W - 1) & (px[:, 1] >= 0) & (px[:, 1] <= H - 1)
    xy, px = xy[inside], px[inside]
    vals = np.stack([ndimage.map_coordinates(scan[..., c], [px[:, 1], px[:, 0]], order=1)
                     for c in range(3)], 1)
    return xy, srgb_to_linear(vals).astype(np.float64)


def flat_field(means: np.ndarray, layout: dict,
               samples: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Divide out a smooth light field estimated from unprinted white.

    A plane ``g(x, y) = a + b x + c y`` per channel is fitted (least squares, points off by more
    than 4 robust sigmas dropped) to ``samples`` = (chart positions mm, linear values) of white
    (from :func:`white_samples`; default: the means of the ``white`` patches), and scaled so its
    brightest point on the chart is 1: uneven light is taken as a fall-off from the scanner's
    nominal exposure, which sets the scale of A. Every patch is divided by it. Fewer than 4
    samples: the values come back unchanged.

    Returns (corrected means, gain per patch (N, 3)).
    """
    w, h = layout["size_mm"]

    def design(xy):
        return np.c_[np.ones(len(xy)), xy[:, 0] / w - 0.5, xy[:, 1] / h - 0.5]

    if samples is None:
        kinds = np.array([p["kind"] for p in layout["patches"]])
        ok = (kinds == "white") & np.isfinite(means).all(1)
        sxy, svals = patch_centres(layout)[ok], means[ok]
    else:
        sxy, svals = samples
    X = design(np.asarray(sxy, float))
    Xp = design(patch_centres(layout))
    corners = np.array([[1, -0.5, -0.5], [1, 0.5, -0.5], [1, 0.5, 0.5], [1, -0.5, 0.5]])
    gain = np.ones_like(means)
    if len(X) < 4:
        return means, gain
    for c in range(3):
        v = np.asarray(svals[:, c], float)
        keep = np.isfinite(v)
        for _ in range(3):
            coef, *_ = np.linalg.lstsq(X[keep], v[keep], rcond=None)
            r = v - X @ coef
            mad = 1.4826 * np.median(np.abs(r[keep])) + 1e-9
            new = np.isfinite(v) & (np.abs(r) < 4 * mad)
            if new.sum() < 4 or (new == keep).all():
                break
            keep = new
        peak = float((corners @ coef).max())
        if peak <= 1e-6:
            continue
        gain[:, c] = Xp @ (coef / peak)  # brightest point of the chart = nominal exposure
    return means / gain, gain


def _load_layout_with_ids(folder: Path) -> dict:
    from calibration.chart import load_layout

    return load_layout(folder / "chart.json")


def measure_scans(folder: Path, scans: list[tuple[str, int]], layout: dict, spacing_mm: float, *,
                  flat: bool = True, accept_problems: bool = False, say=print):
    """Read, locate, check and sample every scan. Returns (measurements {depth: (N,3)}, overlays
    {name: image}, depths per scan). Raises ScanError / UsageError with a clear message."""
    from calibration.detect import locate_chart
    from calibration.sample import overlay, sample_patches
    from calibration.scans import ScanError, check_scan, read_scan

    measurements, overlays, problems_all = {}, {}, []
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
            problems_all.append(text)
            say(f"warning: {text}")
        means, _spread = sample_patches(scan, located, layout)
        if flat:
            means, _ = flat_field(means, layout, white_samples(scan, located, layout))
        measurements[round(n * spacing_mm, 9)] = means
        overlays[path.stem] = overlay(scan, located, layout)
        say(f"  {path.name}: N = {n} ({n * spacing_mm:.3f} mm), chart found "
            f"(residual {located.residual_px:.2f} px)")
    return measurements, overlays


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

def fit_folder(folder: Path, scans: list[tuple[str, int]], out: Path, *, seed: int = 0,
               flat: bool = True, accept_problems: bool = False, say=print):
    """Everything ``calibrate fit`` does; raises on bad input before writing anything."""
    from calibration.fit import fit_airlight
    from calibration.report import plot_fit, write_overlay
    from calibration.store import write_calibration
    from fab.colour import srgb_to_linear
    from profiles import load_tile

    layout = _load_layout_with_ids(folder)
    tile_id, printer_id = layout.get("tile"), layout.get("printer")
    if not tile_id or not printer_id:
        raise UsageError(f"{folder / 'chart.json'}: does not record the printer and tile it was "
                         "made for; write it with 'multilayer calibrate chart'")
    tile = load_tile(tile_id)
    spacing = tile.layer_spacing_mm
    measurements, overlays = measure_scans(folder, scans, layout, spacing, flat=flat,
                                           accept_problems=accept_problems, say=say)
    ok = np.all([np.isfinite(m).all(1) for m in measurements.values()], axis=0)
    if not ok.all():
        say(f"warning: {int((~ok).sum())} patches fall outside some scan and are left out")
    nominal = srgb_to_linear(np.array([p["srgb"] for p in layout["patches"]], float)).astype(float)
    names = [p["name"] for p in layout["patches"]]
    meas = {d: m[ok] for d, m in measurements.items()}
    fit = fit_airlight(nominal[ok], meas, seed=seed, names=[n for n, k in zip(names, ok) if k])
    out.mkdir(parents=True, exist_ok=True)
    cal_path = write_calibration(out / "calibration.toml", fit, printer_id=printer_id,
                                 tile_id=tile_id, chart_version=layout["version"],
                                 depths=sorted(meas), scans=[s for s, _ in sorted(scans, key=lambda t: t[1])],
                                 layers=sorted(n for _, n in scans))
    plot_fit(fit, meas, out / "fit.png", layer_spacing_mm=spacing)
    for name, img in overlays.items():
        write_overlay(out / f"overlay_{name}.png", img)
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


def _corners_arg(text: str) -> list[tuple[float, float]]:
    """``"x,y;x,y;x,y;x,y"`` -> four (x, y) points; argparse type."""
    try:
        points = [tuple(float(v) for v in item.split(",")) for item in text.replace(" ", "").split(";") if item]
    except ValueError:
        points = []
    if len(points) != 4 or any(len(p) != 2 for p in points):
        raise argparse.ArgumentTypeError(f"{text!r}: expected four corners 'x,y;x,y;x,y;x,y' in pixels")
    return points


def run_colorchecker(args: argparse.Namespace) -> int:
    """Sample the 24 patches and compare them with colour-science's reference values."""
    import json

    from calibration.colorchecker import read_colorchecker, reference_srgb
    from calibration.scans import ScanError, read_scan
    from fab.colour import delta_e_2000

    try:
        image = read_scan(args.photo)
        srgb, names = read_colorchecker(image, args.corners)
    except (ScanError, ValueError) as exc:
        print(f"multilayer calibrate colorchecker: error: {exc}", file=sys.stderr)
        return 2
    reference = reference_srgb()
    de = np.asarray(delta_e_2000(np.clip(srgb, 0, 1), np.clip(reference, 0, 1)))
    rows = [{"patch": i + 1, "name": n, "srgb": [round(float(v), 4) for v in c],
             "reference_srgb": [round(float(v), 4) for v in r], "delta_e_2000": round(float(d), 2)}
            for i, (n, c, r, d) in enumerate(zip(names, srgb, reference, de))]
    if args.json:
        print(json.dumps({"photo": str(args.photo), "patches": rows}, indent=2))
        return 0
    print(f"{args.photo}: 24 patches (sRGB 0-255 as photographed; reference: colour-science)")
    for r in rows:
        got = " ".join(f"{round(255 * v):3d}" for v in r["srgb"])
        ref = " ".join(f"{round(255 * v):3d}" for v in r["reference_srgb"])
        print(f"  {r['patch']:2d} {r['name']:<16} {got}   ref {ref}   dE00 {r['delta_e_2000']:5.1f}")
    print(f"mean dE00 {float(np.mean(de)):.1f} (photographs are not measured: exposure and white "
          "balance shift every patch)")
    return 0
