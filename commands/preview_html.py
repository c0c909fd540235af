"""``preview/stack.html``: the interactive 3D preview written by ``multilayer preview``.

Builds the page's inputs from a stack folder already read (:func:`page_stack`) and writes the
page atomically (:func:`write_stack_page`); the page itself is :mod:`fab.webview.page`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["page_stack", "write_stack_page", "LIT_PX"]

#: Longer side of the lit-fraction images the page carries (the lit fraction is smooth).
LIT_PX = 512


def _surface_layers(stack, size: int, layers=None):
    """(coverage (L, h, w), cell pitch mm, RGBA images) on the page's grid: the stack's own images
    when they fit, else ``layers`` (:class:`fab.appearance.stack_look.LookLayers` on that grid)
    or the stack area-averaged onto it."""
    from fab.appearance.stack_look import look_layers, preview_grid, printed_rgba8
    from fab.colour import from_uint8

    grid = preview_grid(stack.height_px, stack.width_px, size)
    if grid == (stack.height_px, stack.width_px):
        alpha = np.stack([from_uint8(im[..., 3]) for im in stack.images])
        return alpha, stack.pixel_pitch_mm, [np.asarray(im, np.uint8) for im in stack.images]
    if layers is None or layers.shape != grid:
        layers = look_layers(stack.images, stack.pixel_pitch_mm, size)
    return layers.alpha, layers.pitch_mm, printed_rgba8(layers)


def _volume_layers(stack, size: int):
    from fab.area_resample import area_resize
    from fab.appearance.stack_look import preview_grid
    from fab.volume.encoding import rgba_to_transmittance, transmittance_to_rgba

    h, w = preview_grid(stack.height_px, stack.width_px, size)
    if (h, w) == (stack.height_px, stack.width_px):
        return list(stack.images), stack.pixel_pitch_mm
    out = [transmittance_to_rgba(area_resize(rgba_to_transmittance(im), h, w)) for im in stack.images]
    return out, stack.pixel_pitch_mm * stack.width_px / w


def page_stack(stack, room=None, max_px: int | None = None, lit=None, layers=None, medium=None):
    """The :class:`fab.webview.page.PageStack` of a stack read from its folder.

    ``lit`` is the stack's :class:`fab.appearance.lit.LitFraction` when the caller already has it
    (its working grid does not depend on the grid it was computed from); otherwise it is
    computed here, with the inter-reflection fill. ``layers`` are the stack's layers already on
    the page's grid, when the caller has them. ``medium`` is the
    :class:`commands.preview_common.Medium` the look is seen through (default: the stack's
    tile record in the surround it was computed for, else 1): the page's shader uses its
    surround-scaled airlight and the page says which assembly and surround it assumes."""
    from commands.preview_common import stack_medium
    from fab.appearance.lit import INTER_REFLECTION_FILL, lit_fraction
    from fab.appearance.stack_look import preview_grid, tile_light_cone_rad
    from fab.webview.page import MAX_PAGE_PX, PageStack

    size = int(max_px or MAX_PAGE_PX)
    medium = stack_medium(stack) if medium is None else medium
    model = medium.model
    airlight = None if model is None else {"A": np.asarray(model.A).tolist(),
                                           "sigma_per_mm": np.asarray(model.sigma_per_mm).tolist(),
                                           "beta_per_mm": np.asarray(model.beta_per_mm).tolist(),
                                           "oblique": None if model.oblique is None else model.oblique.record()}
    z = np.asarray(stack.z_mm, np.float64)
    lit = None
    label = f"medium: {medium.label()}"
    if stack.kind == "volume":
        layers, pitch = _volume_layers(stack, size)
        airlight, label = None, ""
    else:
        alpha, pitch, layers = _surface_layers(stack, size, layers)
        if len(z) > 1:
            cone = tile_light_cone_rad(stack.tile, stack.theta_max_deg)
            fraction = lit if lit is not None else \
                lit_fraction(alpha, z, pitch, cone).with_fill(INTER_REFLECTION_FILL)
            lh, lw = preview_grid(alpha.shape[1], alpha.shape[2], LIT_PX)
            lit = fraction.resampled(lh, lw)
    tile = stack.tile if isinstance(stack.tile, dict) else {}
    light = (1.0, 1.0, 1.0) if room is None else tuple(float(v) for v in room.light)
    background = (0.0, 0.0, 0.0) if room is None else tuple(float(v) for v in room.background)
    title = f"{tile.get('id', 'stack')}: {len(z)} layers" + (
        f" of {Path(str((stack.source or {}).get('file', ''))).name}" if isinstance(stack.source, dict) else "")
    return PageStack(stack.kind, layers, pitch, z, float(stack.theta_max_deg), tile, airlight, lit,
                     light, background, title, label)


def write_stack_page(stack, out: Path, mesh_in_stack=None, room=None, lit=None, layers=None,
                     medium=None) -> Path:
    """Write ``out/stack.html`` atomically; returns its path."""
    from fab.exchange.atomic import atomic_write_text
    from fab.webview.page import build_page

    path = Path(out) / "stack.html"
    atomic_write_text(path, build_page(page_stack(stack, room, lit=lit, layers=layers, medium=medium),
                                       mesh_in_stack))
    return path
