"""Stack folders: round trip, validation, and atomic replacement."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from fab.exchange.atomic import atomic_directory
from fab.exchange.stack_folder import StackFormatError, read_stack, write_stack
from fab.stack import Stack


def _stack(layers=3, h=12, w=16):
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (h, w, 4), dtype=np.uint8) for _ in range(layers)]
    m = np.eye(4)
    m[:3, 3] = [1, 2, 3]
    return Stack(kind="surface", images=images, z_mm=np.arange(layers) * 3.3, pixel_pitch_mm=0.1,
                 theta_max_deg=42.0, tile={"id": "acrylic-100mm"}, model_to_stack=m,
                 source={"file": "x.obj", "sha256": "00"}, steps={"method": "mean-view"},
                 extra={"seconds": {"total": 1.0}})


def test_round_trip(tmp_path):
    s = _stack()
    write_stack(s, tmp_path / "st")
    back = read_stack(tmp_path / "st")
    for a, b in zip(s.images, back.images):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(back.z_mm, s.z_mm)
    np.testing.assert_allclose(back.model_to_stack, s.model_to_stack)
    assert back.tile == s.tile and back.steps == s.steps and back.extra["seconds"] == {"total": 1.0}
    data = json.loads((tmp_path / "st" / "stack.json").read_text())
    for key in ("format", "version", "kind", "width_px", "height_px", "pixel_pitch_mm", "layers",
                "theta_max_deg", "tile", "model_to_stack", "source", "steps"):
        assert key in data
    assert data["layers"][1] == {"index": 1, "z_mm": pytest.approx(3.3), "image": "layer_01.png"}


def test_failed_write_leaves_the_old_folder_and_no_debris(tmp_path):
    write_stack(_stack(), tmp_path / "st")
    before = sorted(os.listdir(tmp_path / "st"))
    bad = _stack()
    bad.images[2] = bad.images[2][..., :3]  # not RGBA: the writer refuses half way through
    with pytest.raises(ValueError):
        write_stack(bad, tmp_path / "st")
    assert sorted(os.listdir(tmp_path / "st")) == before
    assert os.listdir(tmp_path) == ["st"]  # no temporary folder left behind
    read_stack(tmp_path / "st")


def test_interrupted_directory_write_is_cleaned_up(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with atomic_directory(tmp_path / "d") as tmp:
            (tmp / "a").write_text("partial")
            raise KeyboardInterrupt
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("damage,message", [
    (lambda d: (d / "stack.json").unlink(), "not found"),
    (lambda d: (d / "stack.json").write_text("{broken"), "not valid JSON"),
    (lambda d: (d / "layer_01.png").unlink(), "layer_01.png"),
    (lambda d: (d / "stack.json").write_text(json.dumps({"format": "multilayer-stack"})), "missing field"),
])
def test_broken_stacks_name_the_file(tmp_path, damage, message):
    write_stack(_stack(), tmp_path / "st")
    damage(tmp_path / "st")
    with pytest.raises(StackFormatError, match=message) as err:
        read_stack(tmp_path / "st")
    assert str(tmp_path / "st") in str(err.value)


def test_an_existing_folder_that_is_not_a_stack_is_never_replaced(tmp_path):
    precious = tmp_path / "documents"
    precious.mkdir()
    (precious / "thesis.txt").write_text("years of work")
    with pytest.raises(FileExistsError, match="not a stack folder"):
        write_stack(_stack(), precious)
    assert (precious / "thesis.txt").read_text() == "years of work"
    (tmp_path / "empty").mkdir()
    write_stack(_stack(), tmp_path / "empty")  # an empty folder is fine
    read_stack(tmp_path / "empty")


def test_written_files_get_ordinary_permissions(tmp_path):
    from fab.exchange.atomic import atomic_write_text

    old = os.umask(0o022)
    try:
        write_stack(_stack(), tmp_path / "st")
        atomic_write_text(tmp_path / "note.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "st").stat().st_mode & 0o777 == 0o755
    assert (tmp_path / "st" / "stack.json").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "note.txt").stat().st_mode & 0o777 == 0o644


def test_atomic_directory_never_takes_a_folder_created_meanwhile(tmp_path):
    target = tmp_path / "job"
    with pytest.raises(FileExistsError):
        with atomic_directory(target, overwrite=False) as tmp:
            (tmp / "mine").write_text("mine")
            target.mkdir()
            (target / "theirs").write_text("theirs")
    assert (target / "theirs").read_text() == "theirs" and not (target / "mine").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["job"]


# --- the one validator: every field read is checked ----------------------------------------------

def _edit(folder, change):
    path = folder / "stack.json"
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))      # NaN and Infinity as json.dumps writes them


def _set(key, value):
    return lambda d: d.__setitem__(key, value)


def _layer(k, key, value=None, drop=False):
    def change(d):
        if drop:
            del d["layers"][k][key]
        else:
            d["layers"][k][key] = value
    return change


def _png_header(width, height) -> bytes:
    """The first bytes of a PNG whose IHDR claims width x height (RGBA, 8 bit), nothing else."""
    import struct
    import zlib

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    chunk = struct.pack(">I", 13) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    return b"\x89PNG\r\n\x1a\n" + chunk


#: name -> (damage, words the message holds); the field review's findings first (they raised
#: TypeError, AttributeError, KeyError in print, or inf reached fab/evaluate.py)
DAMAGES = {
    "tile id not a string": (_set("tile", {"id": 7}), "'tile.id'"),
    "tile a list": (_set("tile", []), "'tile' must be an object"),
    "pitch null": (_set("pixel_pitch_mm", None), "'pixel_pitch_mm'"),
    "layers a string": (_set("layers", "abc"), "'layers' must be a list"),
    "layer without index": (_layer(1, "index", drop=True), "'layers[1]' has no 'index'"),
    "z infinite": (_layer(2, "z_mm", math.inf), "'layers[2].z_mm'"),
    "z minus infinity": (_layer(0, "z_mm", -math.inf), "'layers[0].z_mm'"),
    "z not a number": (_layer(0, "z_mm", math.nan), "finite"),
    "z not increasing": (_layer(2, "z_mm", 1.0), "depths must increase"),
    "duplicate index": (_layer(2, "index", 1), "'layers[2].index' is 1"),
    "index past the end": (_layer(2, "index", 3), "outside [0, 2]"),
    "index a float": (_layer(0, "index", 0.5), "whole number"),
    "index true": (_layer(1, "index", True), "whole number"),
    "image outside the folder": (_layer(0, "image", "../layer_00.png"), "inside"),
    "image absolute": (_layer(0, "image", "/etc/passwd"), "inside"),
    "image a number": (_layer(0, "image", 3), "'layers[0].image'"),
    "layer a list": (lambda d: d["layers"].__setitem__(0, [0, 0.0]), "'layers[0]'"),
    "no layers": (_set("layers", []), "empty"),
    "width a string": (_set("width_px", "16"), "'width_px'"),
    "width zero": (_set("width_px", 0), "'width_px'"),
    "width huge": (lambda d: d.update(width_px=1 << 31, height_px=1 << 31), "'width_px'"),
    "too many pixels": (lambda d: d.update(width_px=60000, height_px=60000), "pixels per layer"),
    "pitch negative": (_set("pixel_pitch_mm", -0.1), "'pixel_pitch_mm'"),
    "pitch infinite": (_set("pixel_pitch_mm", math.inf), "'pixel_pitch_mm'"),
    "theta 90": (_set("theta_max_deg", 90), "'theta_max_deg'"),
    "theta a string": (_set("theta_max_deg", "42"), "'theta_max_deg'"),
    "version true": (_set("version", True), "version"),
    "kind a list": (_set("kind", ["surface"]), "kind"),
    "matrix 3x3": (_set("model_to_stack", [[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "4 x 4"),
    "matrix with NaN": (lambda d: d["model_to_stack"][1].__setitem__(2, math.nan),
                        "'model_to_stack[1][2]'"),
    "source a string": (_set("source", "x.obj"), "'source'"),
    "source file a number": (_set("source", {"file": 3}), "'source.file'"),
    "steps a list": (_set("steps", []), "'steps'"),
    "airlight wrong length": (lambda d: d["tile"].update(airlight={"A": [0.5, 0.5]}),
                              "'tile.airlight.A'"),
    "critical angle infinite": (lambda d: d["tile"].update(critical_angle_deg=math.inf),
                                "'tile.critical_angle_deg'"),
    "json nested too deep": (lambda d: d.update(steps=None), "not valid JSON"),
}


@pytest.mark.parametrize("name", list(DAMAGES))
def test_damaged_manifests_are_refused_naming_the_file_and_the_field(tmp_path, name):
    change, words = DAMAGES[name]
    folder = tmp_path / "st"
    write_stack(_stack(), folder)
    _edit(folder, change)
    if name == "json nested too deep":
        (folder / "stack.json").write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(StackFormatError) as err:
        read_stack(folder)
    message = str(err.value)
    assert message.startswith(f"{folder / 'stack.json'}: ") and "\n" not in message, message
    assert words in message, message


def test_a_png_header_claiming_a_huge_image_is_refused_before_decoding(tmp_path):
    folder = tmp_path / "st"
    write_stack(_stack(), folder)
    (folder / "layer_01.png").write_bytes(_png_header(1 << 31, 1 << 31) + b"\0" * 64)
    with pytest.raises(StackFormatError, match=r"layer_01.png: 2147483648x2147483648 px, "
                                               r"manifest says 16x12"):
        read_stack(folder)
    (folder / "layer_01.png").write_bytes(b"GIF89a" + b"\0" * 64)
    with pytest.raises(StackFormatError, match="layer_01.png: not a PNG file"):
        read_stack(folder)


def test_a_truncated_layer_png_is_refused_naming_it(tmp_path):
    folder = tmp_path / "st"
    write_stack(_stack(h=64, w=64), folder)
    data = (folder / "layer_02.png").read_bytes()
    (folder / "layer_02.png").write_bytes(data[:len(data) // 2])
    with pytest.raises(StackFormatError, match=r"layer_02.png: cannot decode layer 2 \(") as err:
        read_stack(folder)
    assert "\n" not in str(err.value)


def test_layers_in_any_order_and_unknown_fields_are_still_read(tmp_path):
    folder = tmp_path / "st"
    original = _stack()
    write_stack(original, folder)
    _edit(folder, lambda d: d.update(layers=d["layers"][::-1], note="kept"))
    back = read_stack(folder)
    np.testing.assert_allclose(back.z_mm, original.z_mm)
    for a, b in zip(original.images, back.images):
        np.testing.assert_array_equal(a, b)
    assert back.extra["note"] == "kept"


def test_lazy_layers_decode_on_use_and_name_a_damaged_layer(tmp_path):
    s = _stack(layers=4)
    write_stack(s, tmp_path / "st")
    lazy = read_stack(tmp_path / "st", lazy=True)
    assert (lazy.n_layers, lazy.height_px, lazy.width_px) == (4, 12, 16)
    for a, b in zip(s.images, lazy.images):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(lazy.images[-1], s.images[3])
    assert len(lazy.images[1:3]) == 2
    # a layer whose header is fine but whose data is damaged is named when it is used
    path = tmp_path / "st" / "layer_02.png"
    data = bytearray(path.read_bytes())
    data[60:80] = b"\0" * 20
    path.write_bytes(bytes(data))
    lazy = read_stack(tmp_path / "st", lazy=True)
    np.testing.assert_array_equal(lazy.images[1], s.images[1])
    with pytest.raises(StackFormatError, match="layer_02.png"):
        lazy.images[2]
    # a header that disagrees with the manifest is refused when the folder is read
    from PIL import Image

    Image.fromarray(np.zeros((5, 5, 4), np.uint8)).save(tmp_path / "st" / "layer_03.png")
    with pytest.raises(StackFormatError, match="layer_03.png: 5x5 px"):
        read_stack(tmp_path / "st", lazy=True)


def test_streamed_stack_writes_a_folder_read_back_whole(tmp_path):
    from fab.exchange.stack_folder import streamed_stack

    s = _stack(layers=3, h=30, w=9)
    with streamed_stack(tmp_path / "st", 3, 30, 9) as layers:
        for r in range(0, 30, 7):
            for k in range(3):
                layers.write(k, s.images[k][r:r + 7])
        meta = _stack(layers=3, h=30, w=9)
        meta.images, meta.size_px = [], (30, 9)
        layers.finish(meta)
    back = read_stack(tmp_path / "st")
    for a, b in zip(s.images, back.images):
        np.testing.assert_array_equal(a, b)
    assert back.steps == s.steps
    # not finished: nothing is left behind
    with pytest.raises(ValueError, match="not finished"):
        with streamed_stack(tmp_path / "other", 3, 30, 9) as layers:
            layers.write(0, s.images[0][:5])
    assert sorted(os.listdir(tmp_path)) == ["st"]


def test_a_killed_writers_partial_folder_is_removed_by_the_next_write(tmp_path):
    """A write killed with SIGKILL leaves ``.NAME.PID.*.partial``; the next write to the same
    folder removes it when that process is gone, and leaves a live writer's alone."""
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    stale = tmp_path / f".st.{int(dead.stdout)}.abc123.partial"
    live = tmp_path / f".st.{os.getpid()}.xyz789.partial"
    other = tmp_path / ".other.1.abc.partial"
    for folder in (stale, live, other):
        folder.mkdir()
        (folder / "layer_00.png").write_bytes(b"half")
    write_stack(_stack(), tmp_path / "st")
    assert not stale.exists() and live.exists() and other.exists()
    read_stack(tmp_path / "st")


def test_layers_in_bands_equal_the_whole_layers_streamed_or_not(tmp_path, monkeypatch):
    """``LayerImages.bands`` reads a streamed layer (the row reader) and a Pillow-written one
    (decoded whole, then cut) to the same rows, and the preview's banded average of them is the
    average of the whole layers."""
    import fab.appearance.stack_look as stack_look
    from fab.appearance.stack_look import look_layers
    from fab.exchange.stack_folder import streamed_stack

    s = _stack(layers=3, h=300, w=290)
    write_stack(s, tmp_path / "pil")
    with streamed_stack(tmp_path / "st", 3, 300, 290) as layers:
        for r in range(0, 300, 64):
            for k in range(3):
                layers.write(k, s.images[k][r:r + 64])
        meta = _stack(layers=3, h=300, w=290)
        meta.images, meta.size_px = [], (300, 290)
        layers.finish(meta)
    for name in ("pil", "st"):
        lazy = read_stack(tmp_path / name, lazy=True)
        for k in range(3):
            got = np.concatenate([rows for _, rows in lazy.images.bands(k, 37)])
            np.testing.assert_array_equal(got, s.images[k])
        eager = look_layers(s.images, s.pixel_pitch_mm, 64)         # whole layers
        monkeypatch.setattr(stack_look, "_BANDED_PX", 1000)             # bands, as for large layers
        banded = look_layers(lazy.images, s.pixel_pitch_mm, 64, (300, 290))
        monkeypatch.undo()
        np.testing.assert_allclose(banded.colour, eager.colour, atol=1e-6)
        np.testing.assert_allclose(banded.alpha, eager.alpha, atol=1e-7)
