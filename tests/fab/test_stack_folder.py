"""Stack folders: round trip, validation, and atomic replacement."""

from __future__ import annotations

import json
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
