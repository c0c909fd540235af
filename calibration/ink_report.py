"""What the ink fit shows and hands on: the fit plot, the CGATS ``.ti3`` measurement file and the
ICC output profile made from it by ArgyllCMS's ``colprof`` where it is installed.

``fit.png`` has two panels: the dot-gain curve of every ink (effective against asked coverage,
the diagonal is no gain) and, for every held-out patch sorted by its error, the measured colour
beside the model's with the CIEDE2000 between them.

``inks.ti3`` is CGATS text as Argyll reads it (``CTI3``, ``DEVICE_CLASS "OUTPUT"``,
``COLOR_REP "CMY_XYZ"``, fields ``SAMPLE_ID CMY_C CMY_M CMY_Y XYZ_X XYZ_Y XYZ_Z``, device values
and XYZ in 0-100, every patch measured). The project does not write ICC profiles itself:
:func:`make_icc_profile` calls ``colprof`` (Debian's ``argyll``) on it, or says it is not there.
"""

from __future__ import annotations

import io
import shutil
import subprocess
import tempfile
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

__all__ = ["render_ink_fit", "ti3_text", "make_icc_profile", "COLPROF"]

COLPROF = "colprof"
_INK_DRAW = {"cyan": (0, 160, 200), "magenta": (200, 0, 140), "yellow": (200, 170, 0), "black": (0, 0, 0)}


def render_ink_fit(fit, layout: dict, measured_linear: np.ndarray) -> bytes:
    """``fit.png`` (module docstring) as PNG bytes."""
    from PIL import Image, ImageDraw

    from fab.colour import linear_to_srgb, to_uint8

    held = np.flatnonzero(fit.holdout)
    held = held[np.argsort(-fit.errors[held])]
    cols, sw = 8, 34
    rows = max(1, int(np.ceil(len(held) / cols)))
    W, H = 360 + cols * (2 * sw + 14), max(360, 40 + rows * (sw + 22))
    img = Image.new("RGB", (W, H), (255, 255, 255))
    dr = ImageDraw.Draw(img)
    # dot gain
    x0, y0, s = 40, 40, 280
    dr.rectangle([x0, y0, x0 + s, y0 + s], outline=(0, 0, 0))
    dr.line([x0, y0 + s, x0 + s, y0], fill=(170, 170, 170))
    m = fit.model
    for k, ink in enumerate(m.inks):
        pts = [(x0 + s * a, y0 + s * (1 - e)) for a, e in zip(m.gain_knots, m.gain[k])]
        dr.line(pts, fill=_INK_DRAW.get(ink, (90, 90, 90)), width=2)
    dr.text((x0, 12), f"dot gain (effective vs asked), Yule-Nielsen n {m.yule_nielsen_n:.2f}", fill=(0, 0, 0))
    dr.text((x0, y0 + s + 8), "asked coverage 0..1", fill=(0, 0, 0))
    # held-out patches: measured | model
    st = fit.stats
    dr.text((360, 12), f"held-out patches ({st['n_holdout']}): CIEDE2000 mean {st['dE00_mean']:.2f}, "
                       f"p95 {st['dE00_p95']:.2f}, max {st['dE00_max']:.2f}; left measured, right model",
            fill=(0, 0, 0))
    meas = to_uint8(linear_to_srgb(np.clip(measured_linear, 0, 1).astype(np.float32)))
    pred = to_uint8(linear_to_srgb(np.clip(fit.predicted, 0, 1).astype(np.float32)))
    for j, i in enumerate(held):
        r, c = divmod(j, cols)
        x, y = 360 + c * (2 * sw + 14), 40 + r * (sw + 22)
        dr.rectangle([x, y, x + sw, y + sw], fill=tuple(int(v) for v in meas[i]))
        dr.rectangle([x + sw, y, x + 2 * sw, y + sw], fill=tuple(int(v) for v in pred[i]))
        dr.text((x, y + sw + 2), f"{fit.errors[i]:.1f}", fill=(0, 0, 0))
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def ti3_text(layout: dict, measured_linear: np.ndarray, printer: str) -> str:
    """The patches as an Argyll ``.ti3`` (module docstring); patches not read are left out."""
    from fab.colour import SRGB_TO_XYZ

    inks = layout["inks"]
    if list(inks) != ["cyan", "magenta", "yellow"]:
        raise ValueError(f"a .ti3 is written for cyan, magenta, yellow inks, not {', '.join(inks)}")
    xyz = np.asarray(measured_linear, np.float64) @ SRGB_TO_XYZ.T * 100.0
    created = datetime.now(timezone.utc).strftime("%a %b %d %H:%M:%S %Y")
    rows = []
    for i, (p, v) in enumerate(zip(layout["patches"], xyz)):
        if not np.all(np.isfinite(v)):
            continue
        c = [100.0 * p["coverage"][ink] for ink in inks]
        rows.append(f"{len(rows) + 1} {c[0]:.4f} {c[1]:.4f} {c[2]:.4f} {v[0]:.5f} {v[1]:.5f} {v[2]:.5f}")
    head = ["CTI3", "", 'DESCRIPTOR "Argyll Calibration Target chart information 3"',
            'ORIGINATOR "multilayer calibrate inks fit"', f'CREATED "{created}"',
            'KEYWORD "PRINTER"', f'PRINTER "{printer}"', 'DEVICE_CLASS "OUTPUT"', 'COLOR_REP "CMY_XYZ"', "",
            "NUMBER_OF_FIELDS 7", "BEGIN_DATA_FORMAT", "SAMPLE_ID CMY_C CMY_M CMY_Y XYZ_X XYZ_Y XYZ_Z",
            "END_DATA_FORMAT", "", f"NUMBER_OF_SETS {len(rows)}", "BEGIN_DATA"]
    return "\n".join(head + rows + ["END_DATA", ""])


def make_icc_profile(ti3: str, description: str, timeout_s: float = 120.0) -> tuple[bytes | None, str]:
    """Make an ICC output profile from ``.ti3`` text with ArgyllCMS's ``colprof`` (in a
    temporary folder; the caller writes the bytes).

    Returns
    -------
    (profile bytes or None, what was done, for the user)
        None with the reason when ``colprof`` is not installed or fails: never raises for that,
        the profile is an extra beside ``inks.toml``.
    """
    exe = shutil.which(COLPROF)
    if exe is None:
        return None, "no ICC profile: ArgyllCMS's colprof is not installed (Debian: apt install argyll)"
    with tempfile.TemporaryDirectory(prefix="multilayer-colprof-") as work:
        base = Path(work) / "inks"
        base.with_suffix(".ti3").write_text(ti3, encoding="ascii")
        try:
            done = subprocess.run([exe, "-ql", "-D", description, str(base)], capture_output=True, text=True,
                                  timeout=timeout_s)
        except (OSError, subprocess.TimeoutExpired) as exc:
            return None, f"no ICC profile: colprof failed ({exc})"
        made = base.with_suffix(".icm") if base.with_suffix(".icm").exists() else base.with_suffix(".icc")
        if done.returncode != 0 or not made.exists():
            last = (done.stderr or done.stdout).strip().splitlines()
            return None, f"no ICC profile: colprof failed ({last[-1] if last else f'exit {done.returncode}'})"
        return made.read_bytes(), "ICC output profile made by ArgyllCMS colprof"
