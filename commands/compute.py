"""``multilayer compute MODEL --out DIR``: a textured mesh or a volume to a stack folder.

Volumes (DICOM, NIfTI, TIFF stacks, NumPy arrays) are handed to :mod:`commands.compute_volume`.
For meshes (DESIGN 3, 4) it loads the mesh, places it (view direction, uniform scale to the
tile), runs the surface pipeline layer by layer with progress on stderr, writes the stack
folder atomically and ends with a summary. Exit codes: 0 done; 2 bad input (mesh, tile profile, arguments), nothing written.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path


__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    from fab.appearance.correct import LookCorrection
    from commands.arguments import SURROUND_HELP, colour_arg, jobs_arg, surround_arg
    from fab.surface.projection import PROJECTIONS, ProjectionOptions

    defaults = ProjectionOptions()
    p = subparsers.add_parser(
        "compute", help="turn a textured mesh or a CT/MRI volume into a stack of layer images",
        description="Turn a textured mesh (OBJ+MTL, PLY, GLB/glTF, STL) or a volume (DICOM series "
                    "folder or file, NIfTI, TIFF stack, .npy/.npz) into a multilayer stack "
                    "folder: stack.json plus one RGBA PNG per layer, front to back.")
    p.add_argument("mesh", metavar="MODEL", help="the mesh file, or the volume file or DICOM folder")
    p.add_argument("--out", required=True, help="stack folder to write (replaced atomically)")
    p.add_argument("--method", choices=sorted(PROJECTIONS), default="mean-view",
                   help="projection method (default: mean-view; the others are the paper's baselines)")
    p.add_argument("--layers", type=int,
                   help="number of layers / tiles (default 9 for meshes, 17 for volumes)")
    p.add_argument("--tile", help="tile profile id or .toml path (default borosilicate-4in for "
                                  "meshes, acrylic-100mm for volumes)")
    res = p.add_mutually_exclusive_group()
    res.add_argument("--resolution", type=int, help="pixels on the tile's long side (default 1024)")
    res.add_argument("--dpi", type=float, help="pixels per inch instead of --resolution")
    res.add_argument("--printer", metavar="ID|TOML",
                     help="print at this printer profile's resolution (e.g. dcs-directjet-1309: "
                          "720 dpi) instead of --resolution")
    p.add_argument("--view", default="+z",
                   help="principal view: the side the viewer stands on (+z, -x, ...), or rotations "
                        "'RX,RY,RZ' in degrees, or '+x:RX,RY,RZ' (default +z)")
    p.add_argument("--theta-max", type=float, dest="theta_max",
                   help="viewing-cone half angle inside the medium, degrees (default: the tile's critical angle)")
    p.add_argument("--no-graphcut", action="store_true", help="skip the min-cut (plain nearest-boundary split)")
    p.add_argument("--cut-weight", type=float, default=defaults.cut_weight,
                   help=f"weight of saliency edges against depth in the min-cut (default {defaults.cut_weight})")
    p.add_argument("--corrections", choices=["look", "paper"], default="look",
                   help="colour corrections: 'look' (default) aims every layer at a look through the "
                        "medium in the light that gets past the layers in front, keeping the object's "
                        "contrast (depth-graded targets chosen per stack, see docs/appearance.md); 'paper' "
                        "divides by the flattened-occluder ambient occlusion and compresses linearly (the "
                        "yardstick)")
    p.add_argument("--no-shadow-correction", action="store_true",
                   help="do not compensate the shadows of the layers in front")
    p.add_argument("--no-absorption", action="store_true", help="do not compensate the medium's absorption")
    p.add_argument("--contrast", type=float, metavar="K",
                   help="look corrections: the share of the object's contrast (L* spread) the reference "
                        "look keeps, in (0, 1] (default: chosen per stack by the judge, trading contrast "
                        "against uniformity; see docs/appearance.md)")
    p.add_argument("--grading", type=float, metavar="W",
                   help="look corrections: how much hazier deeper layers may look (aerial perspective), "
                        "0 (none) to 1 (as much as each needs, one just-noticeable step per layer "
                        "boundary) (default: chosen per stack by the judge)")
    p.add_argument("--compress-layers", type=int,
                   help="one target for every layer instead of depth-graded ones: the depth, in layers, "
                        "whose visible range every layer is compressed into (with --corrections paper: "
                        "default 3, the paper's fourth layer)")
    p.add_argument("--shadow-level", type=float, dest="shadow_level", metavar="E",
                   help="one target for every layer instead of depth-graded ones: the lit fraction down "
                        "to which white still looks white; the whole object is dimmed to it")
    p.add_argument("--refine", action="store_true",
                   help="look corrections: choose the printed colours that best match the model over "
                        "views across the cone (straight on, 20 and 35 deg at four azimuths) instead of "
                        "at the design angle alone; slower (see docs/quality.md)")
    p.add_argument("--optimise", choices=["none", "views"], default="none",
                   help="look corrections: 'views' then optimises where every layer prints and what it "
                        "prints over views across the cone (straight on, 15-40 deg at several azimuths); "
                        "an experiment, minutes per stack, its gain in the model not yet confirmed in a "
                        "path tracer (docs/appearance.md); default 'none'")
    p.add_argument("--design-angle", type=float, dest="design_angle", metavar="DEG",
                   help="look corrections: view angle inside the medium the depth compensation is made "
                        f"for (default {LookCorrection().design_theta_deg:g})")
    p.add_argument("--surround", type=surround_arg, metavar="S",
                   help=f"meshes: {SURROUND_HELP}; the corrections aim at the look in that room "
                        "(default 1)")
    p.add_argument("--default-colour", type=colour_arg, dest="default_colour", metavar="R,G,B",
                   help="colour (0-255 sRGB, or #rrggbb) for parts that have none; STL files, "
                        "which never have colour, default to mid grey")
    p.add_argument("--bake", choices=["none", "ambient"], default="none",
                   help="bake lighting into the colour: 'ambient' multiplies by mesh ambient occlusion")
    p.add_argument("--jobs", type=jobs_arg, metavar="N",
                   help="meshes above 1024 px: worker processes that make the print pixels at once "
                        "(default: every core; 1: in this process)")
    p.add_argument("--whole-layers", action="store_true", dest="whole_layers",
                   help="meshes above 1024 px: compute every layer whole at print resolution instead of "
                        "deciding on a 1024 px working grid and making the print pixels in bands (the "
                        "reference path: about 40 bytes of memory per print pixel)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    from commands.compute_volume import add_arguments

    add_arguments(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from fab.exchange.volumes import is_volume_path
    from profiles import ProfileError, load_printer

    if getattr(args, "printer", None):
        try:
            args.dpi = float(load_printer(args.printer).dpi)
        except ProfileError as exc:
            print(f"multilayer compute: error: {exc}", file=sys.stderr)
            return 2
    if is_volume_path(args.mesh):
        from commands.compute_volume import run as run_volume

        return run_volume(args)
    return _run_surface(args)


def _look_parameters(args: argparse.Namespace):
    """The look correction's parameters from the command line (ValueError naming the option)."""
    from fab.appearance.correct import LookCorrection

    given = {k: v for k, v in (("shadow_level", args.shadow_level), ("design_theta_deg", args.design_angle))
             if v is not None}
    graded = [name for name, v in (("--contrast", args.contrast), ("--grading", args.grading)) if v is not None]
    if (given or args.refine or graded or args.optimise != "none") and args.corrections != "look":
        raise ValueError("--shadow-level, --contrast, --grading, --design-angle, --refine and --optimise "
                         "belong to --corrections look")
    if graded and (args.shadow_level is not None or args.compress_layers is not None):
        raise ValueError(f"{' and '.join(graded)} shape depth-graded targets; --shadow-level and "
                         "--compress-layers fix one target for every layer instead: give one kind")
    if args.contrast is not None and not (math.isfinite(args.contrast) and 0.0 < args.contrast <= 1.0):
        raise ValueError(f"--contrast must be in (0, 1], got {args.contrast:g}")
    if args.grading is not None and not (math.isfinite(args.grading) and 0.0 <= args.grading <= 1.0):
        raise ValueError(f"--grading must be in [0, 1], got {args.grading:g}")
    if args.shadow_level is not None and not 0.0 < args.shadow_level <= 1.0:
        raise ValueError(f"--shadow-level must be in (0, 1], got {args.shadow_level:g}")
    if args.design_angle is not None and not 0.0 <= args.design_angle < 90.0:
        raise ValueError(f"--design-angle must be in [0, 90) degrees, got {args.design_angle:g}")
    return LookCorrection(**given)


def _medium_phrase(tile, surround: float) -> str:
    """``assembly air-gap (loose film), surround 1`` for the progress line."""
    film = f" ({tile.film_mounting} film)" if tile.film_mounting else ""
    return f"assembly {tile.assembly}{film}, surround {surround:g}"


def _run_surface(args: argparse.Namespace) -> int:
    from fab.absorption import AirlightModel
    from fab.appearance.refine import RefineOptions
    from fab.exchange.mesh_files import MeshLoadError, load_mesh
    from fab.surface.pipeline import SurfaceOptions, compute_surface_layers, place_surface
    from fab.placement import ViewSpecError, parse_view
    from fab.surface.projection import ProjectionOptions
    from fab.cores import available_cores
    from fab.surface.tiled import Tiling, coarse_factor, tiling_supports
    from profiles import ProfileError, load_tile

    from commands.compute_volume import volume_options_given

    from commands.common import Progress, check_disk_space, write_stack_folder

    progress = Progress(args.quiet)
    started = time.perf_counter()
    args.layers = 9 if args.layers is None else args.layers
    args.tile = args.tile or "borosilicate-4in"
    try:
        given = volume_options_given(args)
        if given:
            raise ValueError(f"{', '.join(given)}: volume options, not used for meshes "
                             f"({args.mesh} is read as a mesh)")
        if args.layers < 1:
            raise ValueError(f"--layers must be at least 1, got {args.layers}")
        tile = load_tile(args.tile)
        rotation = parse_view(args.view)
        theta = tile.critical_angle_deg if args.theta_max is None else float(args.theta_max)
        if not 0 < theta < 90:
            raise ValueError(f"--theta-max must be between 0 and 90 degrees, got {theta}")
        if args.compress_layers is not None and args.compress_layers < 0:
            raise ValueError("--compress-layers must be >= 0")
        look = _look_parameters(args)
        t0 = time.perf_counter()
        mesh = load_mesh(args.mesh, default_colour=args.default_colour)
        load_seconds = time.perf_counter() - t0
    except (ProfileError, ViewSpecError, MeshLoadError, ValueError) as exc:
        print(f"multilayer compute: error: {exc}", file=sys.stderr)
        return 2
    for warning in mesh.warnings:
        progress.warn(f"{args.mesh}: {warning}")
    if args.bake == "ambient":
        from fab.surface.bake import bake_ambient_occlusion

        t0 = time.perf_counter()
        mesh = bake_ambient_occlusion(mesh)
        progress.say(f"baked ambient occlusion in {time.perf_counter() - t0:.1f} s")
    placed = place_surface(mesh, rotation, tile, args.layers, args.resolution, args.dpi, theta)
    placement, geometry = placed.placement, placed.geometry
    try:
        check_disk_space(args.out, args.layers, placement.height_px, placement.width_px)
    except ValueError as exc:
        print(f"multilayer compute: error: {exc}", file=sys.stderr)
        return 2
    absorption = not args.no_absorption
    surround = 1.0 if args.surround is None else float(args.surround)
    if absorption and not tile.airlight.calibrated:
        progress.warn(f"tile {tile.id} is not calibrated: absorption uses its nominal airlight "
                     f"parameters ({tile.airlight.source}); run 'multilayer calibrate' for measured ones")
    options = SurfaceOptions(
        method=args.method,
        projection=ProjectionOptions(graphcut=not args.no_graphcut, cut_weight=args.cut_weight),
        corrections=args.corrections, shadow_correction=not args.no_shadow_correction,
        absorption=absorption,
        airlight=AirlightModel.from_profile(tile.airlight).with_surround(surround),
        compress_layers=3 if args.compress_layers is None else args.compress_layers, look=look,
        light_cone_rad=math.radians(tile.critical_angle_deg),
        refine=RefineOptions() if args.refine else None,
        measured=tuple(name for name, given in (("shadow_level", args.shadow_level),
                                                ("reference_layers", args.compress_layers))
                       if given is None),
        targets="uniform" if (args.shadow_level is not None or args.compress_layers is not None) else "graded",
        contrast=args.contrast, grading=args.grading, optimise=args.optimise)
    progress.say(f"{Path(args.mesh).name}: {len(mesh.faces)} faces -> {args.layers} layers of "
                 f"{placement.width_px} x {placement.height_px} px on {tile.id} "
                 f"(spacing {placement.spacing_mm:.3f} mm = {placement.spacing_px:.1f} px, "
                 f"theta_max {theta:.1f} deg, method {args.method}; {_medium_phrase(tile, surround)})")
    tiling = Tiling(jobs=args.jobs or available_cores())
    why_whole = tiling_supports(options)
    if args.whole_layers:
        why_whole = "--whole-layers"
    tiled = why_whole is None and coarse_factor(geometry.height_px, geometry.width_px, tiling.working_px) > 1
    if why_whole is not None and max(geometry.height_px, geometry.width_px) > tiling.working_px:
        progress.say(f"{why_whole} needs every layer whole in memory (about "
                     f"{40 * args.layers * geometry.height_px * geometry.width_px / 1e9:.1f} GB)")
    if tiled:
        return _write_tiled(args, placed, tile, options, tiling, theta, surround, absorption, load_seconds,
                            progress, started)
    result = compute_surface_layers(placed.mesh, geometry, options, progress)
    stack = _stack(args, placement, tile, options, result.notes, theta, surround, absorption,
                   {"load": load_seconds, **result.seconds}, images=result.images,
                   coverage=[int((im[..., 3] > 0).sum()) for im in result.images])
    t0 = time.perf_counter()
    failed = write_stack_folder(stack, args.out)
    if failed:
        return failed
    return _summary(args, stack, stack.extra["seconds"], time.perf_counter() - t0, started, theta)


def _stack(args, placement, tile, options, notes: dict, theta: float, surround: float, absorption: bool,
           seconds: dict, images: list, coverage: list, tiling: dict | None = None):
    """The stack (its manifest, and the layers when they are in memory)."""
    from fab.stack import Stack

    from commands.common import file_sha256

    steps = options.describe(notes)
    steps["view"] = args.view
    steps["surround"] = surround
    steps["bake"] = args.bake
    steps["default_colour"] = None if args.default_colour is None else list(args.default_colour)
    if tiling is not None:
        steps["tiling"] = tiling
    if absorption:
        steps["absorption"]["calibrated"] = tile.airlight.calibrated
    return Stack(
        kind="surface", images=images, z_mm=placement.z_mm, pixel_pitch_mm=placement.pixel_pitch_mm,
        theta_max_deg=theta, tile=tile.to_manifest(), model_to_stack=placement.model_to_stack,
        source={"file": str(Path(args.mesh)), "sha256": file_sha256(Path(args.mesh))},
        steps=steps,
        extra={"seconds": {k: round(v, 4) for k, v in seconds.items()},
               "scale_mm_per_unit": placement.scale,
               "coverage_px": coverage},
        size_px=(placement.height_px, placement.width_px))


def _write_tiled(args, placed, tile, options, tiling, theta: float, surround: float, absorption: bool,
                 load_seconds: float, progress, started: float) -> int:
    """The tiled pipeline (:mod:`fab.surface.tiled`), every layer written band by band into the
    stack folder as it is made."""
    from fab.exchange.stack_folder import streamed_stack
    from fab.surface.tiled import compute_surface_tiled

    from commands.common import stack_write_failed

    placement, geometry = placed.placement, placed.geometry
    t0 = time.perf_counter()
    try:
        with streamed_stack(args.out, args.layers, geometry.height_px, geometry.width_px) as layers:
            result = compute_surface_tiled(placed.mesh, geometry, options, layers, tiling, progress)
            stack = _stack(args, placement, tile, options, result.notes, theta, surround, absorption,
                           {"load": load_seconds, **result.seconds}, images=[],
                           coverage=result.stats["kept_px"], tiling=result.tiling)
            layers.finish(stack)
    except OSError as exc:
        return stack_write_failed(exc, args.out)
    write = time.perf_counter() - t0 - sum(result.seconds.values())
    return _summary(args, stack, stack.extra["seconds"], write, started, theta)


def _summary(args, stack, seconds: dict, write_s: float, started: float, theta: float) -> int:
    seconds = {**seconds, "write": write_s}
    total = time.perf_counter() - started
    print(f"wrote {args.out}: {stack.n_layers} layers, {stack.width_px} x {stack.height_px} px "
          f"({stack.pixel_pitch_mm * 1000:.1f} um pixels), theta_max {theta:.1f} deg, "
          f"{sum(stack.extra['coverage_px'])} printed pixels")
    print("seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in seconds.items()) + f"; total {total:.2f}")
    print(f"look at it: multilayer preview {args.out}")
    return 0
