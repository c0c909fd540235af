"""``multilayer preview DIR`` for surface stacks: the stack as it will look through its glass.

For every view it renders, on a grid of at most ``--preview-px`` pixels (layers area-averaged onto
it), the stack *as seen through the medium* (:mod:`fab.appearance`: each layer lit by the room
light that gets past the layers in front and seen through the glass in front of it, over the
background behind the stack) and the printed colours as they are; when the source mesh is at
hand, the mesh along the same rays, with cracks, ghosts and the colour error of both the look
and the printed colours. The look is judged as :mod:`fab.appearance.judge` does: CIEDE2000 raw,
after a per-channel gain and offset ("adapted") and after a gain alone ("von Kries"), and beside
them what those adaptations forgive, the contrast kept and the SSIM of lightness. The medium is
the tile record's airlight in the room's surround (``--surround``, else the one the stack was
computed for); the summary, ``scores.json``, the contact sheet and the page say which assembly
and surround they assume. Writes
``VIEW_look.png``, ``VIEW_printed.png``, ``VIEW_mesh.png``, ``contact_sheet.png``,
``scores.json`` and ``stack.html`` (the interactive 3D preview, :mod:`fab.webview`), every file
atomically.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

__all__ = ["run_surface", "DEFAULT_PREVIEW_PX", "parse_background", "parse_light"]

#: Longer side of the grid surface stacks are previewed on, pixels.
DEFAULT_PREVIEW_PX = 512

def parse_background(text: str) -> tuple[float, float, float]:
    """``black``, ``white``, ``grey``, ``R,G,B`` (0-255 sRGB) or ``#rrggbb`` -> linear RGB;
    argparse type."""
    from commands.arguments import colour_arg

    return colour_arg(text)


def parse_light(text: str) -> tuple[float, float, float]:
    """``1``, ``0.5`` or ``R,G,B``: room light relative to the light the colours are made for
    (linear, each in [0, 10]); argparse type."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) == 1:
        values *= 3
    if len(values) != 3 or not all(math.isfinite(v) and 0.0 <= v <= 10.0 for v in values):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected one relative brightness or R,G,B, each between 0 and 10")
    return tuple(values)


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


#: The preview table's columns with a mesh: (heading over the group, heading, width, row key,
#: figure key within it or None, kind). Kept within 120 characters.
_COLUMNS = (
    ("", "view", 15, "view", None, "text"), ("", "theta", 5, "theta_deg", None, "g"),
    ("", "phi", 5, "phi_deg", None, "g"), ("", "band", 4, "band_px", None, "int"),
    ("", "object", 7, "object_px", None, "int"), ("", "cracks", 7, "crack_fraction", None, "pct"),
    ("", "raw", 7, "raw_crack_fraction", None, "pct"), ("", "ghosts", 7, "ghost_fraction", None, "pct"),
    ("printed", "dE", 7, "delta_e_mean", None, "num"),
    ("look dE00 (mean)", "raw", 6, "look", "raw_mean", "num"),
    ("", "adapted", 7, "look", "adapted_mean", "num"), ("", "vKries", 6, "look", "von_kries_mean", "num"),
    ("look", "kept", 5, "look", "contrast_kept", "num"), ("", "SSIM", 5, "look", "ssim_lightness", "num"),
    ("", "hue99", 6, "look", "hue_p99_deg", "num1"),
)
#: The line under the table that says what its look columns are.
_LEGEND = ("look dE00 (CIEDE2000 against the mesh albedo): raw; adapted = after a per-channel gain and "
           "offset;\nvKries = after a gain alone. kept = contrast kept (L* p95-p5 of the look over the "
           "albedo's); SSIM of L*; hue99 (deg)")


def _cell(value, width: int, kind: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return f"{'n/a':>{width}}"
    if kind == "text":
        return f"{value:<{width}}"
    if kind == "g":
        return f"{value:>{width}g}"
    if kind == "int":
        return f"{value:>{width}d}"
    if kind == "pct":
        return f"{100.0 * value:>{width - 1}.2f}%"
    return f"{value:>{width}.{1 if kind == 'num1' else 2}f}"


def _table(rows: list[dict], with_mesh: bool) -> str:
    def pct(v):
        return "     n/a" if v is None else f"{100.0 * v:7.2f}%"

    if not with_mesh:
        lines = ["view               theta    phi   stack covers"]
        lines += [f"{r['view']:<18} {r['theta_deg']:5g} {r['phi_deg']:6g}   {pct(r['stack_covered_fraction'])}"
                  for r in rows]
        return "\n".join(lines)
    heads, top, pos = [], "", 0
    for n, (group, head, width, *_rest) in enumerate(_COLUMNS):
        heads.append(f"{head:<{width}}" if n == 0 else f"{head:>{width}}")
        if group:  # a group heading starts over its first column and runs over the next ones
            top = top.ljust(pos) + group
        pos += width + 1
    lines = [top, " ".join(heads)]
    for r in rows:
        cells = []
        for _group, _head, width, key, sub, kind in _COLUMNS:
            value = r.get(key) if sub is None else (r.get(key) or {}).get(sub)
            cells.append(_cell(value, width, kind))
        lines.append(" ".join(cells))
    lines.append(_LEGEND)
    return "\n".join(lines)


def _caption(theta: float, phi: float, score, look) -> list[str]:
    """Four lines under a view on the contact sheet: the view and its band; cracks; ghosts and
    the printed colours' error; the look's raw / adapted error and the contrast it keeps."""
    from fab.preview import caption_lines

    lines = caption_lines(theta, phi, score)
    if score is None:
        return lines

    def fmt(v, digits=1):
        return "n/a" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"

    pct = lambda v: "n/a" if v is None or not np.isfinite(v) else f"{100.0 * v:.2f}%"  # noqa: E731
    return [f"theta {theta:g}  phi {phi:g}  band {score.band_px}px",
            f"cracks {pct(score.crack_fraction)} (raw {pct(score.raw_crack_fraction)})",
            f"ghosts {pct(score.ghost_fraction)}  printed dE {fmt(score.delta_e_mean)}",
            f"look dE {fmt(look.raw_mean)}/{fmt(look.adapted_mean)}  kept {fmt(look.contrast_kept, 2)}"]


#: Which adaptation (a key of ``scores.json``'s ``look.adaptations``) each figure of a view's
#: ``look`` record was measured after.
_ADAPTATION_OF = {
    **{k: "none" for k in ("raw_mean", "raw_median", "raw_p95", "contrast_kept", "contrast_look",
                           "contrast_albedo", "ssim_lightness")},
    **{k: "adapted" for k in ("adapted_mean", "adapted_median", "adapted_p95", "gain", "offset",
                              "hue_p99_deg")},
    **{k: "von_kries" for k in ("von_kries_mean", "von_kries_p95", "von_kries_gain")},
}


def _tile_name(stack) -> str:
    tile = stack.tile if isinstance(stack.tile, dict) else {}
    return str(tile.get("id") or "the stack's tile")


def _sheet_header(stack, medium, room) -> str:
    """The contact sheet's header: the medium and room the look row assumes."""
    light = room.light.tolist()
    light_text = f"{light[0]:g}" if len(set(light)) == 1 else ",".join(f"{v:g}" for v in light)
    return (f"look through {_tile_name(stack)}: {medium.label()}; room light {light_text}; "
            f"background {','.join(f'{v:.2g}' for v in room.background.tolist())} (linear)")


#: Contrast kept (L* spread of the look over the albedo's) below which an oblique view is washed out.
WASHED_OUT = 0.4


def veil_note(rows: list[dict], assembly: str | None) -> str | None:
    """A note when air-gapped tiles wash the oblique views out: the view keeping the least
    contrast at 30 deg or more, if under :data:`WASHED_OUT` (None otherwise, and for laminated
    or unrecorded assemblies). The faces of the air gaps veil the deeper layers; laminating the
    tiles removes most of it (docs/quality_optimise.md, "The laminated assembly")."""
    if not assembly or not assembly.startswith("air-gap"):
        return None
    kept = [(r["look"]["contrast_kept"], r) for r in rows
            if r.get("look") and r["look"].get("contrast_kept") is not None and r.get("theta_deg", 0) >= 30]
    if not kept:
        return None
    worst, row = min(kept, key=lambda item: item[0])
    if worst >= WASHED_OUT:
        return None
    return (f"note: at {row['theta_deg']:.0f} deg ({row['view']}) the look keeps {100 * worst:.0f}% of the object's "
            "contrast: the faces of the air gaps between the tiles veil the deeper layers. Laminated tiles "
            "(bonded with an index-matched adhesive, e.g. borosilicate-4in-laminated) avoid most of it: on Spot "
            "at 30 deg the added error was 0.43x the air-gapped stack's (docs/quality_optimise.md)")


class _PrintedImages:
    """Layer images as a printer's inks print them, each made when it is asked for."""

    def __init__(self, images, model):
        self._images, self._model = images, model

    def __len__(self) -> int:
        return len(self._images)

    def __getitem__(self, k: int) -> np.ndarray:
        from drivers.raster.inks import as_printed

        image = np.array(self._images[k], np.uint8)
        inked = image[..., 3] > 0
        if inked.any():
            image[inked, :3] = as_printed(self._model, image[inked, :3])
        return image


def _as_printed(images, printer_id: str):
    """(images as the printer prints them, a line saying which inks); ValueError for a printer
    that is not a thermal one (a flatbed's RIP owns colour) or a damaged ink calibration."""
    from drivers.raster.inks_file import describe_inks, ink_model_for
    from profiles import ProfileError, load_printer

    try:
        printer = load_printer(printer_id)
    except ProfileError as exc:
        raise ValueError(str(exc)) from None
    if printer.driver != "alps-rgl":
        raise ValueError(f"--printer {printer.id}: a {printer.driver} printer's colour is its RIP's "
                         "(docs/flatbed.md, 'Colour on flatbeds'): preview it without --printer")
    model, _ = ink_model_for(printer)
    return _PrintedImages(images, model), describe_inks(printer) + "; the layers are shown as it prints them"


def run_surface(args: argparse.Namespace, stack, folder: Path, views) -> int:
    """The preview of a ``kind = "surface"`` stack; returns the exit code."""
    from fab import evaluate, preview
    from fab.appearance.judge import ADAPTATIONS, look_errors
    from fab.appearance.lit import INTER_REFLECTION_FILL, lit_fraction
    from fab.appearance.look import Room, render_look
    from fab.appearance.stack_look import look_layers, printed_rgba, tile_light_cone_rad
    from commands.preview_common import find_source, nan_to_none, png_bytes, stack_medium, u8, view_name
    from fab.colour import linear_to_srgb, srgb_to_linear
    from fab.exchange.atomic import atomic_write_bytes, atomic_write_text

    quiet = bool(getattr(args, "quiet", False))

    def say(text: str, end: str = "\n") -> None:
        if not quiet:
            print(text, end=end, file=sys.stderr, flush=True)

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
    medium = stack_medium(stack, getattr(args, "surround", None))
    model = medium.model
    if model is None:
        print("note: the stack's tile record has no airlight model: the look is shown through "
              "clear glass" + (", and --surround has nothing to scale" if medium.surround_from == "--surround"
                               else ""), file=sys.stderr)
    room = Room(light=getattr(args, "light", None) or (1.0, 1.0, 1.0),
                background=getattr(args, "background", None) or (0.0, 0.0, 0.0))
    started = time.perf_counter()
    size = int(getattr(args, "preview_px", None) or DEFAULT_PREVIEW_PX)
    html = getattr(args, "html", True)
    from fab.exchange.stack_folder import StackFormatError

    shape = (stack.height_px, stack.width_px)
    images = stack.images
    if getattr(args, "printer", None):
        try:
            images, text = _as_printed(stack.images, args.printer)
        except ValueError as exc:
            print(f"multilayer preview: error: {exc}", file=sys.stderr)
            return 2
        say(text)
    try:
        if html:  # decode the print once, a layer at a time: the page's grid, then the preview's from it
            from fab.webview.page import MAX_PAGE_PX

            page_layers = look_layers(images, stack.pixel_pitch_mm, max(MAX_PAGE_PX, size), shape)
            layers = page_layers.reduced(size)
        else:
            page_layers, layers = None, look_layers(images, stack.pixel_pitch_mm, size, shape)
    except StackFormatError as exc:
        print(f"multilayer preview: cannot read stack folder {folder}: {exc}", file=sys.stderr)
        return 2
    h, w = layers.shape
    rgba = printed_rgba(layers)
    z = np.asarray(stack.z_mm, np.float64)
    lit = lit_fraction(layers.alpha, z, layers.pitch_mm, tile_light_cone_rad(stack.tile, stack.theta_max_deg)
                       ).with_fill(INTER_REFLECTION_FILL) if len(z) > 1 else None
    lit_img = lit.resampled(h, w) if lit is not None else np.ones_like(layers.alpha)
    say(f"  layers on a {w} x {h} grid ({layers.pitch_mm * 1000:.0f} um cells), lit fraction: "
        f"{time.perf_counter() - started:.1f} s")
    out = Path(args.out) if getattr(args, "out", None) else folder / "preview"
    if html:
        from commands.preview_html import write_stack_page

        try:
            page = write_stack_page(stack, out, mesh, room, lit, page_layers, medium=medium)
        except OSError as exc:
            print(f"multilayer preview: cannot write the preview into {out}: {exc}", file=sys.stderr)
            return 1
        say(f"  3D preview: {page} ({page.stat().st_size / 1e6:.1f} MB), "
            f"{time.perf_counter() - started:.1f} s")
    stack.images = []  # the print-size images are no longer needed
    thumb = int(getattr(args, "thumb", 256) or 256)
    background = preview.checkerboard(h, w)
    cells, masks, captions, rows = [], [], [], []
    try:
        for n, (theta, phi) in enumerate(views):
            name = view_name(theta, phi)
            say(f"\r  view {n + 1}/{len(views)} (theta {theta:g}, phi {phi:g})  "
                f"{time.perf_counter() - started:6.1f} s", end="")
            look, coverage = render_look(layers.colour, layers.alpha, lit_img, z, layers.pitch_mm,
                                         theta, phi, model, room)
            look_img = linear_to_srgb(look)
            if mesh is not None:
                score, im = evaluate.score_view(rgba, z, layers.pitch_mm, mesh, theta, phi,
                                                min_band_px=1 if layers.factor > 1 else 0)
                printed_img = preview.over_background(im["stack"], background)
                mesh_img = preview.mesh_on_background(im["mesh"], im["covered"], background)
                errors, _ = look_errors(look, srgb_to_linear(im["mesh"]), im["covered"] & (coverage >= 0.5))
                marks = np.zeros((h, w, 3), dtype=np.float32)
                marks[im["cracks"]] = preview.CRACK_RGB
                marks[im["ghosts"]] = preview.GHOST_RGB
                cells.append([mesh_img, look_img, printed_img,
                              preview.defect_overlay(im["stack"], im["cracks"], im["ghosts"])])
                masks.append([None, None, None, marks])
                captions.append(_caption(theta, phi, score, errors))
                rows.append({"view": name, **{k: nan_to_none(v) for k, v in asdict(score).items()},
                             "look": {k: nan_to_none(v) for k, v in asdict(errors).items()}})
                atomic_write_bytes(out / f"{name}_mesh.png", png_bytes(u8(mesh_img)))
            else:
                image = evaluate.composite_stack(rgba, z, layers.pitch_mm, theta, phi)
                printed_img = preview.over_background(image, background)
                cells.append([look_img, printed_img])
                captions.append(preview.caption_lines(theta, phi, None))
                rows.append({"view": name, "theta_deg": theta, "phi_deg": phi,
                             "stack_covered_fraction": float(np.mean(image[..., 3] >= 0.5))})
            atomic_write_bytes(out / f"{name}_look.png", png_bytes(u8(look_img)))
            atomic_write_bytes(out / f"{name}_printed.png", png_bytes(u8(printed_img)))
        say(f"\r  {len(views)} views rendered in {time.perf_counter() - started:.1f} s" + " " * 24)
        labels = ["mesh", "look", "printed", "cracks/ghosts"] if mesh is not None else ["look", "printed"]
        sheet = preview.contact_sheet(cells, labels, captions, thumb_max=thumb,
                                      masks=masks if mesh is not None else None,
                                      header=[_sheet_header(stack, medium, room)])
        atomic_write_bytes(out / "contact_sheet.png", png_bytes(sheet))
        report = {
            "stack": str(folder.resolve()),
            "kind": "surface",
            "mesh": None if mesh is None else str(mesh_path),
            "mesh_note": note if mesh is None else None,
            "preview_px": [h, w], "preview_pitch_mm": layers.pitch_mm,
            "look": {
                "model": "DESIGN 4.8: lit fraction inside the critical cone from every front layer, "
                         "plus the inter-reflection fill, airlight model at the view's angle (the tile's oblique law), "
                         "background behind",
                "inter_reflection_fill": INTER_REFLECTION_FILL,
                "room_light": room.light.tolist(), "background_linear": room.background.tolist(),
                "airlight": None if model is None else model.record(),
                "assembly": medium.assembly, "film_mounting": medium.film_mounting,
                "surround": medium.surround, "surround_from": medium.surround_from,
                "airlight_scaled_by_surround": model is not None,
                "adapted": "after the per-channel gain and offset (linear RGB, least squares) that "
                           "bring the look closest to the mesh albedo over the view",
                "adaptations": {"none": "nothing fitted: the look as it is", **ADAPTATIONS},
                "adaptation_of": _ADAPTATION_OF,
            },
            "alpha_threshold": 0.5,
            "band": "ceil(0.5 * spacing_px * tan(theta)), at least 1 px on a grid coarser than the "
                    "print's; silhouette eroded/dilated by a disc",
            "views": rows,
        }
        atomic_write_text(out / "scores.json", json.dumps(report, indent=2, allow_nan=False) + "\n")
    except OSError as exc:
        print(f"multilayer preview: cannot write the preview into {out}: {exc}", file=sys.stderr)
        return 1
    print(f"look through {_tile_name(stack)}: {medium.label()}")
    print(_table(rows, mesh is not None))
    veil = veil_note(rows, medium.assembly)
    if veil:
        print(veil)
    print(f"wrote {len(views)} views, contact_sheet.png and scores.json to {out}"
          + ("; open stack.html in a browser to turn the stack in 3D" if getattr(args, "html", True) else ""))
    return 0
