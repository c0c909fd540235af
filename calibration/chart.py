"""The calibration chart: what is printed on a tile and then scanned through 0..n tiles.

The chart fills the tile's printable area (tile size minus the margin on every side) at the
printer's resolution. Its patches sit on a grid separated by white gutters, in an order shuffled by
a seed (to spread printer unevenness). Five black discs mark the corners and the top edge of the
patch grid; they differ in size (top-left, top-middle and bottom-left small, top-right 1.25x,
bottom-right 1.6x), so the chart's location and orientation, including a mirror image, follow from
geometry alone and never from patch colour, which fades under the medium. Each disc sits alone in a
white quiet zone at least 0.7 of its radius wide.

Coordinates in the layout are mm from the top-left corner of the printable area, x to the right,
y down. A pixel (col, row) of the chart image covers ``[col, col + 1) * 25.4 / dpi`` mm.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CHART_VERSION", "Chart", "LayoutError", "KINDS", "make_chart", "load_layout",
           "colorchecker_srgb"]

CHART_VERSION = "fab-chart-v1"
KINDS = ("colorchecker", "grey", "ramp-r", "ramp-g", "ramp-b", "white", "black")

GREY_STEPS = 10            # grey ramp, excluding black and white (those are separate patches)
RAMP_STEPS = 6             # per-channel ramps: (v, 0, 0) ... for v = 1/6 .. 1
MIN_WHITE = MIN_BLACK = 4  # leftover grid cells are filled with more white and black
_MAX_PITCH_MM = 16.0
_MIN_PITCH_MM = 3.0
_FIDUCIAL_BLOCK_MM = 16.0  # a fiducial occupies a square block of k x k grid cells at least this big


class LayoutError(ValueError):
    """A chart layout (chart.json) is missing, unreadable or malformed; the message names the file."""


@dataclass
class Chart:
    """A rendered chart: the image to print and its layout.

    Attributes
    ----------
    image : (H, W, 4) uint8
        RGBA at ``dpi``, exactly the tile's printable area; sRGB colour; alpha 255 everywhere
        (the chart is opaque ink on a white underbase).
    dpi : int
    layout : dict
        JSON-able layout (see :func:`make_chart`).
    """

    image: np.ndarray
    dpi: int
    layout: dict

    def write(self, folder) -> None:
        """Write ``chart.png`` and ``chart.json`` into ``folder`` (created if needed), atomically."""
        write_chart_files(folder, self.image, self.dpi, self.layout)


def write_chart_files(folder, image: np.ndarray, dpi: int, layout: dict) -> None:
    """``chart.png`` (RGBA, its dpi recorded) and ``chart.json`` into ``folder`` (created if
    needed), each atomically."""
    from PIL import Image

    from fab.exchange.atomic import atomic_write_bytes, atomic_write_text

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image), "RGBA").save(buf, format="PNG", dpi=(dpi, dpi))
    atomic_write_bytes(folder / "chart.png", buf.getvalue())
    atomic_write_text(folder / "chart.json", json.dumps(layout, indent=1) + "\n")


def colorchecker_srgb() -> tuple[list[str], np.ndarray]:
    """Names and sRGB (D65, encoded, clipped to [0, 1]) of the 24 ColorChecker patches.

    From colour-science's ``'ColorChecker24 - After November 2014'`` (xyY relative to its own
    illuminant, D50), adapted to D65 with CAT02; illuminants passed explicitly.
    """
    from fab.colour import _colour_science

    colour = _colour_science()
    cc = colour.CCS_COLOURCHECKERS["ColorChecker24 - After November 2014"]
    names = list(cc.data.keys())
    xyY = np.array([cc.data[n] for n in names], dtype=np.float64)
    XYZ = colour.xyY_to_XYZ(xyY)
    # XYZ_to_sRGB adapts from the given (source) illuminant to sRGB's D65 white point
    srgb = colour.XYZ_to_sRGB(XYZ, illuminant=cc.illuminant, chromatic_adaptation_transform="CAT02",
                              apply_cctf_encoding=True)
    return names, np.clip(srgb, 0.0, 1.0)


def _patch_list() -> list[dict[str, Any]]:
    names, cc = colorchecker_srgb()
    out: list[dict[str, Any]] = []

    def add(name: str, kind: str, rgb) -> None:
        q = [round(float(v) * 255.0) / 255.0 for v in rgb]  # the value actually printed (8 bit)
        out.append({"id": len(out), "name": name, "kind": kind, "srgb": q})

    for n, c in zip(names, cc):
        add(n, "colorchecker", c)
    for i in range(1, GREY_STEPS + 1):
        v = i / (GREY_STEPS + 1)
        add(f"grey {i}/{GREY_STEPS + 1}", "grey", (v, v, v))
    for ch, kind in enumerate(("ramp-r", "ramp-g", "ramp-b")):
        for i in range(1, RAMP_STEPS + 1):
            c = [0.0, 0.0, 0.0]
            c[ch] = i / RAMP_STEPS
            add(f"{kind} {i}/{RAMP_STEPS}", kind, c)
    for i in range(MIN_WHITE):
        add(f"white {i + 1}", "white", (1, 1, 1))
    for i in range(MIN_BLACK):
        add(f"black {i + 1}", "black", (0, 0, 0))
    return out


def _grid(w_mm: float, h_mm: float, n_patches: int) -> tuple[float, int, int, int]:
    """Largest pitch (mm) whose grid holds ``n_patches`` besides the 5 fiducial blocks."""
    p = _MAX_PITCH_MM
    while p >= _MIN_PITCH_MM:
        cols, rows = int(w_mm // p), int(h_mm // p)
        k = max(2, math.ceil(_FIDUCIAL_BLOCK_MM / p))
        if cols >= 3 * k + 2 and rows >= 2 * k + 1 and cols * rows - 5 * k * k >= n_patches:
            return p, cols, rows, k
        p -= 0.125
    raise ValueError(f"printable area {w_mm:g} x {h_mm:g} mm is too small for the chart")


@dataclass
class GridLayout:
    """A chart's grid: patch cells and fiducial discs (chart mm, x right, y down).

    Attributes
    ----------
    pitch_mm, gutter_mm : float
    fiducials : list of dict
        ``name``, ``centre_mm``, ``radius_mm`` (the module docstring's five discs).
    cells_mm : list of [x0, y0, x1, y1]
        The cells left for patches, row by row.
    """

    pitch_mm: float
    gutter_mm: float
    fiducials: list[dict]
    cells_mm: list[list[float]]


def grid_layout(w_mm: float, h_mm: float, n_patches: int) -> GridLayout:
    """The largest grid of at least ``n_patches`` cells on a ``w_mm`` x ``h_mm`` area, with the
    five fiducial blocks (module docstring) reserved; cells centred in the area."""
    pitch, cols, rows, k = _grid(w_mm, h_mm, n_patches)
    gutter = max(1.0, 0.2 * pitch)
    ox = (w_mm - cols * pitch) / 2 + gutter / 2  # grid origin: cells centred in the area
    oy = (h_mm - rows * pitch) / 2 + gutter / 2

    # fiducial blocks: k x k cells at the four corners and the middle of the top edge
    cm = (cols - k) // 2
    blocks = {"top-left": (0, 0), "top-middle": (cm, 0), "top-right": (cols - k, 0),
              "bottom-right": (cols - k, rows - k), "bottom-left": (0, rows - k)}
    block_mm = k * pitch - gutter
    r_big = block_mm / 3.4                       # leaves a quiet zone of 0.7 r_big in its block
    r_small = r_big / 1.6
    radii = {"top-left": r_small, "top-middle": r_small, "top-right": 1.25 * r_small,
             "bottom-right": r_big, "bottom-left": r_small}
    reserved = set()
    fiducials = []
    for name, (c0, r0) in blocks.items():
        for dc in range(k):
            for dr in range(k):
                reserved.add((c0 + dc, r0 + dr))
        cx = ox + c0 * pitch + block_mm / 2
        cy = oy + r0 * pitch + block_mm / 2
        fiducials.append({"name": name, "centre_mm": [round(cx, 6), round(cy, 6)],
                          "radius_mm": round(radii[name], 6)})
    size = pitch - gutter
    cells = []
    for r in range(rows):
        for c in range(cols):
            if (c, r) not in reserved:
                x0, y0 = ox + c * pitch, oy + r * pitch
                cells.append([round(x0, 6), round(y0, 6), round(x0 + size, 6), round(y0 + size, 6)])
    return GridLayout(pitch, gutter, fiducials, cells)


def fiducial_coverage(h: int, w: int, fiducials: list[dict], px_mm: float) -> np.ndarray:
    """(h, w) float32: the fraction of each chart pixel (``px_mm`` wide) the fiducial discs cover."""
    cov = np.zeros((h, w), np.float32)
    for f in fiducials:
        cov = np.maximum(cov, _disc_coverage(h, w, f["centre_mm"][0], f["centre_mm"][1], f["radius_mm"], px_mm))
    return cov


def _disc_coverage(h: int, w: int, cx: float, cy: float, r: float, px_mm: float) -> np.ndarray:
    """Fraction of each pixel inside a disc (centre/radius in mm), by 4x4 supersampling."""
    cov = np.zeros((h, w), np.float32)
    x0, x1 = max(0, int((cx - r) / px_mm) - 1), min(w, int((cx + r) / px_mm) + 2)
    y0, y1 = max(0, int((cy - r) / px_mm) - 1), min(h, int((cy + r) / px_mm) + 2)
    sub = (np.arange(4) + 0.5) / 4
    xs = (np.arange(x0, x1)[:, None] + sub[None, :]).ravel() * px_mm
    ys = (np.arange(y0, y1)[:, None] + sub[None, :]).ravel() * px_mm
    inside = ((xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2) <= r * r
    cov[y0:y1, x0:x1] = inside.reshape(y1 - y0, 4, x1 - x0, 4).mean(axis=(1, 3))
    return cov


def make_chart(printer, tile, *, seed: int = 0) -> Chart:
    """Lay out and render the calibration chart for ``printer`` (uses ``dpi``) and ``tile``.

    Parameters
    ----------
    printer : object with ``dpi``
    tile : object with ``width_mm``, ``height_mm``, ``margin_mm``
    seed : int
        Seeds the shuffle of patch positions; the same seed gives the same layout.

    Returns
    -------
    Chart
        ``layout`` holds ``version``, ``size_mm`` [w, h] (printable area), ``dpi``, ``seed``,
        ``pitch_mm``, ``gutter_mm``, ``patches`` (in id order: the 24 ColorChecker colours, the grey
        ramp, the R, G, B ramps, then white and black; each with ``id``, ``name``, ``kind``,
        ``srgb`` (8-bit-exact values in [0, 1]) and ``rect_mm`` [x0, y0, x1, y1]) and ``fiducials``
        (``name``, ``centre_mm``, ``radius_mm``).
    """
    dpi = int(printer.dpi)
    w_mm = float(tile.width_mm) - 2.0 * float(tile.margin_mm)
    h_mm = float(tile.height_mm) - 2.0 * float(tile.margin_mm)
    patches = _patch_list()
    grid = grid_layout(w_mm, h_mm, len(patches))
    pitch, gutter, fiducials, cells = grid.pitch_mm, grid.gutter_mm, grid.fiducials, grid.cells_mm

    # fill leftover cells with more white and black, alternately
    while len(patches) < len(cells):
        white = sum(p["kind"] == "white" for p in patches) <= sum(p["kind"] == "black" for p in patches)
        kind = "white" if white else "black"
        n = sum(p["kind"] == kind for p in patches) + 1
        patches.append({"id": len(patches), "name": f"{kind} {n}", "kind": kind,
                        "srgb": [1.0] * 3 if white else [0.0] * 3})

    order = np.random.default_rng(seed).permutation(len(cells))
    for p, ci in zip(patches, order):
        p["rect_mm"] = list(cells[ci])

    # render
    px_mm = 25.4 / dpi
    wpx, hpx = int(round(w_mm / px_mm)), int(round(h_mm / px_mm))
    rgb = np.ones((hpx, wpx, 3), np.float32)
    centres_x = (np.arange(wpx) + 0.5) * px_mm
    centres_y = (np.arange(hpx) + 0.5) * px_mm
    for p in patches:
        x0, y0, x1, y1 = p["rect_mm"]
        cs = np.nonzero((centres_x >= x0) & (centres_x < x1))[0]
        rs = np.nonzero((centres_y >= y0) & (centres_y < y1))[0]
        if cs.size and rs.size:
            rgb[rs[0]:rs[-1] + 1, cs[0]:cs[-1] + 1] = p["srgb"]
    rgb *= (1.0 - fiducial_coverage(hpx, wpx, fiducials, px_mm))[..., None]
    image = np.empty((hpx, wpx, 4), np.uint8)
    image[..., :3] = np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)
    image[..., 3] = 255
    layout = {"version": CHART_VERSION, "size_mm": [w_mm, h_mm], "dpi": dpi, "seed": int(seed),
              "pitch_mm": pitch, "gutter_mm": gutter, "patches": patches, "fiducials": fiducials}
    return Chart(image=image, dpi=dpi, layout=layout)


# --- loading ------------------------------------------------------------------------------------

def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def validate_layout(layout: Any, origin: str = "layout") -> dict:
    """Check a layout dict; raise :class:`LayoutError` naming ``origin`` and the problem."""
    def fail(msg: str) -> LayoutError:
        return LayoutError(f"{origin}: {msg}")

    if not isinstance(layout, dict):
        raise fail("not a JSON object")
    if layout.get("version") != CHART_VERSION:
        raise fail(f"version is {layout.get('version')!r}, expected {CHART_VERSION!r}")
    size = layout.get("size_mm")
    if not (isinstance(size, list) and len(size) == 2 and all(_num(v) and v > 0 for v in size)):
        raise fail("size_mm must be [width, height], positive numbers")
    w, h = size
    if not isinstance(layout.get("seed"), int):
        raise fail("seed must be an integer")
    patches = layout.get("patches")
    if not isinstance(patches, list) or not patches:
        raise fail("patches must be a non-empty list")
    for i, p in enumerate(patches):
        where = f"patches[{i}]"
        if not isinstance(p, dict):
            raise fail(f"{where} is not an object")
        for key in ("id", "name", "kind", "srgb", "rect_mm"):
            if key not in p:
                raise fail(f"{where} has no {key!r}")
        if not isinstance(p["id"], int) or not isinstance(p["name"], str):
            raise fail(f"{where}: id must be an integer and name a string")
        if p["kind"] not in KINDS:
            raise fail(f"{where}: kind {p['kind']!r} is not one of {', '.join(KINDS)}")
        check_patch_look_and_place(p, where, w, h, fail)
    check_ids_and_fiducials(layout, fail)
    return layout


def check_patch_look_and_place(p: dict, where: str, w: float, h: float, fail) -> None:
    """A patch's ``srgb`` (three numbers in [0, 1]) and ``rect_mm`` (inside the w x h mm chart);
    ``fail(message)`` makes the exception raised."""
    c = p["srgb"]
    if not (isinstance(c, list) and len(c) == 3 and all(_num(v) and 0 <= v <= 1 for v in c)):
        raise fail(f"{where}: srgb must be three numbers in [0, 1]")
    r = p["rect_mm"]
    if not (isinstance(r, list) and len(r) == 4 and all(_num(v) for v in r)
            and 0 <= r[0] < r[2] <= w and 0 <= r[1] < r[3] <= h):
        raise fail(f"{where}: rect_mm must be [x0, y0, x1, y1] inside the {w:g} x {h:g} mm chart")


def check_ids_and_fiducials(layout: dict, fail) -> None:
    """Unique patch ids and at least 4 well-formed fiducial discs, one clearly the biggest."""
    patches = layout["patches"]
    if len({p["id"] for p in patches}) != len(patches):
        raise fail("patch ids are not unique")
    fids = layout.get("fiducials")
    if not isinstance(fids, list) or len(fids) < 4:
        raise fail("fiducials must be a list of at least 4")
    for i, f in enumerate(fids):
        if not (isinstance(f, dict) and isinstance(f.get("name"), str)
                and isinstance(f.get("centre_mm"), list) and len(f["centre_mm"]) == 2
                and all(_num(v) for v in f["centre_mm"])
                and _num(f.get("radius_mm")) and f["radius_mm"] > 0):
            raise fail(f"fiducials[{i}] must have name, centre_mm [x, y] and radius_mm > 0")
    radii = sorted(f["radius_mm"] for f in fids)
    if radii[-1] < 1.2 * radii[-2]:
        raise fail("fiducials need one disc clearly bigger than the others (orientation)")


def read_layout_json(path) -> Any:
    """The JSON of a chart layout file; :class:`LayoutError` naming the file when it cannot be
    read or is not JSON."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise LayoutError(f"{path}: cannot read chart layout: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise LayoutError(f"{path}: not a text (JSON) file") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise LayoutError(f"{path}: not valid JSON: {e}") from None


def load_layout(path) -> dict:
    """Read and validate ``chart.json``; :class:`LayoutError` naming the file on any problem."""
    return validate_layout(read_layout_json(path), str(path))
