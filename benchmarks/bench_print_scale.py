"""Time and peak memory of ``multilayer compute`` as a whole process at print resolution.

Each run is a fresh ``python -m commands compute`` child; its wall time is measured around it and
its peak memory is the largest sum, sampled every 200 ms, of the proportional set size of the child
and its band workers (``/proc/PID/smaps_rollup``), at least the child's own peak resident size
(``os.wait4``). The
banded pipeline (the default above 1024 px) is compared with the whole-layer one
(``--whole-layers``, the path every stack took before), in the same run:

* the ALPS MD-5500 stack: Spot on borosilicate-4in at the printer's 600 dpi (9 x 2400^2);
* a large tile: Spot on acrylic-300mm, 12 layers at the Durst's 600 dpi (7087^2);
* scaling: Spot on acrylic-300mm, 12 layers, at 1, 4, 16 and 50 MP per layer.

The whole-layer runs stop where they would need more memory than the machine has (about 40
bytes per print pixel). Writes a markdown report to ``--out`` only; prints it otherwise.

Usage::

    python benchmarks/bench_print_scale.py --out /tmp/print_scale.md [--quick]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fab.exchange.atomic import atomic_write_text  # noqa: E402

SPOT = ROOT / "examples" / "spot" / "spot_triangulated.obj"
#: Bytes per print pixel the whole-layer pipeline needs (measured: 40-42).
WHOLE_BYTES_PER_PX = 42


def total_memory() -> int:
    """Physical memory in bytes."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _tree(pid: int) -> list[int]:
    """``pid`` and its descendants (``/proc/PID/task/TID/children``)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as fh:
                    todo.extend(int(c) for c in fh.read().split())
        except OSError:
            continue
    return out


def _pss_bytes(pid: int) -> int:
    """Proportional set size of one process (shared pages split between their users)."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def _sample_memory(pid: int, stop: threading.Event, peak: list) -> None:
    """Keep in ``peak[0]`` the largest sum of PSS over ``pid``'s process tree (the workers too)."""
    while not stop.is_set():
        peak[0] = max(peak[0], sum(_pss_bytes(p) for p in _tree(pid)))
        stop.wait(0.2)


def run_compute(args: list[str]) -> dict:
    """One ``compute`` child: wall seconds, peak RSS bytes, and its summary line."""
    work = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    out = work / "stack"
    cmd = [sys.executable, "-m", "commands", "compute", str(SPOT), "--out", str(out), "--view", "+x",
           "--quiet", *args]
    try:
        with open(work / "stdout", "w+") as stdout, open(work / "stderr", "w+") as stderr:
            t0 = time.perf_counter()
            child = subprocess.Popen(cmd, cwd=ROOT, stdout=stdout, stderr=stderr)
            stop, peak = threading.Event(), [0]
            sampler = threading.Thread(target=_sample_memory, args=(child.pid, stop, peak), daemon=True)
            sampler.start()
            _, status, usage = os.wait4(child.pid, 0)  # the peak RSS of the largest process
            wall = time.perf_counter() - t0
            stop.set()
            sampler.join()
            child.returncode = os.waitstatus_to_exitcode(status)
            stdout.seek(0)
            stderr.seek(0)
            stdout_text, stderr_text = stdout.read(), stderr.read()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if child.returncode != 0:
        raise RuntimeError(f"compute {' '.join(args)} failed ({child.returncode}): {stderr_text.strip()[-400:]}")
    seconds = next((line for line in stdout_text.splitlines() if line.startswith("seconds:")), "")
    return {"wall_s": wall, "peak_bytes": max(peak[0], usage.ru_maxrss * 1024), "seconds": seconds}


def row(label: str, layers: int, px: int, run: dict | None, note: str = "") -> str:
    if run is None:
        return f"| {label} | {px / 1e6:.1f} | - | - | - | {note} |"
    total_px = layers * px
    return (f"| {label} | {px / 1e6:.1f} | {run['wall_s']:.1f} | {run['peak_bytes'] / 2**30:.2f} | "
            f"{run['peak_bytes'] / total_px:.1f} | {note} |")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="markdown report to write (default: print it)")
    p.add_argument("--quick", action="store_true", help="only the ALPS stack and 1 and 4 MP")
    args = p.parse_args(argv)
    memory = total_memory()
    lines = ["# Print resolution: time and memory of compute", "",
             f"Measured by `benchmarks/bench_print_scale.py`: each figure one `compute` process (wall "
             f"time; peak memory of it and its band workers together, GiB) on {platform.machine()}, {os.cpu_count()} cores, "
             f"{memory / 2**30:.0f} GB. *Banded*: the default (working grid at most 1024 px, print pixels "
             f"in bands of about 0.5 MP in a worker process per core); *whole*: `--whole-layers`, the path every stack took before.",
             "", "| stack | MP per layer | wall s | peak GB | bytes per output px | |", "|---|---:|---:|---:|---:|---|"]

    def both(label: str, layers: int, px: int, extra: list[str]) -> None:
        for mode, flags in (("banded", []), ("whole", ["--whole-layers"])):
            if mode == "whole" and WHOLE_BYTES_PER_PX * layers * px > 0.8 * memory:
                lines.append(row(f"{label}, {mode}", layers, px, None,
                                 f"not run: needs about {WHOLE_BYTES_PER_PX * layers * px / 2**30:.0f} GB"))
                continue
            result = run_compute(["--layers", str(layers), *extra, *flags])
            lines.append(row(f"{label}, {mode}", layers, px, result))
            print(lines[-1], file=sys.stderr)

    both("ALPS MD-5500, borosilicate-4in, 9 x 2400^2", 9, 2400 ** 2, ["--printer", "alps-md5500"])
    if not args.quick:
        both("acrylic-300mm, 12 layers at 600 dpi (7087^2)", 12, 7087 ** 2,
             ["--tile", "acrylic-300mm", "--printer", "durst-rho-uv"])
    sizes = (1024, 2048) if args.quick else (1024, 2048, 4096, 7071)
    lines += ["", "Scaling: Spot on acrylic-300mm, 12 layers.", "",
              "| stack | MP per layer | wall s | peak GB | bytes per output px | |", "|---|---:|---:|---:|---:|---|"]
    for side in sizes:
        both(f"{side}^2", 12, side * side, ["--tile", "acrylic-300mm", "--resolution", str(side)])
    text = "\n".join(lines) + "\n"
    if args.out:
        atomic_write_text(args.out, text)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
