"""The ink chart: patches of known ink coverage, printed on the white underbase, to measure inks.

The chart fills the tile's printable area at the printer's resolution with a grid of square
patches (the airlight chart's grid and fiducials, :func:`calibration.chart.grid_layout`), each
printed with exactly the coverages it names, bypassing the separation:

* the 8 Neugebauer primaries (bare underbase, each ink, each pair, all three), three times;
* a ramp of each ink alone (:data:`RAMP_LEVELS`);
* a grid of every combination of :data:`GRID_LEVELS` per ink (6 x 6 x 6 = 216);
* in the cells left, more primaries, then grid colours again.

Positions are shuffled by a seed (printer unevenness spreads over the patches). The five
fiducial discs are printed with every ink at full cover (the darkest the printer makes), in
underbase-white quiet zones, so a scan is found in any position, rotated or mirrored, from
geometry alone. The white underbase covers the whole chart.

``chart.json`` (:func:`validate_ink_layout` checks it)::

    {"kind": "ink-chart", "version": "fab-ink-chart-v1", "printer": ID, "tile": ID, "dpi": 600,
     "inks": ["cyan", "magenta", "yellow"], "size_mm": [w, h], "seed": 0, "pitch_mm": p,
     "gutter_mm": g, "fiducials": [{"name", "centre_mm", "radius_mm"}, ...],
     "patches": [{"id": 0, "name": "...", "role": "primary" | "ramp" | "grid",
                  "coverage": {"cyan": c, "magenta": m, "yellow": y},
                  "box_px": [x0, y0, x1, y1], "rect_mm": [x0, y0, x1, y1],
                  "srgb": [r, g, b]}, ...]}

``box_px`` is in ``chart.png`` pixels (x right, y down, end-exclusive); ``rect_mm`` the same
square in chart mm; ``srgb`` what the patch should look like under the ink model in use (the
nominal ribbons until the printer's inks are calibrated), as ``chart.png`` shows it.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .chart import (LayoutError, check_ids_and_fiducials, check_patch_look_and_place, fiducial_coverage,
                    grid_layout, read_layout_json, write_chart_files)

__all__ = ["InkChart", "make_ink_chart", "chart_coverage", "chart_tile_layer", "chart_size_px", "load_ink_layout", "validate_ink_layout", "INK_CHART_VERSION",
           "GRID_LEVELS", "RAMP_LEVELS", "ROLES"]

INK_CHART_VERSION = "fab-ink-chart-v1"
KIND = "ink-chart"
GRID_LEVELS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
RAMP_LEVELS = tuple(round(i / 12, 6) for i in range(1, 12))
PRIMARY_REPEATS = 3
ROLES = ("primary", "ramp", "grid")


@dataclass
class InkChart:
    """A laid-out ink chart.

    Attributes
    ----------
    coverage : (H, W, n) float32
        Coverage of each ink to print, at the printer's dots (chart pixels).
    image : (H, W, 4) uint8
        What it should look like (sRGB under the ink model), alpha 255: the underbase everywhere.
    dpi : int
    layout : dict
        ``chart.json`` (module docstring).
    """

    coverage: np.ndarray
    image: np.ndarray
    dpi: int
    layout: dict

    def write(self, folder) -> None:
        """Write ``chart.png`` and ``chart.json`` into ``folder`` (created if needed), atomically."""
        write_chart_files(folder, self.image, self.dpi, self.layout)


def _patches(inks: tuple[str, ...], n_cells: int) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    n = len(inks)

    def add(name: str, role: str, cov) -> None:
        out.append({"id": len(out), "name": name, "role": role,
                    "coverage": {ink: float(c) for ink, c in zip(inks, cov)}})

    def primary_name(p: int) -> str:
        present = [ink for k, ink in enumerate(inks) if p >> k & 1]
        return "+".join(present) if present else "white"

    for rep in range(PRIMARY_REPEATS):
        for p in range(2 ** n):
            add(f"{primary_name(p)} {rep + 1}", "primary", [(p >> k) & 1 for k in range(n)])
    for k, ink in enumerate(inks):
        for level in RAMP_LEVELS:
            cov = [0.0] * n
            cov[k] = level
            add(f"{ink} {level:.3f}", "ramp", cov)
    grid = [c for c in itertools.product(GRID_LEVELS, repeat=n) if not all(v in (0.0, 1.0) for v in c)]
    for cov in grid:
        add("grid " + " ".join(f"{v:.1f}" for v in cov), "grid", cov)
    # the cells left: more primaries (twice over), then the grid again, as far as they go
    bits = [[(p >> k) & 1 for k in range(n)] for p in range(2 ** n)]
    extra = [(primary_name(p), "primary", bits[p]) for p in range(2 ** n)] * 2 \
        + [("grid " + " ".join(f"{v:.1f}" for v in cov), "grid", cov) for cov in grid]
    for i in range(n_cells - len(out)):
        name, role, cov = extra[i % len(extra)]
        add(f"{name} (extra {i // len(extra) + 1})", role, cov)
    return out


def make_ink_chart(printer, tile, inks: tuple[str, ...], model, *, seed: int = 0) -> InkChart:
    """Lay out and render the ink chart.

    Parameters
    ----------
    printer : printer profile (``id``, ``dpi``)
    tile : tile profile (``id``, ``width_mm``, ``height_mm``, ``margin_mm``)
    inks : tuple of str
        The colour inks, in the order of the model's bits.
    model : fab.ink_model.InkModel
        Pictures ``chart.png`` (what the chart should look like).
    seed : int
        Shuffles the patches; the same seed gives the same chart.

    Raises
    ------
    ValueError
        The printable area cannot hold the chart.
    """
    dpi = int(printer.dpi)
    w_mm = float(tile.width_mm) - 2.0 * float(tile.margin_mm)
    h_mm = float(tile.height_mm) - 2.0 * float(tile.margin_mm)
    n_min = PRIMARY_REPEATS * 2 ** len(inks) + len(inks) * len(RAMP_LEVELS) \
        + len(GRID_LEVELS) ** len(inks) - 2 ** len(inks)
    grid = grid_layout(w_mm, h_mm, n_min)
    patches = _patches(tuple(inks), len(grid.cells_mm))
    order = np.random.default_rng(seed).permutation(len(grid.cells_mm))
    px_mm = 25.4 / dpi
    wpx, hpx = int(round(w_mm / px_mm)), int(round(h_mm / px_mm))
    for p, ci in zip(patches, order):
        rect = grid.cells_mm[ci]
        p["rect_mm"] = list(rect)
        p["box_px"] = [min(max(int(math.ceil(v / px_mm - 0.5)), 0), lim)
                       for v, lim in zip(rect, (wpx, hpx, wpx, hpx))]
    layout = {"kind": KIND, "version": INK_CHART_VERSION, "printer": str(printer.id), "tile": str(tile.id),
              "dpi": dpi, "inks": list(inks), "size_mm": [w_mm, h_mm], "seed": int(seed),
              "pitch_mm": grid.pitch_mm, "gutter_mm": grid.gutter_mm, "fiducials": grid.fiducials,
              "patches": patches}
    cov = chart_coverage(layout)
    srgb = _look(model, layout, cov)
    for p in patches:  # what each patch should look like (the scan checks read it)
        x0, y0 = p["box_px"][:2]
        p["srgb"] = [round(float(v) / 255.0, 6) for v in srgb[y0, x0]]
    image = np.empty((hpx, wpx, 4), np.uint8)
    image[..., :3] = srgb
    image[..., 3] = 255
    return InkChart(cov, image, dpi, layout)


def chart_size_px(layout: dict) -> tuple[int, int]:
    """(rows, cols) of the chart at its dpi."""
    px_mm = 25.4 / layout["dpi"]
    w_mm, h_mm = layout["size_mm"]
    return int(round(h_mm / px_mm)), int(round(w_mm / px_mm))


def _disc_mask(layout: dict) -> np.ndarray:
    hpx, wpx = chart_size_px(layout)
    return fiducial_coverage(hpx, wpx, layout["fiducials"], 25.4 / layout["dpi"]) >= 0.5


def chart_coverage(layout: dict) -> np.ndarray:
    """The coverages to print, (rows, cols, n) float32, from a (validated) layout alone: each
    patch's box at its coverage, the fiducial discs at full cover of every ink, the rest none."""
    inks = layout["inks"]
    cov = np.zeros(chart_size_px(layout) + (len(inks),), np.float32)
    for p in layout["patches"]:
        x0, y0, x1, y1 = p["box_px"]
        cov[y0:y1, x0:x1] = [p["coverage"][ink] for ink in inks]
    cov[_disc_mask(layout)] = 1.0
    return cov


def chart_tile_layer(layout: dict, tile) -> tuple[np.ndarray, np.ndarray, float]:
    """The chart as a layer covering the whole tile, to print: the chart's pixels inside the
    tile's margin.

    Returns
    -------
    rgba : (H, W, 4) uint8
        Alpha 255 over the chart (the underbase), 0 in the margin.
    coverage : (H, W, n) float32
        The chart's coverages, 0 in the margin.
    pitch_mm : float
        Pixel size (the chart's dpi).
    """
    pitch = 25.4 / layout["dpi"]
    cov = chart_coverage(layout)
    h, w = cov.shape[:2]
    m = int(round(float(tile.margin_mm) / pitch))
    H = max(int(round(float(tile.height_mm) / pitch)), h + m)
    W = max(int(round(float(tile.width_mm) / pitch)), w + m)
    rgba = np.zeros((H, W, 4), np.uint8)
    rgba[m:m + h, m:m + w, 3] = 255
    rgba[m:m + h, m:m + w, :3] = 255
    full = np.zeros((H, W, cov.shape[2]), np.float32)
    full[m:m + h, m:m + w] = cov
    return rgba, full, pitch


def _look(model, layout: dict, cov: np.ndarray) -> np.ndarray:
    """sRGB uint8 (rows, cols, 3) of the chart under the model: one evaluation per patch."""
    from fab.colour import linear_to_srgb, to_uint8

    def look(c) -> np.ndarray:
        return to_uint8(linear_to_srgb(model.reflectance(np.asarray(c, np.float64)).astype(np.float32)))

    n = cov.shape[-1]
    srgb = np.empty(cov.shape[:2] + (3,), np.uint8)
    srgb[:] = look([0.0] * n)
    for p in layout["patches"]:
        x0, y0, x1, y1 = p["box_px"]
        srgb[y0:y1, x0:x1] = look([p["coverage"][ink] for ink in layout["inks"]])
    srgb[_disc_mask(layout)] = look([1.0] * n)
    return srgb


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def validate_ink_layout(layout: Any, origin: str = "chart.json") -> dict:
    """Check an ink chart layout; :class:`~calibration.chart.LayoutError` naming ``origin`` and
    the problem (another chart's layout included)."""
    def fail(msg: str) -> LayoutError:
        return LayoutError(f"{origin}: {msg}")

    if not isinstance(layout, dict):
        raise fail("not a JSON object")
    if layout.get("kind") != KIND:
        raise fail(f"not an ink chart (kind {layout.get('kind')!r}; 'multilayer calibrate inks chart' writes one)")
    if layout.get("version") != INK_CHART_VERSION:
        raise fail(f"version is {layout.get('version')!r}, expected {INK_CHART_VERSION!r}")
    inks = layout.get("inks")
    if not (isinstance(inks, list) and inks and all(isinstance(i, str) for i in inks) and len(set(inks)) == len(inks)):
        raise fail("inks must be a list of distinct ink names")
    for key in ("printer", "tile"):
        if not isinstance(layout.get(key), str):
            raise fail(f"{key} must be a string")
    if not (isinstance(layout.get("dpi"), int) and not isinstance(layout["dpi"], bool) and 0 < layout["dpi"] <= 4800):
        raise fail("dpi must be a whole number from 1 to 4800")
    size = layout.get("size_mm")
    if not (isinstance(size, list) and len(size) == 2 and all(_num(v) and 0 < v <= 2000 for v in size)):
        raise fail("size_mm must be [width, height], numbers in (0, 2000] mm")
    if not _num(layout.get("gutter_mm")):
        raise fail("gutter_mm must be a number")
    patches = layout.get("patches")
    if not isinstance(patches, list) or not patches:
        raise fail("patches must be a non-empty list")
    w, h = size
    rows, cols = chart_size_px(layout)
    for i, p in enumerate(patches):
        where = f"patches[{i}]"
        if not isinstance(p, dict):
            raise fail(f"{where} is not an object")
        for key in ("id", "name", "role", "coverage", "box_px", "rect_mm", "srgb"):
            if key not in p:
                raise fail(f"{where} has no {key!r}")
        if p["role"] not in ROLES:
            raise fail(f"{where}: role {p['role']!r} is not one of {', '.join(ROLES)}")
        c = p["coverage"]
        if not (isinstance(c, dict) and set(c) == set(inks) and all(_num(v) and 0 <= v <= 1 for v in c.values())):
            raise fail(f"{where}: coverage must give each of {', '.join(inks)} a number in [0, 1]")
        check_patch_look_and_place(p, where, w, h, fail)
        b = p["box_px"]
        if not (isinstance(b, list) and len(b) == 4 and all(isinstance(v, int) for v in b) and 0 <= b[0] < b[2]
                <= cols and 0 <= b[1] < b[3] <= rows):
            raise fail(f"{where}: box_px must be [x0, y0, x1, y1] whole pixels inside the {cols} x {rows} px "
                       "chart, end-exclusive")
    primaries = {tuple(p["coverage"][i] for i in inks) for p in patches if p["role"] == "primary"}
    if len(primaries) < 2 ** len(inks) or any(v not in (0.0, 1.0) for c in primaries for v in c):
        raise fail(f"the chart must hold all {2 ** len(inks)} Neugebauer primaries")
    check_ids_and_fiducials(layout, fail)
    return layout


def load_ink_layout(path) -> dict:
    """Read and validate an ink chart's ``chart.json``: :class:`LayoutError` naming the file."""
    return validate_ink_layout(read_layout_json(path), str(path))
