"""``multilayer print-layer`` on bad input: one line on stderr naming what is wrong, exit 2, no
traceback, nothing written; all found before any planning."""

from __future__ import annotations

import numpy as np
import pytest

from commands import main


@pytest.fixture(scope="module")
def png(tmp_path_factory):
    from PIL import Image

    path = tmp_path_factory.mktemp("png") / "square.png"
    rgba = np.zeros((32, 32, 4), np.uint8)
    rgba[8:24, 8:24] = (200, 40, 40, 255)
    Image.fromarray(rgba).save(path)
    return path


def run(capsys, *args):
    code = main(["print-layer", *map(str, args), "--quiet"])
    out = capsys.readouterr()
    return code, out.err


def assert_one_line(err: str, *fragments: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and all(f in lines[0] for f in fragments), err


def test_a_missing_source_is_not_found(capsys, tmp_path):
    code, err = run(capsys, tmp_path / "missing" / "path")
    assert code == 2
    assert_one_line(err, f"{tmp_path}/missing/path", "not found")
    assert "--tile" not in err


@pytest.mark.parametrize("target", ["folder", "missing-folder"])
def test_save_job_into_a_folder_or_a_missing_folder(capsys, tmp_path, png, target):
    job = tmp_path if target == "folder" else tmp_path / "nope" / "job.rgl"
    code, err = run(capsys, png, "--tile", "borosilicate-4in", "--save-job", job,
                    "--device", f"file://{tmp_path}/out.rgl")
    assert code == 2
    assert_one_line(err, f"--save-job {job}", "is a folder" if target == "folder"
                    else "does not exist")
    assert list(tmp_path.iterdir()) == []                          # nothing written


def test_save_job_that_cannot_be_written(capsys, tmp_path, png, monkeypatch):
    import fab.exchange.atomic as atomic

    def refuse(path, data):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(atomic, "atomic_write_bytes", refuse)
    code, err = run(capsys, png, "--tile", "borosilicate-4in", "--save-job", tmp_path / "j.rgl",
                    "--device", f"file://{tmp_path}/out.rgl")
    assert code == 2
    assert_one_line(err, f"--save-job {tmp_path}/j.rgl", "Permission denied")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("where, fragment", [
    ("folder", "is a folder"),
    ("missing", "does not exist"),
])
def test_file_device_naming_a_folder_or_into_a_missing_one_is_bad_input(
        capsys, tmp_path, png, where, fragment):
    target = tmp_path if where == "folder" else tmp_path / "a" / "b" / "job.rgl"
    code, err = run(capsys, png, "--tile", "borosilicate-4in", "--device", f"file://{target}")
    assert code == 2                                               # bad input, not a printer fault
    assert_one_line(err, f"file://{target}", fragment)
    assert list(tmp_path.iterdir()) == []                          # no tree made


@pytest.mark.parametrize("query, named", [
    ("after=x", "after='x'"), ("delay_s=abc", "delay_s='abc'"), ("ink=purple", "ink='purple'"),
])
def test_bad_simulator_values_are_named(capsys, png, query, named):
    code, err = run(capsys, png, "--tile", "borosilicate-4in",
                    "--device", f"sim://alps-md5500?{query}")
    assert code == 2
    assert_one_line(err, f"sim://alps-md5500?{query}", named)


def test_save_job_writes_what_the_device_gets(tmp_path, png):
    saved, sent = tmp_path / "saved.rgl", tmp_path / "sent.rgl"
    assert main(["print-layer", str(png), "--tile", "borosilicate-4in", "--quiet",
                 "--save-job", str(saved), "--device", f"file://{sent}"]) == 0
    assert saved.read_bytes() == sent.read_bytes() and len(saved.read_bytes()) > 1000
