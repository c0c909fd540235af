"""Helpers of the flatbed tests: an independent reader of the Photoshop resources, tiny profiles."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import tifffile


def resources_by_hand(block: bytes) -> dict[int, bytes]:
    """Parse an 8BIM image resource block with nothing but struct (not the driver's parser)."""
    out, pos = {}, 0
    while pos + 12 <= len(block):
        assert block[pos:pos + 4] == b"8BIM", pos
        rid = struct.unpack(">H", block[pos + 4:pos + 6])[0]
        name_len = block[pos + 6]
        pos += 7 + name_len
        if pos % 2:
            pos += 1
        size = struct.unpack(">I", block[pos:pos + 4])[0]
        out[rid] = block[pos + 4:pos + 4 + size]
        pos += 4 + size + (size % 2)
    return out


def blocks(a, rows, cols, pitch_mm, dpi):
    """Nearest-neighbour upsampling written independently: the layer pixel under each dot's
    centre, (k + 0.5) x 25.4 / dpi mm from the tile corner (0 past the layer)."""
    h, w = a.shape[:2]
    out = np.zeros((rows, cols), float)
    for r in range(rows):
        y = int((r + 0.5) * 25.4 / dpi / pitch_mm)
        for c in range(cols):
            x = int((c + 0.5) * 25.4 / dpi / pitch_mm)
            if y < h and x < w:
                out[r, c] = a[y, x]
    return out


def tiff_facts(data_or_path) -> dict:
    """Width, height, resolution, samples, extra samples and spot names, read with tifffile."""
    src = data_or_path if isinstance(data_or_path, (str, Path)) else __import__("io").BytesIO(
        data_or_path)
    with tifffile.TiffFile(src) as tf:
        page = tf.pages.first
        tags = {t.code: t.value for t in page.tags.values()}
        array = page.asarray()
    res = resources_by_hand(bytes(tags[34377])) if 34377 in tags else {}
    names, raw, pos = [], res.get(0x03EE, b""), 0
    while pos < len(raw):
        n = raw[pos]
        names.append(raw[pos + 1:pos + 1 + n].decode("latin-1"))
        pos += 1 + n
    kinds = []
    if 0x0435 in res:
        info = res[0x0435]
        kinds = [info[4 + 13 * k + 12] for k in range((len(info) - 4) // 13)]
    xres, yres = tags[282], tags[283]
    return {"width": tags[256], "height": tags[257], "photometric": int(tags[262]),
            "xres": xres[0] / xres[1], "yres": yres[0] / yres[1], "unit": int(tags[296]),
            "samples": int(tags[277]), "extra": tags.get(338), "names": names, "kinds": kinds,
            "array": array, "icc": 34675 in tags}


FLATBED_TOML = '''schema = 1
id = "{id}"
name = "tiny test flatbed"
driver = "flatbed"

[device]
default_uri = "{uri}"
connections = ["hotfolder", "escp2"]

[raster]
dpi = {dpi}
colour_model = "{model}"
bits_per_sample = {bits}
compression = "deflate"

[white]
mode = "{mode}"
channel_name = "Spot 1"
display_rgb = [255, 255, 255]
choke_mm = {choke}
density = 1.0
inverted = false

[media]
mirror = {mirror}
tiles = ["tiny-tile"]

[hotfolder]
ticket = "{ticket}"
success_dir = "success"
error_dir = "error"
report_dir = "reports"
completion_timeout_s = {timeout}
poll_s = 0.02
user = "tests"

[escp2]
white_channel_code = 0x40
white_code_verified = false
dot_bits = {dot_bits}
band_lines = 16
inks = {inks}

[timing]
seconds_per_tile = 5.0
tile_seconds = {{}}

[limits]
max_media_thickness_mm = 10.0
'''


def write_flatbed_profile(folder: Path, *, id: str = "tiny-flatbed", uri: str = "sim://rip",
                          dpi: int = 360, model: str = "rgb", bits: int = 16,
                          mode: str = "under", choke: float = 0.0, mirror: bool = False,
                          ticket: str = "durst", timeout: float = 20.0, dot_bits: int = 2,
                          inks: tuple[str, ...] = ("cyan", "magenta", "yellow", "black")) -> Path:
    """A flatbed printer profile for the tiny 20 mm test tile (``dot_bits`` and ``inks``: its
    ESC/P2 dots and colour inks)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{id}.toml"
    path.write_text(FLATBED_TOML.format(id=id, uri=uri, dpi=dpi, model=model, bits=bits,
                                        mode=mode, choke=choke, mirror=str(mirror).lower(),
                                        ticket=ticket, timeout=timeout, dot_bits=dot_bits,
                                        inks=json.dumps(list(inks))), encoding="utf-8")
    return path


def assert_decodes_to_the_plan(data: bytes, stack, printer, tile, k: int) -> None:
    """ESC/P2 bytes of tile ``k``, decoded by the decoder, hold exactly the halftoned planes
    planned for that layer (the 4 colour inks, 2-bit dots, white byte 0x40)."""
    from drivers.escp2.decoder import decode_job
    from drivers.flatbed.plan import escp2_planes, plan_flatbed_layer

    decoded = decode_job(data, white_code=0x40)
    plan = plan_flatbed_layer(stack.images[k], stack.pixel_pitch_mm, printer, tile, k)
    want = escp2_planes(plan, ("cyan", "magenta", "yellow", "black"), 2)
    assert set(decoded.planes) == set(want)
    for ink, plane in want.items():
        np.testing.assert_array_equal(decoded.planes[ink][:plane.shape[0], :plane.shape[1]],
                                      plane)


def flatbed_rip(hot: Path, printer_path: Path, tile_path: Path, **kw):
    """A simulated RIP on the hot folder ``hot`` (success/, error/, reports/, Durst tickets),
    checking files against the two profiles, as a RIP on a share would; ``kw`` go to
    :class:`~drivers.hotfolder.simulator.SimulatedRip` (``process_s``, ``out``...). Use it as a
    context manager to run it in a thread."""
    from drivers.flatbed.rip_checks import make_validator
    from drivers.hotfolder.simulator import SimulatedRip
    from drivers.hotfolder.watch import HotFolderLayout
    from profiles import load_printer, load_tile

    printer = load_printer(printer_path)
    layout = HotFolderLayout.from_uri_path(hot, "success", "error", "reports")
    return SimulatedRip(layout, validator=make_validator(printer, load_tile(tile_path)),
                        ticket="durst", settle_s=0.1, poll_s=0.02, **kw)
