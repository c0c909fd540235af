"""Issue 4's acceptance test: kill ``multilayer print`` at every journal save, resume, count prints.

A 5-tile job (the tiny Spot stack) prints on ``sim://alps-md5500`` in a subprocess with
``MULTILAYER_TEST_KILL_AFTER_SAVE=N`` (the runner SIGKILLs itself right after its N-th journal
save), for N = 1, 2, ... until a run completes without being killed. After each kill the job is
resumed (a subprocess again) by an "operator who looks at the printer": an interrupted tile
whose job bytes are in the simulator's ledger (``printed.jsonl``, fsynced before the printer
acknowledges the last chunk) printed, so ``--printed N``; otherwise ``--reprint N``. In the end
every tile must have printed exactly once by the ledger, the journal must load cleanly and
``multilayer jobs --json`` must report the job done. Two trials run at a time (2 cores); the
expected number of saves is run at once, and the search goes on if none of them completed.

Also: a truncated journal is recovered from its backup (and the operator decides the tile the
backup left interrupted), and with the backup gone too the job is refused, never restarted; a
kill inside the very first journal save leaves no job (``jobs`` and ``--resume`` agree); a job
folder whose journal and backup are gone is refused as damaged; a live journal damaged after a
kill makes resume ask about the tile the lost save started; and a hot-folder job is killed at
every one of its saves while a RIP keeps running on the folder: the RIP's folders settle each
tile by themselves except right after a tile's ``sending`` save, and every tile prints once.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from drivers.jobs.journal import Journal
from drivers.jobs.runner import KILL_ENV
from commands import main
from jobs_testing import ledger_counts

ROOT = Path(__file__).resolve().parents[2]
N_TILES, PASSES = 5, 4
#: Journal saves of one uninterrupted run: the new journal, then per tile sending, sent, one per
#: pass on the head and done. Each is a kill point.
SAVES = 1 + N_TILES * (3 + PASSES)


def sim_uri(out: Path) -> str:
    return f"sim://alps-md5500?out={out}&polls_per_pass=1&render=0"


def cli(args, kill_after: int | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != KILL_ENV}
    env["OMP_NUM_THREADS"] = env["OPENBLAS_NUM_THREADS"] = "1"   # two trials share two cores
    if kill_after is not None:
        env[KILL_ENV] = str(kill_after)
    return subprocess.run([sys.executable, "-m", "commands", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def only_job(jobs: Path) -> Path:
    (folder,) = [d for d in jobs.iterdir() if d.is_dir() and not d.name.startswith(".")]
    return folder


def trial(n: int, base: Path, stack: Path, profiles, shas: list[str]) -> dict:
    """Print killed after save ``n``, resume once like an operator; return what happened."""
    jobs, out = base / f"kill-{n:02d}" / "jobs", base / f"kill-{n:02d}" / "sim"
    first = cli(["print", stack, "--printer", profiles[0], "--tile", profiles[1], "--device",
                 sim_uri(out), "--jobs-dir", jobs, "--yes", "--json"], kill_after=n)
    if first.returncode == 0:
        return {"n": n, "killed": False, "jobs": jobs, "out": out}
    assert first.returncode == -signal.SIGKILL, f"kill {n}: {first.returncode}\n{first.stderr}"
    folder = only_job(jobs)
    journal = Journal.load(folder / "journal.json")
    assert not journal.recovered_from_backup and journal.seq == n
    printed = ledger_counts(out)
    flags = []
    for i in journal.interrupted():
        flags += ["--printed" if printed[shas[i]] else "--reprint", i]
    resumed = cli(["print", "--resume", folder.name, "--jobs-dir", jobs, "--yes", "--json", *flags])
    assert resumed.returncode == 0, f"kill {n}, resume {flags}: {resumed.stderr}"
    summary = json.loads(resumed.stdout)
    assert summary["state"] == "done" and [t["state"] for t in summary["tiles"]] == ["done"] * N_TILES
    return {"n": n, "killed": True, "jobs": jobs, "out": out, "flags": flags,
            "states": [t.state for t in journal.tiles]}


def test_killed_at_every_journal_save_each_tile_prints_exactly_once(
        tmp_path, capsys, tiny_stack, tiny_profiles, tiny_job_sha):
    assert len(set(tiny_job_sha)) == N_TILES
    args = (tmp_path, tiny_stack, tiny_profiles, tiny_job_sha)
    with ThreadPoolExecutor(max_workers=2) as pool:     # N = 1 .. SAVES + 1, two at a time
        results = list(pool.map(lambda k: trial(k, *args), range(1, SAVES + 2)))
    while all(r["killed"] for r in results):            # more saves than expected: go on
        assert len(results) < 3 * SAVES, "the print never completed unkilled"
        results.append(trial(len(results) + 1, *args))
    results = results[:min(r["n"] for r in results if not r["killed"])]
    killed = [r for r in results if r["killed"]]
    completed = min(r["n"] for r in results if not r["killed"])
    # every save up to the last was a kill point, and then a run got through
    assert [r["n"] for r in killed] == list(range(1, completed)) and completed == SAVES + 1
    decided = [f for r in killed for f in r["flags"][::2]]
    assert "--printed" in decided and "--reprint" in decided       # both kinds of crash seen
    for r in results:
        assert ledger_counts(r["out"]) == {sha: 1 for sha in tiny_job_sha}, r
        journal = Journal.load(only_job(r["jobs"]) / "journal.json")
        assert not journal.recovered_from_backup and journal.summary()["state"] == "done"
        capsys.readouterr()
        assert main(["jobs", "--jobs-dir", str(r["jobs"]), "--json"]) == 0
        (job,) = json.loads(capsys.readouterr().out)["jobs"]
        assert job["state"] == "done" and job["counts"]["done"] == N_TILES
    print(f"{len(killed)} kill points, all resumed to exactly one print per tile")


def finished_job(tmp_path, capsys, stack, profiles):
    jobs, out = tmp_path / "jobs", tmp_path / "sim"
    assert main(["print", str(stack), "--printer", str(profiles[0]), "--tile", str(profiles[1]),
                 "--device", sim_uri(out), "--jobs-dir", str(jobs), "--yes"]) == 0
    capsys.readouterr()
    return jobs, out, only_job(jobs)


def test_a_truncated_journal_is_recovered_from_its_backup(tmp_path, capsys, tiny_stack,
                                                          tiny_profiles, tiny_job_sha):
    jobs, out, folder = finished_job(tmp_path, capsys, tiny_stack, tiny_profiles)
    live = folder / "journal.json"
    live.write_bytes(live.read_bytes()[:200])          # truncated: the last save is lost
    args = ["print", "--resume", folder.name, "--jobs-dir", str(jobs), "--yes", "--json"]
    assert main(args) == 3                                # the backup has tile 4 still "sent"
    err = capsys.readouterr().err
    assert "recovered" in err and "journal.json.bak" in err and "--printed N" in err
    assert main(args + ["--printed", "4"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["state"] == "done" and s["printed_this_run"] == []
    assert ledger_counts(out) == {sha: 1 for sha in tiny_job_sha}
    assert not Journal.load(live).recovered_from_backup


def test_a_journal_without_a_usable_backup_is_refused_not_restarted(tmp_path, capsys, tiny_stack,
                                                                    tiny_profiles):
    jobs, out, folder = finished_job(tmp_path, capsys, tiny_stack, tiny_profiles)
    live, bak = folder / "journal.json", folder / "journal.json.bak"
    live.write_bytes(live.read_bytes()[:100])
    bak.write_bytes(b"")
    before = (live.read_bytes(), bak.read_bytes(), (out / "printed.jsonl").read_bytes())
    assert main(["print", "--resume", folder.name, "--jobs-dir", str(jobs), "--yes"]) == 2
    err = capsys.readouterr().err
    assert "both unusable" in err and "NOT restarted" in err
    assert (live.read_bytes(), bak.read_bytes(), (out / "printed.jsonl").read_bytes()) == before
    assert main(["jobs", "--jobs-dir", str(jobs)]) == 0
    assert "unusable" in capsys.readouterr().out


@pytest.mark.parametrize("flags, words", [
    (["--reprint", "1"], "use them with --resume"),
    (["--dry-run", "--device", "sim://alps-md5500"], "leave out --device"),
])
def test_bad_arguments_exit_2(tmp_path, capsys, tiny_stack, tiny_profiles, flags, words):
    assert main(["print", str(tiny_stack), "--printer", str(tiny_profiles[0]), "--tile",
                 str(tiny_profiles[1]), "--jobs-dir", str(tmp_path), "--yes", *flags]) == 2
    assert words in capsys.readouterr().err


# ---------------------------------------------------------------------------- issue 12's cases
_DIE_IN_FIRST_SAVE = """
import os, signal, sys
from pathlib import Path
import drivers.jobs.journal as jmod

def dying(path, data, *, backup=True):
    # the very first journal save dies after writing its .new, before the rename
    Path(str(path) + ".new").write_bytes(data)
    os.kill(os.getpid(), signal.SIGKILL)

jmod.atomic_replace_with_backup = dying
from commands import main
sys.exit(main(sys.argv[1:]))
"""


def jobs_listing(capsys, jobs: Path, as_json: bool = True):
    capsys.readouterr()
    assert main(["jobs", "--jobs-dir", str(jobs)] + (["--json"] if as_json else [])) == 0
    out = capsys.readouterr().out
    return json.loads(out)["jobs"] if as_json else out


def first_print(tiny_stack, tiny_profiles, out: Path, jobs: Path, kill_after=None):
    return cli(["print", tiny_stack, "--printer", tiny_profiles[0], "--tile", tiny_profiles[1],
                "--device", sim_uri(out), "--jobs-dir", jobs, "--yes", "--json"],
               kill_after=kill_after)


def test_killed_during_the_very_first_save_jobs_and_resume_agree(tmp_path, capsys, tiny_stack,
                                                                 tiny_profiles, tiny_job_sha):
    """SIGKILL inside the first journal save: ``jobs`` and ``--resume`` must tell the same story.
    The first journal is part of the atomic job-folder creation, so no job exists at all: there
    is nothing to resume, and printing again prints every tile once."""
    jobs, out = tmp_path / "jobs", tmp_path / "sim"
    env = {k: v for k, v in os.environ.items() if k != KILL_ENV}
    died = subprocess.run([sys.executable, "-c", _DIE_IN_FIRST_SAVE, "print", str(tiny_stack),
                           "--printer", str(tiny_profiles[0]), "--tile", str(tiny_profiles[1]),
                           "--device", sim_uri(out), "--jobs-dir", str(jobs), "--yes"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert died.returncode == -signal.SIGKILL, died.stderr
    assert jobs_listing(capsys, jobs) == []                  # no job half-made...
    assert not [d for d in jobs.iterdir() if not d.name.startswith(".")]   # ...none to resume
    assert ledger_counts(out) == {}                          # and nothing was sent
    again = first_print(tiny_stack, tiny_profiles, out, jobs)
    assert again.returncode == 0, again.stderr
    assert ledger_counts(out) == {sha: 1 for sha in tiny_job_sha}
    [job] = jobs_listing(capsys, jobs)
    assert job["state"] == "done"


def test_a_job_left_with_only_a_complete_first_save_starts_from_it(tmp_path, capsys, tiny_stack,
                                                                   tiny_profiles, tiny_job_sha):
    """A job folder written before the first journal was part of its creation, killed in that
    first save: job.json and a complete journal.json.new. Nothing was sent, so ``jobs`` lists it
    pending and ``--resume`` starts it."""
    jobs, out = tmp_path / "jobs", tmp_path / "sim"
    assert first_print(tiny_stack, tiny_profiles, out, jobs, kill_after=1).returncode == \
        -signal.SIGKILL
    folder = only_job(jobs)
    (folder / "journal.json").rename(folder / "journal.json.new")
    [job] = jobs_listing(capsys, jobs)
    assert job["state"] == "pending" and "nothing was sent yet" in job["recovery_note"]
    resumed = cli(["print", "--resume", folder.name, "--jobs-dir", jobs, "--yes", "--json"])
    assert resumed.returncode == 0, resumed.stderr
    assert ledger_counts(out) == {sha: 1 for sha in tiny_job_sha}


def test_a_job_folder_whose_journal_and_backup_are_gone_is_refused(tmp_path, capsys, tiny_stack,
                                                                   tiny_profiles):
    jobs, out = tmp_path / "jobs", tmp_path / "sim"
    killed_at = 1 + 2 * (3 + PASSES)                         # tile 1 done
    assert first_print(tiny_stack, tiny_profiles, out, jobs, kill_after=killed_at).returncode \
        == -signal.SIGKILL
    folder = only_job(jobs)
    for name in ("journal.json", "journal.json.bak"):
        (folder / name).unlink()
    before = ledger_counts(out)
    resumed = cli(["print", "--resume", folder.name, "--jobs-dir", jobs, "--yes"])
    assert resumed.returncode == 2 and "damaged" in resumed.stderr, resumed.stderr
    assert "NOT restarted" in resumed.stderr and "Traceback" not in resumed.stderr
    assert ledger_counts(out) == before                      # not a tile printed again
    [job] = jobs_listing(capsys, jobs)
    assert job["state"] == "broken" and "damaged" in job["error"]


def test_a_damaged_journal_after_a_kill_asks_about_the_tile_the_lost_save_started(
        tmp_path, capsys, tiny_stack, tiny_profiles, tiny_job_sha):
    """Killed right after the save that journalled tile 2 ``sending``, then the live journal is
    damaged: the backup (one save older) has tile 2 pending. Resume must ask about tile 2, not
    print it again silently; ``jobs`` says why."""
    jobs, out = tmp_path / "jobs", tmp_path / "sim"
    sending_2 = 1 + 2 * (3 + PASSES) + 1
    assert first_print(tiny_stack, tiny_profiles, out, jobs, kill_after=sending_2).returncode \
        == -signal.SIGKILL
    folder = only_job(jobs)
    assert Journal.load(folder / "journal.json").tile(2).state == "sending"
    live = folder / "journal.json"
    live.write_bytes(live.read_bytes()[:300])                # damaged after the kill
    text = jobs_listing(capsys, jobs, as_json=False)
    assert "note: the journal was recovered" in text and "tile 2 may have been started" in text
    args = ["print", "--resume", folder.name, "--jobs-dir", jobs, "--yes", "--json"]
    asked = cli(args)
    assert asked.returncode == 3, asked.stderr
    assert "tile 2" in asked.stderr and "lost save may have started" in asked.stderr
    assert "--reprint 2" in asked.stderr
    printed = ledger_counts(out)
    flag = "--printed" if printed[tiny_job_sha[2]] else "--reprint"
    resumed = cli(args + [flag, 2])
    assert resumed.returncode == 0, resumed.stderr
    assert ledger_counts(out) == {sha: 1 for sha in tiny_job_sha}


#: Journal saves of an uninterrupted hot-folder job: the new journal, then per tile sending,
#: sent (the drop is complete), its one pass printing (the RIP's first status) and done.
HOT_SAVES = 1 + N_TILES * 4


def rip_ledger_counts(out: Path) -> Counter:
    """Tiles the RIP printed, by tile index, from its own ledger (not from the journal)."""
    from drivers.hotfolder.simulator import read_ledger

    return Counter(int(line["job_id"][4:6]) for line in read_ledger(out)
                   if line["status"] == "printed")


def hot_trial(n: int, base: Path, stack: Path, tile: Path, printer: Path) -> dict:
    """A hot-folder print killed after save ``n`` while a RIP keeps running on the folder; once
    the RIP is idle, resume; an operator decides only what the folders cannot tell, from the
    RIP's ledger."""
    from flatbed_testing import flatbed_rip

    hot, out, jobs = base / f"hot-{n:02d}" / "in", base / f"hot-{n:02d}" / "rip", \
        base / f"hot-{n:02d}" / "jobs"
    hot.mkdir(parents=True)
    with flatbed_rip(hot, printer, tile, out=out) as rip:
        first = cli(["print", stack, "--printer", printer, "--tile", tile, "--device",
                     f"hotfolder://{hot}", "--jobs-dir", jobs, "--yes", "--json"],
                    kill_after=n)
        if first.returncode == 0:
            return {"n": n, "killed": False, "out": out, "hot": hot}
        assert first.returncode == -signal.SIGKILL, f"kill {n}: {first.stderr}"
        end = time.monotonic() + 30
        while [p for p in hot.iterdir() if p.is_file()] or any(hot.glob("working/*")):
            assert time.monotonic() < end, f"kill {n}: the RIP never went idle"
            time.sleep(0.05)                       # the RIP finishes what it was given
        folder = only_job(jobs)
        args = ["print", "--resume", folder.name, "--jobs-dir", jobs, "--yes", "--json"]
        resumed = cli(args)
        flags = []
        if resumed.returncode == 3:                # the folders could not tell: decide
            printed = rip_ledger_counts(out)
            for i in Journal.load(folder / "journal.json").interrupted():
                flags += ["--printed" if printed[i] else "--reprint", i]
            resumed = cli(args + flags)
        assert resumed.returncode == 0, f"kill {n}, resume {flags}: {resumed.stderr}"
        assert rip.errors == []
    return {"n": n, "killed": True, "out": out, "hot": hot, "flags": flags}


def test_a_hot_folder_job_killed_at_every_save_prints_each_tile_once(tmp_path, tiny_stack,
                                                                     tiny_profiles):
    from flatbed_testing import write_flatbed_profile

    printer = write_flatbed_profile(tmp_path / "printers", timeout=60)
    args = (tmp_path, tiny_stack, tiny_profiles[1], printer)
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda k: hot_trial(k, *args), range(1, HOT_SAVES + 2)))
    assert [r["killed"] for r in results] == [True] * HOT_SAVES + [False]
    for r in results:
        assert rip_ledger_counts(r["out"]) == {k: 1 for k in range(N_TILES)}, r
        assert [len(list((r["hot"] / "success").glob(f"ml-t{k:02d}-*.tif")))
                for k in range(N_TILES)] == [1] * N_TILES, r
    # the RIP's folders settled every kill but the one right after a tile's 'sending' save
    # (nothing dropped yet, nothing anywhere): that one the operator decides
    asked = [r["n"] for r in results if r["killed"] and r["flags"]]
    assert asked == [2 + 4 * k for k in range(N_TILES)], asked
