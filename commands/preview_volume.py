"""``multilayer preview DIR`` for volume stacks: the backlit stack beside a direct volume rendering.

For every view it renders the stack as it looks on a white light box (the product of the
layers' transmittances along each ray, :func:`fab.volume.render.backlit_view`, composed from
the layers area-averaged to twice the preview's resolution and then averaged to it), and, when the source volume is at hand, casts the same rays through the source
with the stack's transfer function (:func:`fab.volume.render.direct_volume_render`) and scores
the difference (CIEDE2000 on the pixels that absorb). The source is checked against the
manifest's record first (:func:`check_source`): a grid of another shape is refused when named
with ``--source`` (and left out, with a note, when found through the manifest), other bytes on
the same grid are rendered with a warning and ``source_matches_manifest: false`` in
``scores.json``. It writes ``VIEW_stack.png``,
``VIEW_volume.png``, ``VIEW_delta_e.png``, ``contact_sheet.png`` and ``scores.json``, every file
atomically.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["run_volume", "DEFAULT_PREVIEW_PX", "delta_e_image", "check_source", "SourceMismatch"]

DEFAULT_PREVIEW_PX = 384
#: Views are composed at this many times the preview's resolution, then area-averaged to it.
WORKING_FACTOR = 2
#: Ray-march steps per voxel of the longest grid axis above which a manifest's placement is
#: taken as damaged (a real one needs about the grid's anisotropy, rarely above 10).
MAX_STEPS_PER_VOXEL = 100
#: Colour difference shown as full scale in the difference image.
DELTA_E_FULL_SCALE = 6.0


def _working_layers(stack, size: int) -> tuple[list[np.ndarray], float]:
    """Each layer's transmittance, area-averaged to at most ``size`` pixels on the long side
    (the stack's own size if smaller), and the pixel pitch of that grid.

    Views are composed from these: the product of averaged layers differs from the average of
    the products only by detail finer than a working pixel, which at twice the preview's
    resolution is far below a voxel of any volume that fills a tile.
    """
    from fab.volume.encoding import rgba_to_transmittance
    from fab.area_resample import area_resize

    h, w = stack.height_px, stack.width_px
    factor = min(1.0, size / max(h, w))
    wh, ww = max(1, int(round(h * factor))), max(1, int(round(w * factor)))
    layers = [area_resize(rgba_to_transmittance(image), wh, ww) for image in stack.images]
    return layers, stack.pixel_pitch_mm * w / ww


def delta_e_image(delta_e: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(h, w, 3) float: black (no difference) through red to yellow (>= full scale); pixels
    outside ``mask`` dark grey."""
    v = np.clip(np.asarray(delta_e, np.float32) / DELTA_E_FULL_SCALE, 0.0, 1.0)
    out = np.stack([np.clip(2 * v, 0, 1), np.clip(2 * v - 1, 0, 1), np.zeros_like(v)], axis=-1)
    out[~mask] = 0.15
    return out


class SourceMismatch(ValueError):
    """The volume given is not the one the stack was made from, in a way no rendering survives:
    its grid has another shape, so ``steps.volume.index_to_stack`` does not place it."""


def _shape_text(shape) -> str:
    return " x ".join(str(int(n)) for n in shape)


def check_source(stack, volume, path: Path) -> str | None:
    """Compare a source volume with the manifest's ``source`` record.

    Parameters
    ----------
    stack : Stack
        Its ``source`` holds ``file``, ``sha256`` and (volume stacks) ``shape``.
    volume : Volume
        The volume about to be rendered.
    path : Path
        The file or folder it was read from.

    Returns
    -------
    str or None
        None when the bytes are those the stack was made from; else a warning: same grid,
        other bytes (another export, an edited file): rendered and scored, and said.

    Raises
    ------
    SourceMismatch
        The grid's shape differs from the manifest's: the rendering would not line up.
    """
    from commands.common import file_sha256

    record = stack.source if isinstance(stack.source, dict) else {}
    made_from = record.get("file") or "its source"
    shape = record.get("shape")
    if shape is not None and list(volume.shape) != list(shape):
        raise SourceMismatch(f"{path}: a {_shape_text(volume.shape)} volume, but the stack was "
                             f"made from a {_shape_text(shape)} one ({made_from}): its rendering "
                             "would not line up with the layers")
    sha = record.get("sha256")
    if sha and file_sha256(path) != sha:
        return (f"{path}: not the file the stack was made from ({made_from}: its sha256 differs, "
                f"the {_shape_text(volume.shape)} grid is the same); rendering and scoring it "
                "anyway")
    return None


def _source_volume(stack, folder: Path, explicit: str | None):
    """(Volume or None, note, mismatch warning or None); raises SourceMismatch only for a
    volume the user named (one found through the manifest is then left out, with a note)."""
    from commands.preview_common import find_source
    from fab.exchange.volumes import VolumeLoadError, load_volume

    path, note = find_source(stack, folder, explicit)
    if path is None:
        return None, note, None
    spacing = (stack.steps or {}).get("spacing_override")
    try:
        volume = load_volume(path, spacing_mm=None if spacing is None else tuple(spacing))
    except VolumeLoadError as exc:
        return None, str(exc), None
    try:
        return volume, None, check_source(stack, volume, path)
    except SourceMismatch as exc:
        if explicit:
            raise
        return None, str(exc), None


class _Reference:
    """What the direct volume rendering needs, from the manifest and the source volume."""

    def __init__(self, stack, volume):
        from fab.volume.transfer import TransferFunction

        entry = stack.steps["volume"]
        self.transfer = TransferFunction.from_description(entry["transfer"])
        if self.transfer.window is None or self.transfer.density_od_per_mm is None:
            raise ValueError("steps.volume.transfer has no resolved window or density")
        index_to_stack = np.asarray(entry["index_to_stack"], np.float64).reshape(4, 4)
        if not np.all(np.isfinite(index_to_stack)) or \
                not np.allclose(index_to_stack[3], [0, 0, 0, 1]):
            raise ValueError("steps.volume.index_to_stack is not a finite affine 4 x 4 matrix")
        self.values = volume.data
        with np.errstate(all="ignore"):
            self.stack_to_index = np.linalg.inv(index_to_stack)
        if not np.all(np.isfinite(self.stack_to_index)):
            raise ValueError("steps.volume.index_to_stack cannot be inverted")
        # Path lengths: the placed volume is rendered as a solid object in the stack whose
        # absorption per stack mm is the source's per source mm divided by the depth scale, so
        # straight-on rays see the source's own line integrals and oblique rays cross it as
        # they cross the printed stack (with depth="proportional" this is the source path).
        scale_z = float(entry["scale_z"])
        if not (math.isfinite(scale_z) and scale_z > 0):
            raise ValueError(f"steps.volume.scale_z is {scale_z!r}, not a finite number > 0")
        self.stack_to_source = np.eye(3) / scale_z
        corners = np.array([[a, b, c, 1.0] for a in (-0.5, volume.shape[0] - 0.5)
                            for b in (-0.5, volume.shape[1] - 0.5)
                            for c in (-0.5, volume.shape[2] - 0.5)])
        with np.errstate(all="ignore"):        # a damaged matrix overflows: refused below
            z = (corners @ index_to_stack.T)[:, 2]
            self.z_range = (float(z.min()), float(z.max()))
            self.step = float(min(np.linalg.norm(index_to_stack[:3, :3], axis=0)))
            depth = self.z_range[1] - self.z_range[0]
            steps = depth / self.step if self.step > 0 else math.inf
        # a placement of this grid marches at most a few steps per voxel along the view
        if not (math.isfinite(depth) and steps <= MAX_STEPS_PER_VOXEL * max(volume.shape)):
            raise ValueError("steps.volume.index_to_stack does not place this volume's grid")
        self.background = float(np.min(volume.data))

    def render(self, shape, pitch, theta, phi):
        from fab.volume.render import direct_volume_render

        return direct_volume_render(self.values, self.stack_to_index, self.stack_to_source,
                                    self.transfer.absorbance, self.background, shape, pitch,
                                    self.z_range, theta, phi, step_mm=self.step)


def _stats(values: np.ndarray) -> dict:
    if values.size == 0:
        return {"delta_e_mean": None, "delta_e_median": None, "delta_e_p95": None,
                "delta_e_max": None}
    return {"delta_e_mean": float(values.mean()), "delta_e_median": float(np.median(values)),
            "delta_e_p95": float(np.percentile(values, 95)), "delta_e_max": float(values.max())}


def _table(rows: list[dict], with_source: bool) -> str:
    def num(v):
        return "    n/a" if v is None else f"{v:7.2f}"

    head = "view               theta    phi  absorbs  transmit"
    if with_source:
        head += "  dE mean  median     p95"
    lines = [head]
    for r in rows:
        line = (f"{r['view']:<18} {r['theta_deg']:5g} {r['phi_deg']:6g} "
                f"{100 * r['object_fraction']:7.2f}% {r['mean_transmittance']:9.3f}")
        if with_source:
            line += f"  {num(r['delta_e_mean'])} {num(r['delta_e_median'])} {num(r['delta_e_p95'])}"
        lines.append(line)
    return "\n".join(lines)


def run_volume(args: argparse.Namespace, stack, folder: Path, views) -> int:
    """The preview of a ``kind = "volume"`` stack; returns the exit code."""
    from fab import preview
    from commands.preview_common import nan_to_none, png_bytes, u8, view_name
    from fab.colour import delta_e_2000, linear_to_srgb
    from fab.exchange.atomic import atomic_write_bytes, atomic_write_text
    from fab.area_resample import area_resize
    from fab.volume.render import backlit_view, object_mask

    try:
        volume, note, mismatch = _source_volume(stack, folder, getattr(args, "mesh", None))
    except SourceMismatch as exc:
        print(f"multilayer preview: error: {exc}", file=sys.stderr)
        return 2
    if getattr(args, "mesh", None) and volume is None:
        print(f"multilayer preview: {note}", file=sys.stderr)
        return 2
    if mismatch:
        print(f"warning: {mismatch}", file=sys.stderr)
    reference = None
    if volume is not None:
        try:
            reference = _Reference(stack, volume)
        except (KeyError, TypeError, ValueError) as exc:
            note = f"the manifest's steps.volume cannot drive a rendering ({exc})"
    if reference is None:
        print(f"note: {note}: rendering the stack only", file=sys.stderr)
    size = int(getattr(args, "preview_px", None) or DEFAULT_PREVIEW_PX)
    h, w = stack.height_px, stack.width_px
    factor = max(1.0, max(h, w) / size)
    ph, pw = max(1, int(round(h / factor))), max(1, int(round(w / factor)))
    pitch = stack.pixel_pitch_mm * w / pw
    out = Path(args.out) if getattr(args, "out", None) else folder / "preview"
    work, work_pitch = _working_layers(stack, WORKING_FACTOR * max(ph, pw))
    cells, captions, rows = [], [], []
    started = time.perf_counter()
    try:
        for n, (theta, phi) in enumerate(views):
            name = view_name(theta, phi)
            print(f"\r  view {n + 1}/{len(views)} (theta {theta:g}, phi {phi:g})  "
                  f"{time.perf_counter() - started:6.1f} s", end="", file=sys.stderr, flush=True)
            lit = area_resize(backlit_view(work, stack.z_mm, work_pitch, theta, phi), ph, pw)
            lit_srgb = linear_to_srgb(lit)
            row = {"view": name, "theta_deg": theta, "phi_deg": phi,
                   "mean_transmittance": float(lit.mean())}
            caption = [f"theta {theta:g}  phi {phi:g}"]
            atomic_write_bytes(out / f"{name}_stack.png", png_bytes(u8(lit_srgb)))
            if reference is not None:
                rendered = reference.render((ph, pw), pitch, theta, phi)
                rendered_srgb = linear_to_srgb(rendered)
                mask = object_mask(lit, rendered)
                de = np.asarray(delta_e_2000(lit_srgb, rendered_srgb), np.float32)
                row.update(object_fraction=float(mask.mean()), **_stats(de[mask]))
                heat = delta_e_image(de, mask)
                cells.append([rendered_srgb, lit_srgb, heat])
                mean = row["delta_e_mean"]
                caption += ["mean dE00 " + ("n/a" if mean is None else f"{mean:.2f}"),
                            "p95 dE00 " + ("n/a" if mean is None else f"{row['delta_e_p95']:.2f}")]
                atomic_write_bytes(out / f"{name}_volume.png", png_bytes(u8(rendered_srgb)))
                atomic_write_bytes(out / f"{name}_delta_e.png", png_bytes(u8(heat)))
            else:
                row["object_fraction"] = float(object_mask(lit).mean())
                cells.append([lit_srgb])
                caption.append("no source: stack only")
            captions.append(caption)
            rows.append(row)
        print(f"\r  {len(views)} views rendered in {time.perf_counter() - started:.1f} s"
              + " " * 24, file=sys.stderr)
        labels = ["volume", "stack", f"dE00 0-{DELTA_E_FULL_SCALE:g}"] if reference else ["stack"]
        sheet = preview.contact_sheet(cells, labels, captions, thumb_max=int(args.thumb or 256))
        atomic_write_bytes(out / "contact_sheet.png", png_bytes(sheet))
        report = {
            "stack": str(folder.resolve()), "kind": "volume",
            "source": None if volume is None else str(volume.path),
            "source_note": note if reference is None else mismatch,
            "source_matches_manifest": None if reference is None else mismatch is None,
            "preview_px": [ph, pw], "preview_pitch_mm": pitch,
            "lighting": "white backlight, transmittance per channel, medium's own loss ignored",
            "object": "pixels where either image transmits less than 0.98 in some channel",
            "views": [{k: nan_to_none(v) for k, v in r.items()} for r in rows],
        }
        atomic_write_text(out / "scores.json", json.dumps(report, indent=2, allow_nan=False) + "\n")
    except OSError as exc:
        print(f"multilayer preview: cannot write the preview into {out}: {exc}", file=sys.stderr)
        return 1
    print(_table(rows, reference is not None))
    print(f"wrote {len(views)} views, contact_sheet.png and scores.json to {out}")
    return 0
