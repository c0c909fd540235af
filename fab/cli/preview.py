"""``multilayer preview DIR``: render a stack folder from several directions and judge it.

Volume stacks (``kind = "volume"``) are rendered backlit beside a direct volume rendering of
their source, by :mod:`fab.cli.preview_volume`. For surface stacks it reads the stack folder,
renders the stack straight on and from oblique directions inside the viewing cone, and, when
the source mesh is at hand, ray-casts the mesh along the same rays and scores cracks, ghosts
and colour error (:mod:`fab.evaluate`). Writes one stack and one mesh PNG per view,
``contact_sheet.png`` and ``scores.json`` into ``DIR/preview/`` (or ``--out``), every file
atomically, and prints a table of the figures.

Exit codes: 0 done; 1 the preview could not be written; 2 the stack folder cannot be read or the
arguments are wrong.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
from pathlib import Path

import numpy as np

__all__ = ["add_parser", "run", "parse_views", "default_views", "view_name", "find_source",
           "png_bytes", "u8", "nan_to_none"]

DEFAULT_THETAS = (30.0, 40.0)
DEFAULT_PHIS = (0.0, 90.0, 180.0, 270.0)


def parse_views(text: str) -> list[tuple[float, float]]:
    """``"30,0;40,90"`` -> ``[(30.0, 0.0), (40.0, 90.0)]`` (degrees); argparse type."""
    views = []
    for item in text.replace(" ", "").split(";"):
        if not item:
            continue
        try:
            theta, phi = (float(v) for v in item.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"bad view {item!r}: expected THETA,PHI in degrees, views separated by ';'") from None
        if not 0.0 <= theta < 90.0 or not (math.isfinite(phi)):
            raise argparse.ArgumentTypeError(f"bad view {item!r}: theta must be in [0, 90) degrees")
        views.append((theta, phi % 360.0))
    if not views:
        raise argparse.ArgumentTypeError("no views given")
    return views


def default_views(theta_max_deg: float) -> list[tuple[float, float]]:
    """Straight on, then 30 and 40 degrees (clamped to the cone) at phi 0, 90, 180, 270."""
    views = [(0.0, 0.0)]
    for theta in DEFAULT_THETAS:
        theta = min(theta, float(theta_max_deg))
        if theta <= 0.0:
            continue
        for phi in DEFAULT_PHIS:
            if (theta, phi) not in views:
                views.append((theta, phi))
    return views


def view_name(theta_deg: float, phi_deg: float) -> str:
    """File stem of a view: ``view_t30_p090`` (``view_t42.2_p090`` for fractional angles)."""
    def part(value: float, width: int) -> str:
        return f"{int(round(value)):0{width}d}" if float(value).is_integer() else f"{value:g}"
    return f"view_t{part(theta_deg, 2)}_p{part(phi_deg, 3)}"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``preview`` on an ``argparse`` sub-parser collection and return its parser."""
    parser = subparsers.add_parser(
        "preview", help="render a stack from several directions and score it against its mesh",
        description=__doc__.split("\n\n")[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", metavar="DIR", help="stack folder (stack.json + layer PNGs)")
    parser.add_argument("--mesh", "--source", metavar="PATH", dest="mesh",
                        help="source mesh or volume to compare with (default: the manifest's "
                             "source.file, looked up relative to the current folder, then to DIR)")
    parser.add_argument("--views", metavar='"T,P;T,P"', type=parse_views,
                        help="view directions inside the medium, degrees (default: 0,0 and 30 "
                             "and 40 clamped to theta_max, at phi 0, 90, 180, 270)")
    parser.add_argument("--out", metavar="PNGDIR", help="output folder (default: DIR/preview)")
    parser.add_argument("--thumb", metavar="PX", type=int, default=256,
                        help="larger side of a contact-sheet thumbnail (default: 256)")
    parser.add_argument("--preview-px", metavar="PX", type=int, dest="preview_px",
                        help="volume stacks: larger side of the rendered views (default: 384)")
    parser.set_defaults(func=run)
    return parser


def png_bytes(image: np.ndarray) -> bytes:
    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    return buf.getvalue()


def u8(image: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(image, dtype=np.float32) * 255.0), 0, 255).astype(np.uint8)


def find_source(stack, folder: Path, explicit: str | None) -> tuple[Path | None, str | None]:
    """(path, note): the source file (or DICOM folder) to use, or None and why not."""
    if explicit:
        path = Path(explicit)
        return (path, None) if path.exists() else (None, f"--source {path}: not found")
    name = (stack.source or {}).get("file") if isinstance(stack.source, dict) else None
    if not name:
        return None, "the manifest names no source file"
    candidates = [Path(name)] if Path(name).is_absolute() else [Path.cwd() / name, folder / name]
    for path in candidates:
        if path.exists():
            return path, None
    return None, "source %s not found (looked in %s)" % (
        name, ", ".join(str(p.parent) for p in candidates))


def _load_mesh(path: Path, default_colour=None):
    """(ColoredMesh or None, note). Parts without colour take the stack's default colour (the
    one ``compute`` was given), else mid grey: the preview compares coverage even then."""
    try:
        from fab.exchange.mesh_files import load_mesh
    except Exception as exc:  # the loader is optional here: preview the stack alone
        return None, f"mesh loader unavailable ({type(exc).__name__}: {exc})"
    try:
        return load_mesh(path, default_colour=default_colour or (0.5, 0.5, 0.5)), None
    except Exception as exc:
        return None, f"cannot load mesh {path} ({type(exc).__name__}: {exc})"


def nan_to_none(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _table(rows: list[dict], with_mesh: bool) -> str:
    def pct(v):
        return "     n/a" if v is None else f"{100.0 * v:7.2f}%"

    def num(v):
        return "    n/a" if v is None else f"{v:7.2f}"

    if not with_mesh:
        lines = ["view               theta    phi   stack covers"]
        lines += [f"{r['view']:<18} {r['theta_deg']:5g} {r['phi_deg']:6g}   {pct(r['stack_covered_fraction'])}"
                  for r in rows]
        return "\n".join(lines)
    lines = ["view               theta    phi  band   object    cracks     raw   ghosts"
             "  dE mean  median     p95"]
    for r in rows:
        lines.append(
            f"{r['view']:<18} {r['theta_deg']:5g} {r['phi_deg']:6g} {r['band_px']:5d} "
            f"{r['object_px']:8d} {pct(r['crack_fraction'])} {pct(r['raw_crack_fraction'])} "
            f"{pct(r['ghost_fraction'])} {num(r['delta_e_mean'])} {num(r['delta_e_median'])} "
            f"{num(r['delta_e_p95'])}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run ``multilayer preview``; returns the exit code."""
    from dataclasses import asdict

    from fab import evaluate, preview
    from fab.exchange.atomic import atomic_write_bytes, atomic_write_text
    from fab.exchange.stack_folder import read_stack

    folder = Path(args.folder)
    try:
        stack = read_stack(folder)
        rgba = stack.rgba_float() if stack.kind != "volume" else None
    except Exception as exc:  # StackFormatError, or a manifest malformed beyond what it checks
        print(f"multilayer preview: cannot read stack folder {folder}: {exc}", file=sys.stderr)
        return 2
    views = args.views or default_views(stack.theta_max_deg)
    for theta, phi in views:
        if theta > stack.theta_max_deg:
            print(f"note: view theta {theta:g} is outside the viewing cone "
                  f"(theta_max {stack.theta_max_deg:g} deg)", file=sys.stderr)
    if stack.kind == "volume":
        from fab.cli.preview_volume import run_volume

        return run_volume(args, stack, folder, views)

    mesh_path, note = find_source(stack, folder, getattr(args, "mesh", None))
    if getattr(args, "mesh", None) and mesh_path is None:
        print(f"multilayer preview: {note}", file=sys.stderr)
        return 2
    mesh = None
    if mesh_path is not None:
        mesh, note = _load_mesh(mesh_path, (stack.steps or {}).get("default_colour"))
    if mesh is None:
        print(f"note: {note}: rendering the stack only", file=sys.stderr)
    else:
        mesh = evaluate.mesh_in_stack_coordinates(stack, mesh)

    out = Path(args.out) if getattr(args, "out", None) else folder / "preview"
    thumb = int(getattr(args, "thumb", 256) or 256)
    h, w = stack.height_px, stack.width_px
    background = preview.checkerboard(h, w)
    cells, masks, captions, rows = [], [], [], []
    try:
        for theta, phi in views:
            name = view_name(theta, phi)
            if mesh is not None:
                score, im = evaluate.score_view(rgba, stack.z_mm, stack.pixel_pitch_mm, mesh,
                                                theta, phi)
                stack_img = preview.over_background(im["stack"], background)
                mesh_img = preview.mesh_on_background(im["mesh"], im["covered"], background)
                marks = np.zeros((h, w, 3), dtype=np.float32)
                marks[im["cracks"]] = preview.CRACK_RGB
                marks[im["ghosts"]] = preview.GHOST_RGB
                cells.append([mesh_img, stack_img,
                              preview.defect_overlay(im["stack"], im["cracks"], im["ghosts"])])
                masks.append([None, None, marks])
                captions.append(preview.caption_lines(theta, phi, score))
                rows.append({"view": name, **{k: nan_to_none(v) for k, v in asdict(score).items()}})
                atomic_write_bytes(out / f"{name}_mesh.png", png_bytes(u8(mesh_img)))
            else:
                image = evaluate.composite_stack(rgba, stack.z_mm, stack.pixel_pitch_mm, theta, phi)
                stack_img = preview.over_background(image, background)
                cells.append([stack_img])
                captions.append(preview.caption_lines(theta, phi, None))
                rows.append({"view": name, "theta_deg": theta, "phi_deg": phi,
                             "stack_covered_fraction": float(np.mean(image[..., 3] >= 0.5))})
            atomic_write_bytes(out / f"{name}_stack.png", png_bytes(u8(stack_img)))
        labels = ["mesh", "stack", "cracks/ghosts"] if mesh is not None else ["stack"]
        sheet = preview.contact_sheet(cells, labels, captions, thumb_max=thumb,
                                      masks=masks if mesh is not None else None)
        atomic_write_bytes(out / "contact_sheet.png", png_bytes(sheet))
        report = {
            "stack": str(folder.resolve()),
            "mesh": None if mesh is None else str(mesh_path),
            "mesh_note": note if mesh is None else None,
            "alpha_threshold": 0.5,
            "band": "ceil(0.5 * spacing_px * tan(theta)); silhouette eroded/dilated by a disc",
            "views": rows,
        }
        atomic_write_text(out / "scores.json", json.dumps(report, indent=2, allow_nan=False) + "\n")
    except OSError as exc:
        print(f"multilayer preview: cannot write the preview into {out}: {exc}", file=sys.stderr)
        return 1
    print(_table(rows, mesh is not None))
    print(f"wrote {len(views)} views, contact_sheet.png and scores.json to {out}")
    return 0
