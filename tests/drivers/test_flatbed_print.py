"""``multilayer print`` on flatbeds: hot folder to the simulated RIP, faults that hold, ESC/P2.

The 5-layer tiny Spot stack (64 px on the 20 mm tiny tile) prints on a tiny flatbed profile at
360 dpi. Each TIFF the RIP moved to its success folder is read back with tifffile and checked
against the stack's layer, independently of the driver's own reader.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from commands import main
from fab.exchange.stack_folder import read_stack
from flatbed_testing import (assert_decodes_to_the_plan, blocks, tiff_facts,
                             write_flatbed_profile)


def run_print(capsys, stack, printer, tile, device, jobs, *extra):
    code = main(["print", str(stack), "--printer", str(printer), "--tile", str(tile),
                 "--device", device, "--jobs-dir", str(jobs), "--yes", "--json", *extra])
    out = capsys.readouterr()
    return code, json.loads(out.out), out.err


@pytest.fixture
def flatbed(tmp_path):
    return write_flatbed_profile(tmp_path / "printers", timeout=1.5)


def test_stack_prints_through_the_hot_folder_and_every_tiff_is_the_layer(
        tmp_path, capsys, tiny_stack, tiny_profiles, flatbed):
    rip = tmp_path / "rip"
    code, summary, _ = run_print(capsys, tiny_stack, flatbed, tiny_profiles[1],
                                 f"sim://rip?out={rip}", tmp_path / "jobs")
    assert code == 0 and summary["outcome"] == "done", summary
    stack = read_stack(tiny_stack)
    success = rip / "hotfolder" / "success"
    tiffs = sorted(success.glob("*.tif"))
    assert len(tiffs) == stack.n_layers == 5
    reports = [json.loads(p.read_text()) for p in sorted((rip / "hotfolder" / "reports").glob("*"))]
    assert [r["status"] for r in reports] == ["printed"] * 5
    tickets = sorted(success.glob("*.xml"))
    assert len(tickets) == 5                                     # Durst tickets went along
    rows = cols = int(round(20.0 / 25.4 * 360))                  # the tile at 360 dpi
    for k, path in enumerate(tiffs):
        assert f"-t{k:02d}-" in path.name                        # the job id names the file
        f = tiff_facts(path)
        assert (f["width"], f["height"]) == (cols, rows)
        assert f["unit"] == 2 and f["xres"] == pytest.approx(cols / (20.0 / 25.4))
        assert f["yres"] == pytest.approx(rows / (20.0 / 25.4))
        assert f["names"] == ["Spot 1"] and f["kinds"] == [2] and f["samples"] == 4
        coverage = blocks(stack.images[k][..., 3] / 255.0, rows, cols, stack.pixel_pitch_mm, 360)
        white = f["array"][..., 3] / 65535.0
        np.testing.assert_allclose(white, coverage, atol=1 / 65535)
        assert coverage.any()
        ticket = path.with_suffix(".xml").read_text()
        assert path.stem in ticket and "HotfolderJob" in ticket
    previews = sorted((rip / "printed").glob("*.png"))
    assert len(previews) == 5


def test_rejected_tile_is_held_with_the_rips_reason_and_resumes(
        tmp_path, capsys, tiny_stack, tiny_profiles, flatbed):
    rip, jobs = tmp_path / "rip", tmp_path / "jobs"
    code, summary, err = run_print(capsys, tiny_stack, flatbed, tiny_profiles[1],
                                   f"sim://rip?out={rip}&fault=reject&after=2", jobs)
    assert code == 1 and summary["outcome"] == "held"
    states = [t["state"] for t in summary["tiles"]]
    assert states == ["done", "done", "held", "pending", "pending"]
    msg = summary["tiles"][2]["message"]
    assert "rejected" in msg and "report" in msg.lower()
    assert len(list((rip / "hotfolder" / "error").glob("*.tif"))) == 1
    # the operator fixes the queue; the resumed job sends tile 2 under a new job id
    job = summary["job_id"]
    code = main(["print", "--resume", job, "--jobs-dir", str(jobs), "--yes", "--json",
                 "--device", f"sim://rip?out={rip}"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and [t["state"] for t in out["tiles"]] == ["done"] * 5
    assert len(list((rip / "hotfolder" / "success").glob("*-t02-*.tif"))) == 1


@pytest.mark.parametrize("fault,words", [("silent", "never picked it up"),
                                         ("crash", "crashed mid-job")])
def test_unanswered_tile_is_held_with_a_clear_message(
        tmp_path, capsys, tiny_stack, tiny_profiles, flatbed, fault, words):
    rip = tmp_path / "rip"
    code, summary, err = run_print(capsys, tiny_stack, flatbed, tiny_profiles[1],
                                   f"sim://rip?out={rip}&fault={fault}", tmp_path / "jobs")
    assert code == 1 and summary["tiles"][0]["state"] == "held", summary
    assert [t["state"] for t in summary["tiles"][1:]] == ["pending"] * 4
    msg = summary["tiles"][0]["message"]
    assert "no result from the RIP" in msg and words in msg
    assert "misfeed" not in msg                                   # not the ALPS advice
    visible = [p for p in (rip / "hotfolder").iterdir() if p.is_file()]
    if fault == "silent":                                         # withdrawn, ticket first
        assert visible == [] and "withdrew" in msg
        # and the advice does not then say they are still there to be picked up
        assert "still there" not in msg and "nothing of this tile is left" in msg
    else:
        assert len(list((rip / "hotfolder" / "working").iterdir())) == 2


def test_a_hot_folder_watched_by_a_separate_rip(tmp_path, capsys, tiny_stack, tiny_profiles):
    """hotfolder://PATH with the simulated RIP watching that folder, as a real RIP would."""
    from drivers.flatbed.rip_checks import make_validator
    from drivers.hotfolder.simulator import SimulatedRip
    from drivers.hotfolder.watch import HotFolderLayout
    from profiles import load_printer, load_tile

    hot = tmp_path / "share" / "in"
    hot.mkdir(parents=True)
    printer_path = write_flatbed_profile(tmp_path / "printers", ticket="printfactory")
    printer, tile = load_printer(printer_path), load_tile(tiny_profiles[1])
    layout = HotFolderLayout.from_uri_path(hot)
    rip = SimulatedRip(layout, validator=make_validator(printer, tile), ticket="printfactory",
                       settle_s=0.1, poll_s=0.02)
    with rip:
        code, summary, _ = run_print(capsys, tiny_stack, printer_path, tiny_profiles[1],
                                     f"hotfolder://{hot}", tmp_path / "jobs")
    assert code == 0, summary
    assert len(rip.finished) == 5 and all(j.status == "printed" for j in rip.finished)
    # the RIP saw every file whole: each pick's hash is the hash of a file in success/
    import hashlib

    done = {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in (hot / "success").iterdir()}
    assert all(done[r.name] == r.sha256 for r in rip.picked)


def test_escp2_tiles_decode_back_to_the_halftoned_planes(tmp_path, capsys, tiny_stack,
                                                         tiny_profiles):
    flatbed = write_flatbed_profile(tmp_path / "printers", dpi=360)   # ESC/P2 units: 1440 / n
    from drivers.flatbed.tile_driver import Escp2TileDriver
    from profiles import load_printer, load_tile

    out = tmp_path / "prints"
    code, summary, _ = run_print(capsys, tiny_stack, flatbed, tiny_profiles[1],
                                 f"sim://escp2?out={out}", tmp_path / "jobs")
    assert code == 0 and [t["state"] for t in summary["tiles"]] == ["done"] * 5
    ledger = [json.loads(line) for line in (out / "printed.jsonl").read_text().splitlines()]
    assert len(ledger) == 5
    printer, tile = load_printer(flatbed), load_tile(tiny_profiles[1])
    stack = read_stack(tiny_stack)
    driver = Escp2TileDriver(printer, tile, stack, "file:///dev/null")
    for k in range(5):
        data = driver.prepare(k).data
        assert ledger[k]["sha256"] == __import__("hashlib").sha256(data).hexdigest()
        assert_decodes_to_the_plan(data, stack, printer, tile, k)


def test_escp2_refuses_a_real_device_while_white_is_unverified(tmp_path, capsys, tiny_stack,
                                                               tiny_profiles, flatbed):
    code = main(["print", str(tiny_stack), "--printer", str(flatbed), "--tile",
                 str(tiny_profiles[1]), "--device", "usb://1234:5678", "--jobs-dir",
                 str(tmp_path / "jobs"), "--yes"])
    err = capsys.readouterr().err
    assert code == 2 and "unverified" in err and "--allow-unverified-white" in err
    assert not (tmp_path / "jobs").exists() or not any((tmp_path / "jobs").iterdir())


def test_dry_run_on_a_flatbed_writes_pictures(tmp_path, capsys, tiny_stack, tiny_profiles,
                                              flatbed):
    code = main(["print", str(tiny_stack), "--printer", str(flatbed), "--tile",
                 str(tiny_profiles[1]), "--dry-run", "--jobs-dir", str(tmp_path / "jobs"),
                 "--yes", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["dry_run"]
    pictures = [Path(p) for p in summary["pictures"]]
    assert any(p.name == "assembled_sheet.png" for p in pictures)
    from PIL import Image

    tile0 = np.asarray(Image.open(next(p for p in pictures if p.name == "tile_00.png")))
    assert tile0.size > 0


def test_rip_sim_command_in_another_process(tmp_path, capsys, tiny_stack, tiny_profiles):
    """``multilayer rip-sim`` watching the folder from a separate process, as a real RIP does."""
    import subprocess
    import sys
    import time

    printer = write_flatbed_profile(tmp_path / "printers", ticket="json")
    hot = tmp_path / "hot"
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from commands import main; "
                             "sys.exit(main(sys.argv[1:]))", "rip-sim", str(hot), "--printer",
                             str(printer), "--tile", str(tiny_profiles[1]), "--settle-s", "0.2",
                             "--poll-s", "0.05"], stdout=subprocess.PIPE, text=True,
                            cwd=Path(__file__).resolve().parents[2])
    try:
        deadline = time.monotonic() + 30
        while not hot.is_dir() and time.monotonic() < deadline:
            time.sleep(0.05)
        code, summary, _ = run_print(capsys, tiny_stack, printer, tiny_profiles[1],
                                     f"hotfolder://{hot}", tmp_path / "jobs")
    finally:
        proc.terminate()
        out = proc.communicate(timeout=10)[0]
    assert code == 0 and [t["state"] for t in summary["tiles"]] == ["done"] * 5, summary
    assert out.count(": printed") == 5
    assert len(list((hot / "success").glob("*.tif"))) == 5
    assert len(list((hot / "success").glob("*.json"))) == 5          # the JSON tickets
