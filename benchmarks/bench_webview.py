"""Measure the 3D preview page: its size and how fast a headless Chromium opens it.

Spot (+x), 9 layers at 1024 px on borosilicate-4in by default: the stack is computed, its page
written with the mesh (as ``multilayer preview`` writes it), and opened ``--repeat`` times in
Debian's headless Chromium (software WebGL, no GPU). Reported: the page's size, the seconds to
build it, the page's own time from navigation to its first drawn view (``data-ms``), and the wall
time of the whole browser run (start-up included). The report goes only where ``--out`` says.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_surface import machine, write_atomic

ROOT = Path(__file__).resolve().parents[1]
SPOT = ROOT / "examples" / "spot" / "spot_triangulated.obj"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--force-device-scale-factor=1", "--window-size=1280,800"]
TARGET = {"size_mb": 15.0, "open_s": 3.0}


def open_page(chromium: str, page: Path, profile: Path, fragment: str) -> tuple[float, float, str]:
    """(wall seconds, page milliseconds to its first view, state) of one headless run."""
    t0 = time.perf_counter()
    out = subprocess.run([chromium, *FLAGS, f"--user-data-dir={profile}", "--dump-dom",
                          f"{page.resolve().as_uri()}#{fragment}"], capture_output=True, text=True, timeout=300)
    wall = time.perf_counter() - t0
    root = re.search(r"<html[^>]*>", out.stdout)
    tag = root.group(0) if root else ""
    ms = re.search(r'data-ms="(\d+)"', tag)
    state = re.search(r'data-state="(\w+)"', tag)
    return wall, float(ms.group(1)) if ms else float("nan"), state.group(1) if state else "none"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", type=Path, required=True, help="markdown report to write (e.g. docs/benchmarks_webview.md)")
    p.add_argument("--mesh", type=Path, default=SPOT)
    p.add_argument("--view", default="+x")
    p.add_argument("--layers", type=int, default=9)
    p.add_argument("--resolution", type=int, default=1024)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    from commands import main as cli
    from commands.preview_html import write_stack_page
    from fab.evaluate import mesh_in_stack_coordinates
    from fab.exchange.mesh_files import load_mesh
    from fab.exchange.stack_folder import read_stack

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        folder = tmp / "stack"
        if cli(["compute", str(args.mesh), "--out", str(folder), "--layers", str(args.layers), "--resolution",
                str(args.resolution), "--view", args.view, "--quiet"]) != 0:
            return 1
        stack = read_stack(folder)
        mesh = mesh_in_stack_coordinates(stack, load_mesh(args.mesh))
        t0 = time.perf_counter()
        page = write_stack_page(stack, tmp, mesh)
        build_s = time.perf_counter() - t0
        size_mb = page.stat().st_size / 1e6
        lines = ["# The 3D preview page", "", "Measured by `benchmarks/bench_webview.py`.", "", "## Machine",
                 *machine(), "", "## Command", "```", " ".join([sys.executable, *sys.argv]), "```", "",
                 f"{args.mesh.name} ({args.view}), {stack.n_layers} layers of {stack.width_px} x {stack.height_px} px, "
                 f"with the mesh ({len(mesh.faces)} faces).", "",
                 "| measure | value | target |", "|---|---:|---:|",
                 f"| page size | {size_mb:.1f} MB | under {TARGET['size_mb']:.0f} MB |",
                 f"| building the page (layers, lit fraction, mesh, PNG encoding) | {build_s:.2f} s | |"]
        if chromium is None:
            lines.append("| opening it | no chromium on this machine | |")
        else:
            profile = tmp / "profile"
            runs = {frag: [open_page(chromium, page, profile, frag) for _ in range(args.repeat)]
                    for frag in ("theta=0&phi=0", "theta=30&phi=90&mesh=1&overlay=1")}
            for frag, rs in runs.items():
                ms = [r[1] for r in rs]
                wall = [r[0] for r in rs]
                states = sorted({r[2] for r in rs})
                lines.append(f"| opening `#{frag}`: navigation to first view, page's own clock (median of "
                             f"{len(rs)}) | {np.median(ms) / 1000:.2f} s | under {TARGET['open_s']:.0f} s |")
                lines.append(f"| the same, whole headless run with browser start-up (median) | "
                             f"{np.median(wall):.2f} s | |")
                lines.append(f"| state reported | {', '.join(states)} | ready |")
        write_atomic(args.out, "\n".join(lines) + "\n")
        print("\n".join(lines[-8:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
