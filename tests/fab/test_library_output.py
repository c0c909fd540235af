"""fab.exchange.library_output: library logs and warnings held, one line each."""

from __future__ import annotations

import logging
import warnings

import pytest

from fab.exchange.library_output import describe, held_library_output, one_line


def test_a_logged_traceback_is_held_and_comes_back_as_one_line(capfd):
    log = logging.getLogger("trimesh.exchange.fake")
    with held_library_output() as notes:
        try:
            raise ValueError("could not be read\nto its end")
        except ValueError:
            log.warning("failed to extract %s", "face_normals", exc_info=True)
        log.debug("chatter nobody needs")
        for _ in range(3):
            warnings.warn("a big image\n  maybe a bomb", UserWarning)
        warnings.warn("old API", DeprecationWarning)
    assert capfd.readouterr() == ("", "")
    assert notes == ["trimesh: failed to extract face_normals (ValueError: could not be read to "
                     "its end)", "UserWarning: a big image maybe a bomb (3 times)"]
    assert logging.getLogger("trimesh").propagate and not logging.getLogger("trimesh").handlers


def test_notes_are_kept_when_the_block_raises():
    with pytest.raises(OSError):
        with held_library_output() as notes:
            logging.getLogger("PIL.PngImagePlugin").error("broken chunk")
            raise OSError("truncated")
    assert notes == ["PIL: broken chunk"]


def test_one_line_and_describe():
    assert one_line("Expected 5 bytes\n - could the file be damaged?") == \
        "Expected 5 bytes - could the file be damaged?"
    assert describe(OSError("image file is truncated\n(0 bytes)")) == \
        "OSError: image file is truncated (0 bytes)"
    assert describe(KeyError()) == "KeyError"
