"""Time the surface pipeline on real meshes at print resolution; check the FFT mean view direction
against a brute-force integral over the cone. Writes docs/benchmarks.md (see benchmarks/README.md).
"""

from __future__ import annotations

import argparse
import importlib.metadata as md
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from fab.absorption import AirlightModel
from fab.exchange.atomic import atomic_write_text
from fab.exchange.mesh_files import load_mesh
from fab.surface.pipeline import SurfaceOptions, compute_surface_layers, place_surface
from fab.placement import parse_view
from fab.surface.projection import PROJECTIONS, ProjectionOptions
from fab.surface.mean_view import mean_view_direction
from profiles import load_tile

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
SPOT = [SHARED / "meshes/spot/spot_triangulated.obj", ROOT / "examples/spot/spot_triangulated.obj"]
BOB = SHARED / "meshes/bob/bob_tri.obj"
# Bob is a duck: from +x one sees the back of its head; -z shows the face in profile (eye, beak).
BOB_VIEW = "-z"
PAPER = {"fft": "3-4 s", "pipeline": "5-45 s (mostly ray casting)", "brute": "~2 h (7200 s)"}
TARGET_S = 2.0  # project target: whole pipeline per 1024^2 layer on this 2-core machine


def run_pipeline(mesh_path: Path, view: str, method: str, args) -> tuple[dict, float, object]:
    """One end-to-end run: load, place, compute. Returns (stage seconds, px factor, result)."""
    tile = load_tile(args.tile)
    t0 = time.perf_counter()
    mesh = load_mesh(mesh_path)
    t1 = time.perf_counter()
    p = place_surface(mesh, parse_view(view), tile, args.layers, args.resolution)
    pl, geometry, placed = p.placement, p.geometry, p.mesh
    options = SurfaceOptions(method=method, projection=ProjectionOptions(),
                             airlight=AirlightModel.from_profile(tile.airlight))
    t2 = time.perf_counter()
    result = compute_surface_layers(placed, geometry, options)
    t3 = time.perf_counter()
    sec = {"load mesh": t1 - t0, "placement": t2 - t1, **result.seconds}
    sec["other (plan, Embree scene)"] = (t3 - t2) - sum(result.seconds.values())
    sec["pipeline (compute_surface_layers)"] = t3 - t2
    sec["total"] = t3 - t0
    return sec, pl.height_px * pl.width_px / 1024 ** 2, (result, geometry)


def time_runs(mesh_path: Path, view: str, method: str, args) -> dict:
    """Repeat :func:`run_pipeline`; per stage min and median over the repeats."""
    runs = []
    for i in range(args.repeat):
        sec, px, last = run_pipeline(mesh_path, view, method, args)
        runs.append(sec)
        print(f"  {mesh_path.name} {view} {method} run {i + 1}: total {sec['total']:.2f} s", file=sys.stderr)
    stages = list(dict.fromkeys(k for r in runs for k in r))
    stats = {k: (min(r.get(k, 0.0) for r in runs), statistics.median(r.get(k, 0.0) for r in runs)) for k in stages}
    return {"stats": stats, "px": px, "last": last}


def stage_table(timing: dict, layers: int) -> list[str]:
    """Markdown rows: stage, min, median, and both normalised per 1024^2 layer."""
    norm = layers * timing["px"]
    rows = ["| stage | min s | median s | min s / 1024^2 layer | median s / 1024^2 layer |", "|---|---:|---:|---:|---:|"]
    for k, (lo, med) in timing["stats"].items():
        b = "**" if k in ("total", "pipeline (compute_surface_layers)") else ""
        rows.append(f"| {b}{k}{b} | {lo:.3f} | {med:.3f} | {lo / norm:.3f} | {med / norm:.3f} |")
    return rows


def brute_mean_view(opacity: np.ndarray, d_px: float, theta_max: float, n_theta: int, n_phi: int):
    """Reference mean visible view direction by direct integration over the cone.

    Midpoint (theta, phi) grid with ``sin(theta) dtheta dphi`` weights; for each direction the
    occluder is looked up at the nearest pixel to ``(x + D tan(theta) cos(phi), y + D tan(theta)
    sin(phi))`` (outside the image is clear). Vectorised over pixels, looping over directions.
    Returns (unit directions (H, W, 3) with (0, 0, 1) where all is blocked, visible fraction).
    """
    h, w = opacity.shape
    pad = int(math.ceil(d_px * math.tan(theta_max))) + 2
    occ = np.zeros((h + 2 * pad, w + 2 * pad), np.float64)
    occ[pad:pad + h, pad:pad + w] = opacity
    acc = np.zeros((4, h, w))
    dth, dph = theta_max / n_theta, 2 * math.pi / n_phi
    total = 0.0
    for th in (np.arange(n_theta) + 0.5) * dth:
        for ph in (np.arange(n_phi) + 0.5) * dph:
            weight = math.sin(th) * dth * dph
            sx = int(np.rint(d_px * math.tan(th) * math.cos(ph)))
            sy = int(np.rint(d_px * math.tan(th) * math.sin(ph)))
            vis = 1.0 - occ[pad + sy:pad + sy + h, pad + sx:pad + sx + w]
            vec = weight * np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th), 1.0])
            acc += vec[:, None, None] * vis
            total += weight
    v = np.moveaxis(acc[:3], 0, -1)
    norm = np.linalg.norm(v, axis=-1)
    out = np.zeros_like(v)
    out[..., 2] = 1.0
    ok = norm > 1e-6 * total
    out[ok] = v[ok] / norm[ok, None]
    return out, acc[3] / total


def downsample(img: np.ndarray, n: int) -> tuple[np.ndarray, int]:
    """Block-mean an image to n x n (centre crop to a multiple); returns (image, factor)."""
    f = min(img.shape) // n
    r0, c0 = (img.shape[0] - n * f) // 2, (img.shape[1] - n * f) // 2
    crop = img[r0:r0 + n * f, c0:c0 + n * f]
    return crop.reshape(n, f, n, f).mean(axis=(1, 3)), f


def timed(fn, repeat: int) -> tuple[float, float, object]:
    """(min, median, last result) of ``repeat`` calls of ``fn()``."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times), out


def brute_vs_fft(alpha: np.ndarray, d_px: float, theta_max: float, args) -> list[str]:
    """Compare brute force and FFT on the flattened first 3 layers, at 64^2 and 128^2 (and the
    FFT at full size). Returns markdown rows."""
    flat = alpha[:3].max(axis=0)
    full = flat.shape[0] * flat.shape[1]
    n_dir = args.n_theta * args.n_phi
    rows = [f"Occluder: max alpha of layers 0-2 of the Spot stack; D = {d_px:.2f} px at full size, scaled with "
            f"the image; theta_max = {math.degrees(theta_max):.2f} deg; brute force on a {args.n_theta} x "
            f"{args.n_phi} (theta, phi) grid = {n_dir} directions. Angles: median / p95 over all pixels, and over "
            "the partly occluded pixels (0 < visible fraction < 1 by the brute force).", "",
            "| size | D px | brute s (min / med) | FFT s warm (min / med) | FFT first call s | angle all: med / p95 deg "
            "| angle partly occluded: med / p95 deg (n px) | brute extrapolated to 1024^2 s |",
            "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for n in args.brute_sizes:
        occ, f = downsample(flat, n)
        d = d_px / f
        t0 = time.perf_counter()
        mean_view_direction(occ, d, theta_max)  # first call builds and caches the kernel transform
        first = time.perf_counter() - t0
        f_lo, f_med, v_fft = timed(lambda: mean_view_direction(occ, d, theta_max), args.repeat)
        b_lo, b_med, (v_bf, vis) = timed(lambda: brute_mean_view(occ, d, theta_max, args.n_theta, args.n_phi),
                                         args.repeat)
        ang = np.degrees(np.arccos(np.clip((v_fft * v_bf).sum(-1), -1, 1)))
        part = (vis > 1e-6) & (vis < 1 - 1e-6)
        p_med, p95 = (np.median(ang[part]), np.percentile(ang[part], 95)) if part.any() else (float("nan"),) * 2
        extrap = b_lo * (1024 ** 2 / (n * n))
        rows.append(f"| {n}^2 | {d:.2f} | {b_lo:.3f} / {b_med:.3f} | {f_lo:.4f} / {f_med:.4f} | {first:.4f} | "
                    f"{np.median(ang):.3f} / {np.percentile(ang, 95):.3f} | {p_med:.3f} / {p95:.3f} ({part.sum()}) "
                    f"| {extrap:.0f} |")
    t0 = time.perf_counter()
    mean_view_direction(flat, d_px, theta_max)
    first = time.perf_counter() - t0
    f_lo, f_med, _ = timed(lambda: mean_view_direction(flat, d_px, theta_max), args.repeat)
    rows.append(f"| {flat.shape[1]} x {flat.shape[0]} (FFT only) | {d_px:.2f} | - | {f_lo:.3f} / {f_med:.3f} "
                f"| {first:.3f} | - | - | - |")
    rows += ["", f"FFT per 1024^2 layer: {f_lo / (full / 1024 ** 2):.3f} s (min, warm) against the paper's "
             f"{PAPER['fft']}.", "",
             "Extrapolation assumes the brute force costs O(N^2 x directions): linear in the pixel count at a "
             f"fixed {n_dir}-direction grid, i.e. t(1024^2) = t(n^2) x (1024/n)^2, from the min time. (A grid "
             "that keeps resolving the cone's footprint as pixels shrink needs directions growing like N^2 too, "
             "O(N^4); at 1024^2 the footprint is pi (D tan theta_max)^2 = "
             f"{math.pi * (d_px * math.tan(theta_max)) ** 2:.0f} px, below the {n_dir} directions used.) "
             f"Paper: {PAPER['brute']} per 1024^2 layer."]
    return rows


def machine() -> list[str]:
    """Markdown lines describing the machine and library versions."""
    vers = ", ".join(f"{p} {md.version(p)}" for p in ("numpy", "scipy", "embreex", "trimesh", "PyMaxflow"))
    return [f"- cores: {os.cpu_count()} (affinity {len(os.sched_getaffinity(0))}); {platform.machine()}, "
            f"{platform.platform()}", f"- Python {platform.python_version()}; {vers}"]


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (fab.exchange.atomic)."""
    atomic_write_text(path, text)


def main(argv=None) -> int:
    """Run every benchmark, print the tables, write the report."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--mesh", type=Path, default=next((m for m in SPOT if m.is_file()), SPOT[-1]))
    p.add_argument("--resolution", type=int, default=1024)
    p.add_argument("--layers", type=int, default=9)
    p.add_argument("--tile", default="borosilicate-4in")
    p.add_argument("--view", default="+x")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--brute-sizes", type=int, nargs="+", default=[64, 128])
    p.add_argument("--n-theta", type=int, default=64)
    p.add_argument("--n-phi", type=int, default=256)
    p.add_argument("--out", type=Path, required=True, help="markdown report to write (e.g. docs/benchmarks.md)")
    args = p.parse_args(argv)
    L = args.layers
    runs = [(f"{args.mesh.name}, view {args.view}, mean-view (all corrections on)", args.mesh, args.view, "mean-view")]
    if BOB.is_file():
        runs.append((f"{BOB.name}, view {BOB_VIEW} (shows the face in profile; +x shows the back of the head), "
                     "mean-view (all corrections on)", BOB, BOB_VIEW, "mean-view"))
    runs += [(f"{args.mesh.name}, view {args.view}, baseline {m}", args.mesh, args.view, m)
             for m in PROJECTIONS if m != "mean-view"]
    lines = ["# Benchmarks: surface pipeline", "", "Measured by `benchmarks/bench_surface.py`; every timing repeated "
             f"{args.repeat} times, min and median reported (the test suite may have run alongside now and then, so medians can be noisy).", "",
             "## Machine", *machine(), "", "## Command", "```", " ".join([sys.executable, *sys.argv]),
             "```", "", f"{args.resolution} px on the long side, {L} layers, tile {args.tile}. Per-layer columns "
             f"divide by layers and by pixels / 1024^2.", "",
             "Print resolution (whole `compute` processes, time and peak memory against pixels per layer, "
             "the ALPS stack and a 300 mm tile): `docs/benchmarks_print_scale.md` "
             "(`benchmarks/bench_print_scale.py`).", ""]
    summary, spot = [], None

    def emit(section: list[str]) -> None:
        """Append a section to the report and print it."""
        lines.extend(section)
        print("\n".join(section), flush=True)

    for title, mesh, view, method in runs:
        timing = time_runs(mesh, view, method, args)
        if spot is None:
            spot = timing
        result, geometry = timing["last"]
        emit([f"## {title}", "", f"{geometry.width_px} x {geometry.height_px} px, spacing "
              f"{geometry.spacing_px:.2f} px, {len(result.projection.albedo)} layers.", "",
              *stage_table(timing, L), ""])
        norm = L * timing["px"]
        summary.append((title.split(",")[0] + " " + method, timing["stats"]["total"][0] / norm,
                        timing["stats"]["pipeline (compute_surface_layers)"][0] / norm))
    result, geometry = spot["last"]
    emit(["## Mean view direction: brute force against FFT", "",
          *brute_vs_fft(result.projection.alpha, geometry.spacing_px, geometry.theta_max_rad, args), ""])
    section = ["## Against the paper and the target", "",
              "| run | total incl. loading s / 1024^2 layer (min) | pipeline only s / 1024^2 layer (min) |",
              "|---|---:|---:|", *[f"| {n} | {a:.3f} | {b:.3f} |" for n, a, b in summary], "",
              f"- Paper: mean view direction (FFT) {PAPER['fft']} per 1024^2 layer; whole pipeline {PAPER['pipeline']} "
              f"per layer; brute force {PAPER['brute']} per layer."]
    spot_total, spot_pipe = summary[0][1], summary[0][2]
    met = "met" if spot_total < TARGET_S else ("not met" if spot_pipe >= TARGET_S else
                                               "met by the pipeline alone, not once mesh loading is counted")
    section += [f"- Target: whole pipeline under {TARGET_S:.0f} s per 1024^2 layer on this 2-core machine. Spot "
              f"mean-view: {spot_total:.2f} s per layer end to end, {spot_pipe:.2f} s in compute_surface_layers "
              f"(min of {args.repeat}): target **{met}**."]
    emit(section)
    write_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
