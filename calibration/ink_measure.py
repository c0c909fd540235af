"""Reading a scan of the printed ink chart: the patches' reflectance, and whether the scan can
be trusted.

As the airlight routine reads its scans (:mod:`calibration.scans`, :mod:`calibration.detect`,
:mod:`calibration.sample`): PNG or TIFF, sRGB, any dpi from 150; the chart found by its
fiducials in any position or turn, and in a mirrored picture (read flipped back: a scanner's flip
keeps the colours; a film laid face down shows only its underbase and fails the checks below); each patch's robust mean in linear light; the
light's unevenness measured on the white gutters and divided out, keeping the scan's level (the
scanner's white is 1, so the values are reflectances).

Then the checks that this scan is a usable scan *of this chart*, each one line naming the scan:

* ``scan`` problems of :func:`calibration.scans.check_scan` (chart partly outside the frame,
  clipped channels, blur); a chart small in its frame is fine (a scan of the whole film sheet)
  as long as a patch is :data:`MIN_PATCH_PX` scan pixels across;
* *exposure*: the white underbase must read between :data:`DARKEST_WHITE` and
  :data:`BRIGHTEST_WHITE` (a very dark or a saturated scan);
* *another chart*: the repeats of each Neugebauer primary must agree with each other far better
  than the primaries differ, the bare underbase must be the brightest primary and every ink must
  darken the channel it absorbs. An airlight chart or another ink chart (same fiducials, other
  patches) fails this.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ScanError

__all__ = ["InkScan", "measure_ink_scan", "chart_problems", "DARKEST_WHITE", "BRIGHTEST_WHITE"]

#: The white underbase's linear level must lie in this range (0.15: a scan far too dark; 0.995:
#: clipped, the scanner saturated).
DARKEST_WHITE = 0.15
BRIGHTEST_WHITE = 0.995
#: Largest spread of a primary's repeats, as a fraction of the smallest difference between two
#: primaries' means (linear, the channel that separates them best).
MAX_REPEAT_SPREAD = 0.35
#: Fewest scan pixels across a patch (a 4 mm patch at 150 dpi is 24).
MIN_PATCH_PX = 12


@dataclass
class InkScan:
    """One scan of the ink chart, measured.

    Attributes
    ----------
    means : (N, 3) float
        Linear reflectance of every patch (layout order), flat-fielded.
    located : calibration.detect.Located
    white : (3,) float
        The underbase's level.
    problems : list of str
        What :func:`calibration.scans.check_scan` found (warnings unless refused by the caller).
    notes : list of str
        What was done that the user should know (a mirrored scan read flipped back).
    """

    means: np.ndarray
    located: object
    white: np.ndarray
    problems: list[str]
    notes: list[str] = field(default_factory=list)


def _primary_codes(layout: dict) -> np.ndarray:
    inks = layout["inks"]
    codes = np.full(len(layout["patches"]), -1)
    for i, p in enumerate(layout["patches"]):
        c = [p["coverage"][ink] for ink in inks]
        if p["role"] == "primary" and all(v in (0.0, 1.0) for v in c):
            codes[i] = int(sum(int(v) << k for k, v in enumerate(c)))
    return codes


def _patch_side_px(located, layout: dict) -> float:
    """The smallest patch side in scan pixels (at the patch centres)."""
    from .detect import local_scale_px_per_mm

    sides = []
    for p in layout["patches"]:
        x0, y0, x1, y1 = p["rect_mm"]
        s = local_scale_px_per_mm(located.homography, ((x0 + x1) / 2, (y0 + y1) / 2))
        sides.append(s * min(x1 - x0, y1 - y0))
    return float(min(sides))


def chart_problems(means: np.ndarray, layout: dict) -> list[str]:
    """Why these patch means cannot be this ink chart's (empty when they can): see the module
    docstring's *another chart* check."""
    codes = _primary_codes(layout)
    n = len(layout["inks"])
    groups = [means[codes == p] for p in range(2 ** n)]
    if any(len(g) == 0 or not np.isfinite(g).all() for g in groups):
        return ["a Neugebauer primary's patches could not be read"]
    centre = np.array([np.median(g, axis=0) for g in groups])
    spread = max(float(np.max(np.abs(g - c))) for g, c in zip(groups, centre))
    gaps = [float(np.max(np.abs(centre[a] - centre[b]))) for a in range(2 ** n) for b in range(a)]
    problems = []
    if spread > MAX_REPEAT_SPREAD * min(gaps):
        problems.append(f"the repeats of one primary differ by {spread:.3f} while two primaries differ by only "
                        f"{min(gaps):.3f}: the patches are not where this chart puts them (another chart?)")
    if int(np.argmax(centre.sum(axis=1))) != 0:
        problems.append("the bare underbase is not the brightest patch (another chart?)")
    for k in range(n):
        solid = centre[1 << k]
        if np.min(solid / np.maximum(centre[0], 1e-9)) > 0.7:
            problems.append(f"solid {layout['inks'][k]} absorbs no channel (another chart, or that ribbon "
                            "did not print?)")
    return problems


def measure_ink_scan(scan_or_path, layout: dict, *, source: str | None = None) -> InkScan:
    """Measure one scan of the printed ink chart (module docstring).

    Parameters
    ----------
    scan_or_path : path or (H, W, 3) float array (sRGB in [0, 1])
    layout : dict
        The chart's validated layout.
    source : str, optional
        Names the scan in messages (default: the path).

    Raises
    ------
    ScanError
        Unreadable, no chart found, part of the chart missing, too dark or saturated, another
        chart: one line naming the scan.
    """
    from .detect import ChartNotFound, locate_chart
    from .flatfield import flat_field, white_samples
    from .sample import sample_patches
    from .scans import check_scan, read_scan

    if isinstance(scan_or_path, (str, Path)):
        source = source or str(scan_or_path)
        scan = read_scan(Path(scan_or_path))
    else:
        source = source or "scan"
        scan = np.asarray(scan_or_path, np.float32)
    notes: list[str] = []
    try:
        located = locate_chart(scan, layout, source=source)
    except ChartNotFound as exc:
        # a mirrored picture (a scanner's flip) holds the same colours: find it flipped back
        try:
            located = locate_chart(scan[:, ::-1], layout, source=source)
        except ChartNotFound:
            raise ScanError(f"{exc} (is the whole chart in the scan?)") from None
        scan = np.ascontiguousarray(scan[:, ::-1])
        notes.append(f"{source}: the scan is mirrored (flipped by the scanner?): read flipped back")
    problems = check_scan(scan, located, layout)
    # a flatbed scan of the whole film sheet shows the chart small in its frame: what matters
    # is the patches' size in scan pixels
    side_px = _patch_side_px(located, layout)
    problems = [p for p in problems if not (p.startswith("coverage: the chart fills only") and side_px >= MIN_PATCH_PX)]
    if side_px < MIN_PATCH_PX:
        raise ScanError(f"{source}: a patch is only {side_px:.0f} scan pixels across (want {MIN_PATCH_PX}: "
                        "scan at 150 dpi or more)")
    means, _ = sample_patches(scan, located, layout)
    seen = np.isfinite(means).all(axis=1)
    if seen.mean() < 0.9:
        raise ScanError(f"{source}: only {int(seen.sum())} of {len(seen)} patches are in the scan: scan the "
                        "whole chart")
    corrected, _, white = flat_field(means, layout, white_samples(scan, located, layout))
    if not np.isfinite(white).all():
        raise ScanError(f"{source}: the white between the patches cannot be measured")
    if white.min() < DARKEST_WHITE:
        raise ScanError(f"{source}: the scan is far too dark (the white underbase reads {white.max():.3f} of "
                        "the scanner's white): rescan with the film on a white backing, exposure automatic")
    if white.max() > BRIGHTEST_WHITE:
        raise ScanError(f"{source}: the scan is saturated (the white underbase reads {white.max():.3f}, clipped): "
                        "rescan with a lower exposure")
    wrong = chart_problems(corrected, layout)
    if wrong:
        raise ScanError(f"{source}: " + "; ".join(wrong))
    return InkScan(corrected, located, white, problems, notes)
