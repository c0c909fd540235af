"""Flatbed print jobs that stop and resume: Ctrl-C while the RIP has the tile, late verdicts, the
device checked before a job exists, ESC/P2 to files, dry-run housekeeping and what the notes say.

The RIP is :class:`drivers.hotfolder.simulator.SimulatedRip` watching a real folder from this
process (as a RIP on a share would), while ``multilayer print`` runs in a subprocess that gets a
real SIGINT. What printed is counted from the RIP's success folder and its ledger, not from the
journal.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from commands import main
from fab.exchange.stack_folder import read_stack
from flatbed_testing import assert_decodes_to_the_plan, flatbed_rip, write_flatbed_profile

ROOT = Path(__file__).resolve().parents[2]


def run_print(capsys, *argv):
    code = main(["print", *map(str, argv), "--yes", "--json"])
    out = capsys.readouterr()
    return code, json.loads(out.out), out.err


def start_print(stack, printer, tile, device, jobs) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "commands", "print", str(stack), "--printer",
                             str(printer), "--tile", str(tile), "--device", device,
                             "--jobs-dir", str(jobs), "--yes", "--json"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(predicate, timeout_s: float = 60.0, what: str = "") -> None:
    end = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.02)


def interrupt(proc: subprocess.Popen) -> tuple[int, str]:
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, err


def tiffs_of_tile(hot: Path, k: int) -> list[Path]:
    return sorted((hot / "success").glob(f"ml-t{k:02d}-*.tif"))


def assert_each_tile_printed_once(summary: dict, hot: Path, this_run: list[int]) -> None:
    """Every tile done, ``this_run`` sent in the last run, one TIFF per tile in success/."""
    assert [t["state"] for t in summary["tiles"]] == ["done"] * 5
    assert summary["printed_this_run"] == this_run
    assert [len(tiffs_of_tile(hot, k)) for k in range(5)] == [1] * 5


def only_job(jobs: Path) -> str:
    (folder,) = [d for d in jobs.iterdir() if d.is_dir() and not d.name.startswith(".")]
    return folder.name


@pytest.fixture
def hot(tmp_path):
    folder = tmp_path / "share" / "in"
    folder.mkdir(parents=True)
    return folder


def test_ctrl_c_while_the_rip_is_paused_withdraws_the_tile_and_resume_prints_it_once(
        tmp_path, capsys, tiny_stack, tiny_profiles, hot):
    """The issue's case: Ctrl-C while waiting, the RIP wakes up later. The files must not be
    left in the hot folder (the RIP would print them beside the resumed job's copy)."""
    printer = write_flatbed_profile(tmp_path / "printers", timeout=60)
    jobs = tmp_path / "jobs"
    proc = start_print(tiny_stack, printer, tiny_profiles[1], f"hotfolder://{hot}", jobs)
    wait_for(lambda: list(hot.glob("*.xml")), what="the first drop")     # ticket: dropped last
    code, err = interrupt(proc)
    assert code == 130, err
    assert [p for p in hot.iterdir() if p.is_file()] == []              # nothing left to pick up
    assert "withdrew" in err and "printed on resume" in err
    rip = flatbed_rip(hot, printer, tiny_profiles[1])
    with rip:
        time.sleep(0.3)                                                 # the RIP is awake
        code, summary, err = run_print(capsys, "--resume", only_job(jobs), "--jobs-dir", jobs)
        assert code == 0, err                                           # no decision needed
    assert_each_tile_printed_once(summary, hot, [0, 1, 2, 3, 4])
    assert len(rip.finished) == 5
    # the withdrawn send's tombstones went once the journal stopped needing them
    assert list((hot / ".multilayer-staging").glob("*.withdrawn")) == []


def test_ctrl_c_while_the_rip_processes_is_settled_from_its_success_folder(
        tmp_path, capsys, tiny_stack, tiny_profiles, hot):
    printer = write_flatbed_profile(tmp_path / "printers", timeout=60)
    jobs = tmp_path / "jobs"
    rip = flatbed_rip(hot, printer, tiny_profiles[1], process_s=1.5)
    with rip:
        proc = start_print(tiny_stack, printer, tiny_profiles[1], f"hotfolder://{hot}", jobs)
        wait_for(lambda: list((hot / "working").glob("*.tif")), what="the RIP taking tile 0")
        code, err = interrupt(proc)
        assert code == 130 and "processing" in err, err
        assert rip.wait_finished(1, 30)
        code, summary, err = run_print(capsys, "--resume", only_job(jobs), "--jobs-dir", jobs)
    assert code == 0, err
    assert "from the device's records" in err
    assert_each_tile_printed_once(summary, hot, [1, 2, 3, 4])   # tile 0 was not sent again
    assert len(rip.finished) == 5


def test_a_tile_held_for_a_late_verdict_is_settled_done_on_resume(
        tmp_path, capsys, tiny_stack, tiny_profiles, hot):
    printer = write_flatbed_profile(tmp_path / "printers", timeout=1.0)
    jobs = tmp_path / "jobs"
    with flatbed_rip(hot, printer, tiny_profiles[1], process_s=2.5) as slow:
        code, summary, _ = run_print(capsys, tiny_stack, "--printer", printer, "--tile",
                                     tiny_profiles[1], "--device", f"hotfolder://{hot}",
                                     "--jobs-dir", jobs)
        assert code == 1 and summary["tiles"][0]["state"] == "held"
        assert "never reported" in summary["tiles"][0]["message"]
        assert slow.wait_finished(1, 30)                          # the verdict comes late
    with flatbed_rip(hot, printer, tiny_profiles[1]) as fast:
        code, summary, err = run_print(capsys, "--resume", summary["job_id"], "--jobs-dir",
                                       jobs)
    assert code == 0, err
    assert_each_tile_printed_once(summary, hot, [1, 2, 3, 4])   # --yes did not reprint it
    assert len(fast.finished) == 4


def test_printed_is_accepted_for_a_held_tile(tmp_path, capsys, tiny_stack, tiny_profiles,
                                             tiny_job_sha):
    from jobs_testing import ledger_counts

    out, jobs = tmp_path / "sim", tmp_path / "jobs"
    uri = f"sim://alps-md5500?out={out}&polls_per_pass=1&render=0"
    code, s, _ = run_print(capsys, tiny_stack, "--printer", tiny_profiles[0], "--tile",
                           tiny_profiles[1], "--device", uri + "&fault=ribbon_out&ink=magenta",
                           "--jobs-dir", jobs, "--timeout", "0.5")
    assert code == 1 and s["tiles"][0]["state"] == "held"
    code, s, err = run_print(capsys, "--resume", s["job_id"], "--jobs-dir", jobs, "--device",
                             uri, "--printed", "0")
    assert code == 0, err
    assert [t["state"] for t in s["tiles"]] == ["done"] * 5 and s["printed_this_run"] == [1, 2,
                                                                                          3, 4]
    assert [ledger_counts(out)[sha] for sha in tiny_job_sha[1:]] == [1] * 4


def test_escp2_to_a_file_writes_one_file_per_tile(tmp_path, capsys, tiny_stack, tiny_profiles):
    from profiles import load_printer, load_tile

    flatbed = write_flatbed_profile(tmp_path / "printers", dpi=360)
    out = tmp_path / "out"
    out.mkdir()
    code, summary, err = run_print(capsys, tiny_stack, "--printer", flatbed, "--tile",
                                   tiny_profiles[1], "--device", f"file://{out}/layers.prn",
                                   "--jobs-dir", tmp_path / "jobs")
    assert code == 0, err
    files = sorted(p.name for p in out.iterdir())
    assert files == [f"layers-t{k:02d}.prn" for k in range(5)]
    printer, tile = load_printer(flatbed), load_tile(tiny_profiles[1])
    stack = read_stack(tiny_stack)
    for k in range(5):
        assert_decodes_to_the_plan((out / f"layers-t{k:02d}.prn").read_bytes(), stack, printer,
                                   tile, k)
    assert "layers-t00.prn ... layers-t04.prn" in err


@pytest.mark.parametrize("case", ["hot-file", "hot-missing", "alps-hotfolder", "file-folder",
                                  "alps-file-missing", "alps-usb"])
def test_a_bad_device_is_refused_before_a_job_is_created(tmp_path, capsys, tiny_stack,
                                                         tiny_profiles, case):
    flatbed = write_flatbed_profile(tmp_path / "printers")
    plain = tmp_path / "a-file"
    plain.write_text("x")
    printer, device, words = {
        "hot-file": (flatbed, f"hotfolder://{plain}", f"{plain} is a file, not a folder"),
        "hot-missing": (flatbed, f"hotfolder://{tmp_path}/nowhere",
                        f"{tmp_path}/nowhere does not exist"),
        "alps-hotfolder": (tiny_profiles[0], f"hotfolder://{tmp_path}",
                           "hotfolder:// is a RIP's hot folder"),
        "file-folder": (flatbed, f"file://{tmp_path}", "give a file name, not a folder"),
        "alps-file-missing": (tiny_profiles[0], f"file://{tmp_path}/nowhere/x.rgl",
                              f"{tmp_path}/nowhere does not exist"),
        "alps-usb": (tiny_profiles[0], "usb://zz", "bad USB address 'usb://zz'"),
    }[case]
    jobs = tmp_path / "jobs"
    code = main(["print", str(tiny_stack), "--printer", str(printer), "--tile",
                 str(tiny_profiles[1]), "--device", device, "--jobs-dir", str(jobs), "--yes"])
    err = capsys.readouterr().err
    assert code == 2 and words in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not jobs.exists() or not [p for p in jobs.iterdir() if not p.name.startswith(".")]


def test_dry_run_notes_name_real_folders_and_short_deadlines_in_seconds(
        tmp_path, capsys, tiny_stack, tiny_profiles):
    flatbed = write_flatbed_profile(tmp_path / "printers", timeout=1.5)
    code, summary, err = run_print(capsys, tiny_stack, "--printer", flatbed, "--tile",
                                   tiny_profiles[1], "--dry-run", "--jobs-dir", tmp_path / "jobs")
    assert code == 0, err
    assert "up to 1.5 s" in err and " 0 min" not in err
    named = [m.group(1) for line in err.splitlines() if "hot folder" in line or "dry run" in line
             for m in re.finditer(r"(/[^\s;,()']+)", line)]
    assert named and all(Path(p).exists() for p in named), named


@pytest.mark.parametrize("keep", [False, True])
def test_dry_run_removes_each_tiff_once_its_verdict_is_in(tmp_path, capsys, tiny_stack,
                                                          tiny_profiles, keep):
    flatbed = write_flatbed_profile(tmp_path / "printers")
    code, summary, err = run_print(capsys, tiny_stack, "--printer", flatbed, "--tile",
                                   tiny_profiles[1], "--dry-run", "--jobs-dir", tmp_path / "jobs",
                                   *(["--keep-dry-run-files"] if keep else []))
    assert code == 0, err
    rip = Path(summary["folder"]) / "dry-run" / "rip" / "hotfolder"
    assert len(list(rip.rglob("*.tif"))) == (5 if keep else 0)
    reports = [json.loads(p.read_text()) for p in (rip / "reports").glob("*.json")]
    assert sorted(r["status"] for r in reports) == ["printed"] * 5     # the verdicts stay
    assert any(Path(p).name == "assembled_sheet.png" for p in summary["pictures"])
