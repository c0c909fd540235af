"""Place a layer on the printer's sheet: resample to dots, centre, choke the white, add marks.

Coordinates are dots at the printer's dpi, rows down the feed direction, on the *page* (the
printable area the job's page length and width describe; its corner sits
``PAPER_MARGIN_DOTS`` = (left, top) from the paper's corner, which is how the margins are
respected: nothing is drawn outside the page, and :attr:`SheetLayout.paper_offset_mm` says where
the tile lands on the paper). Rows and dots across need not have the same pitch: 1200 dpi (RGL
code 04) is 1200 x 600, 1200 dots per inch across the sheet and 600 rows per inch down it
(:func:`drivers.alps.opcodes.dot_pitch`), so every length is turned into rows with
:attr:`SheetLayout.row_dpi` and into columns with :attr:`SheetLayout.col_dpi`. Wherever a
function takes ``dpi``, it takes either one number (square dots) or ``(row_dpi, col_dpi)``.

*Viewer coordinates* are the page as the viewer of the finished model sees it. Everything (tile
image, registration crosses, corner mark, label text) is laid out there; a mirrored film (printed
face down, seen through the film) is then flipped left-right as a whole, so the text too reads
correctly from the viewer's side. *Sheet coordinates* are what the printer prints.

Marks lie outside the tile (``GAP_MM`` clear of it): a registration cross at each corner, the
same dots in every pass (white and every colour), so stacked passes show their registration; a
corner bracket at the top-left corner only (asymmetric: shows orientation and which side is up);
the layer label under the tile, rendered with PIL's default font.

*Bands.* A sheet can be made a band of rows at a time, each band exactly those rows of the whole:
:class:`RowWindow` names the dot rows to make (and the layer rows the array given holds),
:func:`resample_nearest` and :func:`bilinear_rows` (after :func:`bilinear_prefilter`, done once at
the layer's pixels) resample only them, :meth:`SheetMarks.rows` draws the marks of a band of page
rows, and :func:`place` with ``rows`` puts the tile's rows that fall in it (:func:`tile_rows_in`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw, ImageFont
from scipy import ndimage

from drivers.alps.opcodes import PAPER, PAPER_MARGIN_DOTS, DotPitch, dot_pitch

__all__ = ["SheetLayout", "page_dots", "layout_sheet", "resample_nearest", "resample_bilinear",
           "nearest_valid", "bilinear_prefilter", "bilinear_rows", "RowWindow", "choke",
           "SheetMarks", "marks_plane", "place", "tile_rows_in", "GAP_MM", "ARM_MM"]

MM_PER_INCH = 25.4
GAP_MM = 2.0      # clear space between the tile edge and any mark
ARM_MM = 3.0      # half length of a registration cross arm
LINE_MM = 0.127   # mark line width (3 dots at 600 dpi)


Dpi = float | tuple[float, float]


def _pitch(dpi: Dpi) -> tuple[float, float]:
    """(row_dpi, col_dpi) from one number (square dots) or a pair."""
    return (dpi[0], dpi[1]) if isinstance(dpi, tuple) else (dpi, dpi)


def page_dots(paper: str, dpi: int) -> tuple[int, int]:
    """(rows, cols) of the printable page; the table is at 600 dpi (300: halved, 1200: x2 wide)."""
    size = PAPER[paper][1]
    if size is None:
        raise ValueError(f"paper {paper!r} has no fixed size")
    cols, rows = size
    if dpi == 300:
        return rows // 2, cols // 2
    return rows, cols * (2 if dpi == 1200 else 1)


@dataclass(frozen=True)
class SheetLayout(DotPitch):
    """Where the tile lies on the page (dots; see the module docstring for the coordinates).

    ``row_dpi`` / ``col_dpi``: rows per inch and dots per inch across (600, 1200 at 1200 dpi).
    """

    dpi: int
    paper: str
    page_rows: int
    page_cols: int
    tile_rows: int
    tile_cols: int
    row0: int
    col0_view: int
    mirror: bool

    @property
    def tile_box(self) -> tuple[int, int, int, int]:
        """(row0, col0, rows, cols) of the tile in sheet coordinates."""
        col0 = self.page_cols - self.col0_view - self.tile_cols if self.mirror else self.col0_view
        return self.row0, col0, self.tile_rows, self.tile_cols

    @property
    def paper_offset_mm(self) -> tuple[float, float]:
        """(x, y) of the tile box's top-left corner from the paper's top-left corner, mm."""
        left, top = PAPER_MARGIN_DOTS.get(self.paper, PAPER_MARGIN_DOTS["default"])
        r0, c0, _, _ = self.tile_box
        return ((left / 600 + c0 / self.col_dpi) * MM_PER_INCH,
                (top / 600 + r0 / self.row_dpi) * MM_PER_INCH)


def _dots(mm: float, dpi: int) -> int:
    return max(1, int(round(mm / MM_PER_INCH * dpi)))


def layout_sheet(width_mm: float, height_mm: float, dpi: int, paper: str,
                 mirror: bool = False) -> SheetLayout:
    """Centre a tile of the given size (mm) on the page, with room for the marks around it.

    ``dpi`` is the job's resolution (300, 600 or 1200 = 1200 x 600): heights become rows at its
    row pitch, widths columns at its column pitch.
    """
    rows, cols = page_dots(paper, dpi)
    row_dpi, col_dpi = dot_pitch(dpi)
    th, tw = _dots(height_mm, row_dpi), _dots(width_mm, col_dpi)
    room_r, room_c = _dots(GAP_MM + 2 * ARM_MM, row_dpi), _dots(GAP_MM + 2 * ARM_MM, col_dpi)
    if th + 2 * room_r > rows or tw + 2 * room_c > cols:
        size = f"{col_dpi} x {row_dpi}" if col_dpi != row_dpi else f"{dpi}"
        raise ValueError(f"a {width_mm:g} x {height_mm:g} mm tile and its marks "
                         f"({tw + 2 * room_c} x {th + 2 * room_r} dots) do not fit the {paper} "
                         f"page ({cols} x {rows} dots at {size} dpi)")
    return SheetLayout(dpi, paper, rows, cols, th, tw, (rows - th) // 2, (cols - tw) // 2, mirror)


def _centres(n_out: int, pitch_mm: float, dpi: int, start: int = 0) -> np.ndarray:
    """Dot centres in layer-pixel units (pixel k spans [k, k + 1)), along one axis, for dots
    ``start .. start + n_out - 1``."""
    return (np.arange(start, start + n_out) + 0.5) * (MM_PER_INCH / dpi) / pitch_mm


@dataclass(frozen=True)
class RowWindow:
    """Part of a resampling: sheet dot rows ``rows[0]:rows[1]`` made from layer rows that start
    at ``src_row0`` (the array given holds layer rows ``src_row0 ..``) of a layer of
    ``src_rows`` rows in all. Band-by-band planning uses it so that a band's dots are those of
    the whole sheet."""

    rows: tuple[int, int]
    src_row0: int
    src_rows: int

    @classmethod
    def layer_rows_for(cls, rows: tuple[int, int], pitch_mm: float, dpi: Dpi, src_rows: int,
                       halo: int) -> tuple[int, int]:
        """The layer rows ``(r0, r1)`` that dot rows ``rows`` need, with ``halo`` more each side."""
        row_dpi = _pitch(dpi)[0]
        lo = _centres(1, pitch_mm, row_dpi, rows[0])[0]
        hi = _centres(1, pitch_mm, row_dpi, max(rows[1] - 1, rows[0]))[0]
        return max(0, int(np.floor(lo)) - halo), min(src_rows, int(np.ceil(hi)) + 1 + halo)


def _row_window(window: RowWindow | None, n_rows: int, values_rows: int) -> RowWindow:
    return window or RowWindow((0, n_rows), 0, values_rows)


def resample_nearest(values: np.ndarray, pitch_mm: float, shape: tuple[int, int],
                     dpi: Dpi, fill=0, window: RowWindow | None = None) -> np.ndarray:
    """Nearest-neighbour resampling of a (h, w, ...) layer array to ``shape`` dots.

    The tile's corner is the layer's pixel (0, 0) corner; dots past the image get ``fill``.
    ``dpi``: square dots, or (row_dpi, col_dpi). With ``window`` only those dot rows are made,
    from the layer rows ``values`` holds (:class:`RowWindow`).
    """
    values = np.asarray(values)
    win = _row_window(window, shape[0], values.shape[0])
    row_dpi, col_dpi = _pitch(dpi)
    ri = np.floor(_centres(win.rows[1] - win.rows[0], pitch_mm, row_dpi, win.rows[0])).astype(np.int64)
    ci = np.floor(_centres(shape[1], pitch_mm, col_dpi)).astype(np.int64)
    local = np.clip(np.minimum(ri, win.src_rows - 1) - win.src_row0, 0, values.shape[0] - 1)
    out = np.take(np.take(values, local, axis=0), np.minimum(ci, values.shape[1] - 1), axis=1)
    out[ri >= win.src_rows] = fill
    out[:, ci >= values.shape[1]] = fill
    return out


def resample_bilinear(values: np.ndarray, pitch_mm: float, shape: tuple[int, int], dpi: Dpi,
                      valid: np.ndarray | None = None,
                      channels_first: bool = False,
                      window: RowWindow | None = None) -> np.ndarray | list[np.ndarray]:
    """Bilinear resampling of (h, w, C) float channels (colour or ink coverage) to dots.

    Pixels where ``valid`` is False (no ink: their colour means nothing) first take the value of
    the nearest valid pixel, so edges are not pulled towards it. When a dot is larger than 1.5
    layer pixels the layer is box-filtered first (area average), along each axis by its own
    pitch. ``dpi``: square dots, or (row_dpi, col_dpi). Returns (rows, cols, C) float32, or
    with ``channels_first`` a list of C (rows, cols) float32 planes (each channel resampled on
    its own: the same values, contiguous, faster to use one channel at a time). With ``window``
    only those dot rows are made, from the layer rows ``values`` holds (:class:`RowWindow`: it
    must hold the rows the dots interpolate, and a margin for the nearest valid pixel and the
    box filter). The two steps are :func:`bilinear_prefilter` and :func:`bilinear_rows`.
    """
    v = np.asarray(values, dtype=np.float32)
    win = _row_window(window, shape[0], v.shape[0])
    if valid is not None and not valid.any():
        out_shape = (win.rows[1] - win.rows[0], shape[1])
        if channels_first:
            return [np.zeros(out_shape, np.float32) for _ in range(v.shape[2])]
        return np.zeros(out_shape + v.shape[2:], np.float32)
    v = bilinear_prefilter(v, pitch_mm, dpi, nearest_valid(valid))
    if channels_first:
        return [bilinear_rows(np.ascontiguousarray(v[..., c]), pitch_mm, shape, dpi, win)
                for c in range(v.shape[2])]
    return bilinear_rows(v, pitch_mm, shape, dpi, win)


def nearest_valid(valid: np.ndarray | None) -> np.ndarray | None:
    """(2, h, w) indices of the nearest valid pixel of every pixel; None when all are valid.

    ``valid`` : (h, w) bool, or None (all valid). For :func:`bilinear_prefilter`.
    """
    if valid is None or valid.all():
        return None
    return ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)


def bilinear_prefilter(values: np.ndarray, pitch_mm: float, dpi: Dpi,
                       nearest: np.ndarray | None = None) -> np.ndarray:
    """The layer as :func:`bilinear_rows` reads it: every pixel filled from its nearest valid
    pixel, then box-filtered (area average, along each axis by its own pitch) where a dot is
    larger than 1.5 layer pixels.

    Parameters
    ----------
    values : (h, w, ...) float
        Layer channels.
    pitch_mm : float
        Layer pixel size, mm.
    dpi : float or (row_dpi, col_dpi)
        The dots the layer will be resampled to.
    nearest : (2, h, w) int, optional
        :func:`nearest_valid` of the layer's valid pixels (None: no fill).

    Returns
    -------
    (h, w, ...) float32
    """
    v = np.asarray(values, dtype=np.float32)
    if nearest is not None:
        v = v[nearest[0], nearest[1]]
    ratios = [MM_PER_INCH / d / pitch_mm for d in _pitch(dpi)]      # layer pixels per dot
    if max(ratios) > 1.5:
        size = tuple(int(round(r)) if r > 1.5 else 1 for r in ratios) + (1,) * (v.ndim - 2)
        v = ndimage.uniform_filter(v, size=size, mode="nearest")
    return v


def bilinear_rows(prefiltered: np.ndarray, pitch_mm: float, shape: tuple[int, int], dpi: Dpi,
                  window: RowWindow | None = None) -> np.ndarray:
    """Bilinear interpolation of a :func:`bilinear_prefilter`-ed layer at the dot centres.

    Parameters
    ----------
    prefiltered : (h, w, ...) float32
        The layer (or, with ``window``, the layer rows it names).
    pitch_mm : float
        Layer pixel size, mm.
    shape : (rows, cols)
        The whole tile's dots.
    dpi : float or (row_dpi, col_dpi)
    window : RowWindow, optional
        Make only these dot rows (each dot row reads two layer rows, so any band of rows is
        the same as those rows of the whole).

    Returns
    -------
    (window rows or rows, cols, ...) float32
    """
    win = _row_window(window, shape[0], prefiltered.shape[0])
    pitches = _pitch(dpi)
    weights = []
    for axis, n, start, total, offset in (
            (0, win.rows[1] - win.rows[0], win.rows[0], win.src_rows, win.src_row0),
            (1, shape[1], 0, prefiltered.shape[1], 0)):
        u = np.clip(_centres(n, pitch_mm, pitches[axis], start) - 0.5, 0, total - 1)
        i0 = np.floor(u).astype(np.int64)
        i1 = np.minimum(i0 + 1, total - 1)
        weights.append((i0 - offset, i1 - offset, (u - i0).astype(np.float32)))
    return _bilinear(prefiltered, weights)


def _bilinear(v: np.ndarray, weights) -> np.ndarray:
    """Interpolate rows, then columns: ``near * (1 - f) + far * f`` in float32 per axis."""
    out = v
    for axis, (i0, i1, f) in enumerate(weights):
        f = f.reshape((-1,) + (1,) * (out.ndim - 1 - axis))
        near, far = np.take(out, i0, axis), np.take(out, i1, axis)
        near *= 1 - f                      # in place: near * (1 - f) + far * f, float32
        far *= f
        near += far
        out = near
    return out.astype(np.float32, copy=False)


#: Chokes up to this radius (dots) erode by shifted ANDs; wider ones use a distance transform.
_SHIFT_CHOKE_MAX = 16


def _erode_disk(box: np.ndarray, r: int) -> np.ndarray:
    """Erode a bool array by the disk ``dy**2 + dx**2 <= r**2`` (outside = False) by shifts.

    The disk is the union, over its rows ``dy``, of horizontal segments of half-width
    ``w(dy) = isqrt(r**2 - dy**2)``, so the erosion is the AND over ``dy`` of the row-shifted
    horizontal erosions of half-width ``w(dy)``; each of those grows from the last by two
    shifted ANDs. About ``3 r`` whole-array ANDs.
    """
    h, w = box.shape
    pad = np.pad(box, r)                                 # False all round
    across = [pad[:, r:r + w]]                           # across[k]: half-width k, (h + 2r, w)
    for k in range(1, r + 1):
        across.append(across[-1] & pad[:, r - k:r - k + w] & pad[:, r + k:r + k + w])
    out = np.ones((h, w), bool)
    for dy in range(-r, r + 1):
        out &= across[math.isqrt(r * r - dy * dy)][r + dy:r + dy + h]
    return out


def choke(mask: np.ndarray, dots: int) -> np.ndarray:
    """Erode a (rows, cols) bool mask by a disk of radius ``dots`` (outside the array = False).

    A dot survives when no False dot lies within ``dots`` (Euclidean) of it, so the white
    underbase stays that far inside the colour everywhere, the tile edge included. Small radii
    (up to :data:`_SHIFT_CHOKE_MAX`) erode by shifted ANDs, larger ones threshold a distance
    transform; both give the same dots (a dot's nearest False dot is at ``sqrt(k)`` for an
    integer ``k``, and ``sqrt(k) > dots`` exactly when ``k > dots**2``).
    """
    mask = np.asarray(mask, bool)
    if dots <= 0 or not mask.any():
        return mask.copy()
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1     # work on the bounding box
    out = np.zeros_like(mask)
    if dots <= _SHIFT_CHOKE_MAX:
        out[r0:r1, c0:c1] = _erode_disk(mask[r0:r1, c0:c1], int(dots))
    else:
        dist = ndimage.distance_transform_edt(np.pad(mask[r0:r1, c0:c1], 1))
        out[r0:r1, c0:c1] = dist[1:-1, 1:-1] > dots
    return out


def _text_bitmap(text: str, dpi: Dpi) -> np.ndarray:
    """(h, w) bool bitmap of ``text`` in PIL's default font, about 2.5 mm high.

    Drawn at the row pitch, then widened by ``col_dpi / row_dpi`` (2 at 1200 x 600), so the
    letters keep their shape on the sheet.
    """
    row_dpi, col_dpi = _pitch(dpi)
    size = _dots(2.5, row_dpi)
    try:                                    # scalable default font (Pillow >= 10.1, FreeType)
        font, scale = ImageFont.load_default(size=size), 1
    except (TypeError, ImportError, OSError):
        font, scale = ImageFont.load_default(), max(1, size // 11)   # 11 px bitmap font
    _, _, right, bottom = font.getbbox(text)
    im = Image.new("L", (max(1, int(right)), max(1, int(bottom))))
    ImageDraw.Draw(im).text((0, 0), text, fill=255, font=font)
    wide = max(1, round(scale * col_dpi / row_dpi))
    return (np.asarray(im) >= 128).repeat(scale, 0).repeat(wide, 1)


class SheetMarks:
    """The marks of one sheet (registration crosses, corner bracket, label), drawn into any band
    of page rows: a band's marks are those rows of :func:`marks_plane`.

    Every length is in mm and becomes rows at the layout's row pitch and columns at its column
    pitch, so the marks have the same size on paper at 600 x 600 and at 1200 x 600.

    Parameters
    ----------
    layout : SheetLayout
    label : str, optional
        Text under the tile's bottom-left corner (e.g. the layer number).
    registration : bool
        Draw the four corner crosses and the top-left corner bracket.
    """

    def __init__(self, layout: SheetLayout, label: str | None = None, registration: bool = True):
        L = self.layout = layout
        gy, ay, wy = (_dots(mm, L.row_dpi) for mm in (GAP_MM, ARM_MM, LINE_MM))   # rows
        gx, ax, wx = (_dots(mm, L.col_dpi) for mm in (GAP_MM, ARM_MM, LINE_MM))   # columns
        r0, c0, r1, c1 = L.row0, L.col0_view, L.row0 + L.tile_rows, L.col0_view + L.tile_cols
        #: (page rows, viewer columns) of each filled rectangle
        self.rects: list[tuple[slice, slice]] = []
        if registration:
            for cy in (r0 - gy - ay, r1 + gy + ay):
                for cx in (c0 - gx - ax, c1 + gx + ax):
                    self.rects.append((slice(cy - ay, cy + ay + 1),
                                       slice(cx - wx // 2, cx - wx // 2 + wx)))
                    self.rects.append((slice(cy - wy // 2, cy - wy // 2 + wy),
                                       slice(cx - ax, cx + ax + 1)))
            self.rects.append((slice(r0 - gy - wy, r0 - gy), slice(c0, c0 + 2 * ax)))  # bracket,
            self.rects.append((slice(r0, r0 + 2 * ay), slice(c0 - gx - wx, c0 - gx)))  # top-left
        self.text = (_text_bitmap(label, (L.row_dpi, L.col_dpi))[:2 * ay, :L.tile_cols]
                     if label else np.zeros((0, 0), bool))                   # in the mark room
        self.text_corner = (r1 + gy, c0)

    def rows(self, top: int, bottom: int) -> np.ndarray:
        """Page rows ``top:bottom`` of the marks: (bottom - top, page_cols) bool, sheet coords."""
        L = self.layout
        band = np.zeros((bottom - top, L.page_cols), bool)
        for rows, cols in self.rects:
            a, b, _ = rows.indices(L.page_rows)            # the page's rows, as a slice takes them
            a, b = max(a, top), min(b, bottom)
            if a < b:
                band[a - top:b - top, cols] = True
        t_row, t_col = self.text_corner
        a, b = max(t_row, top), min(t_row + self.text.shape[0], bottom)
        if a < b:
            band[a - top:b - top, t_col:t_col + self.text.shape[1]] |= self.text[a - t_row:b - t_row]
        return band[:, ::-1].copy() if L.mirror else band


def marks_plane(layout: SheetLayout, label: str | None = None,
                registration: bool = True) -> np.ndarray:
    """The marks of one sheet: (page_rows, page_cols) bool in sheet coordinates.

    Parameters are those of :class:`SheetMarks`, which draws any band of these rows.
    """
    return SheetMarks(layout, label, registration).rows(0, layout.page_rows)


def tile_rows_in(layout: SheetLayout, rows: tuple[int, int]) -> tuple[int, int]:
    """The tile's rows ``(t0, t1)`` that page rows ``rows`` hold (``t0 == t1``: none)."""
    t0 = min(max(rows[0] - layout.row0, 0), layout.tile_rows)
    return t0, min(max(rows[1] - layout.row0, t0), layout.tile_rows)


def place(tile_plane: np.ndarray, layout: SheetLayout, marks: np.ndarray | None = None,
          rows: tuple[int, int] | None = None) -> np.ndarray:
    """Put a plane of the tile, in viewer coordinates, onto the page (sheet coordinates).

    Parameters
    ----------
    tile_plane : (tile rows, tile_cols) bool
        The whole tile, or with ``rows`` the tile rows :func:`tile_rows_in` names.
    layout : SheetLayout
    marks : (page rows, page_cols) bool, optional
        Marks (e.g. :func:`marks_plane`, or :meth:`SheetMarks.rows` of ``rows``), OR-ed in, in
        the same pass over the page.
    rows : (int, int), optional
        Make only these page rows (a band); default the whole page.

    Returns
    -------
    (page rows, page_cols) bool
    """
    top, bottom = rows or (0, layout.page_rows)
    page = (np.zeros((bottom - top, layout.page_cols), bool) if marks is None
            else np.array(marks, bool))
    r0, c0, _, cols = layout.tile_box
    t0, t1 = tile_rows_in(layout, (top, bottom))
    if t0 < t1:
        page[r0 + t0 - top:r0 + t1 - top, c0:c0 + cols] |= (tile_plane[:, ::-1] if layout.mirror
                                                             else tile_plane)
    return page
