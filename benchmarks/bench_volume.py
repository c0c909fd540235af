"""Time the volume path on the MNI brain at print resolution and compare with a per-pixel gather.

The paper (section 4.2): 16-20 layers of a volume resampled onto 100 x 100 x 3 mm acrylic for the
DCS Direct Jet 1309 in "a few seconds". Default here: the MNI152 T1 template
(``../shared/data/volumes/mni152``), 17 layers on acrylic-100mm at 720 dpi (2835 x 2835 px),
transfer function mri-brain, viewed from +z. Stages: load, classify + crop + place, forward
projection (all layers), encoding, writing the stack folder, and the preview's straight-on
backlit view and direct volume rendering (with the CIEDE2000 between them). The brute-force
reference gathers, pixel by pixel, the filter over the voxels it overlaps; it is timed on a
random sample of pixels, extrapolated to the whole stack, and its values are compared with the
forward projection's on those pixels. Writes docs/benchmarks_volume.md.

Run: ``python benchmarks/bench_volume.py [--repeat 2] [--dpi 720] [--resolution 1024] [--layers 17]``
(the second run, at 1024 px per side, is the paper's interactive case).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_surface import ROOT, SHARED, machine, timed, write_atomic
from fab.colour import delta_e_2000, linear_to_srgb
from fab.exchange.stack_folder import write_stack
from fab.exchange.volumes import load_volume
from fab.placement import parse_view
from fab.stack import Stack
from fab.volume.encoding import optical_density_to_rgba
from fab.volume.pipeline import VolumeOptions, compute_volume_layers, prepare_volume
from fab.area_resample import area_resize
from fab.volume.render import backlit_view, direct_volume_render, object_mask
from fab.volume.resample import (iter_projected_layers, layer_weights, pixel_weights,
                                 tent_box_integral)
from fab.volume.transfer import load_transfer
from profiles import load_tile

MNI = SHARED / "volumes" / "mni152" / "mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz"


def gather_pixels(prepared, pixels: np.ndarray) -> np.ndarray:
    """(n, L, 3) optical density of the given (row, col) pixels, gathered one pixel at a time:
    the voxels whose tents overlap the pixel, their in-plane weights, then the layer weights."""
    p = prepared.placement
    size, pitch = p.voxel_size_mm, p.pixel_pitch_mm
    xs, ys = p.centres_mm("x"), p.centres_mm("y")
    wz = layer_weights(*p.slab_bounds_mm(), p.z_mm) * p.grid.spacing_src_mm[0]   # (L, nz)
    out = np.zeros((len(pixels), len(p.z_mm), 3))
    for n, (r, c) in enumerate(pixels):
        x0, x1, y0, y1 = c * pitch, (c + 1) * pitch, r * pitch, (r + 1) * pitch
        ix = np.flatnonzero((xs > x0 - size[0]) & (xs < x1 + size[0]))
        iy = np.flatnonzero((ys > y0 - size[1]) & (ys < y1 + size[1]))
        if not ix.size or not iy.size:
            continue
        wx = tent_box_integral(xs[ix], size[0], x0, x1) / pitch
        wy = tent_box_integral(ys[iy], size[1], y0, y1) / pitch
        block = prepared.mu[:, iy[0]:iy[-1] + 1, ix[0]:ix[-1] + 1]      # (nz, ny', nx', 3)
        column = np.einsum("zyxc,y,x->zc", block, wy, wx)
        out[n] = wz @ column
    return out


def bench(args, dpi: float | None, resolution: int | None) -> list[str]:
    tile = load_tile(args.tile)
    options = VolumeOptions(layers=args.layers, dpi=dpi, resolution_px=resolution)
    rows = []
    t0, t1, volume = timed(lambda: load_volume(args.volume), args.repeat)
    rows.append((f"load ({volume.format}, {'x'.join(map(str, volume.shape))} voxels)", t0, t1))
    transfer = load_transfer(args.transfer)
    rotation = parse_view(args.view, up="z")
    t0, t1, prepared = timed(lambda: prepare_volume(volume.data, volume.index_to_world, transfer,
                                                    rotation, tile, options), args.repeat)
    rows.append(("classify (transfer function), crop, place", t0, t1))
    p = prepared.placement

    def layers_of_od():
        wx = pixel_weights(p.centres_mm("x"), p.voxel_size_mm[0], p.width_px, p.pixel_pitch_mm)
        wy = pixel_weights(p.centres_mm("y"), p.voxel_size_mm[1], p.height_px, p.pixel_pitch_mm)
        wz = layer_weights(*p.slab_bounds_mm(), p.z_mm)
        return iter_projected_layers(prepared.mu, p.grid.spacing_src_mm[0], wz, wy, wx)

    def project():          # streamed, as compute runs it: one layer in memory at a time
        return sum(float(layer[::97, ::97].sum()) for layer in layers_of_od())

    t0, t1, _ = timed(project, args.repeat)
    rows.append((f"forward projection, {len(p.z_mm)} layers of {p.width_px} x {p.height_px} px",
                 t0, t1))
    def encode_all():       # the encoding part of each streamed layer, summed
        spent = 0.0
        for layer in layers_of_od():
            start = time.perf_counter()
            optical_density_to_rgba(layer)
            spent += time.perf_counter() - start
        return spent

    spent = sorted(encode_all() for _ in range(args.repeat))
    rows.append((f"encode (optical density -> RGBA transmittance), {len(p.z_mm)} layers",
                 spent[0], spent[len(spent) // 2]))
    t0, t1, layers = timed(lambda: compute_volume_layers(prepared, options), 1)
    rows.append(("projection + clip + encode, as compute runs it", t0, t1))
    stack = Stack(kind="volume", images=layers.images, z_mm=p.z_mm,
                  pixel_pitch_mm=p.pixel_pitch_mm, theta_max_deg=tile.critical_angle_deg)
    with tempfile.TemporaryDirectory() as tmp:
        t0, t1, _ = timed(lambda: write_stack(stack, Path(tmp) / "stack"), 1)
        size_mb = sum(f.stat().st_size for f in (Path(tmp) / "stack").iterdir()) / 1e6
    rows.append((f"write the stack folder ({size_mb:.0f} MB of PNG)", t0, t1))
    preview = 384
    pitch = p.pixel_pitch_mm * p.width_px / preview
    t0, t1, lit = timed(lambda: area_resize(
        backlit_view(layers.images, p.z_mm, p.pixel_pitch_mm, 0.0, 0.0), preview, preview), 1)
    rows.append((f"preview: backlit view straight on (full size, averaged to {preview} px)", t0, t1))
    index_to_stack = p.index_to_stack()
    stack_to_index = np.linalg.inv(index_to_stack)
    corners = index_to_stack @ np.array([[a, b, c, 1.0] for a in (-0.5, volume.shape[0] - 0.5)
                                         for b in (-0.5, volume.shape[1] - 0.5)
                                         for c in (-0.5, volume.shape[2] - 0.5)]).T
    t0, t1, dvr = timed(lambda: direct_volume_render(
        volume.data, stack_to_index, volume.index_to_world[:3, :3] @ stack_to_index[:3, :3],
        prepared.transfer.absorbance, float(volume.data.min()), (preview, preview), pitch,
        (corners[2].min(), corners[2].max()), 0.0, 0.0,
        step_mm=float(np.linalg.norm(index_to_stack[:3, :3], axis=0).min())), 1)
    rows.append((f"preview: direct volume rendering straight on ({preview} px)", t0, t1))
    mask = object_mask(lit, dvr)
    de = np.asarray(delta_e_2000(linear_to_srgb(lit), linear_to_srgb(dvr)))[mask]

    rng = np.random.default_rng(0)
    sample = np.stack([rng.integers(0, p.height_px, args.gather_pixels),
                       rng.integers(0, p.width_px, args.gather_pixels)], axis=1)
    start = time.perf_counter()
    gathered = gather_pixels(prepared, sample)
    per_pixel = (time.perf_counter() - start) / len(sample)
    projected = np.stack([layer[sample[:, 0], sample[:, 1]] for layer in layers_of_od()], axis=1)
    scale = np.abs(gathered).max()
    worst = float(np.abs(projected - gathered).max() / scale) if scale > 0 else 0.0
    projection_s = next(a for name, a, _ in rows if name.startswith("forward projection"))
    gather_s = per_pixel * p.width_px * p.height_px

    where = f"{dpi:g} dpi" if dpi else f"{resolution} px"
    lines = [f"## {Path(args.volume).name}: {args.layers} layers on {tile.id} at {where} "
             f"({p.width_px} x {p.height_px} px)", "",
             f"Transfer function {prepared.transfer.name} (window level "
             f"{prepared.transfer.window.level:g}, width {prepared.transfer.window.width:g}; "
             f"density {prepared.transfer.density_od_per_mm:.4g} OD/mm), view {args.view}, "
             f"cropped to {' x '.join(map(str, p.shape_zyx[::-1]))} voxels, scale "
             f"{p.scale_xy:.3f} in-plane and {p.scale_z:.3f} in depth.", "",
             "| step | min s | median s |", "|---|---:|---:|"]
    lines += [f"| {name} | {a:.2f} | {b:.2f} |" for name, a, b in rows]
    lines += ["",
              f"- Resampling (classify + projection, clip and encoding as compute runs them): "
              f"{rows[1][1] + rows[4][1]:.1f} s; the paper: \"a few seconds\" for 16-20 layers.",
              f"- Brute-force per-pixel gather: {per_pixel * 1e6:.0f} us per pixel (all layers) on "
              f"{len(sample)} random pixels, so {gather_s:.0f} s for the whole stack, "
              f"{gather_s / projection_s:.0f} x the forward projection. Largest difference from "
              f"the forward projection on those pixels: {worst:.1e} of the largest value.",
              f"- Straight-on backlit stack against the direct volume rendering at {preview} px: "
              f"CIEDE2000 mean {de.mean():.2f}, median {np.median(de):.2f}, p95 "
              f"{np.percentile(de, 95):.2f}, max {de.max():.2f} on the {mask.mean():.0%} of "
              f"pixels that absorb.",
              f"- Darkest layer {max(layers.layer_max_od):.2f} OD; clipped pixels "
              f"{sum(layers.clipped_px)}.", ""]
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--volume", default=str(MNI))
    ap.add_argument("--transfer", default="mri-brain")
    ap.add_argument("--tile", default="acrylic-100mm")
    ap.add_argument("--layers", type=int, default=17)
    ap.add_argument("--dpi", type=float, default=720.0,
                    help="the print-resolution run (default 720, the DCS Direct Jet's)")
    ap.add_argument("--resolution", type=int, default=1024,
                    help="a second run at this many pixels per tile side (0: none; default 1024)")
    ap.add_argument("--view", default="+z")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--gather-pixels", type=int, default=2000, dest="gather_pixels")
    ap.add_argument("--out", required=True, help="markdown report to write (e.g. docs/benchmarks_volume.md)")
    args = ap.parse_args(argv)
    if not Path(args.volume).exists():
        print(f"bench_volume: {args.volume} not found", file=sys.stderr)
        return 2
    lines = ["# Volume benchmarks", "",
             "Measured by `benchmarks/bench_volume.py` (min and median of the repeats).", "",
             *machine(), "", *bench(args, args.dpi, None)]
    if args.resolution:
        lines += bench(args, None, args.resolution)
    write_atomic(Path(args.out), "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
