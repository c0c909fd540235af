"""``multilayer compute VOLUME --out DIR``: a CT/MRI volume to a backlit stack (DESIGN 6).

Loads the volume (:mod:`fab.exchange.volumes`), classifies it with a transfer function
(:mod:`fab.volume.transfer`), places it on the tile and forward-projects it onto the layers
(:mod:`fab.volume.pipeline`), then writes a ``kind = "volume"`` stack folder atomically. Exit
codes: 0 done; 2 bad input (volume, transfer function, tile profile, arguments), nothing
written; 1 the folder could not be written.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["add_arguments", "run", "default_transfer", "volume_options_given"]

DEFAULT_LAYERS = 17
DEFAULT_TILE = "acrylic-100mm"

#: Mesh-only options and their defaults: given with a volume they are an error, not ignored.
_SURFACE_ONLY = {"method": "mean-view", "no_graphcut": False, "no_shadow_correction": False,
                 "no_absorption": False, "compress_layers": None, "default_colour": None,
                 "bake": "none", "corrections": "look", "shadow_level": None, "design_angle": None,
                 "refine": False, "surround": None, "contrast": None, "grading": None,
                 "optimise": "none", "jobs": None, "whole_layers": False}


#: Volume-only options and their defaults: given with a mesh they are an error, not ignored.
_VOLUME_ONLY = {"transfer": None, "window": None, "density": None, "peak_od": 1.5,
                "max_layer_od": 2.0, "depth": "fill", "no_crop": False, "spacing": None}


def _given(args: argparse.Namespace, defaults: dict) -> list[str]:
    """The options of ``defaults`` set to something else, as ``--names``."""
    return ["--" + name.replace("_", "-") for name, default in defaults.items()
            if getattr(args, name, default) != default]


def volume_options_given(args: argparse.Namespace) -> list[str]:
    """The volume-only options set to something other than their default, as ``--names``."""
    return _given(args, _VOLUME_ONLY)


def _triple(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(np.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: expected three positive numbers S0,S1,S2 in mm")
    return values


def _window(text: str) -> tuple[float, float]:
    try:
        level, width = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LEVEL,WIDTH") from None
    if not (np.isfinite(level) and np.isfinite(width) and width > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: the width must be > 0")
    return level, width


def _density(text: str) -> float | str:
    if text.strip().lower() == "auto":
        return "auto"
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected 'auto' or an optical density per mm > 0")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The volume options of ``multilayer compute``."""
    g = parser.add_argument_group(
        "volumes", "for DICOM, NIfTI, TIFF stacks and .npy/.npz: printed with semi-transparent ink "
                   "and lit from behind; --view names a side of the volume's world frame (RAS)")
    g.add_argument("--transfer", metavar="PRESET|TOML",
                   help="transfer function: grey, ct-bone, ct-soft-tissue, mri-brain or a .toml "
                        "file (default: ct-bone for CT in HU, mri-brain for MR, grey otherwise)")
    g.add_argument("--window", type=_window, metavar="LEVEL,WIDTH",
                   help="window in the volume's units (HU for CT), replacing the transfer function's")
    g.add_argument("--density", type=_density, metavar="OD_PER_MM",
                   help="ink optical density per mm of source at full absorbance, or 'auto' "
                        "(default: the transfer function's, else auto)")
    g.add_argument("--peak-od", type=float, default=_VOLUME_ONLY["peak_od"], dest="peak_od",
                   help="with an automatic density: optical density of the darkest straight-on "
                        "ray (default 1.5, 3 %% of the light)")
    g.add_argument("--max-layer-od", type=float, default=_VOLUME_ONLY["max_layer_od"],
                   dest="max_layer_od",
                   help="most optical density one tile's ink can hold; layers are clipped to it "
                        "(default 2.0)")
    g.add_argument("--depth", choices=["fill", "proportional"], default=_VOLUME_ONLY["depth"],
                   help="fill: the content fills the stack's depth (usually compressed); "
                        "proportional: one scale for all axes (default fill)")
    g.add_argument("--no-crop", action="store_true", dest="no_crop",
                   help="keep the whole grid instead of cropping to what absorbs")
    g.add_argument("--spacing", type=_triple, metavar="S0,S1,S2",
                   help="voxel spacing in mm along the file's array axes, replacing the file's")


def default_transfer(volume) -> str:
    """The preset for a volume: ct-bone for HU, mri-brain for MR, grey otherwise."""
    if volume.units == "HU":
        return "ct-bone"
    if str(volume.info.get("modality", "")).upper() == "MR":
        return "mri-brain"
    return "grey"


def _check_surface_options(args: argparse.Namespace) -> None:
    given = _given(args, _SURFACE_ONLY)
    if given:
        raise ValueError(f"{', '.join(given)}: mesh options, not used for volumes")


def _stack_for(volume, prepared, layers, options, args, theta: float, tile):
    """The ``kind = "volume"`` Stack with its manifest (docs/volumes.md lists the fields)."""
    from commands.common import file_sha256
    from fab.stack import Stack
    from fab.volume.pipeline import describe

    p = prepared.placement
    index_to_stack = p.index_to_stack()
    steps = {"view": args.view, "volume": describe(prepared, options),
             "spacing_override": None if args.spacing is None else list(args.spacing)}
    source = {"file": str(Path(args.mesh)), "sha256": file_sha256(Path(args.mesh)),
              "format": volume.format, "units": volume.units, "shape": list(volume.shape),
              "spacing_mm": [float(v) for v in volume.spacing_mm],
              "index_to_world": np.asarray(volume.index_to_world, float),
              "oriented": bool(volume.oriented)}
    extra = {"seconds": {k: round(v, 4) for k, v in layers.seconds.items()},
             "layer_max_od": [round(v, 4) for v in layers.layer_max_od],
             "clipped_px": layers.clipped_px,
             "peak_column_od": round(prepared.peak_column_od, 4),
             "volume_warnings": list(volume.warnings),
             "coverage_px": [int((im[..., 3] > 0).sum()) for im in layers.images]}
    return Stack(kind="volume", images=layers.images, z_mm=p.z_mm,
                 pixel_pitch_mm=p.pixel_pitch_mm, theta_max_deg=theta, tile=tile.to_manifest(),
                 model_to_stack=index_to_stack @ np.linalg.inv(volume.index_to_world),
                 source=source, steps=steps, extra=extra)


def run(args: argparse.Namespace) -> int:
    """Run ``multilayer compute`` on a volume; returns the exit code."""
    from commands.common import Progress, check_disk_space, write_stack_folder
    from fab.exchange.volumes import VolumeLoadError, load_volume
    from fab.placement import ViewSpecError, parse_view
    from fab.volume.pipeline import VolumeOptions, compute_volume_layers, prepare_volume
    from fab.volume.transfer import TransferError, load_transfer
    from profiles import ProfileError, load_tile

    progress = Progress(args.quiet)
    started = time.perf_counter()
    try:
        _check_surface_options(args)
        options = VolumeOptions(
            layers=DEFAULT_LAYERS if args.layers is None else args.layers,
            resolution_px=args.resolution, dpi=args.dpi, depth=args.depth,
            crop=not args.no_crop, peak_od=args.peak_od, max_layer_od=args.max_layer_od)
        tile = load_tile(args.tile or DEFAULT_TILE)
        rotation = parse_view(args.view, up="z")
        theta = tile.critical_angle_deg if args.theta_max is None else float(args.theta_max)
        if not 0 < theta < 90:
            raise ValueError(f"--theta-max must be between 0 and 90 degrees, got {theta}")
        t0 = time.perf_counter()
        volume = load_volume(args.mesh, spacing_mm=args.spacing)
        load_seconds = time.perf_counter() - t0
        transfer = load_transfer(args.transfer or default_transfer(volume))
        if args.window is not None:
            transfer = transfer.with_window(*args.window)
        if args.density == "auto":           # even when the transfer function fixes one
            transfer = dataclasses.replace(transfer, density_od_per_mm=None)
        elif args.density is not None:
            transfer = transfer.with_density(args.density)
        warnings = list(volume.warnings)      # said once the volume is known to be usable
        if transfer.units != volume.units:
            names = {"HU": "Hounsfield units", "value": "arbitrary units"}
            warnings.append(f"transfer function {transfer.name} has its window in "
                            f"{names.get(transfer.units, transfer.units)} but {args.mesh} is in "
                            f"{names.get(volume.units, volume.units)}: check --window")
        try:
            prepared = prepare_volume(volume.data, volume.index_to_world, transfer, rotation,
                                      tile, options)
        except ValueError as exc:               # TransferError too: say which volume
            raise ValueError(f"{args.mesh}: {exc}") from None
        check_disk_space(args.out, options.layers, prepared.placement.height_px,
                         prepared.placement.width_px)
    except (ProfileError, ViewSpecError, VolumeLoadError, TransferError, ValueError) as exc:
        print(f"multilayer compute: error: {exc}", file=sys.stderr)
        return 2
    for warning in warnings:
        progress.warn(warning)
    p, tf = prepared.placement, prepared.transfer
    if p.grid.tilt_deg > 0.5:
        progress.warn(f"{args.mesh}: the voxel grid is tilted {p.grid.tilt_deg:.1f} deg from the "
                      f"view {args.view}; the layers follow the grid's own slices")
    nz, ny, nx = p.shape_zyx
    progress.say(
        f"{Path(args.mesh).name}: {volume.format} {'x'.join(map(str, volume.shape))} voxels "
        f"({', '.join(f'{s:.3g}' for s in volume.spacing_mm)} mm), cropped to {nx} x {ny} x {nz}"
        f" -> {options.layers} layers of {p.width_px} x {p.height_px} px on {tile.id} "
        f"({p.pixel_pitch_mm * 1000:.1f} um pixels); scale {p.scale_xy:.3f} in-plane, "
        f"{p.scale_z:.3f} in depth ({args.depth})")
    progress.say(f"transfer {tf.name}: window level {tf.window.level:g} width {tf.window.width:g} "
                 f"{tf.units}, density {tf.density_od_per_mm:.4g} OD/mm, darkest ray "
                 f"{prepared.peak_column_od:.2f} OD")
    layers = compute_volume_layers(prepared, options, progress)
    layers.seconds = {"load": load_seconds, **layers.seconds}
    stack = _stack_for(volume, prepared, layers, options, args, theta, tile)
    t0 = time.perf_counter()
    failed = write_stack_folder(stack, args.out)
    if failed:
        return failed
    seconds = {**layers.seconds, "write": time.perf_counter() - t0}
    clipped = sum(layers.clipped_px)
    if clipped:
        progress.warn(f"{clipped} layer pixels were darker than --max-layer-od "
                      f"{options.max_layer_od:g} and were clipped; lower --peak-od or --density")
    print(f"wrote {args.out}: {stack.n_layers} volume layers, {stack.width_px} x {stack.height_px} px "
          f"({stack.pixel_pitch_mm * 1000:.1f} um pixels), darkest layer "
          f"{max(layers.layer_max_od):.2f} OD")
    print("seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in seconds.items())
          + f"; total {time.perf_counter() - started:.2f}")
    print(f"look at it: multilayer preview {args.out}")
    return 0
